"""Command line: ``python launch.py [--config FILE] [--workers N] [--set a.b=v ...] ...``.

Subcommands: ``sweep FILE`` (Ray Tune sweep over any training config), ``record --checkpoint PATH
--episodes N --out FILE [--minari-id ID]`` (demonstrations from a checkpoint's deterministic policy, as
an .npz and/or a local Minari dataset).
"""
from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence
from pathlib import Path

from distirl.config import DEFAULT_CONFIG, REPO_ROOT, ConfigError
from distirl.jobs import JobContext
from distirl.jobs.training import run_training, sweep
from distirl.lifecycle import as_interrupted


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
    p.add_argument("--address", help="join a Ray cluster: HOST:PORT, or 'auto' for $RAY_ADDRESS or the one "
                                     "`ray start` began here (default: a private instance)")
    p.add_argument("--out", help="parent folder for the run folder (default: runs/, under $DISTIRL_RUNS if set)")
    p.add_argument("--serial", action="store_true", help="run every actor in this process, no Ray")
    p.add_argument("--resume", help="continue the run in this folder from its last checkpoint")
    p.add_argument("--no-progress", action="store_true", help="no live progress bar")
    return p


def sweep_parser() -> argparse.ArgumentParser:
    """Arguments of ``launch.py sweep``."""
    p = argparse.ArgumentParser(prog="launch.py sweep", description="Ray Tune sweep over a training config.")
    p.add_argument("file", help="sweep YAML (see configs/sweeps/)")
    p.add_argument("--address", help="join a Ray cluster: HOST:PORT, or 'auto' (see launch.py --help)")
    p.add_argument("--out", help="parent folder of the sweep folder (overrides the file's 'out')")
    p.add_argument("--name", help="sweep folder name (overrides the file's 'name')")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="set a training config key in every trial (repeatable)")
    return p


def record_parser() -> argparse.ArgumentParser:
    """Arguments of ``launch.py record``."""
    p = argparse.ArgumentParser(prog="launch.py record", description="Record demonstrations from a checkpoint.")
    p.add_argument("--checkpoint", required=True, help="a run's checkpoints/last.pt (its config.yaml is read)")
    p.add_argument("--episodes", type=positive_int, default=25)
    p.add_argument("--out", help="output .npz (at least one of --out and --minari-id)")
    p.add_argument("--minari-id", metavar="ID",
                   help="also (or instead of --out) write the episodes as the Minari dataset ID, e.g. "
                        "invertedpendulum/expert-v0, in the local store (MINARI_DATASETS_PATH); train "
                        "from it with --set imitation.demos=minari:ID (needs the 'minari' extra)")
    p.add_argument("--seed", type=int, default=0, help="first episode seed (episode i uses seed + i)")
    p.add_argument("--stochastic", action="store_true", help="sample actions instead of the mean")
    return p


def context_of(args: argparse.Namespace) -> JobContext:
    """The :class:`JobContext` of parsed training arguments; an empty ``--resume`` is a ConfigError (it would
    otherwise start a new run of the default config)."""
    if args.resume is not None and not args.resume.strip():
        raise ConfigError("--resume is empty: give the run folder to continue (runs/<name>)")
    return JobContext(workers=args.workers, serial=args.serial, address=args.address,
                      resume=Path(args.resume) if args.resume is not None else None, progress=not args.no_progress)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``launch.py``; returns the process exit code."""
    argv = list(sys.argv[1:] if argv is None else argv)
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    try:
        if argv and argv[0] == "sweep":
            a = sweep_parser().parse_args(argv[1:])
            path = sweep(a.file, address=a.address, out=a.out, name=a.name, overrides=a.overrides)
        elif argv and argv[0] == "record":
            from distirl.jobs.imitation import record

            a = record_parser().parse_args(argv[1:])
            path, message = record(a.checkpoint, episodes=a.episodes, out=a.out, seed=a.seed,
                                   stochastic=a.stochastic, minari_id=a.minari_id)
            print(message)
        else:
            args = train_parser().parse_args(argv)
            path = run_training(args.config, args.overrides, out=args.out, ctx=context_of(args))
    except ConfigError as exc:
        print(f"config error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as caught:
        exc = as_interrupted(caught)
        print(f"{exc}: stopped the workers, wrote the last checkpoint and summary.json", file=sys.stderr)
        return exc.exit_code
    print(Path(path).resolve())
    return 0
