"""What each message of the daemon's API does, independent of the transport (the Zenoh edge
is adapters/zenoh/server.py; the README's API section documents the keys).

Handlers take the raw payload and a `send(bytes)` callable, validate the payload
(service/messages.py), hand the work to the supervisor and return at once: the reply is sent
from the supervisor thread (a future's done-callback) when the work is done, so a transport
callback never waits for a solve. Every request gets exactly one reply (service/replies.py):
a handler never raises, and `close()` answers whatever is still open with internal_error.

One module per key: plans.py (`plan`), reads.py (`scene`, `stats`), scene_updates.py
(`scene/update`), triggers.py (`trigger` and the published `path`), guidance.py (`guidance`),
observations.py (`observations`, tracked obstacles); counters.py counts for `stats`.
`Service` wires them on one supervisor.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from concurrent.futures import Future
from typing import TYPE_CHECKING, Any

from metaplanner.guidance.haptics import GuidanceConfig
from metaplanner.model.robot import Robot
from metaplanner.model.scene import Mutation
from metaplanner.planning.results import Status
from metaplanner.race.supervisor import Supervisor
from metaplanner.service.counters import Counters
from metaplanner.service.guidance import GuidanceService
from metaplanner.service.plans import PlanQueries
from metaplanner.service.reads import ReadQueries
from metaplanner.service.replies import LatestVersion, OpenRequests, Send, Shared
from metaplanner.service.scene_updates import SceneUpdates
from metaplanner.service.triggers import Publish, TriggerSlot

if TYPE_CHECKING:
    from metaplanner.service.observations import ObservationService

log = logging.getLogger(__name__)


class Service:
    """The daemon's message handlers on one supervisor. `publish(bytes)` sends a path message
    (set by the transport; a no-op until then). owns_supervisor: close() closes it too."""

    def __init__(
        self,
        supervisor: Supervisor,
        publish: Publish | None = None,
        *,
        owns_supervisor: bool = True,
        guidance_config: GuidanceConfig | None = None,
    ) -> None:
        self.sup = supervisor
        self.publish: Publish = publish or (lambda data: None)
        self._owns = owns_supervisor
        self._counters = Counters()
        self._version = version = LatestVersion(int(supervisor.scene.version))
        self.requests = OpenRequests(self._counters, version)
        shared = Shared(supervisor, self.requests, self._counters, version)
        self._observers: list[Callable[[dict[str, Any]], None]] = []
        self.observations: ObservationService | None = None  # attach_observations
        self.triggers = TriggerSlot(
            supervisor,
            self._counters,
            lambda data: self.publish(data),
            force_at=lambda q, path: self.guidance.force_at(q, path),
            emit=self.emit,
        )
        self.guidance = GuidanceService(shared, self.triggers, self.emit, guidance_config)
        self.requests.on_refusal("guidance", self.guidance.refusal)
        self._plans = PlanQueries(shared)
        self._reads = ReadQueries(shared, self.triggers, extras=self._dynamic_stats)
        self._updates = SceneUpdates(shared, self.triggers)

    @property
    def robot(self) -> Robot:
        """The served robot (requests are checked against its joints and limits)."""
        return self.sup.scenario.robot

    # -- the keys ---------------------------------------------------------------------------
    def handle_plan(self, payload: bytes | None, send: Send) -> None:
        self._plans.handle(payload, send)

    def handle_scene(self, payload: bytes | None, send: Send) -> None:
        self._reads.handle_scene(payload, send)

    def handle_stats(self, payload: bytes | None, send: Send) -> None:
        self._reads.handle_stats(payload, send)

    def handle_scene_update(self, payload: bytes | None, send: Send | None = None) -> None:
        """A scene update: a put (send is None) or a query that gets an acknowledgement."""
        self._updates.handle(payload, send)

    def handle_trigger(self, payload: bytes | None) -> None:
        self.triggers.handle(payload)

    def handle_guidance(self, payload: bytes | None, send: Send) -> None:
        self.guidance.handle(payload, send)

    def handle_observations(self, payload: bytes | None) -> None:
        if self.observations is None:
            self.note_put_error("observations", Status.INTERNAL_ERROR.value, "tracking is off")
            return
        self.observations.handle(payload)

    # -- what guidance and tracking share with the other keys ---------------------------------
    def attach_observations(self, observations: ObservationService) -> None:
        """Serve `<ns>/observations` through `observations` (its puts count in stats)."""
        self.observations = observations
        self._counters.add_put_source("observations (put)", observations.counts)

    def note_error(self, key: str, status: str, error: str) -> None:
        """Into recent_errors (a reply carries the error to its client)."""
        self._counters.error(key, status, error)

    def note_put_error(self, key: str, status: str, error: str) -> None:
        """A put that failed: no reply carries it, so it is counted as an error too (after it
        is in recent_errors: whoever sees the count sees the error)."""
        self._counters.error(key, status, error)
        self._counters.put_failed()

    def apply_mutations(self, muts: list[Mutation]) -> Future:
        """Apply mutations through the supervisor's versioned scene exactly as a
        `<ns>/scene/update` does (the latest path is re-checked and replanned after it). The
        future gives the new version or raises (SceneError)."""
        received = time.perf_counter()
        fut = self.sup.update_scene(muts)

        def done(f: Future) -> None:
            if f.exception() is None:
                self._version.seen(int(f.result()))
                self.triggers.scene_changed(received)

        fut.add_done_callback(done)
        return fut

    def observe(self, fn: Callable[[dict[str, Any]], None]) -> None:
        """Call fn with a plain-data dict for every service event (path_published,
        guidance, tracks): observers only watch (the dashboard is one)."""
        self._observers.append(fn)

    def emit(self, event: str, **data: Any) -> None:
        if not self._observers:
            return
        ev = {"event": event, "t": time.time(), **data}
        for fn in self._observers:
            try:
                fn(ev)
            except Exception:
                log.exception("service: observer failed on %s", event)

    def _dynamic_stats(self) -> dict[str, Any]:
        """The stats reply's `tracks` and `guidance`."""
        return {
            "tracks": self.observations.stats() if self.observations is not None else {},
            "guidance": self.guidance.stats(),
        }

    def counters(self) -> dict:
        """The stats reply's `counters`."""
        return self._counters.snapshot(self.triggers.dropped)

    # -- shutdown ---------------------------------------------------------------------------
    def close(self) -> None:
        """Refuse new work, finish the stats thread, close the supervisor (if owned), then
        answer every request still open with internal_error."""
        self.requests.close()
        self.triggers.close()
        if self.observations is not None:
            self.observations.close()
        self._reads.close()
        if self._owns:
            try:
                self.sup.close()
            except Exception:
                log.exception("closing the supervisor failed")
        self.requests.answer_all("the daemon shut down before this request was answered")
        self._plans.close()
