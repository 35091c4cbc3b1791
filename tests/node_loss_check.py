"""Run by tests/test_node_loss.py in a fresh process: a 4-node ray.cluster_utils.Cluster on loopback (a head
without CPUs and three nodes), from which the node of a rollout worker and then the node of the learner are
removed mid-run; prints one JSON line with what survived."""
import faulthandler
import json
import os
import sys
import time

os.environ["RAY_USAGE_STATS_ENABLED"] = "0"
os.environ["RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"] = "0"
faulthandler.dump_traceback_later(float(os.environ.get("NODE_LOSS_DUMP_S", "200")))  # where a stalled run waits

import ray  # noqa: E402
from ray._private.state import actors as actor_table  # noqa: E402
from ray.cluster_utils import Cluster  # noqa: E402

from distirl.actors.runner import make_backend  # noqa: E402
from distirl.jobs.training import resolve_config  # noqa: E402

FAST_HEALTH = {"health_check_period_ms": 500, "health_check_failure_threshold": 4}

cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": 0, "node_ip_address": "127.0.0.1",
                                                       "include_dashboard": False, "_system_config": FAST_HEALTH})
nodes = [cluster.add_node(num_cpus=2, node_ip_address="127.0.0.1") for _ in range(3)]
ray.init(address=cluster.address, log_to_driver=False)


def node_of(actor) -> str:
    """The node id of the process that runs ``actor`` now (Ray's actor table)."""
    return actor_table(actor._actor_id.hex())["Address"]["NodeID"]


def remove(node_id: str) -> None:
    node = next(n for n in cluster.list_all_nodes() if n.node_id == node_id)
    cluster.remove_node(node, allow_graceful=False)


START = time.monotonic()


def note(what: str) -> None:
    """A timestamped progress line on stderr (the test shows it when the run fails)."""
    print(f"[{time.monotonic() - START:6.1f} s] {what}", file=sys.stderr, flush=True)


def train(backend, n: int) -> list[int]:
    versions = []
    for _ in range(n):
        versions.append(backend.train_step()["policy_version"])
        note(f"update -> policy version {versions[-1]}")
        backend.broadcast()
    return versions


try:
    _, cfg = resolve_config("configs/cartpole_ppo.yaml", ["learner.train_batch_size=1024", "workers.step_timeout_s=1",
                                                          "workers.learner_cpus=1", "workers.worker_cpus=1",
                                                          "workers.stall_timeout_s=60"])
    backend = make_backend(cfg, num_workers=2, serial=False, address=None)
    out = {}
    try:
        versions = train(backend, 2)
        backend.state()
        learner_node = node_of(backend.learner)
        victim = next(i for i, w in enumerate(backend.workers) if node_of(w) != learner_node)
        remove(node_of(backend.workers[victim]))
        note(f"removed the node of rollout worker {victim}")
        t0 = time.monotonic()
        versions += train(backend, 3)
        out["worker_node_recovery_s"] = time.monotonic() - t0
        backend.state()
        cluster.add_node(num_cpus=2, node_ip_address="127.0.0.1")        # the cluster replaces the lost node
        note("added a node")
        learner_node = node_of(backend.learner)
        out["workers_on_learners_node"] = sum(node_of(w) == learner_node for w in backend.workers)
        remove(learner_node)
        note("removed the learner's node")
        t0 = time.monotonic()
        versions += train(backend, 3)
        out.update(learner_node_recovery_s=time.monotonic() - t0, versions=versions, restarts=backend.restarts,
                   learner_restarts=backend.learner_restarts, learner_recovery_s=backend.recovery_s,
                   nodes=len([n for n in ray.nodes() if n["Alive"]]))
    finally:
        backend.close()
    print(json.dumps(out))
finally:
    ray.shutdown()
    cluster.shutdown()
sys.exit(0)
