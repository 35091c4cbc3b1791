"""Shared fixtures: one local Ray instance per test session, started lazily; one torch thread for tiny nets.

Every test that uses ``ray_session`` is marked ``ray`` here, so ``-m "not ray"`` leaves out every test that
starts Ray through the fixture. Under pytest-xdist (``make test`` runs ``-n 2 --dist loadgroup``) every ``ray``
test goes to one worker, in turn, so Ray instances never compete with each other for the two CPUs; the other
worker runs the rest."""
from __future__ import annotations

import os

import pytest
import torch

os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        if "ray_session" in getattr(item, "fixturenames", ()):
            item.add_marker(pytest.mark.ray)
        if item.get_closest_marker("ray") is not None:
            item.add_marker(pytest.mark.xdist_group("ray"))


@pytest.fixture(scope="session")
def ray_session():
    """A real local Ray instance (2 CPUs, no dashboard) shared by every test that asks for it."""
    import ray

    if not ray.is_initialized():
        ray.init(address="local", num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield ray
    ray.shutdown()


@pytest.fixture
def one_torch_thread():
    """Tiny networks: one torch thread avoids contention on a 2-core machine."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)
