"""Shared fixtures. Shared helpers live in tests/support/."""

from __future__ import annotations

import pytest

from metaplanner import app


def pytest_sessionstart(session: pytest.Session) -> None:
    """Compile (or load from numba's cache) every collision and RRT kernel once, before any
    test starts worker processes: on a cold cache each worker would compile them itself for
    minutes and its first plans would time out; and the decisions' kernels."""
    from metaplanner.planning.collision.warmup import warm_up
    from metaplanner.policies.kernels import warm_up_once

    warm_up()
    warm_up_once()


@pytest.fixture(scope="session")
def planar():
    return app.scenario("planar-2link-spheres")


@pytest.fixture(scope="session")
def arm6():
    return app.scenario("arm6-free")
