"""``python launch.py sweep FILE``: a Ray Tune sweep over any training config.

A sweep YAML names a base training config, the dotted keys to sweep (a list or ``{grid: [...]}``
is a grid; ``{uniform|loguniform|quniform|randint|randn|choice: [...]}`` a distribution), the
metric and mode, ``num_samples`` and optionally a Tune search algorithm by name. Each trial runs
the job through the same code path as ``launch.py`` (``distirl.jobs.training.run_training``) into
``<out>/<name>/trials/<trial id>/``, inside a placement group with one bundle for its driver and one per actor
the job starts (learner, rollout workers, planners), so trials run as many at once as the cluster fits; the sweep
writes ``trials.csv``, ``heatmap.png``, ``best.json`` (and ``scaling.png`` for a ``scaling`` key) beside them.

The sweep file is checked before Ray starts and before anything is written, each error a ConfigError naming the file
and the key: every distribution's arguments, the base config with the ``fixed`` keys, ``--set`` and each swept value,
and the ``metric`` against the summary numbers the base config's job declares (``Job.summary_keys`` in distirl/jobs/).
"""
from __future__ import annotations

import functools
import itertools
import json
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, Protocol

import yaml

from distirl.actors.sweep_report import is_grid, override_text, trial_rows, write_report
from distirl.config import REPO_ROOT, ConfigError, build, finite_number, load_yaml, to_dict

TrainFn = Callable[..., Path]
"""``train(config, overrides, out=folder) -> run folder`` (the jobs layer's ``run_training``)."""
ResolveFn = Callable[[Path, list[str]], Any]
"""``resolve(config, overrides) -> (job, config)``: raises ConfigError on a bad trial config."""
BundlesFn = Callable[[Path, list[str]], list[tuple[str, float]]]
"""``bundles(config, overrides) -> [(actor, CPUs), ...]``: the actors a trial starts, after its driver."""
OutFn = Callable[[str], Path]
"""``out_dir(out) -> folder``: where a sweep's ``out`` (absolute or relative) puts the sweep folder."""


class ReportingJob(Protocol):
    """What a sweep asks of the base config's job (the jobs layer's ``Job``): the summary numbers it reports."""

    @property
    def reported(self) -> tuple[str, ...]:
        """Its summary numbers (keys and ``*`` patterns)."""

    def reports(self, key: str) -> bool:
        """Whether ``key`` is one of them."""


MAX_FIT_CHECKS = 512
"""Trial configs checked against the cluster before the sweep starts (the grid, or each key's values alone)."""

DISTRIBUTIONS = {"uniform": 2, "loguniform": 2, "quniform": 3, "randint": 2, "randn": 2, "choice": None}
BASIC_SEARCHERS = ("variant_generator", "random")

@dataclass(frozen=True)
class SweepConfig:
    """One sweep: what to run, what to vary, what to optimise."""

    base: str
    """Training config to sweep (a ``launch.py --config`` file), relative to the cwd or the repo root."""
    params: dict[str, Any]
    """Dotted config key -> a list / ``{grid: [...]}`` (grid) or ``{<distribution>: [args]}``."""
    metric: str = "win_rate"
    """Summary key to optimise."""
    mode: Literal["max", "min"] = "max"
    """Maximise or minimise ``metric``."""
    num_samples: int = 1
    """Tune ``num_samples``: repeats of the grid, or number of random draws."""
    search: str = "variant_generator"
    """Tune search algorithm by name (``tune.create_searcher``); grids need ``variant_generator``."""
    name: str = ""
    """Sweep folder name under ``out``; empty means the sweep file's stem."""
    out: str = "runs"
    """Parent folder of the sweep folder."""
    fixed: dict[str, Any] = field(default_factory=dict)
    """Dotted key -> value set in every trial (e.g. a smaller episode budget)."""
    cpus_per_trial: float = 1.0
    """CPUs of each trial's driver bundle (all of an in-process job); actor jobs add one bundle per actor."""
    max_concurrent_trials: int = 0
    """Trials running at once at most; 0: as many as the cluster fits (1 for timings that must not share CPUs)."""
    heatmap: list[str] = field(default_factory=list)
    """Two swept keys for the heatmap's axes (x, y); default: the first two swept keys."""
    scaling: str = ""
    """A swept key (e.g. ``workers.num_workers``): the report adds ``scaling.png``, the metric against it with
    the ideal linear line from its smallest value; empty: no such plot."""

    def __post_init__(self) -> None:
        if not self.params:
            raise ConfigError("params: name at least one config key to sweep")
        if self.num_samples < 1:
            raise ConfigError(f"num_samples must be >= 1, got {self.num_samples}")
        if self.cpus_per_trial <= 0:
            raise ConfigError(f"cpus_per_trial must be > 0, got {self.cpus_per_trial}")
        if self.max_concurrent_trials < 0:
            raise ConfigError(f"max_concurrent_trials must be >= 0, got {self.max_concurrent_trials}")
        if self.scaling and self.scaling not in self.params:
            raise ConfigError(f"scaling: expected a key of params {sorted(self.params)}, got {self.scaling!r}")
        object.__setattr__(self, "params", {key: _check_spec(key, spec) for key, spec in self.params.items()})
        both = [k for k in self.fixed if k in self.params]
        if both:
            raise ConfigError(f"fixed.{both[0]}: the key is also swept in params; set it in one of them")
        bad = [k for k in self.heatmap if k not in self.params]
        if bad or len(self.heatmap) not in (0, 2):
            raise ConfigError(f"heatmap: expected two keys of params {sorted(self.params)}, got {self.heatmap}")
        has_grid = any(is_grid(s) for s in self.params.values())
        if has_grid and self.search.lower() not in BASIC_SEARCHERS:
            raise ConfigError(f"search: {self.search!r} cannot run grid params; use search: variant_generator")


def _number(where: str, value: Any, *, integer: bool = False) -> int | float:
    """A distribution's argument as a finite number (an int for ``integer``); a ConfigError naming ``where``."""
    number = finite_number(value, where)
    if integer:
        if not number.is_integer():
            raise ConfigError(f"{where}: expected an integer, got {value!r}")
        return value if isinstance(value, int) else int(number)     # an int as given: no float rounding
    return value if isinstance(value, (int, float)) else number


def _check_spec(key: str, spec: Any) -> Any:
    """Check one params entry (a grid or a distribution with valid arguments); return it with its numbers read."""
    where = f"params.{key}"
    if isinstance(spec, list):
        if not spec:
            raise ConfigError(f"{where}: an empty grid; give at least one value")
        return list(spec)
    if not isinstance(spec, dict) or len(spec) != 1:
        raise ConfigError(f"{where}: expected a list (grid) or one of {{grid, {', '.join(DISTRIBUTIONS)}}}: [args]")
    (kind, args), = spec.items()
    if kind == "grid":
        if not isinstance(args, list) or not args:
            raise ConfigError(f"{where}.grid: expected a non-empty list")
        return {kind: list(args)}
    if kind not in DISTRIBUTIONS:
        raise ConfigError(f"{where}: unknown distribution {kind!r}; known: grid, {', '.join(DISTRIBUTIONS)}")
    n = DISTRIBUTIONS[kind]
    if not isinstance(args, list) or (n is not None and len(args) != n) or not args:
        raise ConfigError(f"{where}.{kind}: expected a list of {n or 'one or more'} values, got {args!r}")
    if kind == "choice":
        return {kind: list(args)}
    where = f"{where}.{kind}"
    vals = [_number(f"{where}[{i}]", v, integer=kind == "randint") for i, v in enumerate(args)]
    if kind == "randn":
        if vals[1] <= 0:
            raise ConfigError(f"{where}: expected [mean, sd] with sd > 0, got {vals}")
        return {kind: vals}
    low, high = vals[0], vals[1]
    if kind == "randint":
        if high <= low:
            raise ConfigError(f"{where}: expected [low, high] integers with high > low (high is exclusive: it "
                              f"draws low .. high - 1), got {vals}")
        return {kind: vals}
    if kind == "loguniform" and low <= 0:
        raise ConfigError(f"{where}: both bounds must be > 0 (a log scale), got {vals}")
    if high <= low:
        raise ConfigError(f"{where}: expected bounds with low < high, got {vals}" +
                          (" (a constant belongs in fixed)" if high == low else ""))
    if kind == "quniform":
        q = vals[2]
        if q <= 0:
            raise ConfigError(f"{where}: q (the step values are rounded to) must be > 0, got {vals}")
        if math.ceil(low / q) > math.floor(high / q):
            raise ConfigError(f"{where}: no multiple of q = {q} lies between {low} and {high}, got {vals}")
    return {kind: vals}


def samples_of(spec: Any) -> list[Any]:
    """Values used to check a spec against the base config before anything runs."""
    if isinstance(spec, list):
        return list(spec)
    (kind, args), = spec.items()
    if kind in ("grid", "choice"):
        return list(args)
    if kind == "randn":
        return [float(args[0])]
    if kind == "randint":
        return [int(args[0]), int(args[1]) - 1]
    if kind == "quniform":      # Tune rounds to multiples of q inside the bounds
        q = args[2]
        return sorted({math.ceil(args[0] / q) * q, math.floor(args[1] / q) * q})
    return [args[0], args[1]]


def tune_space(params: dict[str, Any]) -> dict[str, Any]:
    """Tune ``param_space`` from the sweep's params."""
    from ray import tune

    space = {}
    for key, spec in params.items():
        if isinstance(spec, list):
            space[key] = tune.grid_search(spec)
            continue
        (kind, args), = spec.items()
        space[key] = tune.grid_search(args) if kind == "grid" else (
            tune.choice(args) if kind == "choice" else getattr(tune, kind)(*args))
    return space


def find_base(base: str, sweep_file: Path) -> Path:
    """The base config: as given, else relative to the sweep file, else to the repo root."""
    for cand in (Path(base), sweep_file.parent / base, REPO_ROOT / base):
        if cand.is_file():
            return cand.resolve()
    raise ConfigError(f"base: training config {base!r} not found (key 'base' in {sweep_file})")


def check_fixed(base: Path, sets: Sequence[tuple[str, str]], resolve: ResolveFn,
                source: Path | str) -> tuple[str, ReportingJob] | None:
    """Resolve the base config with the overrides every trial gets (``(label, key=value)``: the sweep's ``fixed.<key>``,
    then ``--set``); a bad one is a ConfigError naming its label and the sweep file. Returns the job's name and the job
    (None where ``resolve`` gives no job that declares what it reports)."""
    texts = [text for _, text in sets]
    try:
        resolved = resolve(base, texts)
    except ConfigError as exc:
        for i, label in enumerate(["base", *(label for label, _ in sets)]):     # the first prefix that fails
            try:
                resolve(base, texts[:i])
            except ConfigError as first:
                if label == "base":
                    raise ConfigError(f"key 'base' in {source}: the training config {base} is invalid: {first}") \
                        from None
                where = f"key '{label}' in {source}" if label.startswith("fixed.") else \
                    f"{label} (given to the sweep {source})"
                raise ConfigError(f"{where} does not fit the base config {base}: {first}") from None
        raise ConfigError(f"the fixed keys of {source} do not fit the base config {base}: {exc}") from None
    if not (isinstance(resolved, tuple) and len(resolved) == 2):
        return None
    job, name = resolved[0], getattr(resolved[1], "job", None)
    return (name, job) if isinstance(name, str) and callable(getattr(job, "reports", None)) else None


def check_metric(cfg: SweepConfig, job: tuple[str, ReportingJob] | None, base: Path, source: Path | str) -> None:
    """Refuse a ``metric`` that is not a summary number of the base config's job (``job``: its name and the job, from
    :func:`check_fixed`), before any trial runs."""
    if job is None or job[1].reports(cfg.metric):
        return
    name, reporter = job
    keys = ", ".join(sorted(reporter.reported))
    raise ConfigError(f"key 'metric' in {source}: {cfg.metric!r} is not a number job {name!r} (base config {base}) "
                      f"reports in its summary; it reports: {keys}. (If the job does report it, declare it in its "
                      "Job's summary_keys in distirl/jobs/.)")


def check_trials(cfg: SweepConfig, base: Path, fixed: list[str], resolve: ResolveFn, *,
                 source: Path | str = "the sweep file") -> None:
    """Resolve the base config with every grid value (and distribution bounds): errors before Ray starts."""
    for key, spec in cfg.params.items():
        for value in samples_of(spec):
            try:
                resolve(base, fixed + [override_text(key, value)])
            except ConfigError as exc:
                raise ConfigError(f"key 'params.{key}' in {source}: the value {value!r} does not fit the base config "
                                  f"{base}: {exc}") from None


def run_trial(config: dict[str, Any], *, train: TrainFn, base: str, fixed: list[str], trials_dir: str,
              metric: str) -> None:
    """One Tune trial: ``train(base, overrides)`` into its own run folder; report the summary."""
    from ray import tune

    trial_id = tune.get_context().get_trial_id()
    sets = trial_overrides(config, fixed) + [override_text("run.name", str(trial_id))]
    path = train(base, sets, out=trials_dir)
    summary = json.loads((path / "summary.json").read_text())
    if metric not in summary:
        raise KeyError(f"metric {metric!r} is not a summary key of {base}; keys: {sorted(summary)} (its job declares "
                       "it in summary_keys but did not write it)")
    metrics = {k: v for k, v in summary.items() if isinstance(v, (int, float)) and not isinstance(v, bool)}
    metrics["run_dir"] = str(path)
    tune.report(metrics)


def _progress_callback(metric: str) -> Any:
    """A Tune callback printing one line per finished trial."""
    from ray import tune

    class Progress(tune.Callback):
        def __init__(self) -> None:
            self.done = 0

        def on_trial_complete(self, iteration: int, trials: list, trial: Any, **info: Any) -> None:
            self.done += 1
            value = (trial.last_result or {}).get(metric)
            print(f"[sweep] {self.done}/{len(trials)} {trial.trial_id} {trial.evaluated_params} {metric}={value}",
                  flush=True)

        def on_trial_error(self, iteration: int, trials: list, trial: Any, **info: Any) -> None:
            self.done += 1
            print(f"[sweep] {self.done}/{len(trials)} {trial.trial_id} {trial.evaluated_params} FAILED", flush=True)

    return Progress()


def trial_overrides(config: dict[str, Any], fixed: list[str]) -> list[str]:
    """The ``--set`` overrides of one trial: the sweep's fixed ones, then the trial's values."""
    return fixed + [override_text(k, v) for k, v in config.items()]


def trial_bundle_list(config: dict[str, Any], *, bundles: BundlesFn | None, base: str, fixed: list[str],
                      driver_cpus: float) -> list[tuple[str, float]]:
    """(name, CPUs) of every bundle of the trial with swept values ``config``: its driver, then its actors."""
    return [("driver", driver_cpus)] + (bundles(Path(base), trial_overrides(config, fixed)) if bundles else [])


def trial_placement(config: dict[str, Any], **plan: Any) -> Any:
    """Tune's resources callable: the trial's placement group (:func:`trial_bundle_list` of ``plan``)."""
    from ray import tune

    return tune.PlacementGroupFactory([{"CPU": cpus} for _, cpus in trial_bundle_list(config, **plan)])


def trial_samples(params: dict[str, Any]) -> list[dict[str, Any]]:
    """Swept values to check before the sweep: every combination of the grid (and distribution bounds), or, past
    :data:`MAX_FIT_CHECKS`, each key's values with the others at their first."""
    values = {k: samples_of(spec) for k, spec in params.items()}
    if math.prod(len(v) for v in values.values()) <= MAX_FIT_CHECKS:
        return [dict(zip(values, combo)) for combo in itertools.product(*values.values())]
    first = {k: v[0] for k, v in values.items()}
    return [first | {k: x} for k, v in values.items() for x in v]


def check_fit(plan: dict[str, Any], params: dict[str, Any]) -> None:
    """Refuse, before any trial starts, a trial whose placement group the cluster can never hold (more CPUs than
    it has, or a bundle larger than its largest node), naming the bundles."""
    import ray

    nodes = [float(n.get("Resources", {}).get("CPU", 0.0)) for n in ray.nodes() if n.get("Alive")]
    total, largest = sum(nodes), max(nodes, default=0.0)
    for config in trial_samples(params):
        bundles = trial_bundle_list(config, **plan)
        need = sum(c for _, c in bundles)
        if need > total + 1e-9 or max(c for _, c in bundles) > largest + 1e-9:
            parts = ", ".join(f"{name} {cpus:g}" for name, cpus in bundles)
            raise ConfigError(f"a trial with {config} reserves bundles of {parts} CPU; {need:g} CPUs in all, but the "
                              f"cluster has {total:g} CPUs (largest node {largest:g}): lower cpus_per_trial, the "
                              "actors' CPUs (workers.worker_cpus, workers.learner_cpus, actors.*_cpus in fixed) or "
                              "their number, or use a larger cluster (--address)")


def run_sweep(file: str | Path, *, train: TrainFn, resolve: ResolveFn, bundles: BundlesFn | None = None,
              address: str | None = None, out: str | None = None, name: str | None = None,
              overrides: Sequence[str] = (), out_dir: OutFn | None = None) -> Path:
    """Run the sweep described by the sweep YAML ``file`` (``out`` and ``name`` override the file's; ``overrides``
    set training keys in every trial); return its folder. Each trial calls ``train(base, overrides, out=trials)``
    in a placement group of a driver bundle and ``bundles(base, overrides)``; ``resolve(base, overrides)`` checks
    every trial's config before Ray starts; ``out_dir`` places the sweep folder (all from the jobs layer)."""
    sweep_file = Path(file)
    cfg = build(SweepConfig, load_yaml(sweep_file), source=str(sweep_file))
    base = find_base(cfg.base, sweep_file)
    sets = [(f"fixed.{k}", override_text(k, v)) for k, v in cfg.fixed.items()] + [(f"--set {o}", o) for o in overrides]
    fixed = [text for _, text in sets]
    job = check_fixed(base, sets, resolve, sweep_file)
    check_metric(cfg, job, base, sweep_file)
    check_trials(cfg, base, fixed, resolve, source=sweep_file)
    parent = (out_dir or (lambda value: Path(value).resolve()))(out or cfg.out)
    from ray import tune

    try:
        searcher = tune.create_searcher(cfg.search, metric=cfg.metric, mode=cfg.mode)
    except Exception as exc:  # an unknown name or a searcher whose package is absent
        raise ConfigError(f"search: cannot create Tune search algorithm {cfg.search!r}: {exc}") from None
    try:        # the params were checked (SweepConfig): Tune refusing them here is a gap in those checks
        space = tune_space(cfg.params)
    except Exception as exc:
        raise ConfigError(f"key 'params' in {sweep_file}: Tune refuses the search space: {exc}") from None
    from distirl.actors.cluster import ensure_ray

    plan = dict(bundles=bundles, base=str(base), fixed=fixed, driver_cpus=cfg.cpus_per_trial)
    started = ensure_ray(address)
    try:
        check_fit(plan, cfg.params)
        name = name or cfg.name or sweep_file.stem
        root = Path(parent).resolve() / name
        if (root / "trials.csv").exists() or (root / "sweep.yaml").exists():     # a sweep's, even a failed one
            root = root.parent / f"{name}-{time.strftime('%Y%m%d-%H%M%S')}"
        root.mkdir(parents=True, exist_ok=True)
        (root / "sweep.yaml").write_text(yaml.safe_dump(to_dict(cfg), sort_keys=False))
        trainable = tune.with_resources(
            tune.with_parameters(run_trial, train=train, base=str(base), fixed=fixed,
                                 trials_dir=str(root / "trials"), metric=cfg.metric),
            functools.partial(trial_placement, **plan),
        )
        tuner = tune.Tuner(
            trainable,
            param_space=space,
            tune_config=tune.TuneConfig(metric=cfg.metric, mode=cfg.mode, num_samples=cfg.num_samples,
                                        search_alg=searcher, reuse_actors=True,
                                        max_concurrent_trials=cfg.max_concurrent_trials or None),
            run_config=tune.RunConfig(name="tune", storage_path=str(root), verbose=0,
                                      callbacks=[_progress_callback(cfg.metric)]),
        )
        grid = tuner.fit()
    finally:
        if started:
            import ray

            ray.shutdown()
    rows = trial_rows(cfg, grid)
    write_report(root, cfg, rows)
    return root
