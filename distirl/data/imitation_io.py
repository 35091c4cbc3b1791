"""Reading trajectories saved by the ``imitation`` library (its condensed .npz, or a HuggingFace ``datasets`` arrow
folder) into a :class:`~distirl.data.demos.DemoSet`; pickled fields (``infos``) are never read."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from distirl.data.demos import DemoError, DemoSet, from_trajectories, read_npz


def _imitation_npz(p: Path) -> list[dict[str, np.ndarray]]:
    """The ``imitation`` library's condensed .npz: obs/acts concatenated, ``indices`` = K-1 split points."""
    data = read_npz(p, "not an imitation-library trajectories .npz (obs, acts, terminal, indices[, rews])",
                    keys=("obs", "acts", "terminal", "indices", "rews"))   # 'infos' (pickled objects) is never read
    for key in ("obs", "acts", "terminal", "indices"):
        if key not in data:
            raise DemoError(f"{p}: missing field '{key}' of the imitation .npz trajectory format")
    obs, acts, term, idx = data["obs"], data["acts"], data["terminal"], data["indices"].astype(np.int64)
    rews = data.get("rews")
    k = len(term)
    if len(idx) != k - 1:
        raise DemoError(f"{p}: field 'indices' has {len(idx)} split points for {k} trajectories (expected {k - 1})")
    obs_parts = np.split(obs, idx + np.arange(k - 1) + 1)
    act_parts = np.split(acts, idx)
    rew_parts = np.split(rews, idx) if rews is not None else [np.zeros(len(a), np.float32) for a in act_parts]
    return [{"obs": o, "actions": a, "rewards": r, "terminated": bool(t), "truncated": not bool(t)}
            for o, a, r, t in zip(obs_parts, act_parts, rew_parts, term)]


def _imitation_arrow(p: Path) -> list[dict[str, np.ndarray]]:
    """A HuggingFace ``datasets`` folder (``save_to_disk``): one row per trajectory, columns obs, acts,
    infos, terminal and optionally rews, in Arrow stream files listed by ``state.json``."""
    import pyarrow as pa

    state = p / "state.json"
    if state.is_file():
        files = [p / f["filename"] for f in json.loads(state.read_text()).get("_data_files", [])]
    else:
        files = sorted(p.glob("*.arrow"))
    if not files:
        raise DemoError(f"{p}: no .arrow data files in this imitation/datasets folder")
    out = []
    for f in files:
        with pa.memory_map(str(f)) as src:
            try:
                table = pa.ipc.open_stream(src).read_all()
            except pa.ArrowInvalid:
                table = pa.ipc.open_file(src).read_all()
        cols = set(table.column_names)
        for key in ("obs", "acts", "terminal"):
            if key not in cols:
                raise DemoError(f"{f}: missing column '{key}' of the imitation trajectory format")
        rows = table.select([c for c in ("obs", "acts", "terminal", "rews") if c in cols]).to_pylist()
        for row in rows:
            acts = np.asarray(row["acts"])
            rews = np.asarray(row["rews"], np.float32) if "rews" in row else np.zeros(len(acts), np.float32)
            out.append({"obs": np.asarray(row["obs"], np.float32), "actions": acts, "rewards": rews,
                        "terminated": bool(row["terminal"]), "truncated": not bool(row["terminal"])})
    return out


def read_imitation(path: str | Path, *, env_id: str = "", command: str = "") -> DemoSet:
    """Read trajectories saved by the ``imitation`` library (its datasets folder or its older .npz) by format."""
    p = Path(path)
    if not p.exists():
        raise DemoError(f"imitation trajectories not found: {p}")
    trajs = _imitation_arrow(p) if p.is_dir() else _imitation_npz(p)
    for i, t in enumerate(trajs):
        if len(t["obs"]) != len(t["actions"]) + 1:
            raise DemoError(f"{p}: trajectory {i} has {len(t['obs'])} obs for {len(t['actions'])} actions "
                            "(expected one more obs than actions)")
    meta = {"env_id": env_id, "command": command or f"read_imitation({str(p)!r})",
            "expert_return": float(np.mean([t["rewards"].sum() for t in trajs])) if trajs else float("nan")}
    return from_trajectories(trajs, meta=meta, source=str(p))
