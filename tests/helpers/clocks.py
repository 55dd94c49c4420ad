"""A clock that moves only when the test says, for code that keeps time on an injected clock
and sleeps through it (CflibLink's sender): the test advances time and then waits until the
sleeping thread has seen it, so what happens at which time is decided by the test, not by how
busy the machine is."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

# A sleeper wakes at least this often in real time, so a test that forgets to advance the clock
# fails on its own bounded wait instead of hanging.
REAL_WAKE_S = 1.0
# Bound on how long `until` waits for another thread (it only guards against a hang: a busy
# machine makes threads slow, never wrong).
SETTLE_TIMEOUT_S = 30.0


class ManualClock:
    def __init__(self, t0_s: float = 0.0) -> None:
        self._t_s = t0_s
        self._lock = threading.Lock()
        self._generation = 0  # advances so far
        # thread name -> (the condition it sleeps on, the generation it went to sleep in)
        self._sleepers: dict[str, tuple[threading.Condition, int]] = {}

    def now_s(self) -> float:
        with self._lock:
            return self._t_s

    def wait(self, cond: threading.Condition, timeout_s: float | None) -> None:
        """Called with `cond` held: sleeps until notified or the clock is advanced."""
        name = threading.current_thread().name
        with self._lock:
            self._sleepers[name] = (cond, self._generation)
        try:
            cond.wait(REAL_WAKE_S)
        finally:
            with self._lock:
                self._sleepers.pop(name, None)

    def advance(self, dt_s: float) -> None:
        with self._lock:
            self._t_s += dt_s
            self._generation += 1
            conds = [cond for cond, _ in self._sleepers.values()]
        for cond in conds:
            with cond:
                cond.notify_all()

    def asleep(self, thread_name: str) -> bool:
        """True when `thread_name` sleeps on this clock and went to sleep after the last
        advance (so it has acted on the current time)."""
        with self._lock:
            entry = self._sleepers.get(thread_name)
            return entry is not None and entry[1] == self._generation


def until(pred: Callable[[], bool], timeout_s: float = SETTLE_TIMEOUT_S) -> bool:
    """Polls `pred` until it holds (True) or `timeout_s` of real time passed (False)."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.002)
    return pred()
