"""cflib's latency pings and a link that fails under them: the failure is reported, no thread
dies with a traceback, and cflib's send lock is free again (`_stop_pings_safely`)."""

from __future__ import annotations

import threading
from typing import Any

import pytest

from cfvision.link.cflib_link import _stop_pings_safely

WAIT_S = 10.0


class _RefusingLink:
    """A driver whose every send fails as the UDP driver's does on a closed socket: it calls
    the link-error callback on the sending thread (cflib's ping thread here)."""

    needs_resending = False

    def __init__(self, on_error: Any) -> None:
        self._on_error = on_error

    def send_packet(self, pk: Any) -> None:
        self._on_error("UdpDriver: Could not send packet to Crazyflie")

    def close(self) -> None:
        pass


def test_a_send_error_on_the_ping_thread_reports_the_loss_and_frees_the_lock(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from cflib.crazyflie import Crazyflie, State

    died: list[BaseException | None] = []
    monkeypatch.setattr(threading, "excepthook", lambda args: died.append(args.exc_value))
    cf = Crazyflie(rw_cache=None)
    _stop_pings_safely(cf)
    lost = threading.Event()
    cf.connection_lost.add_callback(lambda uri, message: lost.set())
    cf.link = _RefusingLink(cf._link_error_cb)
    cf.state = State.CONNECTED
    cf.link_statistics.start()
    try:
        assert lost.wait(WAIT_S), "connection_lost was never called"
        # the lock the failed ping held is released: the next send (a landing) can go out
        assert cf._send_lock.acquire(timeout=WAIT_S)
        cf._send_lock.release()
        ping = cf.link_statistics.latency._ping_thread_instance
        if ping is not None:
            ping.join(WAIT_S)
            assert not ping.is_alive()
        assert died == []
    finally:
        cf.link_statistics.stop()
