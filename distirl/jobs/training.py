"""Training entry below the command line: resolve a config with overrides, make the run folder, run the job and
write its summary. The command line, sweeps and benchmark scripts call these with plain values."""
from __future__ import annotations

import os
import shutil
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from distirl.config import DEFAULT_CONFIG, ConfigError, RunConfig, apply_overrides, build, load_yaml, to_dict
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
    interrupted by SIGINT / SIGTERM, which then raise :class:`~distirl.lifecycle.Interrupted`)."""
    from distirl.runs import RunFolder

    overrides = list(overrides)
    if out is not None:
        overrides.append(f"run.out={out}")
    if ctx.resume is not None:
        if config is not None:
            raise ConfigError("--resume continues a run from its own config.yaml: give no --config with it")
        if not (ctx.resume / "config.yaml").is_file():
            raise ConfigError(f"--resume {ctx.resume}: no config.yaml in that folder")
        config = ctx.resume / "config.yaml"
    job, cfg = resolve_config(config or DEFAULT_CONFIG, overrides)
    if ctx.workers is not None and not job.workers:
        raise ConfigError(f"--workers: job '{cfg.job}' has no workers to set (it runs in one process)")
    run_cfg: RunConfig = cfg.run
    folder = (RunFolder(ctx.resume) if ctx.resume is not None
              else RunFolder.create(resolve_out(run_cfg.out), run_cfg.name, cfg.job))
    folder.write_config(to_dict(cfg))
    try:
        with interruptible():
            summary = job.run(cfg, folder, ctx)
    except ConfigError:
        folder.close()
        if ctx.resume is None and not folder.rows:      # an input error found before anything ran: no half-made folder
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
