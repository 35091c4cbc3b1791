"""The ``.npz`` demonstration file: its documented format, validated loading, writing, and the checks of a path to
write before anything is recorded.

File format (``np.savez_compressed``, readable with ``allow_pickle=False``), K trajectories of
lengths T_1..T_K, N = sum T_k transitions:

=============  ===================  ============================================================
field          shape, dtype         meaning
=============  ===================  ============================================================
obs            (N + K, obs_dim) f4  each trajectory's T_k + 1 observations, trajectories in order
actions        (N, act_dim) f4      action taken in obs[t] (``(N,)`` int64 for Discrete spaces)
rewards        (N,) f4              true environment reward of each step
lengths        (K,) i8              T_k, every one >= 1
terminated     (K,) bool            trajectory k ended in a terminal state (no bootstrap)
truncated      (K,) bool            trajectory k was cut by a time limit
meta           () str               JSON: format_version, env_id, observation_space and
                                    action_space ({"type", "shape", "n"}), expert_return (mean
                                    episode return), random_return (mean return of uniform random
                                    actions, when known), command that produced the file, created
=============  ===================  ============================================================
"""
from __future__ import annotations

import json
import os
import zipfile
import zlib
from pathlib import Path

import gymnasium as gym
import numpy as np

from distirl.data.demo_set import DemoError, DemoSet, check_meta

FORMAT_VERSION = 1
FIELDS = ("obs", "actions", "rewards", "lengths", "terminated", "truncated", "meta")
MINARI_PREFIX = "minari:"
"""A demonstration source ``minari:<dataset id>`` names a local Minari dataset (:mod:`distirl.data.minari_io`)."""

NOT_NPZ = "not a demonstrations .npz (np.savez archive of the fields {fields})"


def read_npz(path: Path, what: str = "", exc_type: type[ValueError] = DemoError,
             keys: tuple[str, ...] | None = None) -> dict[str, np.ndarray]:
    """The arrays of the .npz ``path`` (those of ``keys`` that it has, when given), read without unpickling;
    ``exc_type`` naming the file and what it is not (``what``) for anything numpy cannot read as such: a
    truncated or corrupt archive, an empty file, a renamed .npy, a text or pickle file, object arrays."""
    what = what or NOT_NPZ.format(fields=list(FIELDS))

    def fail(why: str) -> ValueError:
        return exc_type(f"{path}: {what}: {why}")

    try:
        data = np.load(path, allow_pickle=False)
    except EOFError:
        raise fail("the file is empty") from None
    except (zipfile.BadZipFile, zlib.error) as exc:
        raise fail(f"a truncated or corrupt zip archive ({exc})") from None
    except ValueError:     # numpy's words are about unpickling; the point is that this is no .npz
        raise fail("a text file, a pickle or a damaged .npy (never unpickled)") from None
    except OSError as exc:
        raise fail(f"unreadable ({exc})") from None
    if not hasattr(data, "files"):
        raise fail(f"a single .npy array of shape {getattr(data, 'shape', '?')}, not an archive of named fields")
    out: dict[str, np.ndarray] = {}
    with data:
        for key in data.files if keys is None else [k for k in keys if k in data.files]:
            try:
                out[key] = data[key]
            except (zipfile.BadZipFile, zlib.error, EOFError, KeyError, OSError) as exc:
                raise fail(f"member '{key}' of the zip archive is corrupt ({type(exc).__name__}: {exc})") from None
            except ValueError:
                raise fail(f"member '{key}' is an object array (never unpickled) or corrupt") from None
    return out


def check_out_path(path: str | Path, flag: str = "--out") -> Path:
    """``path`` as a file to write: a DemoError naming ``flag`` when it is a folder, when a parent is a file or
    when the nearest existing folder above it is not writable (checked before anything is recorded)."""
    p = Path(path)
    if p.is_dir():
        raise DemoError(f"{flag} {p}: is a folder; give a file path (.npz)")
    parent = p.parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        raise DemoError(f"{flag} {p}: {parent} is a file, not a folder")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise DemoError(f"{flag} {p}: folder {parent} is not writable")
    return p


def save_demos(demos: DemoSet, path: str | Path) -> Path:
    """Write ``demos`` to ``path`` (.npz) in the documented format."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    meta = dict(demos.meta, format_version=FORMAT_VERSION)
    meta.setdefault("expert_return", float(demos.returns().mean()))
    with p.open("wb") as fh:
        np.savez_compressed(fh, obs=demos.obs, actions=demos.actions, rewards=demos.rewards, lengths=demos.lengths,
                            terminated=demos.terminated, truncated=demos.truncated, meta=np.array(json.dumps(meta)))
    return p


def load_demos(path: str | Path, *, obs_space: gym.Space | None = None, act_space: gym.Space | None = None,
               env_id: str = "") -> DemoSet:
    """Read and validate a demonstration file; with spaces given, check them too (DemoError on any fault)."""
    p = Path(path)
    if not p.is_file():
        raise DemoError(f"demonstration file not found: {p}")
    arrays = read_npz(p)
    missing = [f for f in FIELDS if f not in arrays]
    if missing:
        raise DemoError(f"{p}: missing field '{missing[0]}' (a demonstration file has {list(FIELDS)})")
    raw = arrays.pop("meta")
    if raw.dtype.kind != "U" or raw.shape != ():
        raise DemoError(f"{p}: field 'meta' must be a 0-d string array of JSON, got {raw.dtype} of shape {raw.shape}")
    try:
        meta = json.loads(str(raw))
    except json.JSONDecodeError as exc:
        raise DemoError(f"{p}: field 'meta' is not JSON ({exc})") from None
    check_meta(meta, str(p))
    if meta.get("format_version") != FORMAT_VERSION:
        raise DemoError(f"{p}: field 'meta' has format_version {meta.get('format_version')!r}, "
                        f"expected {FORMAT_VERSION}")
    demos = DemoSet(**{k: arrays[k] for k in FIELDS if k != "meta"}, meta=meta, source=str(p))
    if obs_space is not None and act_space is not None:
        demos.check_spaces(obs_space, act_space, env_id)
    return demos
