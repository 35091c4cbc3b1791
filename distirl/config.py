"""Strict, typed configuration: YAML files and ``--set`` overrides into frozen dataclasses.

Every component owns a small frozen dataclass; a job's config is a tree of them. Loading is strict:
an unknown key, a wrong type or a value outside its allowed set raises :class:`ConfigError`, which
names the dotted key, where it came from (the file, or ``--set KEY=VALUE`` for an override) and the
allowed keys or values.

Floats must be finite: NaN, +inf and -inf (``.nan``, ``.inf``, and strings such as ``nan`` or ``1e400``
that ``float()`` reads) are refused for every ``float`` field, except that a field accepts the one
non-finite value it declares as its own default. That is the opt-in: ``target_return: float =
float("inf")`` (:class:`~distirl.rl.evaluation.EvalConfig`, "never stop early", the only such field) accepts
``.inf`` and nothing else non-finite, so that every ``config.yaml`` a run folder writes loads back. NaN is
never accepted (it is no default's value: NaN != NaN).

YAML is read with :class:`StrictLoader`: PyYAML's safe loader (no ``!!python`` tags) that also refuses a
key given twice in one mapping (at any level, with its dotted key and line), where PyYAML would keep the
last silently. Config files, sweep files (through :func:`load_yaml`) and ``--set`` values all use it.
``--set a.b=v`` writes one key; ``--set a={b: v}`` merges the mapping into section ``a`` the same way.
"""
from __future__ import annotations

import dataclasses
import math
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

SEED_LIMIT = 2**31
"""``run.seed`` must be below this: the seeds derived from it (``seed + 1000 * (i + 1)`` for rollout worker i,
plus the env copy, a restart's 7919, ``eval.seed_offset`` and the episode index) then stay below 2**32, a 32-bit
seed that every seeding API takes (numpy's legacy ``seed`` the narrowest; torch stops at 2**64), for any sum of
such offsets below 2**31. Negative seeds fail in numpy and gymnasium."""


class ConfigError(ValueError):
    """A configuration problem; the message names the key and the file."""


@dataclass(frozen=True)
class RunConfig:
    """Settings every job shares: naming, budget, seed and output folder."""

    name: str = ""
    """Run folder name under ``out``; empty means ``<job>-<timestamp>``."""
    seed: int = 0
    """Base seed, ``0 <= seed < 2**31`` (:data:`SEED_LIMIT`, which leaves room for the seeds derived from it);
    rollout worker i uses ``seed + 1000 * (i + 1)``."""
    total_env_steps: int = 100_000
    """Environment-step budget (episodes for tabular jobs are derived by the job itself)."""
    out: str = "runs"
    """Parent folder of run folders: an absolute path, or a relative one resolved against ``$DISTIRL_RUNS`` when that
    is set, else against the current directory (refused inside Ray's temporary copy of a job's working directory)."""
    checkpoint_every: int = 10
    """Write a checkpoint every this many learner updates (and always on exit)."""
    max_wall_s: float = 0.0
    """Stop after this many seconds of wall time (finite, >= 0); 0 means no limit."""

    def __post_init__(self) -> None:
        if not 0 <= self.seed < SEED_LIMIT:
            raise ConfigError(f"run.seed must be an integer with 0 <= seed < 2**31 ({SEED_LIMIT}), so that the "
                              f"seeds derived from it (seed + 1000 * (worker + 1), ...) stay valid; got {self.seed}")
        if not 0 <= self.max_wall_s < math.inf:
            raise ConfigError(f"run.max_wall_s must be a finite number >= 0 (0: no limit), got {self.max_wall_s}")
        if self.total_env_steps < 0:
            raise ConfigError(f"run.total_env_steps must be >= 0, got {self.total_env_steps}")
        if self.checkpoint_every < 1:
            raise ConfigError(f"run.checkpoint_every must be >= 1, got {self.checkpoint_every}")


def _type_name(tp: Any) -> str:
    return getattr(tp, "__name__", None) or str(tp).replace("typing.", "")


def _convert(value: Any, tp: Any, key: str, source: str, nonfinite: frozenset[float] = frozenset()) -> Any:
    """Check and convert one YAML value to the annotated type ``tp``; a float must be finite or in ``nonfinite``
    (the field's own non-finite default, see the module docstring)."""
    origin = get_origin(tp)
    where = f"key '{key}' in {source}"
    if tp is Any:
        return _deep_copy(value)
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
                return _convert(value, arg, key, source, nonfinite)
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
        return _deep_copy(dict(value))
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
        return finite_number(value, where, nonfinite)
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where}: expected a string, got {value!r}")
        return value
    raise ConfigError(f"{where}: unsupported annotation {tp!r}")


def finite_number(value: Any, where: str, nonfinite: frozenset[float] = frozenset()) -> float:
    """``value`` (a number, or a string ``float`` reads: PyYAML reads 1e-3, without a dot, as one) as a float; a
    ConfigError naming ``where`` unless it is finite or one of ``nonfinite``."""
    number = value
    if isinstance(value, str):
        try:
            number = float(value)
        except ValueError:
            pass
    if isinstance(number, bool) or not isinstance(number, (int, float)):
        raise ConfigError(f"{where}: expected a number, got {value!r}")
    try:
        number = float(number)
    except OverflowError:                       # an int with hundreds of digits
        number = math.inf
    if not math.isfinite(number) and number not in nonfinite:
        also = f" (or {', '.join(map(str, sorted(nonfinite)))})" if nonfinite else ""
        raise ConfigError(f"{where}: expected a finite number{also}, got {value!r}")
    return number


def _nonfinite_default(f: dataclasses.Field[Any]) -> frozenset[float]:
    """The non-finite value field ``f`` may take: its own default when that is +-inf, else none."""
    d = f.default
    return frozenset({d}) if isinstance(d, float) and math.isinf(d) else frozenset()


def build(cls: type[T], data: Mapping[str, Any], *, source: str = "<dict>", prefix: str = "") -> T:
    """Build dataclass ``cls`` from a mapping, rejecting unknown keys and wrong types. Keys that
    :func:`apply_overrides` wrote are blamed on their ``--set`` override instead of ``source``."""
    hints = get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    names = list(fields)
    origins: dict[str, str] = getattr(data, "origins", {})
    unknown = [k for k in data if k not in names]
    if unknown:
        key = f"{prefix}.{unknown[0]}" if prefix else str(unknown[0])
        raise ConfigError(f"unknown key '{key}' in {origins.get(unknown[0], source)}; "
                          f"allowed keys here: {sorted(names)}")
    kwargs = {}
    for name in names:
        if name in data:
            key = f"{prefix}.{name}" if prefix else name
            kwargs[name] = _convert(data[name], hints[name], key, origins.get(name, source),
                                    _nonfinite_default(fields[name]))
    sets = sorted({origins[name] for name in data if name in origins} - {source})
    where = f"{source}, with {', '.join(sets)}" if sets else source
    try:
        obj = cls(**kwargs)
    except ConfigError as exc:
        raise ConfigError(f"{exc} (in {where})") from None
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"invalid '{prefix or cls.__name__}' in {where}: {exc}") from None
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


class StrictLoader(yaml.SafeLoader):
    """:class:`yaml.SafeLoader` (no ``!!python`` tags) that raises :class:`DuplicateKeyError` for a key given twice
    in one mapping, at any level (``<<`` merge keys may still be overridden)."""

    def __init__(self, stream: Any) -> None:
        super().__init__(stream)
        self._path: list[str] = []             # the dotted key of the node being composed

    def compose_node(self, parent: Any, index: Any) -> Any:
        # index: the key node for a mapping's value, the position for a sequence's item, None for a key or the root
        self._path.append(f".{index.value}" if isinstance(index, yaml.ScalarNode)
                          else f"[{index}]" if isinstance(index, int) else "")
        try:
            return super().compose_node(parent, index)
        finally:
            self._path.pop()

    def compose_mapping_node(self, anchor: Any) -> Any:
        node = super().compose_mapping_node(anchor)
        seen: dict[Any, int] = {}
        for key_node, _ in node.value:
            if not isinstance(key_node, yaml.ScalarNode) or key_node.tag == "tag:yaml.org,2002:merge":
                continue
            key = self.construct_object(key_node)
            line = key_node.start_mark.line + 1
            if key in seen:
                raise DuplicateKeyError("".join(self._path + [f".{key}"]).lstrip("."), line, seen[key])
            seen[key] = line
        return node


class DuplicateKeyError(yaml.YAMLError):
    """A key given twice in one YAML mapping."""

    def __init__(self, key: str, line: int, first: int) -> None:
        super().__init__(f"duplicate key '{key}' on line {line} (first given on line {first})")
        self.key, self.line, self.first = key, line, first


def _parse_yaml(text: str) -> Any:
    return yaml.load(text, Loader=StrictLoader)     # a SafeLoader: no python tags


def parse_override(text: str) -> tuple[list[str], Any]:
    """Split ``a.b.c=value`` into its key path and YAML-parsed value."""
    if "=" not in text:
        raise ConfigError(f"--set expects KEY=VALUE, got {text!r}")
    key, raw = text.split("=", 1)
    if not key:
        raise ConfigError(f"--set expects KEY=VALUE, got {text!r}")
    path = key.split(".")
    if "" in path:
        raise ConfigError(f"--set {text}: key {key!r} has an empty component (expected a.b.c)")
    try:
        value = _parse_yaml(raw) if raw != "" else ""
    except DuplicateKeyError as exc:
        raise ConfigError(f"--set {text}: {exc}") from None
    except yaml.YAMLError as exc:
        raise ConfigError(f"--set {text}: the value is not valid YAML (safe tags only): {exc}") from None
    return path, value


class _Overridden(dict[str, Any]):
    """A section :func:`apply_overrides` wrote into: ``origins`` maps each key it set to ``--set KEY=VALUE``,
    which :func:`build` names in errors instead of the file."""

    def __init__(self, *args: Any) -> None:
        super().__init__(*args)
        self.origins: dict[str, str] = dict(getattr(args[0], "origins", {})) if args else {}


def _write(node: _Overridden, key: str, value: Any, origin: str) -> None:
    """``node[key] = value``, except that a mapping merges into a section already there, key by key."""
    old = node.get(key)
    if isinstance(value, dict) and isinstance(old, dict):
        child = node[key] = _Overridden(old)
        for k, v in value.items():
            _write(child, k, v, origin)
        return
    node[key] = value
    node.origins[key] = origin


def apply_overrides(data: dict[str, Any], overrides: list[str]) -> dict[str, Any]:
    """Return a copy of ``data`` with each ``a.b=v`` override written in; ``a={b: v}`` merges into section
    ``a`` as ``a.b=v`` would (it does not replace the section)."""
    out = _Overridden(_deep_copy(data))
    for text in overrides:
        path, value = parse_override(text)
        origin = f"--set {text}"
        node = out
        for part in path[:-1]:
            child = node.get(part)
            if child is None and part not in node:
                node.origins[part] = origin        # a section only this override names
                child = {}
            if not isinstance(child, dict):
                raise ConfigError(f"--set {text}: '{part}' is a value, not a section")
            if not isinstance(child, _Overridden):
                child = node[part] = _Overridden(child)
            node = child
        _write(node, path[-1], value, origin)
    return out


def _deep_copy(data: Any) -> Any:
    if isinstance(data, dict):
        return {k: _deep_copy(v) for k, v in data.items()}
    if isinstance(data, list):
        return [_deep_copy(v) for v in data]
    return data


def load_yaml(path: str | Path) -> dict[str, Any]:
    """Read a YAML mapping (with :class:`StrictLoader`), with an error naming the file when it is missing,
    unreadable, not UTF-8 text, not valid YAML, gives a key twice or is not a mapping (an empty file is ``{}``)."""
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"config file not found: {p}")
    try:
        text = p.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{p}: not a text (UTF-8) file: {exc}") from None
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read it: {exc}") from None
    try:
        data = _parse_yaml(text)
    except DuplicateKeyError as exc:
        raise ConfigError(f"{p}: {exc}; give each key once") from None
    except yaml.YAMLError as exc:
        raise ConfigError(f"{p}: not valid YAML: {exc}") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"{p}: the top level must be a mapping of sections (job: ..., run: ...), "
                          f"got {type(data).__name__} {data!r:.60}")
    return data


__all__ = [
    "SEED_LIMIT",
    "ConfigError",
    "DuplicateKeyError",
    "RunConfig",
    "StrictLoader",
    "apply_overrides",
    "build",
    "check_unused_sections",
    "load_yaml",
    "parse_override",
    "to_dict",
]
