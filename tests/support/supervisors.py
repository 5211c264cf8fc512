"""A supervisor with two real workers on the planar scenario, without the roadmap and without
the reachability grid: a trapped query (tests/support/scenes.py) runs to its deadline."""

from __future__ import annotations

from typing import Any

from metaplanner import app
from metaplanner.race.supervisor import Supervisor, SupervisorConfig


def trapping_supervisor(policy: str = "fixed:RRT-vis,RRT-cla", **config: Any) -> Supervisor:
    """config: further SupervisorConfig fields (seed, share_cores, restart_stale_s, ...)."""
    return app.supervisor(
        SupervisorConfig(
            "planar-2link-spheres",
            workers=2,
            policy=policy,
            roadmap_arm=None,
            reachability=False,
            **config,
        )
    )
