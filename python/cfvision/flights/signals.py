"""Ending a flight safely on a signal, and the feed that delivers its end between ticks.

`FlightSignals` turns SIGINT, SIGTERM and SIGHUP into a landing (a second one cuts the
motors); `GuardedFeed` wraps the runner's frame feed so that the interrupt, or a flight log
that stopped writing, reaches the runner at the top of a tick, never in the middle of one.
"""

from __future__ import annotations

import logging
import os
import signal
import threading
import time
from collections.abc import Callable
from types import FrameType
from typing import Any

from cfvision.camera.slot import Frame, FrameCounts, LatestFrameSlot
from cfvision.flightlog.writer import FlightLogWriter
from cfvision.mission.runner import INTERRUPTED_BY_USER
from cfvision.mission.states import FLYING, Mission, State

log = logging.getLogger(__name__)


class FlightInterrupt(KeyboardInterrupt):
    """A signal (SIGINT, SIGTERM, SIGHUP) asked the flight to end; str() says which. A
    KeyboardInterrupt, so whatever already treats Ctrl-C as "land now" treats it so."""


# The signals that end a flight: the same landing for each (a terminal closing sends SIGHUP, a
# service manager or `timeout` SIGTERM).
END_SIGNALS = tuple(
    getattr(signal, n) for n in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, n)
)


def _signal_label(name: str) -> str:
    return "Ctrl-C" if name == "SIGINT" else name


def _interrupted_by(name: str) -> str:
    # SIGINT keeps the runner's own words for Ctrl-C
    return INTERRUPTED_BY_USER if name == "SIGINT" else f"interrupted by {name}"


class FlightSignals:
    """Ends a flight safely on SIGINT, SIGTERM or SIGHUP, and says what it does.

    Before take-off a signal raises FlightInterrupt at once (nothing flies: the preflight
    refuses, or setup stops). In flight the handler only counts: the interrupt is delivered at
    the start of the next tick (`deliver`, called from the feed's wait), never in the middle
    of a send or a state change. The first lands; the second cuts the motors (the vehicle
    drops); a third restores the default action and re-raises it, for a process stuck where no
    tick runs (the firmware's commander watchdog stops motors that get no setpoints). Once the
    mission is over, signals are noted and ignored so its summary is still written.

    SIGXFSZ is ignored meanwhile: a log outgrowing a file size limit must fail its write (the
    log writer handles that), not kill the process mid-flight."""

    def __init__(self, notice: Callable[[str], None] | None = None) -> None:
        self._notice = notice or (lambda msg: log.warning("%s", msg))
        self.mission: Mission | None = None
        # Landed between missions (`--cycles`), waiting on the charger: a signal ends the wait.
        self.waiting = False
        self.received: list[str] = []  # signal names, in order
        self._delivered = 0
        self._previous: dict[int, Any] = {}

    def __enter__(self) -> FlightSignals:
        if threading.current_thread() is not threading.main_thread():
            return self  # signal handlers can only be set from the main thread
        for signum in END_SIGNALS:
            self._previous[signum] = signal.signal(signum, self._handle)
        if hasattr(signal, "SIGXFSZ"):
            self._previous[signal.SIGXFSZ] = signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        return self

    def __exit__(self, *exc: object) -> None:
        for signum, previous in self._previous.items():
            signal.signal(signum, previous if previous is not None else signal.SIG_DFL)
        self._previous.clear()

    def _say(self, msg: str) -> None:
        try:
            self._notice(msg)
        except Exception as exc:  # a hung-up terminal: the handler must not raise for it
            log.debug("notice: %s", exc)

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        del frame
        name = signal.Signals(signum).name
        label = _signal_label(name)
        self.received.append(name)
        n = len(self.received)
        m = self.mission
        if self.waiting:
            self._say(f"{label}: ending the recharge wait (landed, motors off)")
            return
        if m is not None and m.finished:
            self._say(f"{label}: the flight is over; finishing its log")
            return
        if m is None or m.state is State.PREFLIGHT:
            if n == 1:
                self._say(f"{label}: stopping before take-off")
            raise FlightInterrupt(_interrupted_by(self.received[0]))
        if n == 1:
            doing = "already landing" if m.state is State.LAND else "landing"
            self._say(f"{label}: {doing}; press Ctrl-C again to cut the motors (it drops)")
        elif n == 2:
            self._say(f"{label} again: cutting the motors")
        else:
            self._say(f"{label} a third time: quitting now")
            signal.signal(signum, signal.SIG_DFL)
            os.kill(os.getpid(), signum)

    def deliver(self) -> None:
        """Raises the next undelivered interrupt (at most two: land, then cut); called where
        the runner catches KeyboardInterrupt at the top of a tick."""
        m = self.mission
        pending = min(len(self.received), 2)
        if m is None or self._delivered >= pending or m.finished:
            return
        self._delivered += 1
        if self._delivered == 1 and m.state is State.LAND:
            return  # already landing: the first signal changes nothing
        again = " again" if self._delivered == 2 else ""
        raise FlightInterrupt(_interrupted_by(self.received[self._delivered - 1]) + again)


class GuardedFeed:
    """The runner's frame feed, ending the flight from its wait (the first thing a tick does,
    inside the runner's KeyboardInterrupt handling, so never mid-send): FlightSignals'
    interrupts, and a flight log that stopped writing (a full disk, a file size limit: the
    vehicle lands rather than fly on unrecorded)."""

    def __init__(
        self, feed: LatestFrameSlot, signals: FlightSignals, flight_log: FlightLogWriter
    ) -> None:
        self._feed = feed
        self._signals = signals
        self._flight_log = flight_log
        self._log_fault_delivered = False

    def _check(self) -> None:
        self._signals.deliver()
        m = self._signals.mission
        error = self._flight_log.error
        if error and not self._log_fault_delivered and m is not None and m.state in FLYING:
            self._log_fault_delivered = True
            raise FlightInterrupt(f"flight log: {error}")

    def wait(self, timeout_s: float) -> Frame | None:
        self._check()
        t0 = time.monotonic()
        frame = self._feed.wait(timeout_s)
        if frame is None and self._feed.closed:
            # A camera that ended (unplugged, a file at its end) closes the slot, whose wait
            # then returns at once: keep the tick rate, not thousands of empty ticks a second,
            # while the mission lands for want of frames.
            time.sleep(max(0.0, timeout_s - (time.monotonic() - t0)))
        self._check()
        return frame

    def counts(self) -> FrameCounts:
        return self._feed.counts()
