"""The daemon's statistics kept across restarts (`serve --stats-file`): a daemon next to a
machine runs for days, and one restarted with no statistics explores every arm again from the
optimistic prior, the cold start that costs the first races of every run.

The file is JSON, written whole to a temporary file beside it and renamed over it, so a crash
mid-write leaves the previous file. It names the scenario it was learned on; serving another
scenario with it is an error (its statistics would steer the races of another robot), as is a
file that is not one this module wrote (it is read through a typed schema with bounds: no
pickle, and no number unchecked reaches the estimates). `StatsSaver` writes it every
STATS_SAVE_INTERVAL_S while the daemon serves and once more at shutdown."""

from __future__ import annotations

import datetime
import logging
import os
import threading
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Literal

import msgspec

from metaplanner.constants import MAX_DEADLINE_MS, STATS_FILE_MAX_BYTES, STATS_SAVE_INTERVAL_S
from metaplanner.policies.statistics import Sample, SeriesState, StatsState, TimeToSolutionStats

if TYPE_CHECKING:
    from metaplanner.race.supervisor import Supervisor

log = logging.getLogger(__name__)

FORMAT = "metaplanner-stats"
VERSION = 1

_Name = Annotated[str, msgspec.Meta(min_length=1, max_length=2000)]
_Clock = Annotated[int, msgspec.Meta(ge=0, le=2**53)]
_Millis = Annotated[float, msgspec.Meta(ge=0.0, le=MAX_DEADLINE_MS)]  # NaN and inf fail


class _Series(msgspec.Struct, forbid_unknown_fields=True):
    arm: _Name
    durations_ms: list[_Millis]
    censored: list[bool]
    clocks: list[_Clock]
    total_recorded: _Clock


class _Context(msgspec.Struct, forbid_unknown_fields=True):
    context: _Name
    clock: _Clock
    arms: list[_Series]


class _Document(msgspec.Struct, forbid_unknown_fields=True):
    format: Literal["metaplanner-stats"]
    version: Literal[1]
    scenario: _Name
    saved_at: str
    contexts: list[_Context]


def load(path: Path, scenario: str, stats: TimeToSolutionStats) -> int | None:
    """Restore `stats` from the file at `path` (before the supervisor starts: nothing else
    reads them yet). Returns the samples restored, or None when there is no file yet (it is
    written from now on). ValueError names what is wrong with the file."""
    if not path.parent.is_dir():
        raise ValueError(f"{path}: no directory {path.parent} to keep statistics in")
    try:
        size = path.stat().st_size
    except FileNotFoundError:
        return None
    if size > STATS_FILE_MAX_BYTES:
        raise ValueError(f"{path}: {size} bytes, more than a statistics file holds")
    try:
        doc = msgspec.json.decode(path.read_bytes(), type=_Document)
    except (msgspec.ValidationError, msgspec.DecodeError) as e:
        raise ValueError(f"{path}: not a metaplanner statistics file: {e}") from None
    except OSError as e:
        raise ValueError(f"{path}: cannot read it: {e.strerror}") from None
    if doc.scenario != scenario:
        raise ValueError(
            f"{path}: statistics of scenario {doc.scenario!r}, not {scenario!r} "
            "(name another --stats-file)"
        )
    series = []
    for c in doc.contexts:
        for s in c.arms:
            if not len(s.durations_ms) == len(s.censored) == len(s.clocks):
                raise ValueError(f"{path}: {s.arm!r} in {c.context!r}: columns of unequal length")
            samples = tuple(map(Sample, s.durations_ms, s.censored))
            series.append(SeriesState(s.arm, c.context, samples, tuple(s.clocks), s.total_recorded))
    state = StatsState(tuple((c.context, c.clock) for c in doc.contexts), tuple(series))
    try:
        stats.restore(state)
    except ValueError as e:
        raise ValueError(f"{path}: {e}") from None
    return stats.export().sample_count


def save(path: Path, scenario: str, state: StatsState) -> None:
    """Write `state` to `path` whole (a temporary file beside it, renamed over it)."""
    by_context: dict[str, list[_Series]] = {c: [] for c, _ in state.contexts}
    for s in state.series:
        by_context[s.context].append(
            _Series(
                s.arm,
                [x.duration_ms for x in s.samples],
                [x.censored for x in s.samples],
                list(s.clocks),
                s.total_recorded,
            )
        )
    doc = _Document(
        FORMAT,
        VERSION,
        scenario,
        datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        [_Context(c, clock, by_context[c]) for c, clock in state.contexts],
    )
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        tmp.write_bytes(msgspec.json.encode(doc))
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


class StatsSaver:
    """Saves a serving supervisor's statistics every `interval_s` and at `close`. The copy is
    taken on the supervisor's thread (one event, about a millisecond), the file written on
    this one; a failed write is logged and tried again next time (the daemon keeps serving)."""

    def __init__(
        self, sup: Supervisor, path: Path, interval_s: float = STATS_SAVE_INTERVAL_S
    ) -> None:
        self._sup, self._path, self._interval = sup, path, interval_s
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self.saves = 0
        self._thread = threading.Thread(target=self._run, name="stats-saver", daemon=True)
        self._thread.start()

    def save(self) -> bool:
        with self._lock:
            try:
                state = self._sup.call(self._sup.stats.export).result(timeout=10)
                save(self._path, self._sup.scenario.name, state)
            except Exception as e:  # a full disk, a closed supervisor: serving goes on
                log.warning("statistics not saved to %s: %s: %s", self._path, type(e).__name__, e)
                return False
            self.saves += 1
            return True

    def close(self) -> None:
        """Stop the timer and save once more (before the supervisor closes)."""
        if self._stop.is_set():
            return
        self._stop.set()
        self._thread.join(timeout=5)
        self.save()

    def _run(self) -> None:
        while not self._stop.wait(self._interval):
            self.save()
