"""Run by tests/test_multinode.py in a fresh process: a 2-node ray.cluster_utils.Cluster on loopback, one learner,
then a group of two."""
import json
import os
import sys

os.environ["RAY_USAGE_STATS_ENABLED"] = "0"
# Keep every address on loopback: otherwise Ray rewrites 127.0.0.1 to this machine's interface IP.
os.environ["RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"] = "0"

import ray  # noqa: E402
from ray.cluster_utils import Cluster  # noqa: E402

from distirl.actors.runner import make_backend  # noqa: E402
from distirl.jobs.training import resolve_config  # noqa: E402

cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": 1, "node_ip_address": "127.0.0.1",
                                                       "include_dashboard": False})
cluster.add_node(num_cpus=2, node_ip_address="127.0.0.1")
ray.init(address=cluster.address, log_to_driver=False)
try:
    _, cfg = resolve_config("configs/cartpole_ppo.yaml", ["learner.train_batch_size=1024"])
    backend = make_backend(cfg, num_workers=2, serial=False, address=None)
    try:
        versions = []
        for _ in range(3):
            versions.append(backend.train_step()["policy_version"])
            backend.broadcast()
        nodes = len([n for n in ray.nodes() if n["Alive"]])
        result = {"endpoint": backend.endpoint.address, "versions": versions, "nodes": nodes,
                  "multi_node": backend.multi_node}
    finally:
        backend.close()
    # a learner group of two across the nodes: gloo binds the nodes' addresses
    _, cfg = resolve_config("configs/cartpole_ppo.yaml", ["learner.train_batch_size=1024", "learner.num_learners=2"])
    backend = make_backend(cfg, num_workers=2, serial=False, address=None)
    try:
        group_versions = []
        for _ in range(2):
            group_versions.append(backend.train_step()["policy_version"])
            backend.broadcast()
        weights = [ray.get(m.get_weights.remote())[1] for m in backend.learners.members]
        result.update(group_versions=group_versions,
                      group_identical=all((weights[0][k] == weights[1][k]).all() for k in weights[0]))
    finally:
        backend.close()
    print(json.dumps(result))
finally:
    ray.shutdown()
    cluster.shutdown()
sys.exit(0)
