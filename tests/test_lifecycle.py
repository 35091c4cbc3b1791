"""How runs end: SIGINT / SIGTERM stop the run cleanly (exit 130 / 143, a last checkpoint, status interrupted, no
Ray process left), and checkpoints are written atomically with the previous one kept."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from distirl.config import REPO_ROOT
from distirl.lifecycle import previous_path, write_atomic

RAY_DAEMONS = ("raylet", "gcs_server")


def ray_daemons() -> set[int]:
    """Process ids of Ray's node daemons on this machine (Linux /proc)."""
    out = set()
    for entry in Path("/proc").iterdir():
        try:
            name = (entry / "comm").read_text().strip() if entry.name.isdigit() else ""
        except OSError:
            continue
        if any(name.startswith(d[:15]) for d in RAY_DAEMONS):
            out.add(int(entry.name))
    return out


def run_and_signal(tmp_path: Path, signum: int, extra: list[str]) -> tuple[int, dict, Path]:
    """Start a long CartPole run, wait for its first checkpoint, send ``signum``; (exit code, summary, folder)."""
    folder = tmp_path / "cartpole-ppo"
    proc = subprocess.Popen([sys.executable, "launch.py", "--config", "configs/cartpole_ppo.yaml", "--no-progress",
                             "--out", str(tmp_path), "--set", "run.total_env_steps=10000000",
                             "--set", "run.checkpoint_every=1", "--set", "eval.target_return=1e9", *extra],
                            cwd=REPO_ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        while not (folder / "checkpoints" / "last.pt").exists() and time.monotonic() < deadline:
            assert proc.poll() is None, proc.stderr.read()[-2000:]
            time.sleep(0.2)
        proc.send_signal(signum)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    return proc.returncode, json.loads((folder / "summary.json").read_text()), folder


def test_sigterm_stops_a_serial_run_with_a_checkpoint_and_a_summary(tmp_path):
    rc, summary, folder = run_and_signal(tmp_path, signal.SIGTERM, ["--serial"])
    assert rc == 143
    assert summary["status"] == "interrupted" and "SIGTERM" in summary["error"]
    assert summary["env_steps"] > 0 and summary["updates"] >= 1          # the summary so far, not just the error
    assert (folder / "checkpoints" / "last.pt").stat().st_size > 0
    assert not list((folder / "checkpoints").glob(".*.tmp"))


@pytest.mark.ray
def test_sigint_stops_a_ray_run_and_leaves_no_ray_process(tmp_path):
    before = ray_daemons()
    rc, summary, folder = run_and_signal(tmp_path, signal.SIGINT, ["--workers", "2"])
    assert rc == 130 and summary["status"] == "interrupted"
    assert (folder / "checkpoints" / "last.pt").is_file()
    deadline = time.monotonic() + 30
    while ray_daemons() - before and time.monotonic() < deadline:
        time.sleep(0.5)
    assert not ray_daemons() - before, "the run's Ray daemons outlived it"


def test_atomic_write_keeps_the_previous_file(tmp_path):
    path = tmp_path / "last.pt"
    write_atomic(path, b"one")
    write_atomic(path, b"two")
    assert path.read_bytes() == b"two" and previous_path(path).read_bytes() == b"one"
    assert previous_path(path).name == "last.prev.pt" and sorted(os.listdir(tmp_path)) == ["last.prev.pt", "last.pt"]


def test_a_signal_that_ray_turns_into_a_plain_keyboard_interrupt_still_stops_the_run_cleanly(tmp_path, monkeypatch):
    """Ray checks for signals while the driver waits in ``ray.get`` and raises its own ``KeyboardInterrupt`` in place
    of the handler's :class:`Interrupted`: the run must still exit with the signal's code, a checkpoint and a
    summary of what it did."""
    from distirl import lifecycle
    from distirl.actors.serial import SerialBackend
    from distirl.cli import main

    real, calls = SerialBackend.train_step, {"n": 0}

    def waits_in_ray_when_sigterm_comes(self):
        calls["n"] += 1
        if calls["n"] == 3:
            try:
                lifecycle._raise(signal.SIGTERM, None)       # the handler runs inside Ray's wait ...
            except lifecycle.Interrupted:
                raise KeyboardInterrupt() from None          # ... and Ray raises its own exception instead
        return real(self)

    monkeypatch.setattr(SerialBackend, "train_step", waits_in_ray_when_sigterm_comes)
    rc = main(["--config", "configs/cartpole_ppo.yaml", "--serial", "--no-progress", "--out", str(tmp_path),
               "--set", "run.total_env_steps=100000", "--set", "learner.train_batch_size=512",
               "--set", "eval.target_return=1e9"])
    summary = json.loads((tmp_path / "cartpole-ppo" / "summary.json").read_text())
    assert rc == 143 and summary["status"] == "interrupted" and "SIGTERM" in summary["error"]
    assert summary["updates"] == 2 and summary["env_steps"] > 0
    assert (tmp_path / "cartpole-ppo" / "checkpoints" / "last.pt").is_file()
    monkeypatch.setattr(lifecycle, "_last_signal", signal.SIGINT)
    assert lifecycle.as_interrupted(KeyboardInterrupt()).exit_code == 130          # no signal seen: Python's SIGINT
