"""Figures of the IRL jobs: learned reward maps next to the true ones, and EVD against the number of demonstrations."""
from __future__ import annotations

import csv
from typing import Any

import numpy as np

from distirl.envs.tabular_mdp import TabularMDP


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_reward_maps(path: Any, mdp: TabularMDP, reward: np.ndarray, n: int, title: str = "") -> None:
    """Learned reward next to the true one, as N x N maps."""
    plt = _pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(8, 3.6))
    for ax, data, name in ((axes[0], mdp.true_reward, "true reward"), (axes[1], reward, f"learned ({title})")):
        im = ax.imshow(np.asarray(data).reshape(n, n), cmap="viridis")
        ax.set_title(name)
        fig.colorbar(im, ax=ax, fraction=0.046)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def plot_mountaincar_maps(path: Any, reward: np.ndarray, states: np.ndarray, title: str = "") -> None:
    """Learned reward over (position, velocity) next to the expert's visitation (the true reward is -1)."""
    plt = _pyplot()
    visits = np.bincount(states.ravel(), minlength=401)[:400].reshape(20, 20)
    fig, axes = plt.subplots(1, 2, figsize=(8, 3.6))
    for ax, data, name in ((axes[0], visits, "expert visits (true reward -1/step)"),
                           (axes[1], reward[:400].reshape(20, 20), f"learned ({title})")):
        im = ax.imshow(data, origin="lower", extent=(-1.2, 0.6, -0.07, 0.07), aspect="auto")
        ax.set_xlabel("position")
        ax.set_ylabel("velocity")
        ax.set_title(name, fontsize=9)
        fig.colorbar(im, ax=ax, fraction=0.046)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def write_evd_curve(folder_path: Any, rows: list[dict], title: str = "") -> list[dict[str, float]]:
    """Write evd_table.csv (every run) and evd.png (mean +- std over seeds); return the means."""
    with open(folder_path / "evd_table.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    counts = sorted({r["n_demos"] for r in rows})
    means = []
    for n in counts:
        sel = [r for r in rows if r["n_demos"] == n]
        means.append({"n_demos": n, **{k: float(np.nanmean([r[k] for r in sel]))
                                       for k in ("evd", "evd_relative", "reward_correlation")},
                      "evd_relative_std": float(np.nanstd([r["evd_relative"] for r in sel]))})
    plt = _pyplot()
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(9, 3.6))
    a1.errorbar(counts, [m["evd_relative"] for m in means], yerr=[m["evd_relative_std"] for m in means], marker="o")
    a1.set_xscale("log")
    a1.set_xlabel("demonstrations")
    a1.set_ylabel("EVD / optimal value")
    a1.axhline(0.05, color="grey", linestyle="--", linewidth=1)
    a2.plot(counts, [m["reward_correlation"] for m in means], marker="o")
    a2.set_xscale("log")
    a2.set_xlabel("demonstrations")
    a2.set_ylabel("Pearson r (learned, true)")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(folder_path / "evd.png", dpi=100)
    plt.close(fig)
    return means
