"""Core-allocation policies: which jobs the cores run for one query (SamPP section 6).

`fixed`, `round-robin` and `rrt+prm` are the baselines; `adaptive` (policies/adaptive.py) is
the paper's 6.7 "advanced adaptive OR-parallelization" on the hedging objective
(policies/hedging.py). `evaluate` is equation 2 on one set of curves. `make_policy` parses the
CLI names.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from metaplanner.policies.adaptive import AdaptiveConfig, AdaptivePolicy
from metaplanner.policies.base import AllocationRequest, Job, PolicyBase, or_success_probability
from metaplanner.policies.statistics import SurvivalCurve, restricted_mean_of_product

if TYPE_CHECKING:
    from metaplanner.policies.statistics import TimeToSolutionStats

log = logging.getLogger(__name__)

POLICY_FORMS = (
    "fixed:ARM[,ARM...]",
    "round-robin",
    "rrt+prm[:RRT_ARM]",
    "adaptive[:KEY=VALUE,...]",
)

__all__ = [
    "POLICY_FORMS",
    "AdaptiveConfig",
    "AdaptivePolicy",
    "Evaluated",
    "FixedPolicy",
    "RoundRobinPolicy",
    "RrtPrmPolicy",
    "evaluate",
    "make_policy",
]


def _cycle(arms: Sequence[str], start: int, cores: int) -> list[Job]:
    return [Job("solve", arms[(start + i) % len(arms)]) for i in range(cores)]


def _require_arms(names: Sequence[str], req: AllocationRequest, policy: str) -> None:
    missing = [a for a in names if a not in req.arms]
    if missing:
        raise ValueError(
            f"policy {policy}: arm(s) {', '.join(missing)} not available; "
            f"available: {', '.join(req.arms) or '(none)'}"
        )


class FixedPolicy(PolicyBase):
    """The same arms for every query, cycled over the cores (`fixed:A,B` on 3 cores runs
    A, B, A). Arms must be among the request's single-query arms."""

    def __init__(self, arms: Sequence[str]) -> None:
        if not arms:
            raise ValueError("fixed policy needs at least one arm")
        self.arms = tuple(arms)
        self.name = "fixed:" + ",".join(self.arms)

    def allocate(
        self, req: AllocationRequest, stats: TimeToSolutionStats, rng: np.random.Generator
    ) -> list[Job]:
        _require_arms(self.arms, req, self.name)
        return _cycle(self.arms, 0, req.cores)


class RoundRobinPolicy(PolicyBase):
    """Rotates through the request's single-query arms over queries: core i of query q runs
    arm (q * cores + i) mod n, so every arm gets the same share of core-queries. Ignores the
    roadmap."""

    name = "round-robin"

    def __init__(self) -> None:
        self._next = 0

    def allocate(
        self, req: AllocationRequest, stats: TimeToSolutionStats, rng: np.random.Generator
    ) -> list[Job]:
        if not req.arms:
            raise ValueError("round-robin needs at least one single-query arm")
        jobs = _cycle(req.arms, self._next, req.cores)
        self._next = (self._next + req.cores) % len(req.arms)
        return jobs


class RrtPrmPolicy(PolicyBase):
    """SamPP 4.5 / 6.4: the RRT arm on every core but one, which keeps building the roadmap
    while it is not ready; once it is, the RRT arm races a roadmap query. With one core: the
    RRT arm until the roadmap is ready, then the roadmap query alone. Without a roadmap arm:
    the RRT arm on every core."""

    def __init__(self, rrt_arm: str = "RRT-vis") -> None:
        self.rrt_arm = rrt_arm
        self.name = "rrt+prm" if rrt_arm == "RRT-vis" else f"rrt+prm:{rrt_arm}"

    def allocate(
        self, req: AllocationRequest, stats: TimeToSolutionStats, rng: np.random.Generator
    ) -> list[Job]:
        rm = req.roadmap_arm
        if rm is None or (req.cores == 1 and not req.roadmap_ready):
            _require_arms([self.rrt_arm], req, self.name)
            return [Job("solve", self.rrt_arm)] * req.cores
        last = Job("roadmap_query" if req.roadmap_ready else "roadmap_grow", rm)
        if req.cores == 1:
            return [last]
        _require_arms([self.rrt_arm], req, self.name)
        return [Job("solve", self.rrt_arm)] * (req.cores - 1) + [last]

    def refill(
        self,
        req: AllocationRequest,
        running: Sequence[Job],
        ended: Job,
        stats: TimeToSolutionStats,
        rng: np.random.Generator,
    ) -> Job | None:
        """After a roadmap query that did not connect, on a map awaiting its repair or below its
        target size: grow the map on that core (the part a scene change touched comes back, or
        the tuner raised the target because queries fail to connect; the closed loop of a busy
        client leaves no idle time to grow it in). Otherwise the RRT arm again (a roadmap query
        answers the same twice). After a growth job the race lent its core to: grow on while
        the map is not ready (the paper's one core that keeps building it) or wants growth."""
        after_grow = ended.kind == "roadmap_grow" and not req.roadmap_ready
        grow = after_grow or (ended.kind != "solve" and req.roadmap_wants_growth)
        if grow and req.roadmap_arm:
            return Job("roadmap_grow", req.roadmap_arm)
        return Job("solve", self.rrt_arm) if self.rrt_arm in req.arms else None


@dataclass(frozen=True)
class Evaluated:
    """One candidate allocation under one set of (drawn or estimated) curves."""

    jobs: tuple[Job, ...]
    p_within_deadline: float  # equation 2
    expected_ms: float  # E[min(race time, T)]


def evaluate(
    jobs: Sequence[Job], curves: dict[str, SurvivalCurve], deadline_ms: float
) -> Evaluated:
    """Equation 2 and the race's restricted mean time for a multiset of jobs. roadmap_grow
    jobs do not answer the query and are left out."""
    cs = [curves[j.stats_key] for j in jobs if j.stats_key is not None]
    p = or_success_probability([c.at(deadline_ms) for c in cs])
    return Evaluated(tuple(jobs), p, restricted_mean_of_product(cs, deadline_ms))


def make_policy(spec: str) -> PolicyBase:
    """A policy from its CLI name: fixed:ARM[,ARM...], round-robin, rrt+prm[:RRT_ARM],
    adaptive[:KEY=VALUE,...]. Anything else is a ValueError listing the valid forms."""
    text = spec.strip()
    head, sep, rest = text.partition(":")
    valid = "valid: " + ", ".join(POLICY_FORMS)
    if head == "fixed":
        arms = [a.strip() for a in rest.split(",") if a.strip()]
        if not arms:
            raise ValueError(f"policy {spec!r}: fixed needs at least one arm; {valid}")
        return FixedPolicy(arms)
    if head == "round-robin" and not sep:
        return RoundRobinPolicy()
    if head == "rrt+prm":
        if sep and not rest.strip():
            raise ValueError(f"policy {spec!r}: rrt+prm: names no RRT arm; {valid}")
        return RrtPrmPolicy(rest.strip() or "RRT-vis")
    if head == "adaptive":
        return AdaptivePolicy(AdaptiveConfig.parse(rest) if sep else None)
    raise ValueError(f"unknown policy {spec!r}; {valid}")
