"""`<ns>/observations`: noisy observations of moving obstacles, fed to the tracks of
metaplanner.guidance.tracking, whose placements reach the planning scene through the same
versioned scene as `<ns>/scene/update` (Service.apply_mutations), so the latest path is
re-checked and replanned exactly as for any update.

A put is validated whole (schema, bounds, shapes, ids) before any observation applies; a bad
one is counted and listed in `<ns>/stats` `recent_errors`, like any refused put. A timer
thread calls `Tracks.tick()` every refresh period: it places again tracks that missed their
observations and removes expired ones. The mutations of one call are applied in the order
they were made (the tracks' lock is held while they are handed to the supervisor, whose
event queue keeps that order).
"""

from __future__ import annotations

import logging
import threading
from concurrent.futures import Future
from dataclasses import asdict
from typing import TYPE_CHECKING, Any, Protocol

from metaplanner.guidance.tracking import Observation, ObservationError, Tracks, Update
from metaplanner.model.scene import Mutation, MutationOp, SceneError
from metaplanner.model.schema import shape_from_spec
from metaplanner.planning.results import Status
from metaplanner.service import messages as m

if TYPE_CHECKING:
    from metaplanner.race.supervisor import Supervisor


class Host(Protocol):
    """What tracked obstacles need of the service (service.handlers.Service): the
    supervisor's scene, scene changes applied as a scene update would be, events for
    observers, the error count of puts, and the key's registration."""

    sup: Supervisor

    def apply_mutations(self, muts: list[Mutation]) -> Future: ...

    def emit(self, event: str, **data: Any) -> None: ...

    def note_put_error(self, key: str, status: str, error: str) -> None: ...

    def attach_observations(self, observations: ObservationService) -> None: ...


log = logging.getLogger(__name__)


class ObservationService:
    """The observations key of one Service: attach with `ObservationService(service, tracks)`
    (it sets `service.observations`), close() stops the timer. tick_s: the timer's period
    (default: the tracks' refresh period)."""

    def __init__(self, service: Host, tracks: Tracks, tick_s: float | None = None) -> None:
        self.service = service
        self.tracks = tracks
        self.tick_s = float(tick_s if tick_s is not None else tracks.config.refresh_s)
        self._lock = threading.Lock()
        self._counts = {"received": 0, "applied": 0, "invalid": 0}
        self._scene_errors = 0
        self._ours: set[str] = set()  # ids this service put into the scene, not yet removed
        self._stop = threading.Event()
        service.attach_observations(self)
        self._thread = threading.Thread(target=self._timer, name="tracks", daemon=True)
        self._thread.start()

    # -- the put ---------------------------------------------------------------------------
    def handle(self, payload: bytes | None) -> None:
        with self._lock:
            self._counts["received"] += 1
        try:
            msg = m.decode(payload, m.ObservationsMsg)
            obs = [
                Observation(
                    o.id,
                    (float(o.position[0]), float(o.position[1]), float(o.position[2])),
                    float(o.sigma),
                    float(o.stamp),
                    shape_from_spec(o.shape) if o.shape is not None else None,
                )
                for o in msg.observations
            ]
            scene = self.service.sup.scene
            with self.tracks.lock:
                update = self.tracks.observe(
                    obs, taken=lambda oid: oid in scene and oid not in self._ours
                )
                self._apply(update)
            with self._lock:
                self._counts["applied"] += 1
        except (m.Invalid, ObservationError, ValueError) as e:
            text = e.message if isinstance(e, m.Invalid) else str(e)
            self._refused(Status.INVALID_REQUEST.value, text)
        except Exception as e:
            log.exception("observations: failed")
            self._refused(Status.INTERNAL_ERROR.value, f"{type(e).__name__}: {e}")

    def _refused(self, status: str, error: str) -> None:
        # the error is in recent_errors before it is counted: whoever sees the count sees it
        self.service.note_put_error("observations", status, error)
        with self._lock:
            if status == Status.INVALID_REQUEST.value:
                self._counts["invalid"] += 1

    # -- the timer -------------------------------------------------------------------------
    def _timer(self) -> None:
        while not self._stop.wait(self.tick_s):
            try:
                with self.tracks.lock:
                    self._apply(self.tracks.tick())
            except Exception:
                log.exception("observations: the track timer failed")

    def _apply(self, update: Update) -> None:
        """Hand the mutations to the supervisor (called with the tracks' lock held). A removal
        of an obstacle that is no longer in the scene (a client removed it) is left out, so it
        cannot refuse the placements beside it."""
        scene = self.service.sup.scene
        muts = [mu for mu in update.mutations if mu.op != MutationOp.REMOVE or mu.id in scene]
        self._ours = {i for i in self._ours if i in scene or i in self.tracks}
        self._ours.update(mu.id for mu in muts if mu.op == MutationOp.UPSERT)
        if muts:
            fut = self.service.apply_mutations(muts)
            fut.add_done_callback(self._applied)
        if update.mutations or update.removed:
            self.service.emit(
                "tracks",
                tracks=self.tracks.snapshot(),
                started=list(update.started),
                removed=list(update.removed),
                mutations=len(update.mutations),
            )

    def _applied(self, f: Future) -> None:
        e = f.exception()
        if e is None:
            return
        if self._stop.is_set():  # queued before the close, refused by the stopping supervisor
            log.debug("observations: a track update left at shutdown: %s", e)
            return
        with self._lock:
            self._scene_errors += 1
        if isinstance(e, SceneError):  # e.g. a client removed a tracked obstacle itself
            log.warning("observations: a track update did not apply: %s", e)
        else:
            log.error("observations: a track update failed: %s", e)

    # -- reading ---------------------------------------------------------------------------
    def counts(self) -> dict[str, int]:
        with self._lock:
            return dict(self._counts)

    def stats(self) -> dict[str, Any]:
        """`<ns>/stats` `tracks`: the configuration, counters and every track."""
        with self._lock:
            scene_errors = self._scene_errors
        return {
            "config": asdict(self.tracks.config),
            "counters": {**self.tracks.counters.as_dict(), "scene_errors": scene_errors},
            "tracks": self.tracks.snapshot(),
        }

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join(2.0)


__all__ = ["ObservationService"]
