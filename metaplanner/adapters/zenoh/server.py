"""The Zenoh edge of the daemon (eclipse-zenoh 1.10): session configuration, the key space of
the README's API section, and the thin callbacks that hand payloads to metaplanner.service.

The default session is a peer that listens on one explicit loopback endpoint with multicast
scouting and gossip off (an unconfigured peer would listen on every interface). A standard
Zenoh JSON5 file (router mode, TLS, access control, other endpoints) replaces it.

Callbacks never raise and never wait for a solve: a query is kept and answered later from
the supervisor thread (a deferred reply), then dropped so the querier's get() returns at
once. The liveliness token `<ns>/alive` is declared last and undeclared first.
"""

from __future__ import annotations

import json
import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import zenoh

from metaplanner.constants import (
    DEFAULT_NAMESPACE,
    QUERY_ALIVE_CHECK_S,
    QUERY_RETRY_FIRST_S,
    QUERY_RETRY_MAX_S,
)
from metaplanner.service.messages import API_VERSION

if TYPE_CHECKING:
    from metaplanner.service.handlers import Service

log = logging.getLogger(__name__)

JSON = zenoh.Encoding.APPLICATION_JSON

_log_once = threading.Lock()
_log_ready = False


def init_logging() -> None:
    """Zenoh's own log: errors only unless RUST_LOG says otherwise (once per process)."""
    global _log_ready
    with _log_once:
        if not _log_ready:
            zenoh.init_log_from_env_or("error")
            _log_ready = True


def make_config(
    *,
    mode: str = "peer",
    listen: list[str] | None = None,
    connect: list[str] | None = None,
    config_file: str | Path | None = None,
) -> zenoh.Config:
    """A session config. Without `config_file`: `mode`, exactly the `listen` and `connect`
    endpoints given (none by default), multicast scouting and gossip off. With it: the
    file as written, its endpoints replaced only by those given here."""
    if config_file is not None:
        c = zenoh.Config.from_file(str(config_file))
    else:
        c = zenoh.Config()
        c.insert_json5("mode", json.dumps(mode))
        c.insert_json5("scouting/multicast/enabled", "false")
        c.insert_json5("scouting/gossip/enabled", "false")
        c.insert_json5("listen/endpoints", json.dumps(listen or []))
        c.insert_json5("connect/endpoints", json.dumps(connect or []))
        return c
    if listen is not None:
        c.insert_json5("listen/endpoints", json.dumps(listen))
    if connect is not None:
        c.insert_json5("connect/endpoints", json.dumps(connect))
    return c


def listen_endpoints(config: zenoh.Config) -> list[str]:
    """The endpoints a session opened with `config` listens on, as configured."""
    eps = _json(config, "listen/endpoints")
    if isinstance(eps, dict):  # the per-mode default form
        mode = _json(config, "mode") or "peer"
        eps = eps.get(mode, [])
    return [str(e) for e in eps or []]


def _json(config: zenoh.Config, key: str) -> Any:
    try:
        return json.loads(config.get_json(key))
    except (zenoh.ZError, ValueError):
        return None


def check_namespace(ns: str) -> str:
    """A namespace is a concrete key expression: no wildcards, no empty chunks."""
    if (
        not ns
        or any(c in ns for c in "*$#?")
        or ns.startswith("/")
        or ns.endswith("/")
        or "//" in ns
    ):
        raise ValueError(
            f"namespace {ns!r}: must be a key expression without wildcards, e.g. 'metaplanner' or 'lab/door1'"
        )
    try:
        zenoh.KeyExpr(ns)
    except zenoh.ZError as e:
        raise ValueError(f"namespace {ns!r}: {e}") from None
    return ns


@dataclass(frozen=True)
class Keys:
    """The key space under one namespace (the README's API section)."""

    ns: str = DEFAULT_NAMESPACE

    @property
    def plan(self) -> str:
        return f"{self.ns}/plan"

    @property
    def scene(self) -> str:
        return f"{self.ns}/scene"

    @property
    def scene_update(self) -> str:
        return f"{self.ns}/scene/update"

    @property
    def trigger(self) -> str:
        return f"{self.ns}/trigger"

    @property
    def path(self) -> str:
        return f"{self.ns}/path"

    @property
    def stats(self) -> str:
        return f"{self.ns}/stats"

    @property
    def alive(self) -> str:
        return f"{self.ns}/alive"

    @property
    def observations(self) -> str:  # issue 11: tracked obstacles
        return f"{self.ns}/observations"

    @property
    def guidance(self) -> str:  # issue 11: the haptic guidance force
        return f"{self.ns}/guidance"


def _payload(p: zenoh.ZBytes | None) -> bytes | None:
    return None if p is None else p.to_bytes()


class ZenohServer:
    """Serves one Service on one Zenoh session. open() opens the session (so a busy endpoint
    fails before anything else starts); start(service) declares the keys, the liveliness
    token last. close() undeclares the token and the subscribers, closes the service (it
    answers what is still open and refuses what comes), then undeclares the queryables
    and closes the session."""

    def __init__(self, config: zenoh.Config, namespace: str = DEFAULT_NAMESPACE) -> None:
        self.config = config
        self.keys = Keys(check_namespace(namespace))
        self.service: Service | None = None
        self.session: zenoh.Session | None = None
        self._entities: list[Any] = []
        self._publisher: zenoh.Publisher | None = None
        self._token: zenoh.LivelinessToken | None = None
        self._lock = threading.Lock()
        self._closed = False

    def open(self) -> ZenohServer:
        init_logging()
        if self.session is None:
            self.session = zenoh.open(self.config)
        return self

    def start(self, service: Service) -> ZenohServer:
        k = self.keys
        self.service = service
        try:
            s = self.open().session
            assert s is not None
            self._publisher = s.declare_publisher(k.path, encoding=JSON)
            service.publish = self.publish
            self._entities = [
                s.declare_queryable(k.plan, self._query_handler(k.plan, service.handle_plan)),
                s.declare_queryable(k.scene, self._query_handler(k.scene, service.handle_scene)),
                s.declare_queryable(k.stats, self._query_handler(k.stats, service.handle_stats)),
                s.declare_queryable(
                    k.scene_update, self._query_handler(k.scene_update, service.handle_scene_update)
                ),
                s.declare_subscriber(
                    k.scene_update, self._put_handler(k.scene_update, service.handle_scene_update)
                ),
                s.declare_subscriber(
                    k.trigger, self._put_handler(k.trigger, service.handle_trigger)
                ),
                # issue 11: tracked obstacles and the guidance force
                s.declare_subscriber(
                    k.observations,
                    self._put_handler(k.observations, service.handle_observations),
                ),
                s.declare_queryable(
                    k.guidance, self._query_handler(k.guidance, service.handle_guidance)
                ),
            ]
            self._token = s.liveliness().declare_token(k.alive)
        except BaseException:
            self.close()
            raise
        return self

    def publish(self, data: bytes) -> None:
        pub = self._publisher
        if pub is None or self._closed:
            return
        try:
            pub.put(data, encoding=JSON)
        except Exception:
            log.exception("publishing on %s failed", self.keys.path)

    def _query_handler(
        self, key: str, handle: Callable[[bytes | None, Callable[[bytes], None]], None]
    ) -> Callable[[zenoh.Query], None]:
        def on_query(q: zenoh.Query) -> None:
            def send(data: bytes) -> None:
                try:
                    q.reply(key, data, encoding=JSON)
                except Exception as e:
                    log.warning("%s: reply failed (%s); sending an error reply", key, e)
                    err = json.dumps(
                        {
                            "api": API_VERSION,
                            "status": "internal_error",
                            "error": f"reply failed: {e}",
                        }
                    )
                    _quietly(lambda: q.reply_err(err, encoding=JSON))
                finally:
                    _quietly(q.drop)

            try:
                handle(_payload(q.payload), send)
            except Exception as e:  # the service never raises; this is the last line
                log.exception("%s: handler raised", key)
                try:
                    q.reply_err(
                        json.dumps(
                            {"api": API_VERSION, "status": "internal_error", "error": str(e)}
                        ),
                        encoding=JSON,
                    )
                    q.drop()
                except Exception:
                    pass

        return on_query

    def _put_handler(
        self, key: str, handle: Callable[[bytes | None], None]
    ) -> Callable[[zenoh.Sample], None]:
        def on_sample(sample: zenoh.Sample) -> None:
            try:
                if sample.kind == zenoh.SampleKind.PUT:
                    handle(_payload(sample.payload))
            except Exception:
                log.exception("%s: handler raised", key)

        return on_sample

    def close(self) -> None:
        with self._lock:
            if self._closed:
                return
            self._closed = True
        if self._token is not None:
            _quietly(self._token.undeclare)
        subscribers = [e for e in self._entities if isinstance(e, zenoh.Subscriber)]
        for e in subscribers:
            _quietly(e.undeclare)
        # Queries still arrive while the service closes: it refuses them (internal_error)
        # and answers every open one, so each gets exactly one reply.
        if self.service is not None:
            _quietly(self.service.close)
        for e in self._entities:
            if e not in subscribers:
                _quietly(e.undeclare)
        self._entities = []
        if self._publisher is not None:
            _quietly(self._publisher.undeclare)
        if self.session is not None:
            _quietly(self.session.close)

    def __enter__(self) -> ZenohServer:
        return self.open()

    def __exit__(self, *exc: object) -> None:
        self.close()


def _quietly(fn: Callable[[], Any]) -> None:
    try:
        fn()
    except Exception as e:
        log.debug("shutdown step %s: %s", getattr(fn, "__qualname__", fn), e)


class QueryFailed(Exception):
    """A query that got no usable reply: no daemon answered, or Zenoh reported an error
    (e.g. "Timeout")."""


class DaemonNotSeen(QueryFailed):
    """A query that got no reply because this session saw no daemon's liveliness token when
    it ended (it reached nobody: a daemon down, or one this session has not found yet)."""


class Handle:
    """Something declared that close() undeclares (a subscriber)."""

    def __init__(self, entity: Any) -> None:
        self._entity = entity

    def close(self) -> None:
        if self._entity is not None:
            _quietly(self._entity.undeclare)
            self._entity = None

    def __enter__(self) -> Handle:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class ZenohClientTransport:
    """The client side of the API on one Zenoh session: queries, puts, subscriptions and
    liveliness, with payloads as bytes (metaplanner.client builds the messages)."""

    def __init__(self, config: zenoh.Config) -> None:
        init_logging()
        self.session = zenoh.open(config)

    def _replies(
        self, key: str, payload: bytes | None, timeout_s: float, alive_key: str | None
    ) -> tuple[list[zenoh.Reply], bool]:
        """Every reply of one query, and False when it ended with none because this session
        saw no daemon (no token on alive_key: the query reached nobody). A query that ends at
        once with no reply at all while this session sees the daemon's liveliness token
        reached no queryable: a route this session has not learned yet (just after the
        daemon restarted, the token can arrive before every declaration has). The daemon
        answers every query it gets, so nothing ran: it is asked again, with a growing pause,
        within the timeout."""
        end = time.monotonic() + timeout_s
        pause = QUERY_RETRY_FIRST_S
        while True:
            left = end - time.monotonic()
            replies = list(
                self.session.get(
                    key,
                    payload=payload,
                    encoding=JSON if payload is not None else None,
                    timeout=max(left, 1e-3),
                )
            )
            if replies or alive_key is None or end - time.monotonic() <= pause:
                return replies, True
            if not self.alive(alive_key, min(QUERY_ALIVE_CHECK_S, left)):
                return replies, False  # no daemon: fail fast, as before
            time.sleep(pause)
            pause = min(2.0 * pause, QUERY_RETRY_MAX_S)

    def query(
        self, key: str, payload: bytes | None, timeout_s: float, alive_key: str | None = None
    ) -> bytes:
        """The first reply's payload (an error reply's too, when it is JSON); raises
        QueryFailed when nobody answered or the reply is a Zenoh error."""
        replies, _ = self._replies(key, payload, timeout_s, alive_key)
        for r in replies:
            if r.ok is not None:
                return r.ok.payload.to_bytes()
            err = r.err.payload.to_bytes() if r.err is not None else b""
            try:
                if isinstance(json.loads(err), dict):
                    return err
            except (ValueError, UnicodeDecodeError):
                pass
            raise QueryFailed(f"{key}: {err.decode(errors='replace') or 'error reply'}")
        raise QueryFailed(
            f"{key}: no reply (is a metaplanner daemon serving this namespace at the configured endpoint?)"
        )

    def query_all(
        self, key: str, payload: bytes | None, timeout_s: float, alive_key: str | None = None
    ) -> list[tuple[bool, bytes]]:
        """Every reply until the query ends, as (ok, payload): a tool that counts replies
        (the soak: exactly one per request) sees duplicates and missing ones. Raises
        DaemonNotSeen when none came because this session saw no daemon."""
        replies, seen = self._replies(key, payload, timeout_s, alive_key)
        if not replies and not seen:
            raise DaemonNotSeen(f"{key}: no reply: this session sees no daemon on {alive_key}")
        out = []
        for r in replies:
            if r.ok is not None:
                out.append((True, r.ok.payload.to_bytes()))
            else:
                out.append((False, r.err.payload.to_bytes() if r.err is not None else b""))
        return out

    def put(self, key: str, payload: bytes) -> None:
        self.session.put(key, payload, encoding=JSON)

    def subscribe(self, key: str, callback: Callable[[bytes], None]) -> Handle:
        def on_sample(sample: zenoh.Sample) -> None:
            try:
                callback(sample.payload.to_bytes())
            except Exception:
                log.exception("%s: subscriber callback raised", key)

        return Handle(self.session.declare_subscriber(key, on_sample))

    def watch_liveliness(self, key: str, callback: Callable[[bool], None]) -> Handle:
        """callback(True) when a token on `key` appears (also one already present),
        callback(False) when it goes."""

        def on_sample(sample: zenoh.Sample) -> None:
            try:
                callback(sample.kind == zenoh.SampleKind.PUT)
            except Exception:
                log.exception("%s: liveliness callback raised", key)

        return Handle(self.session.liveliness().declare_subscriber(key, on_sample, history=True))

    def alive(self, key: str, timeout_s: float = 1.0) -> bool:
        return any(r.ok is not None for r in self.session.liveliness().get(key, timeout=timeout_s))

    def close(self) -> None:
        _quietly(self.session.close)
