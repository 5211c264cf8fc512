"""What a query's statistics are conditioned on (issue: query-aware statistics).

Four contexts, narrowest first, each a plain string key of the statistics:

    "<scenario>@<configuration>/<kind>"   this scene configuration, this kind of query
    "<scenario>@<configuration>"          this scene configuration, every kind
    "<scenario>/<kind>"                   every configuration, this kind of query
    "<scenario>"                          everything (the pooled context)

Every race's samples are recorded in all four (policies.base.record_race). The adaptive
policy's estimates shrink from the narrowest toward the pooled one while the narrow ones hold
little evidence (AllocationRequest.estimation_contexts); a configuration with no samples yet
is left out of the estimate (so a scene that never repeats a configuration, a tracked
obstacle moving on, asks the policy about two requests only, direct and blocked, and the
decisions drawn ahead stay usable). Why these features:

- The scene configuration: a signature of every obstacle's shape and pose rounded to
  CONTEXT_POSITION_STEP_M (and quaternion steps), kept incrementally (an XOR of per-obstacle
  hashes, O(1) per mutation). A scene that switches between regimes (the paper's dynamic
  door: a pillar moved between its broad and very-narrow positions) finds each regime's
  statistics again when it returns, instead of re-learning through forgetting; a tracked
  obstacle's noise of millimetres does not change it.
- The kind of query: whether the straight motion from start to goal is free ("direct") or
  not ("blocked"). A direct query is solved by every arm in about the time of one motion
  check, so pooled with the others it only dilutes the curves; the blocked ones are where
  the arms differ (the narrow passage is crossed or not). It costs one motion check on the
  supervisor (0.1-0.3 ms on the built-in scenes) before the race's jobs go out.
"""

from __future__ import annotations

import hashlib
import struct
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from metaplanner.constants import CONTEXT_POSITION_STEP_M, CONTEXT_QUATERNION_STEP
from metaplanner.model.scene import Mutation, Obstacle, Scene
from metaplanner.planning.world import World

__all__ = ["QueryContext", "QueryContexts", "obstacle_signature"]

DIRECT, BLOCKED = "direct", "blocked"


def obstacle_signature(o: Obstacle) -> int:
    """A 64-bit hash of an obstacle's id, shape and rounded pose (stable across processes)."""
    s = o.shape
    pos = tuple(round(v / CONTEXT_POSITION_STEP_M) for v in o.pose.position)
    q = np.asarray(o.pose.quaternion, dtype=float)
    q = q / np.linalg.norm(q)
    if q[0] < 0:  # q and -q are the same rotation
        q = -q
    quat = tuple(round(float(v) / CONTEXT_QUATERNION_STEP) for v in q)
    dims = (s.radius, s.length, *s.size)
    text = f"{o.id}|{s.kind}|{s.source}|{len(s.faces) if s.faces is not None else 0}"
    h = hashlib.blake2b(text.encode(), digest_size=8)
    h.update(struct.pack("<5d", *dims))
    h.update(repr((pos, quat)).encode())  # integers of any size (no fixed-width packing)
    return int.from_bytes(h.digest(), "little")


@dataclass(frozen=True)
class QueryContext:
    """context and fallbacks: what the policy estimates from (AllocationRequest's fields);
    recording: where the race's samples go (every level, known or not); kind: direct or
    blocked."""

    context: str
    fallbacks: tuple[str, ...]
    recording: tuple[str, ...]
    kind: str


class QueryContexts:
    """The contexts of each query on one scene (the supervisor's, followed as it changes).

    Owned by the supervisor's state thread (the scene's listener runs where mutations are
    applied, which is that thread too)."""

    def __init__(self, scenario: str, scene: Scene, world: World) -> None:
        self.scenario, self.world = scenario, world
        self._own: dict[str, int] = {}
        self._signature = 0
        for o in scene.obstacles():
            self._set(o.id, obstacle_signature(o))
        scene.subscribe(self._on_mutation)

    @property
    def configuration(self) -> str:
        """The scene configuration's signature (16 hex digits)."""
        return f"{self._signature:016x}"

    def of(self, start: Any, goal: Any, known: Callable[[str], bool]) -> QueryContext:
        """The contexts of a query from start to goal (see the module's docstring); known:
        whether a context holds samples. start and goal have passed the wire's checks
        (finite, the robot's length); a query outside the joint limits (refused soon after)
        is not checked, it is "blocked"."""
        scene = f"{self.scenario}@{self.configuration}"
        a, b = np.asarray(start, dtype=float), np.asarray(goal, dtype=float)
        robot = self.world.robot
        inside = robot.in_bounds(a) and robot.in_bounds(b)
        kind = DIRECT if inside and self.world.check_motion(a, b) else BLOCKED
        every = (f"{scene}/{kind}", scene, f"{self.scenario}/{kind}", self.scenario)
        used = [c for c in every[:2] if known(c)] + list(every[2:])
        return QueryContext(used[0], tuple(used[1:]), every, kind)

    def _on_mutation(self, m: Mutation, old: Obstacle | None, new: Obstacle | None) -> None:
        if old is not None:
            self._set(old.id, None)
        if new is not None:
            self._set(new.id, obstacle_signature(new))

    def _set(self, oid: str, sig: int | None) -> None:
        prev = self._own.pop(oid, None)
        if prev is not None:
            self._signature ^= prev
        if sig is not None:
            self._own[oid] = sig
            self._signature ^= sig
