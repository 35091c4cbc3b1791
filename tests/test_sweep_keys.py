"""Each job declares the numbers its summary reports (``Job.summary_keys``), the metrics a sweep may name: every
declared key is one the code writes (the shipped configs' real summaries are checked against the declarations in
``tests/test_every_config.py``)."""
from __future__ import annotations

import re

from distirl.config import REPO_ROOT
from distirl.jobs import JOB_MODULES, Job, get_job
from distirl.runs import CONTRACT_KEYS, SUMMARY_NUMBERS


def test_every_job_declares_its_summary_numbers():
    assert not [name for name in JOB_MODULES if not get_job(name).summary_keys]


def test_the_run_contracts_numbers_come_with_every_job():
    assert set(SUMMARY_NUMBERS) <= set(CONTRACT_KEYS)
    bare = Job(config_cls=object, run=lambda cfg, folder, ctx: {})
    assert bare.reported == SUMMARY_NUMBERS and bare.reports("wall_s") and not bare.reports("env_steps")


def test_patterns_match_keys_named_after_the_config():
    ppo, search = get_job("ppo"), get_job("search")
    assert ppo.reports("rejected_bad_header") and ppo.reports("refused_handshakes") and not ppo.reports("rejected")
    assert search.reports("astar_hff_ms") and not ppo.reports("astar_hff_ms")
    assert not ppo.reports("Eval_Return") and not ppo.reports("eval_return ")


def test_declared_keys_are_written_by_the_code():
    """Every literal declared key is one the package's source writes: a dict key, an item assigned, a keyword argument
    or the first of a list of names (the declarations themselves, tuples of strings, do not count), so a typo in a
    declaration fails."""
    source = "\n".join(p.read_text() for p in (REPO_ROOT / "distirl").rglob("*.py"))
    declared = {k for name in JOB_MODULES for k in get_job(name).reported if "*" not in k}
    pattern = r"""["']{key}["']\s*:|\[["']{key}["'][\],]|\b{key}=|setdefault\(["']{key}["']"""
    missing = sorted(k for k in declared if not re.search(pattern.format(key=re.escape(k)), source))
    assert not missing, missing
