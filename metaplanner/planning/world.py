"""The contract planners use to ask about validity. metaplanner.adapters.fcl.world's
CollisionWorld is the implementation (its backend-independent part is planning/motion.py's
MotionChecker); the core only depends on this protocol."""

from __future__ import annotations

from typing import TYPE_CHECKING, Protocol

import numpy as np

from metaplanner.model.metric import Metric
from metaplanner.model.robot import Robot

if TYPE_CHECKING:
    from metaplanner.planning.collision.core import CollisionCore


class World(Protocol):
    robot: Robot
    metric: Metric
    state_checks: int
    motion_checks: int
    #: the compiled collision core: compiled planners (the RRT arms) check states on it
    core: CollisionCore

    @property
    def scene_version(self) -> int: ...

    def is_valid(self, q: np.ndarray) -> bool: ...

    def validity(
        self, q: np.ndarray, order: np.ndarray | None = None, stop_at_first: bool = True
    ) -> np.ndarray: ...

    def first_invalid(self, q: np.ndarray) -> int: ...

    def all_valid(self, q: np.ndarray) -> bool: ...

    def check_motion(self, a: np.ndarray, b: np.ndarray) -> bool: ...

    def valid_prefix(self, a: np.ndarray, b: np.ndarray) -> float: ...

    def check_motions(self, a: np.ndarray, b: np.ndarray) -> np.ndarray: ...

    def check_path_dense(self, path: np.ndarray, factor: float = 2.0) -> bool: ...

    def clearance(self, q: np.ndarray, enough: float | np.ndarray = np.inf) -> np.ndarray:
        """(N, dof) -> (N,) a lower bound on each state's clearance [m] (distance to the
        obstacles, half the distance between self-collision pairs; 0 when invalid); it may
        stop refining a state's bound once it is at least `enough` (a scalar or one value per
        state; planning/certify.py)."""
        ...

    def reset_counters(self) -> None: ...

    def geometry_poses(self, q: np.ndarray) -> np.ndarray: ...

    def shape_spheres(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]: ...

    def shape_gaps(self, q: np.ndarray, volumes: np.ndarray) -> np.ndarray: ...
