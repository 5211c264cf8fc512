"""A query to the supervisor and its one reply (what service/ and race-bench send and get)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from metaplanner.constants import DEFAULT_DEADLINE_MS
from metaplanner.planning.results import Status


@dataclass(frozen=True)
class PlanRequest:
    start: tuple[float, ...]
    goal: tuple[float, ...]
    deadline_ms: float = DEFAULT_DEADLINE_MS
    id: str = ""
    policy: str | None = None


@dataclass(frozen=True)
class PlanReply:
    status: Status
    path: list[list[float]]
    planner: str | None
    time_ms: float
    scene_version: int
    id: str
    error: str | None = None
    tried: tuple[dict[str, Any], ...] = ()
    overhead_ms: float | None = None

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {
            "status": self.status.value,
            "path": self.path,
            "planner": self.planner,
            "time_ms": round(self.time_ms, 4),
            "scene_version": self.scene_version,
            "id": self.id,
            "tried": list(self.tried),
        }
        if self.error:
            d["error"] = self.error
        return d
