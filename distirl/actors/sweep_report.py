"""The report of a finished sweep: a row per trial (:func:`trial_rows`), ``trials.csv``, ``best.json``,
``heatmap.png`` and, for a ``scaling`` key, ``scaling.png`` (``cfg`` is the sweep's
:class:`~distirl.actors.sweep.SweepConfig`); a report that fails leaves its rows in ``trials-failed.csv`` and no
``trials.csv``."""
from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from typing import Any


def is_grid(spec: Any) -> bool:
    """Whether a sweep param spec is a grid (a list or ``{grid: [...]}``)."""
    return isinstance(spec, list) or (isinstance(spec, dict) and "grid" in spec)


def override_text(key: str, value: Any) -> str:
    """``key=value`` for ``--set``, with floats written so YAML reads them back as floats."""
    if isinstance(value, float):
        text = repr(value)
        if "e" in text and "." not in text:
            text = text.replace("e", ".0e")
    else:
        text = json.dumps(value)
    return f"{key}={text}"


def trial_rows(cfg: Any, grid: Any) -> list[dict[str, Any]]:
    """One row per trial of Tune's result ``grid``: swept values, reported scalars, run folder and error (if any)."""
    rows = []
    for result in grid:
        metrics = dict(result.metrics or {})
        row: dict[str, Any] = {"trial_id": metrics.get("trial_id", "")}
        row.update({k: result.config.get(k) for k in cfg.params})
        row["error"] = "" if result.error is None else str(result.error).strip().splitlines()[-1][:300]
        skip = {"trial_id", "run_dir", "config", "date", "hostname", "node_ip", "pid", "timestamp",
                "time_this_iter_s", "time_total_s", "time_since_restore", "iterations_since_restore",
                "training_iteration", "checkpoint_dir_name", "done"}
        row.update({k: v for k, v in metrics.items() if k not in skip and not isinstance(v, dict)})
        row["run_dir"] = metrics.get("run_dir", "")
        rows.append(row)
    rows.sort(key=lambda r: str(r["trial_id"]))
    return rows


def _ok(row: dict[str, Any], metric: str) -> bool:
    v = row.get(metric)
    return not row["error"] and isinstance(v, (int, float)) and math.isfinite(v)


FAILED_CSV = "trials-failed.csv"
"""Where the trial rows go when the report fails (every trial failed, or a plot broke): never ``trials.csv``,
which a sweep folder holds only once its report is complete."""


def write_report(root: Path, cfg: Any, rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Write ``trials.csv``, ``heatmap.png`` and ``best.json``; return the best trial's record. ``trials.csv`` comes
    last, once the rest is written: on any failure the rows are left in :data:`FAILED_CSV` instead and no
    ``best.json`` is written."""
    columns: list[str] = []
    for row in rows:
        columns += [k for k in row if k not in columns]
    staged = root / "trials.csv.partial"
    with staged.open("w", newline="") as fh:
        writer = csv.DictWriter(fh, columns)
        writer.writeheader()
        writer.writerows(rows)
    try:
        best = _report(root, cfg, rows)
    except BaseException:
        staged.replace(root / FAILED_CSV)
        raise
    (root / FAILED_CSV).unlink(missing_ok=True)
    staged.replace(root / "trials.csv")
    return best


def _report(root: Path, cfg: Any, rows: list[dict[str, Any]]) -> dict[str, Any]:
    good = [r for r in rows if _ok(r, cfg.metric)]
    if not good:
        first = next((r["error"] for r in rows if r["error"]), f"no trial reported the metric {cfg.metric!r}")
        raise RuntimeError(f"sweep {root}: every trial failed ({len(rows)} trials; their rows are in {FAILED_CSV}); "
                           f"first error: {first}")
    pick = max if cfg.mode == "max" else min
    best_row = pick(good, key=lambda r: r[cfg.metric])
    best = {
        "metric": cfg.metric,
        "mode": cfg.mode,
        "value": best_row[cfg.metric],
        "params": {k: best_row[k] for k in cfg.params},
        "overrides": [override_text(k, best_row[k]) for k in cfg.params],
        "trial_id": best_row["trial_id"],
        "run_dir": best_row["run_dir"],
        "summary": {k: v for k, v in best_row.items()
                    if k not in cfg.params and k not in ("trial_id", "run_dir", "error", "experiment_tag")},
        "num_trials": len(rows),
        "num_failed": len(rows) - len(good),
        "base": cfg.base,
    }
    plot_heatmap(root / "heatmap.png", cfg, good)
    if cfg.scaling:
        plot_scaling(root / "scaling.png", cfg, good)
    (root / "best.json").write_text(json.dumps(best, indent=2, sort_keys=True, default=str))
    return best


def plot_scaling(path: Path, cfg: Any, rows: list[dict[str, Any]]) -> Path:
    """The metric (mean over repeats) against the ``scaling`` key, with linear scaling from its smallest value."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    by: dict[float, list[float]] = {}
    for r in rows:
        by.setdefault(float(r[cfg.scaling]), []).append(float(r[cfg.metric]))
    xs = sorted(by)
    mean = [sum(by[x]) / len(by[x]) for x in xs]
    fig, ax = plt.subplots(figsize=(6, 4.5))
    ax.plot(xs, mean, "o-", label=cfg.metric)
    if xs[0] > 0:
        ax.plot(xs, [mean[0] * x / xs[0] for x in xs], "--", color="grey", label=f"linear in {cfg.scaling}")
    ax.set_xticks(xs, [f"{x:g}" for x in xs])
    ax.set(xlabel=cfg.scaling, ylabel=cfg.metric, title=f"{Path(cfg.base).stem}: {cfg.metric} against {cfg.scaling}")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_heatmap(path: Path, cfg: Any, rows: list[dict[str, Any]]) -> Path:
    """Metric over two swept keys: a cell grid (mean over repeats) for grids, a scatter otherwise."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    keys = list(cfg.heatmap) or list(cfg.params)[:2]
    vals = [r[cfg.metric] for r in rows]
    fig, ax = plt.subplots(figsize=(7, 5.5))
    if len(keys) == 1:
        ax.scatter([r[keys[0]] for r in rows], vals)
        ax.set(xlabel=keys[0], ylabel=cfg.metric)
    elif all(is_grid(cfg.params[k]) for k in keys):
        xv, yv = (sorted({r[k] for r in rows}) for k in keys)
        cells: dict[tuple[Any, Any], list[float]] = {}
        for r in rows:
            cells.setdefault((r[keys[0]], r[keys[1]]), []).append(float(r[cfg.metric]))
        grid = np.full((len(yv), len(xv)), np.nan)
        for (x, y), cell in cells.items():
            grid[yv.index(y), xv.index(x)] = float(np.mean(cell))
        fig.colorbar(ax.imshow(grid, origin="lower", aspect="auto", cmap="viridis"), ax=ax, label=cfg.metric)
        label = [f"{v:g}" if isinstance(v, float) else str(v) for v in xv + yv]
        ax.set_xticks(range(len(xv)), label[:len(xv)], rotation=45)
        ax.set_yticks(range(len(yv)), label[len(xv):])
        for (i, j), v in np.ndenumerate(grid):
            if grid.size <= 400 and np.isfinite(v):
                ax.text(j, i, f"{v:.3f}", ha="center", va="center", fontsize=6, color="w")
        ax.set(xlabel=keys[0], ylabel=keys[1])
    else:
        sc = ax.scatter([r[keys[0]] for r in rows], [r[keys[1]] for r in rows], c=vals, cmap="viridis")
        fig.colorbar(sc, ax=ax, label=cfg.metric)
        ax.set(xlabel=keys[0], ylabel=keys[1])
    peak = max(vals) if cfg.mode == "max" else min(vals)
    ax.set_title(f"{cfg.metric} ({cfg.mode} {peak:.4f}) over {len(rows)} trials")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
