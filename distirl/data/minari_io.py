"""Minari import and export of demonstration sets (optional extra: ``pip install -e '.[minari]'``).

Minari stores a dataset by id under ``MINARI_DATASETS_PATH`` (default ``~/.minari/datasets``); each
episode has observations (T + 1), actions (T), rewards, terminations and truncations (T) — the same
per-trajectory layout as :mod:`distirl.data.demos`, so the conversion is exact. Only the local store
is read: nothing is ever downloaded (fetch a remote dataset beforehand with ``minari download ID``).
"""
from __future__ import annotations

import difflib
import os
import warnings
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from distirl.data.demos import MINARI_PREFIX, DemoError, DemoSet, from_trajectories, load_demos


def _minari() -> Any:
    try:
        import minari
    except ImportError:
        raise DemoError("Minari support needs the optional extra 'minari': pip install -e '.[minari]' "
                        '(or pip install "minari[hdf5]")') from None
    return minari


def store_root() -> str:
    """The local Minari store, as Minari resolves it, with where the setting came from."""
    env = os.environ.get("MINARI_DATASETS_PATH")
    if env is not None:
        return f"{env} (MINARI_DATASETS_PATH)"
    return f"{Path.home() / '.minari' / 'datasets'} (MINARI_DATASETS_PATH unset, Minari's default)"


def check_dataset_id(dataset_id: str, *, exists: bool) -> Path:
    """The folder of ``dataset_id`` in the local store; DemoError if the id is malformed, or if the
    dataset is missing (``exists=True``) or already there (``exists=False``)."""
    minari = _minari()
    from minari.dataset.minari_dataset import parse_dataset_id
    from minari.storage import get_dataset_path

    source = f"{MINARI_PREFIX}{dataset_id}"
    try:
        parse_dataset_id(dataset_id)
    except ValueError:
        raise DemoError(f"{source}: malformed Minari dataset id {dataset_id!r} (expected "
                        "[namespace/]name-v<version>, e.g. invertedpendulum/expert-v0)") from None
    folder = Path(get_dataset_path(dataset_id))
    there = (folder / "data").is_dir()
    if exists and not there:
        local = sorted(minari.list_local_datasets())
        close = difflib.get_close_matches(dataset_id, local, n=3)
        hint = f"; close matches: {close}" if close else (f"; local datasets: {local[:8]}" if local else
                                                            "; the store has no datasets")
        raise DemoError(f"{source}: Minari dataset {dataset_id!r} is not in the local store {store_root()}; "
                        f"distirl never downloads (run `minari download {dataset_id}` first, or set "
                        f"MINARI_DATASETS_PATH){hint}")
    if not exists and folder.exists():
        raise DemoError(f"{source}: Minari dataset {dataset_id!r} already exists at {folder} (Minari never "
                        "overwrites: pick another name or version, or delete it with `minari delete`)")
    return folder


def to_minari(demos: DemoSet, dataset_id: str, *, author: str = "distirl") -> Any:
    """Write ``demos`` as the local Minari dataset ``dataset_id`` (e.g. ``hopper/expert-v0``)."""
    minari = _minari()
    from minari.data_collector.episode_buffer import EpisodeBuffer

    if not demos.env_id:
        raise DemoError(f"{demos.source}: meta 'env_id' is empty; Minari needs the env id")
    check_dataset_id(dataset_id, exists=False)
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
    with warnings.catch_warnings():   # Minari's advice to add an author e-mail, a code link and an eval env
        warnings.filterwarnings("ignore", category=UserWarning, module=r"minari\.")
        return minari.create_dataset_from_buffers(
            dataset_id, buffers, env=demos.env_id, algorithm_name=str(demos.meta.get("command", "distirl")),
            author=author, ref_min_score=None if rand is None else float(rand),
            ref_max_score=None if expert is None else float(expert),
            description="exported by distirl.data.minari_io")


def from_minari(dataset_id: str) -> DemoSet:
    """Read the local Minari dataset ``dataset_id`` into a :class:`DemoSet` (validated like an .npz file).

    Only flat Box observations and Box or Discrete actions convert; anything else is a DemoError naming
    the field. Nothing is downloaded: a dataset missing from the local store is a DemoError naming the
    store (``MINARI_DATASETS_PATH``).
    """
    minari = _minari()
    source = f"{MINARI_PREFIX}{dataset_id}"
    check_dataset_id(dataset_id, exists=True)
    try:
        ds = minari.load_dataset(dataset_id, download=False)
    except Exception as exc:  # Minari raises several types for a broken dataset
        raise DemoError(f"{source}: unreadable Minari dataset ({type(exc).__name__}: {exc})") from None
    if not isinstance(ds.observation_space, gym.spaces.Box) or len(ds.observation_space.shape) != 1:
        raise DemoError(f"{source}: field 'obs' has Minari observation space {ds.observation_space}; only flat "
                        "Box observations convert to distirl demonstrations")
    if not isinstance(ds.action_space, (gym.spaces.Box, gym.spaces.Discrete)) or (
            isinstance(ds.action_space, gym.spaces.Box) and len(ds.action_space.shape) != 1):
        raise DemoError(f"{source}: field 'actions' has Minari action space {ds.action_space}; only flat Box "
                        "or Discrete actions convert")
    trajs = []
    for ep in ds.iterate_episodes():
        if len(ep.actions) < 1:
            raise DemoError(f"{source}: episode {ep.id} has no steps (field 'lengths' must be >= 1)")
        if len(ep.observations) != len(ep.actions) + 1:
            raise DemoError(f"{source}: episode {ep.id} has {len(ep.observations)} observations for "
                            f"{len(ep.actions)} actions (field 'obs' needs one more than 'actions')")
        trajs.append({"obs": np.asarray(ep.observations, np.float32), "actions": np.asarray(ep.actions),
                      "rewards": np.asarray(ep.rewards, np.float32), "terminated": bool(ep.terminations[-1]),
                      "truncated": bool(ep.truncations[-1]) and not bool(ep.terminations[-1])})
    if not trajs:
        raise DemoError(f"{source}: field 'lengths' is empty: the Minari dataset has no episodes")
    spec = ds.spec.env_spec
    meta = {"env_id": spec.id if spec is not None else "", "command": f"from_minari({dataset_id!r})",
            "expert_return": float(np.mean([t["rewards"].sum() for t in trajs]))}
    ref_min = ds.storage.metadata.get("ref_min_score")
    if ref_min is not None:
        meta["random_return"] = float(ref_min)
    return from_trajectories(trajs, meta=meta, source=source)


def load_demo_source(source: str | Path, *, obs_space: gym.Space | None = None, act_space: gym.Space | None = None,
                     env_id: str = "") -> DemoSet:
    """``minari:<dataset id>``: that local Minari dataset; anything else: the .npz file :func:`load_demos` reads.
    Either way the set passes the same checks (fields, shapes, NaN, then the spaces and env id when given)."""
    if not (isinstance(source, str) and source.startswith(MINARI_PREFIX)):
        return load_demos(source, obs_space=obs_space, act_space=act_space, env_id=env_id)
    demos = from_minari(source[len(MINARI_PREFIX):])
    if obs_space is not None and act_space is not None:
        demos.check_spaces(obs_space, act_space, env_id)
    return demos
