"""Strict, typed configuration: YAML files and ``--set`` overrides into frozen dataclasses.

Every component owns a small frozen dataclass; a job's config is a tree of them. Loading is strict:
an unknown key, a wrong type or a value outside its allowed set raises :class:`ConfigError`, which
names the dotted key, the file and the allowed keys or values.
"""
from __future__ import annotations

import dataclasses
import types
import typing
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, TypeVar, get_args, get_origin, get_type_hints

import yaml

REPO_ROOT = Path(__file__).resolve().parent.parent
"""The checkout's root: relative config, demonstration and data paths are tried against it."""
DEFAULT_CONFIG = REPO_ROOT / "configs" / "default.yaml"
"""The job ``python launch.py`` runs without ``--config``."""

T = TypeVar("T")


class ConfigError(ValueError):
    """A configuration problem; the message names the key and the file."""


@dataclass(frozen=True)
class RunConfig:
    """Settings every job shares: naming, budget, seed and output folder."""

    name: str = ""
    """Run folder name under ``out``; empty means ``<job>-<timestamp>``."""
    seed: int = 0
    """Base seed; rollout worker i uses ``seed + 1000 * i``."""
    total_env_steps: int = 100_000
    """Environment-step budget (episodes for tabular jobs are derived by the job itself)."""
    out: str = "runs"
    """Parent folder of run folders: an absolute path, or a relative one resolved against ``$DISTIRL_RUNS`` when that
    is set, else against the current directory (refused inside Ray's temporary copy of a job's working directory)."""
    checkpoint_every: int = 10
    """Write a checkpoint every this many learner updates (and always on exit)."""
    max_wall_s: float = 0.0
    """Stop after this many seconds of wall time; 0 means no limit."""

    def __post_init__(self) -> None:
        if self.total_env_steps < 0:
            raise ConfigError(f"run.total_env_steps must be >= 0, got {self.total_env_steps}")
        if self.checkpoint_every < 1:
            raise ConfigError(f"run.checkpoint_every must be >= 1, got {self.checkpoint_every}")


def _type_name(tp: Any) -> str:
    return getattr(tp, "__name__", None) or str(tp).replace("typing.", "")


def _convert(value: Any, tp: Any, key: str, source: str) -> Any:
    """Check and convert one YAML value to the annotated type ``tp``."""
    origin = get_origin(tp)
    where = f"key '{key}' in {source}"
    if tp is Any:
        return value
    if origin is Literal:
        allowed = get_args(tp)
        if value not in allowed:
            raise ConfigError(f"{where}: {value!r} is not one of {list(allowed)}")
        return value
    if origin in (typing.Union, types.UnionType):
        args = get_args(tp)
        if value is None and type(None) in args:
            return None
        errors = []
        for arg in args:
            if arg is type(None):
                continue
            try:
                return _convert(value, arg, key, source)
            except ConfigError as exc:
                errors.append(str(exc))
        raise ConfigError(f"{where}: {value!r} matches none of {[_type_name(a) for a in args]}")
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, Mapping):
            raise ConfigError(f"{where}: expected a mapping of {tp.__name__} fields, got {value!r}")
        return build(tp, value, source=source, prefix=key)
    if origin in (tuple, list):
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{where}: expected a list, got {value!r}")
        args = get_args(tp)
        if origin is tuple and args and args[-1] is not Ellipsis:
            if len(args) != len(value):
                raise ConfigError(f"{where}: expected {len(args)} items, got {len(value)}")
            items = [_convert(v, a, f"{key}[{i}]", source) for i, (v, a) in enumerate(zip(value, args))]
        else:
            inner = args[0] if args else Any
            items = [_convert(v, inner, f"{key}[{i}]", source) for i, v in enumerate(value)]
        return tuple(items) if origin is tuple else items
    if origin is dict:
        if not isinstance(value, Mapping):
            raise ConfigError(f"{where}: expected a mapping, got {value!r}")
        return dict(value)
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: expected true or false, got {value!r}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            if isinstance(value, float) and value.is_integer():
                return int(value)
            raise ConfigError(f"{where}: expected an integer, got {value!r}")
        return value
    if tp is float:
        if isinstance(value, str):  # PyYAML reads 1e-3 (no dot) as a string
            try:
                return float(value)
            except ValueError:
                pass
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where}: expected a number, got {value!r}")
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where}: expected a string, got {value!r}")
        return value
    raise ConfigError(f"{where}: unsupported annotation {tp!r}")


def build(cls: type[T], data: Mapping[str, Any], *, source: str = "<dict>", prefix: str = "") -> T:
    """Build dataclass ``cls`` from a mapping, rejecting unknown keys and wrong types."""
    hints = get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls) if f.init]
    unknown = [k for k in data if k not in names]
    if unknown:
        key = f"{prefix}.{unknown[0]}" if prefix else str(unknown[0])
        raise ConfigError(f"unknown key '{key}' in {source}; allowed keys here: {sorted(names)}")
    kwargs = {}
    for name in names:
        if name in data:
            key = f"{prefix}.{name}" if prefix else name
            kwargs[name] = _convert(data[name], hints[name], key, source)
    try:
        obj = cls(**kwargs)
    except ConfigError as exc:
        raise ConfigError(f"{exc} (in {source})") from None
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"invalid '{prefix or cls.__name__}' in {source}: {exc}") from None
    check_unused_sections(obj, source=source, prefix=prefix)
    return obj


def check_unused_sections(obj: Any, *, source: str = "<dict>", prefix: str = "") -> None:
    """Refuse settings in sections the config will not use: a config dataclass may define
    ``unused_sections() -> {field: the setting that would use it}``; such a field must keep its defaults."""
    unused = getattr(obj, "unused_sections", None)
    if unused is None:
        return
    defaults = {f.name: f for f in dataclasses.fields(obj)}
    for name, needs in unused().items():
        f = defaults[name]
        default = f.default_factory() if f.default_factory is not dataclasses.MISSING else f.default
        changed = _changed_keys(to_dict(getattr(obj, name)), to_dict(default))
        if changed:
            key = f"{prefix}.{name}" if prefix else name
            raise ConfigError(f"section '{key}' in {source} is not used by this config (it is used with {needs}); "
                              f"it sets {', '.join(f'{key}.{k}' for k in changed)}: remove it or set {needs}")


def _changed_keys(value: Any, default: Any, path: str = "") -> list[str]:
    if isinstance(value, dict) and isinstance(default, dict):
        return [k for name in value for k in _changed_keys(value[name], default.get(name), f"{path}{name}.")]
    return [] if value == default else [path.rstrip(".")]


def to_dict(obj: Any) -> Any:
    """Plain-data view of a config tree (tuples become lists), for YAML and JSON."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: to_dict(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, (list, tuple)):
        return [to_dict(v) for v in obj]
    if isinstance(obj, dict):
        return {k: to_dict(v) for k, v in obj.items()}
    return obj


def parse_override(text: str) -> tuple[list[str], Any]:
    """Split ``a.b.c=value`` into its key path and YAML-parsed value."""
    if "=" not in text:
        raise ConfigError(f"--set expects KEY=VALUE, got {text!r}")
    key, raw = text.split("=", 1)
    if not key:
        raise ConfigError(f"--set expects KEY=VALUE, got {text!r}")
    return key.split("."), yaml.safe_load(raw) if raw != "" else ""


def apply_overrides(data: dict[str, Any], overrides: list[str]) -> dict[str, Any]:
    """Return a copy of ``data`` with each ``a.b=v`` override written in."""
    out = _deep_copy(data)
    for text in overrides:
        path, value = parse_override(text)
        node = out
        for part in path[:-1]:
            child = node.setdefault(part, {})
            if not isinstance(child, dict):
                raise ConfigError(f"--set {text}: '{part}' is a value, not a section")
            node = child
        node[path[-1]] = value
    return out


def _deep_copy(data: Any) -> Any:
    if isinstance(data, dict):
        return {k: _deep_copy(v) for k, v in data.items()}
    if isinstance(data, list):
        return [_deep_copy(v) for v in data]
    return data


def load_yaml(path: str | Path) -> dict[str, Any]:
    """Read a YAML mapping, with an error naming the file when it is missing or not a mapping."""
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"config file not found: {p}")
    try:
        data = yaml.safe_load(p.read_text()) or {}
    except yaml.YAMLError as exc:
        raise ConfigError(f"{p}: not valid YAML: {exc}") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{p}: the top level must be a mapping of sections")
    return data


__all__ = [
    "ConfigError",
    "RunConfig",
    "apply_overrides",
    "build",
    "check_unused_sections",
    "load_yaml",
    "parse_override",
    "to_dict",
]
