"""Command line: ``python launch.py [--config FILE] [--workers N] [--set a.b=v ...] ...``.

Subcommands: ``sweep FILE`` (Ray Tune sweep over any training config), ``record --checkpoint PATH
--episodes N --out FILE`` (demonstrations from a checkpoint's deterministic policy).
"""
from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import Any, Sequence

from distirl.config import ConfigError, RunConfig, apply_overrides, build, load_yaml, to_dict

REPO_ROOT = Path(__file__).resolve().parent.parent
DEFAULT_CONFIG = REPO_ROOT / "configs" / "default.yaml"


def positive_int(text: str) -> int:
    """An argparse type: an integer >= 1."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def train_parser() -> argparse.ArgumentParser:
    """Arguments of a training run."""
    p = argparse.ArgumentParser(prog="launch.py", description="Train or solve one distirl job.")
    p.add_argument("--config", help=f"YAML config (default: {DEFAULT_CONFIG.relative_to(REPO_ROOT)})")
    p.add_argument("--workers", type=positive_int, help="number of rollout workers (overrides the config)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config key, e.g. --set run.seed=3 (repeatable)")
    p.add_argument("--address", help="join a running Ray cluster ('auto' for the local one)")
    p.add_argument("--out", help="parent folder for the run folder (default: runs/)")
    p.add_argument("--serial", action="store_true", help="run every actor in this process, no Ray")
    p.add_argument("--resume", help="continue the run in this folder from its last checkpoint")
    p.add_argument("--no-progress", action="store_true", help="no live progress bar")
    return p


def resolve_config(path: str | Path, overrides: Sequence[str] = ()) -> tuple[Any, Any]:
    """Load ``path`` with overrides into its job's config dataclass; return (job, config)."""
    from distirl.jobs import get_job

    source = str(path)
    data = apply_overrides(load_yaml(path), list(overrides))
    name = data.get("job")
    if not isinstance(name, str):
        raise ConfigError(f"{source}: missing top-level key 'job' (a job name)")
    job = get_job(name, source)
    return job, build(job.config_cls, data, source=source)


def run_training(args: argparse.Namespace) -> Path:
    """Resolve the config, create the run folder, run the job, write the summary."""
    from distirl.jobs import JobContext
    from distirl.runs import RunFolder

    overrides = list(args.overrides)
    if args.out:
        overrides.append(f"run.out={args.out}")
    if args.resume:
        resume = Path(args.resume)
        if not (resume / "config.yaml").is_file():
            raise ConfigError(f"--resume {resume}: no config.yaml in that folder")
        config_path: str | Path = resume / "config.yaml"
    else:
        config_path = args.config or DEFAULT_CONFIG
        resume = None
    job, cfg = resolve_config(config_path, overrides)
    run_cfg: RunConfig = cfg.run
    if resume is not None:
        folder = RunFolder(resume)
    else:
        folder = RunFolder.create(run_cfg.out, run_cfg.name, cfg.job)
    data = to_dict(cfg)
    folder.write_config(data)
    ctx = JobContext(workers=args.workers, serial=args.serial, address=args.address, resume=resume)
    os.environ.setdefault("DISTIRL_NO_PROGRESS", "1" if args.no_progress else "0")
    try:
        summary = job.run(cfg, folder, ctx)
        folder.write_summary(summary)
    finally:
        folder.close()
    return folder.path


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``launch.py``; returns the process exit code."""
    argv = list(sys.argv[1:] if argv is None else argv)
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    try:
        if argv and argv[0] == "sweep":
            from distirl.actors.sweep import main as sweep_main

            path = sweep_main(argv[1:])
        elif argv and argv[0] == "record":
            from distirl.jobs.imitation import record_main

            path = record_main(argv[1:])
        else:
            path = run_training(train_parser().parse_args(argv))
    except ConfigError as exc:
        print(f"config error: {exc}", file=sys.stderr)
        return 2
    print(path)
    return 0
