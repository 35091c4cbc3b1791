"""bench.imitation_report on run folders written here: normalised scores, steps to 0.9 (a seed that never gets
there counts as infinitely late), medians over seeds, and the per-group and combined plots."""
from __future__ import annotations

import csv
from pathlib import Path

import pytest
import yaml

from bench.imitation_report import median_or_none, report
from distirl.data.demos import load_demos

DEMOS = "data/demos/hopper-v5.npz"


def _run(folder: Path, job: str, seed: int, fractions: list[float], every: int) -> Path:
    """A run folder whose evaluations score ``fractions`` of the way from random to expert, every ``every`` steps
    (one row at step 0 for every = 0, as behavioural cloning writes)."""
    demos = load_demos(DEMOS).head(4)
    expert, rand = float(demos.returns().mean()), float(demos.meta["random_return"])
    folder.mkdir(parents=True)
    cfg = {"job": job, "run": {"seed": seed}, "env": {"id": "Hopper-v5"},
           "imitation": {"demos": DEMOS, "num_trajectories": 4}}
    if job != "bc":                              # a BC run's config has no learner section
        cfg["learner"] = {"algorithm": "ppo"}
    (folder / "config.yaml").write_text(yaml.safe_dump(cfg))
    with open(folder / "metrics.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=["step", "eval_return", "wall_s", "loss"])
        w.writeheader()
        for i, f in enumerate(fractions):
            w.writerow({"step": (i + 1) * every, "eval_return": rand + f * (expert - rand), "wall_s": 10.0 * (i + 1),
                        "loss": 0.5})
            w.writerow({"step": (i + 1) * every, "eval_return": "", "wall_s": "", "loss": 0.4})  # a training row
    return folder


def test_scores_steps_and_medians_over_seeds(tmp_path):
    gail = [_run(tmp_path / "g0", "gail", 0, [0.1, 0.5, 0.95, 0.8], 1000),
            _run(tmp_path / "g1", "gail", 1, [0.2, 0.92, 0.99, 0.97], 1000),
            _run(tmp_path / "g2", "gail", 2, [0.1, 0.2, 0.3, 0.4], 1000)]       # never reaches 0.9
    bc = [_run(tmp_path / "b0", "bc", 0, [0.3], 0), _run(tmp_path / "b1", "bc", 1, [0.5], 0)]
    groups = [["gail", *map(str, gail)], ["bc", *map(str, bc)]]
    out = report(groups, tmp_path / "figs", combined="regime")
    runs = out["gail"]["runs"]
    assert {r["algorithm"] for r in runs} == {"ppo"} and {r["algorithm"] for r in out["bc"]["runs"]} == {"bc"}
    assert [r["steps_to_0.9"] for r in runs] == [3000, 2000, None]
    assert [r["wall_s_to_0.9"] for r in runs] == [30.0, 20.0, None]
    assert [r["best_score"] for r in runs] == pytest.approx([0.95, 0.99, 0.4])
    assert [r["final_score"] for r in runs] == pytest.approx([0.8, 0.97, 0.4])
    assert out["gail"]["median_steps_to_0.9"] == 3000 and out["gail"]["median_best_score"] == pytest.approx(0.95)
    assert runs[0]["mean_score_last_20pct"] == pytest.approx(0.8)            # the evaluations at >= 80 % of 4000
    assert out["bc"]["median_best_score"] == pytest.approx(0.4) and out["bc"]["runs"][0]["env_steps"] == 0
    assert out["gail"]["plot"] is None and Path(out["combined_plot"]).stat().st_size > 1000
    alone = report(groups, tmp_path / "each")                   # without --combined: a plot per group
    assert sorted(p.name for p in (tmp_path / "each").iterdir()) == ["bc.png", "gail.png"]
    assert alone["gail"]["median_steps_to_0.9"] == 3000 and "combined_plot" not in alone


def test_a_median_of_seeds_that_mostly_never_got_there_is_none():
    assert median_or_none([100, None, 300]) == 300
    assert median_or_none([100, None, None]) is None
    assert median_or_none([]) is None
