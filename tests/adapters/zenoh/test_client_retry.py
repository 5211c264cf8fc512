"""The API client and a route it has not learned yet (real Zenoh sessions on loopback): a query
that reaches no queryable while the daemon's liveliness token is visible is asked again within
its timeout (just after a daemon restart the token can come before the declarations); with no
token it fails at once, as before."""

from __future__ import annotations

import threading

import pytest
import zenoh

from metaplanner.adapters.zenoh.client import ClientError, PlannerClient
from metaplanner.adapters.zenoh.server import make_config
from tests.support.daemon import free_port


@pytest.fixture
def peer():
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    session = zenoh.open(make_config(listen=[endpoint]))
    yield session, endpoint
    session.close()


def _answer_stats_later(session, ns: str, delay_s: float) -> threading.Timer:
    def declare() -> None:
        def on_query(q: zenoh.Query) -> None:
            q.reply(q.key_expr, b'{"api": 1, "late": true}')

        session.declare_queryable(f"{ns}/stats", on_query)

    t = threading.Timer(delay_s, declare)
    t.start()
    return t


def test_a_query_before_the_route_is_known_is_asked_again(peer):
    session, endpoint = peer
    ns = "retryns"
    token = session.liveliness().declare_token(f"{ns}/alive")  # the token first
    timer = _answer_stats_later(session, ns, 0.3)  # the queryable a moment later
    try:
        with PlannerClient(endpoint, namespace=ns, timeout_s=10.0) as c:
            c.wait_alive(10)
            assert c.request("stats") == {"api": 1, "late": True}
    finally:
        timer.join()
        token.undeclare()


def test_without_a_daemon_token_a_query_with_no_route_fails(peer):
    _, endpoint = peer
    with (
        PlannerClient(endpoint, namespace="nobody", timeout_s=10.0) as c,
        pytest.raises(ClientError, match="no reply"),
    ):
        c.request("stats")


def test_request_all_says_when_its_session_saw_no_daemon(peer):
    """A tool that counts replies (the soak) must tell a query that reached nobody from a lost
    reply: request_all raises DaemonNotSeen, decided when the query ended (the soak asked the
    session afterwards, by when a restarted daemon's token had arrived, and counted such a
    query as lost)."""
    from metaplanner.adapters.zenoh.server import DaemonNotSeen

    session, endpoint = peer
    with PlannerClient(endpoint, namespace="nobody", timeout_s=10.0) as c:
        with pytest.raises(DaemonNotSeen, match="sees no daemon"):
            c.request_all("stats")
        token = session.liveliness().declare_token("nobody/alive")
        timer = _answer_stats_later(session, "nobody", 0.3)
        try:
            c.wait_alive(10)
            replies = c.request_all("stats")  # seen: asked again until the route is known
            assert replies == [(True, b'{"api": 1, "late": true}')]
        finally:
            timer.join()
            token.undeclare()
