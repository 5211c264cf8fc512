"""A client of the metaplanner daemon (`metaplanner serve`): the API of the README's API section as method
calls. Replies come back as plain dicts (the JSON of the reply); a plan that fails to find a
path is a reply with its status, not an exception. Exceptions are for the transport: no
daemon, no reply in time (ClientError), or a scene update it refused (SceneUpdateRejected).
Users import it as metaplanner.client.PlannerClient (an example is there).
"""

from __future__ import annotations

import contextlib
import json
import queue
import threading
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

from metaplanner.adapters.zenoh.server import (
    Handle,
    Keys,
    QueryFailed,
    ZenohClientTransport,
    check_namespace,
    make_config,
)
from metaplanner.constants import DEFAULT_ENDPOINT, DEFAULT_NAMESPACE, PLAN_TIMEOUT_MARGIN_S
from metaplanner.service.messages import API_VERSION, encode

Payload = dict[str, Any] | list[Any] | bytes | str | None
_NAMES = ("plan", "scene", "stats", "scene/update", "trigger", "observations", "guidance")


class ClientError(Exception):
    """No daemon answered, or it did not answer in time."""


class SceneUpdateRejected(ClientError):
    """The daemon refused a scene update (status and message name the field)."""

    def __init__(self, reply: dict[str, Any]) -> None:
        super().__init__(f"{reply.get('status')}: {reply.get('error')}")
        self.reply = reply


class PathStream:
    """Paths published on `<ns>/path`, as dicts, in arrival order. Iterate (blocking) or
    call get(timeout); close() ends the subscription."""

    def __init__(
        self, subscribe: Callable[[Callable[[bytes], None]], Handle], maxsize: int = 10_000
    ) -> None:
        self._q: queue.Queue[dict[str, Any]] = queue.Queue(maxsize)
        self._handle = subscribe(self._on)

    def _on(self, data: bytes) -> None:
        try:
            msg = json.loads(data)
        except ValueError:
            return
        try:
            self._q.put_nowait(msg)
        except queue.Full:  # a reader that stopped reading loses the oldest
            with contextlib.suppress(queue.Empty):
                self._q.get_nowait()
            self._q.put_nowait(msg)

    def get(self, timeout: float | None = None) -> dict[str, Any]:
        """The next path; raises TimeoutError after `timeout` seconds."""
        try:
            return self._q.get(timeout=timeout)
        except queue.Empty:
            raise TimeoutError(f"no path within {timeout} s") from None

    def drain(self) -> list[dict[str, Any]]:
        out = []
        while True:
            try:
                out.append(self._q.get_nowait())
            except queue.Empty:
                return out

    def __iter__(self) -> Iterator[dict[str, Any]]:
        while True:
            yield self._q.get()

    def close(self) -> None:
        self._handle.close()

    def __enter__(self) -> PathStream:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class PlannerClient:
    """connect: the daemon's endpoint(s) (default tcp/127.0.0.1:7447). namespace: the key
    prefix (default "metaplanner"). config_file: a Zenoh JSON5 config used instead of the
    default one (a peer with only `connect`, multicast scouting off); `connect`, if given,
    replaces its connect endpoints. timeout_s: timeout of scene / stats / update queries
    and the margin added to a plan's deadline [s]."""

    def __init__(
        self,
        connect: str | Sequence[str] | None = None,
        *,
        namespace: str = DEFAULT_NAMESPACE,
        config_file: str | Path | None = None,
        timeout_s: float = PLAN_TIMEOUT_MARGIN_S,
    ) -> None:
        endpoints = (
            [connect]
            if isinstance(connect, str)
            else list(connect)
            if connect is not None
            else None
        )
        if config_file is None:
            config = make_config(mode="peer", connect=endpoints or [DEFAULT_ENDPOINT])
        else:
            config = make_config(config_file=config_file, connect=endpoints)
        self.keys = Keys(check_namespace(namespace))
        self.timeout_s = timeout_s
        self._t = ZenohClientTransport(config)

    # -- the API ----------------------------------------------------------------------------
    def plan(
        self,
        start: Sequence[float],
        goal: Sequence[float],
        *,
        deadline_ms: float | None = None,
        id: str | None = None,
        policy: str | None = None,
        timeout_s: float | None = None,
    ) -> dict[str, Any]:
        """One query; the reply {api, status, path, planner, time_ms, scene_version, id,
        error?, tried}."""
        req: dict[str, Any] = {
            "api": API_VERSION,
            "start": [float(v) for v in start],
            "goal": [float(v) for v in goal],
        }
        if deadline_ms is not None:
            req["deadline_ms"] = float(deadline_ms)
        if id is not None:
            req["id"] = id
        if policy is not None:
            req["policy"] = policy
        if timeout_s is None:
            timeout_s = (deadline_ms or 1000.0) / 1000.0 + self.timeout_s
        return self.request("plan", req, timeout_s=timeout_s)

    def scene(self) -> dict[str, Any]:
        """Robot (name, joints, limits), default start and goal, obstacles, scene_version."""
        return _served(self.request("scene"), "scene")

    def update_scene(
        self, ops: dict[str, Any] | Sequence[dict[str, Any]], *, wait: bool = True
    ) -> int | None:
        """Apply mutations ({op: upsert|move|remove|clear, id, shape?, pose?}, or a list,
        atomically in order). wait: ask for an acknowledgement and return the new scene
        version (raises SceneUpdateRejected); otherwise put and return None."""
        payload = ops if isinstance(ops, dict) else list(ops)
        if not wait:
            self.send("scene/update", payload)
            return None
        reply = self.request("scene/update", payload)
        if reply.get("status") != "applied":
            raise SceneUpdateRejected(reply)
        return int(reply["scene_version"])

    def trigger(
        self,
        start: Sequence[float],
        goal: Sequence[float],
        id: str = "",
        *,
        deadline_ms: float | None = None,
    ) -> None:
        """A door-controller trigger; the path comes on paths()."""
        msg: dict[str, Any] = {
            "api": API_VERSION,
            "start": [float(v) for v in start],
            "goal": [float(v) for v in goal],
            "id": id,
        }
        if deadline_ms is not None:
            msg["deadline_ms"] = float(deadline_ms)
        self.send("trigger", msg)

    def observe(self, observations: Sequence[dict[str, Any]]) -> None:
        """Put observations of tracked obstacles ({id, position, sigma, stamp, shape?} each;
        the README's API section): the daemon's tracks follow them."""
        self.send("observations", {"api": API_VERSION, "observations": list(observations)})

    def guidance(self, q: Sequence[float]) -> dict[str, Any]:
        """The guidance force at configuration q: {status: ok | no_path | invalid_request,
        force, path_scene_version, distance_to_path}."""
        return self.request("guidance", {"api": API_VERSION, "q": [float(v) for v in q]})

    def stats(self) -> dict[str, Any]:
        """Per-arm statistics, allocation, PRM parameters, counters (the README's API section)."""
        return _served(self.request("stats"), "stats")

    def paths(
        self, callback: Callable[[dict[str, Any]], None] | None = None
    ) -> PathStream | Handle:
        """Published paths: a PathStream to iterate, or, with `callback`, a Handle whose
        close() stops the calls. Subscribe before triggering."""
        if callback is None:
            return PathStream(lambda on: self._t.subscribe(self.keys.path, on))

        def on(data: bytes) -> None:
            callback(json.loads(data))

        return self._t.subscribe(self.keys.path, on)

    # -- liveliness -------------------------------------------------------------------------
    def wait_alive(self, timeout_s: float = 10.0) -> None:
        """Block until the daemon's liveliness token is present; TimeoutError otherwise."""
        up = threading.Event()
        with self.watch_alive(lambda alive: up.set() if alive else None):
            if not up.wait(timeout_s):
                raise TimeoutError(
                    f"no metaplanner daemon alive on {self.keys.alive} within {timeout_s} s"
                )

    def is_alive(self, timeout_s: float = 1.0) -> bool:
        return self._t.alive(self.keys.alive, timeout_s)

    def watch_alive(self, callback: Callable[[bool], None]) -> Handle:
        """callback(True) when the daemon appears (also if it already is), False when it goes."""
        return self._t.watch_liveliness(self.keys.alive, callback)

    # -- raw access (any payload, for tools and tests) --------------------------------------
    def request(
        self, name: str, payload: Payload = None, *, timeout_s: float | None = None
    ) -> dict[str, Any]:
        """Query `<ns>/<name>` with a payload (a dict / list is JSON-encoded, bytes and str
        are sent as they are); the reply as a dict."""
        data = self._t_query(
            self._key(name), _bytes(payload), self.timeout_s if timeout_s is None else timeout_s
        )
        try:
            reply = json.loads(data)
        except ValueError as e:
            raise ClientError(f"{name}: the reply is not JSON: {e}") from None
        if not isinstance(reply, dict):
            raise ClientError(f"{name}: the reply is not a JSON object")
        return reply

    def request_all(
        self, name: str, payload: Payload = None, *, timeout_s: float | None = None
    ) -> list[tuple[bool, bytes]]:
        """Query `<ns>/<name>` and return every reply as (ok, raw payload), none dropped or
        decoded (for tools that count replies). Raises DaemonNotSeen when there was none
        because this client's session saw no daemon (the query reached nobody)."""
        return self._t.query_all(
            self._key(name),
            _bytes(payload),
            self.timeout_s if timeout_s is None else timeout_s,
            self.keys.alive,
        )

    def send(self, name: str, payload: Payload) -> None:
        """Put a payload on `<ns>/<name>` (trigger, scene/update)."""
        self._t.put(self._key(name), _bytes(payload) or b"")

    def _t_query(self, key: str, payload: bytes | None, timeout_s: float) -> bytes:
        try:
            return self._t.query(key, payload, timeout_s, self.keys.alive)
        except QueryFailed as e:
            raise ClientError(str(e)) from None

    def _key(self, name: str) -> str:
        if name not in _NAMES:
            raise ValueError(f"unknown key {name!r}; valid: {', '.join(_NAMES)}")
        return f"{self.keys.ns}/{name}"

    def close(self) -> None:
        self._t.close()

    def __enter__(self) -> PlannerClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _served(reply: dict[str, Any], name: str) -> dict[str, Any]:
    """A scene or stats reply; an error reply ({status, error}) raises ClientError."""
    if "status" in reply:
        raise ClientError(f"{name}: {reply['status']}: {reply.get('error')}")
    return reply


def _bytes(payload: Payload) -> bytes | None:
    if payload is None:
        return None
    if isinstance(payload, bytes):
        return payload
    if isinstance(payload, str):
        return payload.encode()
    return encode(payload)  # type: ignore[arg-type]  # NaN / inf raise ValueError here
