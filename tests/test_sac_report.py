"""bench.sac_report on run folders written here: ours (metrics.csv) and SB3's (curve.csv) side by side."""
from __future__ import annotations

import csv
from pathlib import Path

import pytest

from bench.sac_report import first_reaching, read_curve, report


def _write(path: Path, step: str, returns: list[float], every: int = 10_000) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=[step, "eval_return", "wall_s", "critic_loss"])
        w.writeheader()
        for i, r in enumerate(returns):
            w.writerow({step: (i + 1) * every, "eval_return": r, "wall_s": 30.0 * (i + 1), "critic_loss": ""})
            w.writerow({step: (i + 1) * every, "eval_return": "", "wall_s": "", "critic_loss": 1.5})


def test_steps_to_the_target_per_side_and_seed(tmp_path):
    _write(tmp_path / "a" / "metrics.csv", "step", [100, 2000, 3100, 2500])
    _write(tmp_path / "b" / "metrics.csv", "step", [100, 3050, 3200])
    _write(tmp_path / "c" / "metrics.csv", "step", [100, 200, 300])                  # never gets there
    _write(tmp_path / "s" / "curve.csv", "env_steps", [50, 500, 900, 3000])
    assert read_curve(tmp_path / "a")[2] == (30_000, 3100.0, 90.0) and len(read_curve(tmp_path / "s")) == 4
    assert first_reaching(read_curve(tmp_path / "c"), 3000) == (None, None)
    out = report([str(tmp_path / d) for d in "abc"], [str(tmp_path / "s")], 3000, tmp_path / "fig.png")
    ours, sb3 = out["distirl"], out["sb3"]
    assert [ours["runs"][d]["steps_to_target"] for d in "abc"] == [30_000, 20_000, None]
    assert ours["median_steps_to_target"] == 30_000 and ours["median_wall_s_to_target"] == 90.0
    assert ours["median_last_return"] == 2500 and ours["runs"]["a"]["best_return"] == 3100
    assert sb3["median_steps_to_target"] == 40_000 and sb3["runs"]["s"]["wall_s_to_target"] == 120.0
    assert Path(out["plot"]).stat().st_size > 1000


def test_a_folder_without_a_curve_is_named(tmp_path):
    with pytest.raises(FileNotFoundError, match="empty: neither metrics.csv nor curve.csv"):
        read_curve(tmp_path / "empty")
