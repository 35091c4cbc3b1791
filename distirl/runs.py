"""Run folders: ``runs/<name>/`` with config.yaml, metrics.csv, TensorBoard events, summary.json,
checkpoints/ and plots."""
from __future__ import annotations

import csv
import functools
import json
import math
import os
import subprocess
import time
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import yaml

from distirl.config import REPO_ROOT, ConfigError
from distirl.hardware import cpu_info

CONTRACT_KEYS = ("status", "eval_return", "env_steps", "wall_s", "env_steps_per_s", "restarts", "dropped_messages",
                 "versions", "cpu", "git")
"""Keys every ``summary.json`` carries, whatever the job (``None`` where a job has no such figure)."""
SUMMARY_NUMBERS = ("wall_s", "restarts", "dropped_messages")
"""Contract keys :meth:`RunFolder.write_summary` fills with a number in every summary, whatever the job returns."""
STEP_KEYS = ("env_steps", "env_steps_per_s")
"""Contract keys that are numbers where a job returns ``env_steps`` (``env_steps_per_s`` is computed from it)."""


def library_versions() -> dict[str, str]:
    """Versions of the libraries a result depends on (those importable here)."""
    import importlib.metadata as md

    out = {}
    for name in ("ray", "torch", "gymnasium", "mujoco", "numpy", "cvxpy", "pyzmq"):
        try:
            out[name] = md.version(name)
        except md.PackageNotFoundError:
            out[name] = "absent"
    return out


@functools.cache
def git_state(root: Path = REPO_ROOT) -> dict[str, Any]:
    """``{"commit": sha, "dirty": bool}`` of the checkout the code runs from (``None`` values outside one)."""
    def git(*args: str) -> str | None:
        try:
            out = subprocess.run(["git", *args], cwd=root, capture_output=True, text=True, timeout=10)
        except (OSError, subprocess.TimeoutExpired):
            return None
        return out.stdout.strip() if out.returncode == 0 else None

    commit = git("rev-parse", "HEAD")
    status = git("status", "--porcelain", "--untracked-files=no") if commit else None
    return {"commit": commit, "dirty": None if status is None else bool(status)}


class RunFolder:
    """One run's output folder; metrics go to CSV and TensorBoard at once."""

    def __init__(self, path: str | Path, *, tensorboard: bool = True) -> None:
        self.path = Path(path)
        self.path.mkdir(parents=True, exist_ok=True)
        self.checkpoints = self.path / "checkpoints"
        self.checkpoints.mkdir(exist_ok=True)
        self.metrics_path = self.path / "metrics.csv"
        self.rows: list[dict[str, Any]] = self._read_rows()
        self._columns: list[str] = list(self.rows[0].keys()) if self.rows else []
        self._tb = None
        self._tensorboard = tensorboard
        self._purge_step: int | None = None
        self.started = time.time()

    @classmethod
    def create(cls, out: str | Path, name: str, job: str, *, key: str = "run.out", **kwargs: Any) -> RunFolder:
        """A new folder ``out/name`` (``out/<job>-<timestamp>`` when name is empty); when that one holds a run, or
        another run claims it at the same moment, ``name-<time>`` (then ``name-<time>-2``, ...). A folder is claimed
        by creating its ``metrics.csv`` exclusively, so two runs started together never share one. An ``out`` that is
        a file, lies under one, or cannot be written is a ConfigError naming ``key`` (where ``out`` came from) and the
        path."""
        if not name:
            name = f"{job}-{time.strftime('%Y%m%d-%H%M%S')}"
        out = Path(out)
        blocker = next((p for p in (out, *out.parents) if p.exists()), None)
        if blocker is not None and not blocker.is_dir():
            raise ConfigError(f"{key}: {out} cannot hold run folders: {blocker} is a file, not a folder")
        stamp = time.strftime("%H%M%S")
        for attempt in range(1000):
            path = out / (name if attempt == 0 else f"{name}-{stamp}" + (f"-{attempt}" if attempt > 1 else ""))
            try:
                path.mkdir(parents=True, exist_ok=True)
                os.close(os.open(path / "metrics.csv", os.O_CREAT | os.O_EXCL | os.O_WRONLY))
            except FileExistsError:
                if path.is_dir():
                    continue
                raise ConfigError(f"{key}: cannot make the run folder {path}: a file of that name is there") from None
            except OSError as exc:
                raise ConfigError(f"{key}: cannot make the run folder {path}: {exc.strerror or exc}") from None
            return cls(path, **kwargs)
        raise RuntimeError(f"no free run folder for {name!r} under {out}")

    def _read_rows(self) -> list[dict[str, Any]]:
        return read_rows(self.metrics_path) if self.metrics_path.exists() else []

    def rewind(self, step: int) -> float:
        """Drop the rows logged after ``step`` (work a resumed run discards and redoes from its checkpoint there;
        TensorBoard purges its events after it the same way) and return the seconds of training logged up to it (the
        largest ``wall_s`` kept; 0 when none), from which the resumed run's ``wall_s`` continues."""
        kept = [r for r in self.rows if not _finite(r.get("step")) or r["step"] <= step]
        if len(kept) != len(self.rows):
            self.rows = kept
            self._rewrite_csv()
        self._purge_step = step + 1
        walls = [float(r["wall_s"]) for r in self.rows if _finite(r.get("wall_s"))]
        return max(walls, default=0.0)

    def write_config(self, data: Mapping[str, Any]) -> None:
        """Write the resolved config as ``config.yaml``."""
        (self.path / "config.yaml").write_text(yaml.safe_dump(dict(data), sort_keys=False))

    def log(self, step: int, metrics: Mapping[str, Any]) -> None:
        """Append one row of scalar metrics at ``step`` (env steps, or episodes for tabular jobs)."""
        row = {"step": int(step)}
        row.update({k: _scalar(v) for k, v in metrics.items() if _scalar(v) is not None})
        self.rows.append(row)
        new_cols = [k for k in row if k not in self._columns]
        if new_cols or not self.metrics_path.exists():
            self._columns += new_cols
            self._rewrite_csv()
        else:
            with self.metrics_path.open("a", newline="") as fh:
                csv.DictWriter(fh, self._columns).writerow(row)
        writer = self._writer()
        if writer is not None:
            for k, v in row.items():
                if k != "step" and isinstance(v, (int, float)):
                    writer.add_scalar(k, v, step)

    def _rewrite_csv(self) -> None:
        with self.metrics_path.open("w", newline="") as fh:
            w = csv.DictWriter(fh, self._columns)
            w.writeheader()
            w.writerows(self.rows)

    def _writer(self) -> Any:
        if not self._tensorboard:
            return None
        if self._tb is None:
            from torch.utils.tensorboard import SummaryWriter

            self._tb = SummaryWriter(str(self.path / "tb"), purge_step=self._purge_step)
        return self._tb

    def write_summary(self, summary: Mapping[str, Any], status: str = "completed") -> dict[str, Any]:
        """Write ``summary.json``: the job's keys completed to :data:`CONTRACT_KEYS` (wall time, throughput, the
        run's ``status``: completed, failed or interrupted, library versions, the CPU and the git commit)."""
        out: dict[str, Any] = {"wall_s": round(time.time() - self.started, 3), "status": status}
        out.update({k: _jsonable(v) for k, v in summary.items()})
        for key in ("eval_return", "env_steps"):
            out.setdefault(key, None)
        out.setdefault("restarts", 0)
        out.setdefault("dropped_messages", 0)
        if "env_steps_per_s" not in out:
            steps, wall = out["env_steps"], out["wall_s"]
            out["env_steps_per_s"] = round(steps / wall, 1) if isinstance(steps, (int, float)) and wall > 0 else None
        out.setdefault("versions", library_versions())
        out.setdefault("cpu", cpu_info())
        out.setdefault("git", git_state())
        (self.path / "summary.json").write_text(json.dumps(out, indent=2, sort_keys=True))
        return out

    def plot(
        self,
        y: str | Sequence[str],
        *,
        x: str = "step",
        filename: str = "learning_curve.png",
        hlines: Mapping[str, float] | None = None,
        title: str = "",
    ) -> Path | None:
        """Plot metric columns ``y`` against ``x`` from metrics.csv; horizontal reference lines."""
        ys = [y] if isinstance(y, str) else list(y)
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(6, 4))
        drawn = False
        for col in ys:
            pts = [(r[x], r[col]) for r in self.rows if _finite(r.get(col)) and _finite(r.get(x))]
            if pts:
                ax.plot(*zip(*pts), label=col)
                drawn = True
        for label, value in (hlines or {}).items():
            ax.axhline(value, linestyle="--", color="grey", linewidth=1)
            ax.annotate(label, (0.01, value), xycoords=("axes fraction", "data"), fontsize=8, color="grey")
        ax.set_xlabel(x)
        ax.set_title(title or self.path.name)
        if drawn:
            ax.legend()
        fig.tight_layout()
        path = self.path / filename
        fig.savefig(path, dpi=100)
        plt.close(fig)
        return path

    def close(self) -> None:
        """Flush TensorBoard events."""
        if self._tb is not None:
            self._tb.close()
            self._tb = None


def read_rows(metrics_csv: Path) -> list[dict[str, Any]]:
    """The rows of a run's ``metrics.csv``, numbers parsed, empty cells None."""
    with metrics_csv.open() as fh:
        return [{k: _parse(v) for k, v in row.items()} for row in csv.DictReader(fh)]


def evaluations(rows: Iterable[Mapping[str, Any]]) -> list[tuple[int, float, float]]:
    """``(env steps, eval_return, wall_s)`` of each logged evaluation in metric rows: the env steps of the evaluated
    policy (``eval_env_steps``; a row without it was evaluated at its ``step``) and the seconds of training when
    the result was logged (nan where not logged)."""
    out = []
    for r in rows:
        if _finite(r.get("eval_return")):
            steps = r.get("eval_env_steps")
            wall = r.get("wall_s")
            out.append((int(steps if _finite(steps) else r["step"]), float(r["eval_return"]),
                        float(wall) if _finite(wall) else math.nan))
    return out


def _finite(v: Any) -> bool:
    return isinstance(v, (int, float)) and math.isfinite(v)


def _scalar(v: Any) -> Any:
    if hasattr(v, "item") and getattr(v, "size", 1) == 1:
        v = v.item()
    if isinstance(v, bool):
        return int(v)
    if isinstance(v, (int, float, str)):
        return v
    return None


def _parse(v: str) -> Any:
    if v is None or v == "":
        return None
    try:
        f = float(v)
    except ValueError:
        return v
    return int(f) if f.is_integer() and "." not in v and "e" not in v.lower() else f


def _jsonable(v: Any) -> Any:
    if hasattr(v, "tolist"):
        return v.tolist()
    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v
