"""Minari import and export of demonstration sets (optional extra: ``pip install "minari[hdf5]"``).

Minari stores a dataset by id under ``MINARI_DATASETS_PATH`` (default ``~/.minari/datasets``); each
episode has observations (T + 1), actions (T), rewards, terminations and truncations (T) — the same
per-trajectory layout as :mod:`distirl.data.demos`, so the conversion is exact.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from distirl.data.demos import DemoError, DemoSet, from_trajectories


def _minari() -> Any:
    try:
        import minari
    except ImportError:
        raise DemoError('Minari support needs the optional extra: pip install "minari[hdf5]"') from None
    return minari


def to_minari(demos: DemoSet, dataset_id: str, *, author: str = "distirl") -> Any:
    """Write ``demos`` as the local Minari dataset ``dataset_id`` (e.g. ``hopper/expert-v0``)."""
    minari = _minari()
    from minari.data_collector.episode_buffer import EpisodeBuffer

    if not demos.env_id:
        raise DemoError(f"{demos.source}: meta 'env_id' is empty; Minari needs the env id")
    buffers, start, t0 = [], 0, 0
    for k, t in enumerate(demos.lengths.tolist()):
        ends = np.zeros(t, bool)
        term, trunc = ends.copy(), ends.copy()
        term[-1], trunc[-1] = bool(demos.terminated[k]), bool(demos.truncated[k])
        buffers.append(EpisodeBuffer(id=k, observations=demos.obs[start:start + t + 1],
                                     actions=demos.actions[t0:t0 + t], rewards=demos.rewards[t0:t0 + t].tolist(),
                                     terminations=term.tolist(), truncations=trunc.tolist()))
        start, t0 = start + t + 1, t0 + t
    rand, expert = demos.meta.get("random_return"), demos.meta.get("expert_return")
    return minari.create_dataset_from_buffers(
        dataset_id, buffers, env=demos.env_id, algorithm_name=str(demos.meta.get("command", "distirl")),
        author=author, ref_min_score=None if rand is None else float(rand),
        ref_max_score=None if expert is None else float(expert), description="exported by distirl.data.minari_io")


def from_minari(dataset_id: str) -> DemoSet:
    """Read the local Minari dataset ``dataset_id`` into a :class:`DemoSet`."""
    minari = _minari()
    try:
        ds = minari.load_dataset(dataset_id)
    except Exception as exc:  # Minari raises several types for a missing or broken dataset
        raise DemoError(f"Minari dataset {dataset_id!r}: {type(exc).__name__}: {exc}") from None
    trajs = [{"obs": np.asarray(ep.observations, np.float32), "actions": np.asarray(ep.actions),
              "rewards": np.asarray(ep.rewards, np.float32), "terminated": bool(ep.terminations[-1]),
              "truncated": bool(ep.truncations[-1]) and not bool(ep.terminations[-1])}
             for ep in ds.iterate_episodes()]
    spec = ds.spec.env_spec
    meta = {"env_id": spec.id if spec is not None else "", "command": f"from_minari({dataset_id!r})",
            "expert_return": float(np.mean([t["rewards"].sum() for t in trajs])) if trajs else float("nan")}
    ref_min = ds.storage.metadata.get("ref_min_score")
    if ref_min is not None:
        meta["random_return"] = float(ref_min)
    return from_trajectories(trajs, meta=meta, source=f"minari:{dataset_id}")
