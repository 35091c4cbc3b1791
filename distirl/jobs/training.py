"""Training entry below the command line: resolve a config with overrides, make the run folder, run the job and
write its summary. The command line, sweeps and benchmark scripts call these with plain values."""
from __future__ import annotations

import os
import shutil
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from distirl.config import (
    DEFAULT_CONFIG,
    REPO_ROOT,
    ConfigError,
    RunConfig,
    apply_overrides,
    build,
    load_yaml,
    parse_override,
    to_dict,
)
from distirl.jobs import JobContext, get_job
from distirl.lifecycle import interruptible

RUNS_ENV = "DISTIRL_RUNS"
"""Environment variable: the directory a relative ``run.out`` (or sweep ``out``) is resolved against."""


def in_ray_working_dir(cwd: Path) -> bool:
    """Whether ``cwd`` lies in Ray's temporary copy of a job's working directory
    (``<ray temp>/session_*/runtime_resources/working_dir_files/...``), which goes when the cluster does."""
    parts = cwd.parts
    return any(a == "runtime_resources" and b == "working_dir_files" for a, b in zip(parts, parts[1:]))


def resolve_out(out: str | Path, *, key: str = "run.out", cwd: Path | None = None,
                environ: Mapping[str, str] = os.environ) -> Path:
    """The folder ``out`` names: an absolute path as is; a relative one against ``$DISTIRL_RUNS`` when that is set,
    else against the current directory, except inside Ray's copy of a job's working directory (``ray job submit
    --working-dir``), where a ConfigError naming ``key`` asks for an absolute path instead."""
    path = Path(out).expanduser()
    if path.is_absolute():
        return path
    base = environ.get(RUNS_ENV, "")
    if base:
        root = Path(base).expanduser()
        if not root.is_absolute():
            raise ConfigError(f"{RUNS_ENV}={base!r}: expected an absolute path (the directory relative {key} "
                              "folders go into)")
        return root / path
    cwd = Path.cwd() if cwd is None else cwd
    if in_ray_working_dir(cwd):
        raise ConfigError(f"{key}={str(out)!r} is relative, and this process runs in Ray's temporary copy of the "
                          f"working directory ({cwd}), which is deleted with the cluster: give --out /absolute/path "
                          f"(on multi-node clusters, one every node shares) or set {RUNS_ENV}=/absolute/path in the "
                          "job's runtime env (env_vars)")
    return cwd / path


def resolve_config(path: str | Path, overrides: Sequence[str] = ()) -> tuple[Any, Any]:
    """Load ``path`` with overrides into its job's config dataclass; return (job, config)."""
    source = str(path)
    data = apply_overrides(load_yaml(path), list(overrides))
    name = data.get("job")
    if not isinstance(name, str):
        raise ConfigError(f"{source}: missing top-level key 'job' (a job name)")
    job = get_job(name, source)
    return job, build(job.config_cls, data, source=source)


def run_training(config: str | Path | None = None, overrides: Sequence[str] = (), *, out: str | Path | None = None,
                 ctx: JobContext = JobContext()) -> Path:
    """Train one job: ``config`` (default: :data:`~distirl.config.DEFAULT_CONFIG`) with ``overrides``, into a new
    run folder under ``out`` (default: the config's ``run.out``), or continue ``ctx.resume``'s folder from its
    config. Returns the run folder. ``summary.json`` says how the run ended (``status``: completed, failed, or
    interrupted by SIGINT / SIGTERM, which then raise :class:`~distirl.lifecycle.Interrupted`).

    Every input error is a ConfigError raised before the run folder is touched: an empty ``--config`` or ``--out``,
    a ``run.out`` that cannot hold run folders, a ``run.name`` that is not a plain folder name; with ``--resume``, a
    job that does not resume (:attr:`~distirl.jobs.Job.resumable`), ``--out`` or a ``run.out``, ``run.name`` or
    ``job`` override, and a checkpoint that does not fit the run's config (the job's ``check_resume``), all before
    ``config.yaml`` is rewritten; a ConfigError the resumed job raises itself puts the previous ``config.yaml``
    back."""
    from distirl.runs import RunFolder

    overrides = list(overrides)
    if ctx.resume is not None:
        _check_resume_arguments(ctx.resume, config, out, overrides)
        config = ctx.resume / "config.yaml"
    else:
        if config is not None and not str(config).strip():
            raise ConfigError("--config is empty: give a YAML file (or no --config for "
                              f"{DEFAULT_CONFIG.relative_to(REPO_ROOT)})")
        if out is not None:
            if not str(out).strip():
                raise ConfigError("--out is empty: give the folder run folders go into (or no --out for the "
                                  "config's run.out)")
            overrides.append(f"run.out={out}")
    source = DEFAULT_CONFIG if config is None else config
    job, cfg = resolve_config(source, overrides)
    if ctx.workers is not None and not job.workers:
        raise ConfigError(f"--workers: job '{cfg.job}' has no workers to set (it runs in one process)")
    run_cfg: RunConfig = cfg.run
    if ctx.resume is not None:
        if job.check_resume is None:
            raise ConfigError(f"--resume {ctx.resume}: job '{cfg.job}' cannot resume (it keeps no state to continue "
                              "from); start a new run")
        job.check_resume(cfg, ctx.resume)           # the checkpoint fits the config, before anything is written
        folder = RunFolder(ctx.resume)
    else:
        where = "--out" if out is not None else _origin("run.out", overrides, source)
        if not run_cfg.out.strip():
            raise ConfigError(f"{where} is empty: give the folder run folders go into")
        _check_run_name(run_cfg.name, _origin("run.name", overrides, source))
        folder = RunFolder.create(resolve_out(run_cfg.out), run_cfg.name, cfg.job, key=where)
    config_path = folder.path / "config.yaml"
    previous_config = config_path.read_bytes() if ctx.resume is not None else None
    folder.write_config(to_dict(cfg))
    try:
        with interruptible():
            summary = job.run(cfg, folder, ctx)
    except ConfigError:
        folder.close()
        if ctx.resume is not None:                      # refused before it resumed: the run stays as it was
            config_path.write_bytes(previous_config)
        elif not folder.rows:       # an input error found before anything ran: no half-made folder
            shutil.rmtree(folder.path, ignore_errors=True)
        raise
    except BaseException as exc:
        status = "interrupted" if isinstance(exc, KeyboardInterrupt) else "failed"
        partial = dict(getattr(exc, "summary", {}))
        folder.write_summary(partial | {"error": f"{type(exc).__name__}: {exc}"[:2000]}, status=status)
        raise
    else:
        folder.write_summary(summary)
    finally:
        folder.close()
    return folder.path


RESUME_FIXED = {("run", "out"): "a resumed run stays in its folder",
                ("run", "name"): "a resumed run keeps its folder's name",
                ("job",): "a run resumes as the job it is"}
"""Config keys ``--set`` cannot change on ``--resume``, and why."""


def _check_resume_arguments(resume: Path, config: str | Path | None, out: str | Path | None,
                            overrides: Sequence[str]) -> None:
    """A ConfigError for what ``--resume`` cannot take: a config, ``--out``, an override of ``run.out``, ``run.name``
    or ``job`` (a resumed run continues its folder and its job), or a folder without ``config.yaml``."""
    if config is not None:
        raise ConfigError("--resume continues a run from its own config.yaml: give no --config with it")
    if out is not None:
        raise ConfigError(f"--resume {resume}: give no --out with it: a resumed run stays in its folder")
    for text in overrides:
        path, value = parse_override(text)
        keys = [tuple(path)]
        if path == ["run"] and isinstance(value, dict):           # --set 'run={out: x}'
            keys = [("run", k) for k in value]
        for key in keys:
            if key in RESUME_FIXED:
                raise ConfigError(f"--resume {resume}: --set {text} cannot change '{'.'.join(key)}': "
                                  f"{RESUME_FIXED[key]}")
    if not (resume / "config.yaml").is_file():
        raise ConfigError(f"--resume {resume}: no config.yaml in that folder")


def _origin(key: str, overrides: Sequence[str], source: str | Path) -> str:
    """Where ``key``'s value came from, for an error: the last ``--set`` that sets it, else the config file."""
    for text in reversed(overrides):
        if text.split("=", 1)[0].strip() == key:
            return f"--set {text}"
    return f"key '{key}' in {source}"


def _check_run_name(name: str, where: str) -> None:
    """A ConfigError naming ``where`` (run.name's origin) unless the name is empty (``<job>-<timestamp>``) or a plain
    folder name: no path separator, not ``.`` or ``..``, which would put the run folder outside ``run.out``."""
    if not name:
        return
    if name.strip() in (".", "..") or any(c in name for c in ("/", "\\", "\0")):
        raise ConfigError(f"{where}: run.name {name!r} is not a plain folder name (no '/' or '\\', not '.' or "
                          "'..'): the run folder goes directly under run.out")


def sweep(file: str | Path, *, address: str | None = None, out: str | None = None, name: str | None = None,
          overrides: Sequence[str] = ()) -> Path:
    """Run the Ray Tune sweep of the sweep YAML ``file`` (:func:`distirl.actors.sweep.run_sweep`); each trial
    trains through :func:`run_training` inside a placement group of :func:`trial_bundles`. Returns the sweep
    folder."""
    from distirl.actors.sweep import run_sweep

    return run_sweep(file, train=_train_trial, resolve=resolve_config, bundles=trial_bundles, address=address,
                     out=out, name=name, overrides=overrides,
                     out_dir=lambda value: resolve_out(value, key="out (of the sweep)"))


def trial_bundles(config: str | Path, overrides: Sequence[str] = ()) -> list[tuple[str, float]]:
    """The actors one run of ``config`` with ``overrides`` starts, as (name, CPUs) bundles after the driver's: the
    learner then each rollout worker (``workers.*``), the mpc job's episode workers or planner actors
    (``actors.*``), the MountainCar model estimator's tasks (``mountaincar.estimator: ray``); none for in-process
    jobs. Each of ``learner.num_learners`` learners gets a bundle. An actor asking 0 CPUs (``learner_cpus: 0``,
    ``worker_cpus: 0``) gets a bundle of 1 CPU."""
    _, cfg = resolve_config(config, overrides)

    def cpu(value: float) -> float:
        return float(value) if value > 0 else 1.0

    workers, actors = getattr(cfg, "workers", None), getattr(cfg, "actors", None)
    if workers is not None and hasattr(workers, "num_workers"):
        learners = cfg.learner.num_learners
        names = ["learner"] if learners == 1 else [f"learner {r}" for r in range(learners)]
        return [(name, cpu(workers.learner_cpus)) for name in names] + [
            (f"rollout worker {i}", cpu(workers.worker_cpus)) for i in range(workers.num_workers)]
    if actors is not None and getattr(actors, "rollout_workers", 0) > 0:
        return [(f"episode worker {i}", cpu(actors.collector_cpus)) for i in range(actors.rollout_workers)]
    if actors is not None and getattr(actors, "num_planners", 0) > 0:
        return [(f"planner {i}", cpu(actors.planner_cpus)) for i in range(actors.num_planners)]
    car, env = getattr(cfg, "mountaincar", None), getattr(cfg, "env", None)
    if car is not None and getattr(env, "kind", "") == "mountaincar" and car.estimator == "ray":
        return [(f"estimator task {i}", 1.0) for i in range(2)]
    return []


def _train_trial(config: str | Path, overrides: Sequence[str], *, out: str | Path) -> Path:
    return run_training(config, overrides, out=out, ctx=JobContext(progress=False))
