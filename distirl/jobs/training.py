"""Training entry below the command line: resolve a config with overrides, make the run folder, run the job and
write its summary. The command line, sweeps and benchmark scripts call these with plain values."""
from __future__ import annotations

import shutil
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from distirl.config import DEFAULT_CONFIG, ConfigError, RunConfig, apply_overrides, build, load_yaml, to_dict
from distirl.jobs import JobContext, get_job
from distirl.lifecycle import interruptible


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
    folder = RunFolder(ctx.resume) if ctx.resume is not None else RunFolder.create(run_cfg.out, run_cfg.name, cfg.job)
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
    trains through :func:`run_training`. Returns the sweep folder."""
    from distirl.actors.sweep import run_sweep

    return run_sweep(file, train=_train_trial, resolve=resolve_config, address=address, out=out, name=name,
                     overrides=overrides)


def _train_trial(config: str | Path, overrides: Sequence[str], *, out: str | Path) -> Path:
    return run_training(config, overrides, out=out, ctx=JobContext(progress=False))
