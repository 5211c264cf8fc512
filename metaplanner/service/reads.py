"""`<ns>/scene` and `<ns>/stats`: queries with an empty payload whose answer is built off the
transport's callback thread (the scene on the supervisor's thread, which owns it; the stats on
a thread of their own, since the supervisor's snapshot waits for the loop)."""

from __future__ import annotations

import logging
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Any

from metaplanner.model.schema import obstacle_to_spec
from metaplanner.planning.results import Status
from metaplanner.service import messages as m
from metaplanner.service.replies import INTERNAL_ERROR, Once, Send, Shared, error_reply
from metaplanner.service.triggers import TriggerSlot

log = logging.getLogger(__name__)


class ReadQueries:
    def __init__(
        self,
        shared: Shared,
        triggers: TriggerSlot,
        extras: Callable[[], dict[str, Any]] = dict,
    ) -> None:
        self.sup = shared.sup
        self._requests, self._counters = shared.requests, shared.counters
        self._triggers = triggers
        self._extras = extras  # the stats of keys added beside these (tracks, guidance)
        self._stats_pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="stats")

    def handle_scene(self, payload: bytes | None, send: Send) -> None:
        self._handle("scene", payload, send, lambda: self.sup.call(self.scene_message))

    def handle_stats(self, payload: bytes | None, send: Send) -> None:
        self._handle("stats", payload, send, lambda: self._stats_pool.submit(self.stats_message))

    def close(self) -> None:
        """Finish the stats thread (a stats query in flight still gets its reply)."""
        self._stats_pool.shutdown(wait=True)

    def _handle(
        self, key: str, payload: bytes | None, send: Send, submit: Callable[[], Future]
    ) -> None:
        once = self._requests.open(key, send)
        if once is None:
            return
        try:
            m.decode(payload, m.EmptyRequestMsg, allow_empty=True)
            submit().add_done_callback(lambda f: self._done(f, once, key))
        except m.Invalid as e:
            self._counters.error(key, e.status.value, e.message)
            once(error_reply(e.status.value, e.message), e.status.value)
        except Exception as e:
            log.exception("%s: request failed", key)
            once(error_reply(INTERNAL_ERROR, str(e)), INTERNAL_ERROR)

    def _done(self, f: Future, once: Once, key: str) -> None:
        try:
            once(f.result(), "ok")
        except Exception as e:
            log.exception("%s: failed", key)
            self._counters.error(key, Status.INTERNAL_ERROR.value, str(e))
            once(error_reply(INTERNAL_ERROR, f"{type(e).__name__}: {e}"), INTERNAL_ERROR)

    # -- the messages -----------------------------------------------------------------------
    def scene_message(self) -> bytes:
        """On the supervisor thread: the robot, the default start and goal, the obstacles."""
        sc, robot, scene = self.sup.scenario, self.sup.scenario.robot, self.sup.scene
        msg = m.SceneReplyMsg(
            api=m.API_VERSION,
            scenario=sc.name,
            robot=m.RobotMsg(
                name=robot.name,
                dof=robot.dof,
                joint_names=list(robot.joint_names),
                lower=[float(v) for v in robot.lower],
                upper=[float(v) for v in robot.upper],
            ),
            start=[float(v) for v in sc.start],
            goal=[float(v) for v in sc.goal],
            obstacles=[obstacle_to_spec(o) for o in scene.obstacles()],
            scene_version=int(scene.version),
        )
        return m.to_bytes(msg)

    def stats_message(self) -> bytes:
        snap = self.sup.snapshot()
        msg = m.StatsReplyMsg(
            api=m.API_VERSION,
            scenario=self.sup.scenario.name,
            policy=snap["policy"],
            scene_version=snap["scene_version"],
            arms=snap["stats"],
            allocation=self._counters.last_allocation(),
            prm={
                # the roadmap worker's effective parameters; `overrides`: the supervisor's
                # (configured and tuned) changes to the arm's defaults
                "params": {**snap["roadmap"].get("params", {}), **snap["prm_params"]},
                "overrides": snap["prm_params"],
                "roadmap": {k: v for k, v in snap["roadmap"].items() if k != "params"},
                "tuning": snap["prm_tuning"],
                # the map's target size (the tuner's: a ready map below it grows on cores its
                # missed queries freed) and what the tuner heard: [connected, told] before its
                # first change, after it, over the latest queries; paths kept from other arms
                "target_vertices": snap.get("prm_target_vertices"),
                "queries": snap.get("prm_queries"),
                # what growth in race time would still cost and serve (race/roadmap_outlook.py)
                "outlook": snap.get("roadmap_outlook"),
                # the map's worker's acknowledgement of the latest scene update: its version
                # and the vertices and edges it marked unknown until the repair
                "change": snap.get("roadmap_change"),
            },
            workers=snap["workers"],
            counters=self._counters.snapshot(self._triggers.dropped),
            triggers=self._triggers.stats(),
            supervisor=snap["counters"],
            recent_errors=self._counters.recent_errors(),
            **self._extras(),
        )
        return m.to_bytes(msg)
