"""A plan is answered by its deadline (plus the watchdog's grace) even while the supervisor's
state is held by a long event; the supervisor's own late reply is dropped (exactly one), and
the daemon keeps serving. A real supervisor with real workers; its state is held through its
own event door (Supervisor.call), as a scene update of thousands of obstacles holds it."""

from __future__ import annotations

import json
import threading
import time

import pytest

from metaplanner import app
from metaplanner.race.supervisor import SupervisorConfig
from metaplanner.service.handlers import Service
from metaplanner.service.watchdog import DeadlineWatchdog
from tests.support.waits import until

NAME = "planar-2link-spheres"


class Replies:
    def __init__(self) -> None:
        self.got: list[tuple[dict, bool]] = []  # (reply, whether the state was still held)
        self.holding = threading.Event()

    def __call__(self, data: bytes) -> None:
        self.got.append((json.loads(data), self.holding.is_set()))


@pytest.fixture(scope="module")
def service():
    sup = app.supervisor(SupervisorConfig(NAME, workers=2, policy="fixed:RRT-vis", seed=1))
    sup.start(wait_ready=120)
    svc = Service(sup)
    yield svc
    svc.close()


def plan(svc: Service, rid: str, deadline_ms: float, send: Replies) -> None:
    payload = {"api": 1, "start": [0.0, 0.0], "goal": [2.8, 0.3], "deadline_ms": deadline_ms}
    svc.handle_plan(json.dumps({**payload, "id": rid}).encode(), send)


def test_a_plan_is_answered_by_its_deadline_while_the_supervisor_is_held(service):
    send = Replies()
    released = threading.Event()

    def hold() -> None:  # one long event on the supervisor's state
        send.holding.set()
        released.wait(20)
        send.holding.clear()

    before = service.counters()["plan_watchdog_replies"]
    threading.Thread(target=service.sup.call, args=(hold,)).start()  # its thread holds it
    assert until(send.holding.is_set, 10)
    t0 = time.monotonic()
    threading.Thread(target=plan, args=(service, "held", 200, send)).start()
    try:
        assert until(lambda: send.got, 10)
        waited = time.monotonic() - t0
    finally:
        released.set()
    reply, while_held = send.got[0]
    assert while_held, "the reply waited for the supervisor"
    assert reply["status"] == "timeout" and "watchdog" in reply["error"], reply
    assert reply["id"] == "held" and reply["path"] == []
    assert waited < 10
    assert service.counters()["plan_watchdog_replies"] == before + 1
    # the supervisor's own answer, once it is free, is not sent: exactly one reply
    time.sleep(0.5)
    assert len(send.got) == 1
    # and it keeps serving: the next plan is solved by the supervisor, not the watchdog
    nxt = Replies()
    plan(service, "next", 2000, nxt)
    assert until(lambda: nxt.got, 10)
    assert nxt.got[0][0]["status"] == "solved" and len(nxt.got) == 1
    assert service.counters()["plan_watchdog_replies"] == before + 1


def test_the_watchdog_fires_in_deadline_order_and_never_for_an_answered_plan():
    from metaplanner.service.replies import Once

    fired: list[str] = []
    dog = DeadlineWatchdog()
    try:
        now = time.monotonic()
        ones = {}

        def fire(name: str) -> bool:
            fired.append(name)
            return ones[name](b"timeout", "timeout")

        for name, due in (("late", 0.3), ("early", 0.1), ("answered", 0.2)):
            ones[name] = Once(name, lambda data: None, lambda o, s: None)
            dog.watch(now + due, ones[name], lambda n=name: fire(n))
        ones["answered"](b"solved", "solved")  # the supervisor answered this one in time
        assert until(lambda: len(fired) == 2, 5)
        assert fired == ["early", "late"] and dog.fired == 2
    finally:
        dog.close()
