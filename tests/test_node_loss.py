"""Node loss on a 4-node ray.cluster_utils.Cluster: the node of a rollout worker, then the node of the learner, is
removed mid-run; the run goes on, restarts are counted and the recovery time is reported."""
from __future__ import annotations

import json
import subprocess
import sys

import pytest


@pytest.mark.ray
def test_losing_a_workers_node_then_the_learners_node():
    out = subprocess.run([sys.executable, "tests/node_loss_check.py"], capture_output=True, text=True, timeout=400)
    assert out.returncode == 0, out.stderr[-3000:]
    result = json.loads(next(line for line in reversed(out.stdout.splitlines()) if line.startswith('{"worker')))
    assert result["versions"] == list(range(1, 9))          # every update happened, versions continued
    assert result["restarts"] >= 1 and result["learner_restarts"] == 1
    assert len(result["learner_recovery_s"]) == 1 and result["learner_recovery_s"][0] < 120
    assert result["nodes"] == 3                                # head + two nodes left of the four
