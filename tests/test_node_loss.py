"""Node loss on a 4-node ray.cluster_utils.Cluster: the node of a rollout worker, then the node of the learner, is
removed mid-run; the run goes on, restarts are counted and the recovery time is reported. Ray may notice the
learner's loss an update or two late; the learner then resumes from the last checkpoint and redoes them."""
from __future__ import annotations

import json
import subprocess
import sys

import pytest


@pytest.mark.ray
@pytest.mark.slow
def test_losing_a_workers_node_then_the_learners_node():
    out = subprocess.run([sys.executable, "tests/node_loss_check.py"], capture_output=True, text=True, timeout=240)
    assert out.returncode == 0, out.stderr[-3000:]
    result = json.loads(next(line for line in reversed(out.stdout.splitlines()) if line.startswith('{"worker')))
    v = result["versions"]
    assert len(v) == 8 and v[:5] == [1, 2, 3, 4, 5]          # every update happened; a worker's loss costs none
    after = v[5:]                                            # the learner's node went after the checkpoint at 5:
    resets = [i for i in range(1, len(after)) if after[i] != after[i - 1] + 1]
    assert after[0] == 6 and len(resets) <= 1 and all(after[i] == 6 for i in resets)   # at most one restore to 5
    assert result["restarts"] >= 1 and result["learner_restarts"] == 1
    assert len(result["learner_recovery_s"]) == 1 and result["learner_recovery_s"][0] < 120
    assert result["nodes"] == 3                                # head + two nodes left of the four
