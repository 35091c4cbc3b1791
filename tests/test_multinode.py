"""Two Ray nodes (ray.cluster_utils.Cluster): the learner binds its node's address, workers join."""
from __future__ import annotations

import json
import subprocess
import sys

import pytest


@pytest.mark.ray
def test_two_node_cluster_trains():
    out = subprocess.run([sys.executable, "tests/multinode_check.py"], capture_output=True, text=True, timeout=400)
    assert out.returncode == 0, out.stderr[-3000:]
    result = json.loads(out.stdout.strip().splitlines()[-1])
    assert result["nodes"] == 2 and result["multi_node"]
    assert result["versions"] == [1, 2, 3]
    # several nodes: the learner binds the node address Ray uses (here loopback), on a real port
    assert result["endpoint"].startswith("tcp://127.0.0.1:")
    assert result["group_versions"] == [1, 2] and result["group_identical"]     # two learners across the nodes
