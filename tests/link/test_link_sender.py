"""CflibLink's sender thread with a fake cflib `Crazyflie` whose sends can block, on a manual
clock: the keep-alive and stuck limits are judged at times the test sets, never by how fast
the machine happens to be."""

from __future__ import annotations

import itertools
import math
import threading
from collections.abc import Iterator
from typing import Any

import pytest

from cfvision.link.base import LinkError
from cfvision.link.cflib_link import KEEPALIVE_LIMIT_S, KEEPALIVE_S, CflibLink
from tests.helpers.clocks import ManualClock, until

SENDER = "cfvision-sender"


class FakeCrazyflie:
    """Records the calls cflib would turn into packets; `gate` closed makes them block, like
    cflib's send lock held by a dead ping thread."""

    def __init__(self) -> None:
        self.calls: list[tuple[Any, ...]] = []
        self.gate = threading.Event()
        self.gate.set()
        self.entered = threading.Event()  # a call is inside "cflib"
        self.caller_threads: set[str] = set()
        self._lock = threading.Lock()
        self.commander = _Part(self, "commander")
        self.high_level_commander = _Part(self, "hl")
        self.param = _Params(self)

    def record(self, *call: Any) -> None:
        self.caller_threads.add(threading.current_thread().name)
        self.entered.set()
        self.gate.wait(10.0)  # bounded: a wrong link fails the test instead of hanging it
        with self._lock:
            self.calls.append(call)

    def names(self) -> list[str]:
        with self._lock:
            return [c[0] for c in self.calls]


class _Part:
    def __init__(self, cf: FakeCrazyflie, prefix: str) -> None:
        self._cf, self._prefix = cf, prefix

    def __getattr__(self, name: str) -> Any:
        return lambda *args, **kwargs: self._cf.record(f"{self._prefix}.{name}", *args)


class _Toc:
    def get_element_by_complete_name(self, name: str) -> object | None:
        return object() if name == "kalman.resetEstimation" else None


class _Params:
    def __init__(self, cf: FakeCrazyflie) -> None:
        self._cf = cf
        self.toc = _Toc()

    def set_value(self, name: str, value: str) -> None:
        self._cf.record("param.set_value", name, value)


poll = until
SEND_TIMEOUT_S = 0.2


@pytest.fixture
def clock() -> ManualClock:
    return ManualClock()


@pytest.fixture
def fake(clock: ManualClock) -> Iterator[tuple[CflibLink, FakeCrazyflie]]:
    cf = FakeCrazyflie()
    link = CflibLink(
        "udp://127.0.0.1:1", clock=clock, send_timeout_s=SEND_TIMEOUT_S, command_wait_s=0.5
    )
    # What connect() does once cflib reports the link up, without the socket.
    link._cf = cf
    link._start_sender()
    link._t_last_s = 3600.0  # fresh telemetry for the whole test: only the sender can fail
    yield link, cf
    cf.gate.set()
    link.close()


def settled(link: CflibLink, clock: ManualClock) -> bool:
    """The sender has handed everything to cflib and sleeps, having seen the clock's time."""
    with link._cv:
        return link._hover is None and not link._jobs and clock.asleep(SENDER)


def advance(link: CflibLink, clock: ManualClock, dt_s: float) -> None:
    clock.advance(dt_s)
    assert until(lambda: settled(link, clock))


def test_setpoints_are_sent_in_order_each_newest_once(
    fake: tuple[CflibLink, FakeCrazyflie],
) -> None:
    link, cf = fake
    link.take_off(0.3, 2.0)
    for i in range(5):
        link.send_hover(0.0, 0.0, math.radians(i), 0.3)  # cflib gets i deg/s
    last = ("commander.send_hover_setpoint", 0.0, 0.0, pytest.approx(4.0), 0.3)
    assert poll(lambda: last in cf.calls)
    names = cf.names()
    assert names[:3] == ["param.set_value", "param.set_value", "hl.takeoff"]
    hovers = [c[3] for c in cf.calls if c[0] == "commander.send_hover_setpoint"]
    hovers = hovers[: hovers.index(pytest.approx(4.0)) + 1]  # keep-alives may follow it
    assert hovers == sorted(set(hovers)) and hovers[-1] == pytest.approx(4.0)  # none twice
    assert poll(lambda: link.setpoints_sent + link.setpoints_dropped == 5)
    link.land(2.0)
    assert poll(lambda: cf.names()[-1:] == ["hl.land"])
    assert cf.names()[-2] == "commander.send_notify_setpoint_stop"
    assert link.health().ok


def test_a_blocked_send_never_blocks_the_caller_and_turns_health_bad(
    fake: tuple[CflibLink, FakeCrazyflie], clock: ManualClock
) -> None:
    link, cf = fake
    cf.gate.clear()
    link.send_hover(0.1, 0.0, 0.0, 0.3)
    assert cf.entered.wait(3.0)  # the sender is now stuck inside "cflib"
    # The control thread goes on: setpoints only replace the slot, commands wait briefly.
    for i in range(50):
        link.send_hover(0.0, 0.0, math.radians(i), 0.3)
    link.land(2.0)  # queued behind the stuck call; returns after command_wait_s
    # Stuck is judged on the link's clock: up to send_timeout_s the link is still healthy ...
    clock.advance(SEND_TIMEOUT_S)
    assert link.health().ok
    # ... and past it, reported with how long the call has been blocked.
    clock.advance(0.05)
    health = link.health()
    assert not health.ok
    assert health.reason == "link stuck: hover setpoint blocked in cflib for 0.25 s"
    # Unsent setpoints were replaced, never queued up: the land superseded the last one.
    assert link.setpoints_dropped == 50
    cf.gate.set()
    assert poll(lambda: cf.names()[-1:] == ["hl.land"])
    assert "commander.send_hover_setpoint" not in cf.names()[1:]
    assert not link.health().ok  # a stuck link stays reported: the mission is landing
    assert cf.caller_threads == {"cfvision-sender"}  # nothing reached cflib from the caller


def test_stop_motors_preempts_queued_commands_and_setpoints(
    fake: tuple[CflibLink, FakeCrazyflie],
) -> None:
    link, cf = fake
    cf.gate.clear()
    link.send_hover(0.1, 0.0, 0.0, 0.3)
    assert cf.entered.wait(3.0)
    link.take_off(0.3, 2.0)  # queued, waits command_wait_s, returns
    link.send_hover(0.2, 0.0, 0.0, 0.3)
    link.stop_motors()
    cf.gate.set()
    assert poll(lambda: cf.names()[-1:] == ["hl.stop"])
    assert cf.names() == [
        "commander.send_hover_setpoint",
        "commander.send_stop_setpoint",
        "hl.stop",
    ]


def test_a_failing_send_reports_the_link_lost(fake: tuple[CflibLink, FakeCrazyflie]) -> None:
    link, cf = fake

    def broken(*args: Any, **kwargs: Any) -> None:
        raise OSError("radio unplugged")

    cf.high_level_commander = type("HL", (), {"land": staticmethod(broken)})()
    cf.commander = type("C", (), {"send_notify_setpoint_stop": staticmethod(lambda: None)})()
    with pytest.raises(LinkError, match="land: radio unplugged"):
        link.land(2.0)  # the failure is back well within command_wait_s
    assert link.health().reason == "send failed: land: OSError: radio unplugged"


def test_commands_after_close_are_refused(fake: tuple[CflibLink, FakeCrazyflie]) -> None:
    link, _ = fake
    link.close()
    with pytest.raises(LinkError, match="not connected"):
        link.stop_motors()


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [({"send_timeout_s": 0.0}, "send_timeout_s"), ({"command_wait_s": -1.0}, "command_wait_s")],
)
def test_bad_sender_arguments_are_refused(kwargs: dict[str, float], message: str) -> None:
    with pytest.raises(ValueError, match=message):
        CflibLink("udp://127.0.0.1:1", **kwargs)  # type: ignore[arg-type]


def test_a_late_control_thread_is_bridged_by_hold_setpoints(
    fake: tuple[CflibLink, FakeCrazyflie], clock: ManualClock
) -> None:
    link, cf = fake
    link.send_hover(0.1, 0.0, math.radians(5.0), 0.3)
    assert until(lambda: settled(link, clock))
    assert (link.setpoints_sent, link.keepalives_sent) == (1, 0)
    # Time passes in steps shorter than the keep-alive period (exact in binary, so no rounding
    # decides a comparison) and the control thread sends nothing: the sender repeats a hold
    # once a period has passed since the last packet, until KEEPALIVE_LIMIT_S after the last
    # fresh setpoint; from then on it leaves the vehicle to the firmware's watchdog.
    step = 0.0625
    t, t_sent, expected, times = 0.0, 0.0, 0, []
    while t < 2.0:
        advance(link, clock, step)
        t += step
        if t < KEEPALIVE_LIMIT_S and t - t_sent >= KEEPALIVE_S:
            expected, t_sent = expected + 1, t
            times.append(t)
        assert link.keepalives_sent == expected, t
    assert 2 <= expected < KEEPALIVE_LIMIT_S / KEEPALIVE_S  # the rule above was exercised
    hovers = [c for c in cf.calls if c[0] == "commander.send_hover_setpoint"]
    assert hovers[0][1:] == pytest.approx((0.1, 0.0, 5.0, 0.3))  # cflib's deg/s
    assert hovers[1:] == [("commander.send_hover_setpoint", 0.0, 0.0, 0.0, 0.3)] * expected
    assert link.max_setpoint_gap_s == max(b - a for a, b in itertools.pairwise([0.0, *times]))
    # A fresh setpoint starts the keep-alive again.
    link.send_hover(0.0, 0.0, math.radians(1.0), 0.3)
    assert until(lambda: settled(link, clock))
    advance(link, clock, KEEPALIVE_S)
    assert link.keepalives_sent == expected + 1


def test_no_hold_setpoints_after_a_command(
    fake: tuple[CflibLink, FakeCrazyflie], clock: ManualClock
) -> None:
    link, cf = fake
    link.send_hover(0.0, 0.0, 0.0, 0.3)
    link.land(1.0)
    for _ in range(10):
        advance(link, clock, KEEPALIVE_S)
    assert link.keepalives_sent == 0
    assert cf.names()[-1] == "hl.land"
