"""Job registry: a YAML's ``job:`` key names one of these; each job module is imported lazily.

A job module exposes ``JOB = Job(config_cls=..., run=..., summary_keys=...)``. ``config_cls`` is a frozen
dataclass whose fields include ``job: str`` and ``run: RunConfig``; ``run(cfg, folder, ctx)`` trains or
solves, logs through ``folder`` and returns the job's own summary keys (a dict of plain values), and
``summary_keys`` declares which of them are numbers (the metrics a sweep may name).
A job that can continue a run with ``--resume`` says so with ``check_resume``; the others are refused.
"""
from __future__ import annotations

import fnmatch
import importlib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from distirl.config import ConfigError
from distirl.runs import SUMMARY_NUMBERS

#: job name -> module that defines ``JOB``
JOB_MODULES: dict[str, str] = {
    "ppo": "distirl.jobs.rl",
    "trpo": "distirl.jobs.rl",
    "reinforce": "distirl.jobs.rl",
    "sac": "distirl.jobs.rl",
    "td3": "distirl.jobs.rl",
    "pcl": "distirl.jobs.rl",
    "gail": "distirl.jobs.imitation",
    "vail": "distirl.jobs.imitation",
    "airl": "distirl.jobs.imitation",
    "dac": "distirl.jobs.imitation",
    "gcl_continuous": "distirl.jobs.imitation",
    "bc": "distirl.jobs.imitation",
    "easy21_qlearning": "distirl.jobs.tabular",
    "easy21_mc": "distirl.jobs.tabular",
    "easy21_sarsa_lambda": "distirl.jobs.tabular",
    "easy21_policy_iteration": "distirl.jobs.tabular",
    "easy21_value_iteration": "distirl.jobs.tabular",
    "irl_linear": "distirl.jobs.irl",
    "irl_app": "distirl.jobs.irl",
    "irl_mmp": "distirl.jobs.irl",
    "irl_maxent": "distirl.jobs.irl",
    "irl_deep_maxent": "distirl.jobs.irl",
    "gcl": "distirl.jobs.gcl",
    "mpc": "distirl.jobs.mpc",
    "search": "distirl.jobs.search",
}


@dataclass(frozen=True)
class JobContext:
    """How the command line asked the job to run."""

    workers: int | None = None
    """``--workers``: number of rollout workers, overriding the config; None keeps the config's."""
    serial: bool = False
    """``--serial``: run every actor in this process, without Ray."""
    address: str | None = None
    """``--address``: join this Ray cluster (``auto`` for a running local one)."""
    resume: Path | None = None
    """``--resume``: run folder to continue from its last checkpoint."""
    progress: bool = True
    """A live progress bar (``--no-progress`` turns it off)."""

    def __post_init__(self) -> None:
        if self.workers is not None and self.workers < 1:
            raise ConfigError(f"--workers must be >= 1, got {self.workers}")

    def num_workers(self, configured: int) -> int:
        """``--workers`` where it was given, else ``configured``."""
        return configured if self.workers is None else self.workers


@dataclass(frozen=True)
class Job:
    """A config dataclass and the function that runs it."""

    config_cls: type
    """The job's frozen config dataclass."""
    run: Callable[[Any, Any, JobContext], dict[str, Any]]
    """``run(cfg, folder, ctx) -> summary keys``."""
    workers: str = ""
    """What ``--workers N`` sets in this job (e.g. ``workers.num_workers``); empty: the job has no workers and
    ``--workers`` is refused."""
    check_resume: Callable[[Any, Path], None] | None = None
    """Whether and how the job resumes: ``check_resume(cfg, folder)`` checks the run folder's checkpoint against the
    resolved config for ``--resume`` before anything is written (a ConfigError naming the file and what is wrong);
    None (the default): the job cannot resume, and :func:`~distirl.jobs.training.run_training` refuses ``--resume``
    before it touches the folder."""
    summary_keys: tuple[str, ...] = ()
    """The keys of ``run``'s summary that hold numbers, the metrics a sweep may name: a key, or an fnmatch pattern
    with ``*`` for keys named after the config (a planner, a rejection reason). A key may be None in a run that has
    no such figure. :data:`~distirl.runs.SUMMARY_NUMBERS` come with every job and need no declaration."""

    @property
    def resumable(self) -> bool:
        """Whether ``--resume`` can continue a run of this job."""
        return self.check_resume is not None

    @property
    def reported(self) -> tuple[str, ...]:
        """Every summary number of this job: :data:`~distirl.runs.SUMMARY_NUMBERS`, then :attr:`summary_keys`."""
        return (*SUMMARY_NUMBERS, *self.summary_keys)

    def reports(self, key: str) -> bool:
        """Whether ``key`` is a summary number of this job (one of :attr:`reported`, or matches a pattern there)."""
        return any(fnmatch.fnmatchcase(key, k) if "*" in k else key == k for k in self.reported)


def get_job(name: str, source: str = "<config>") -> Job:
    """The registered job called ``name``; a ConfigError lists the known names otherwise."""
    if name not in JOB_MODULES:
        raise ConfigError(f"unknown job {name!r} (key 'job' in {source}); known jobs: {sorted(JOB_MODULES)}")
    module = importlib.import_module(JOB_MODULES[name])
    jobs = getattr(module, "JOBS", None)
    return jobs[name] if isinstance(jobs, dict) else module.JOB
