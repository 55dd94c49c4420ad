"""The simulated world: vehicle, on-board firmware and faults, stepped with explicit simulated
time. No sockets and no wall clock here, so a lockstep runner can step it directly.
"""

from __future__ import annotations

import threading
from collections.abc import Mapping

from cfvision.sim.crtp import CrtpPacket
from cfvision.sim.faults import FaultSchedule
from cfvision.sim.params import ParamStore
from cfvision.sim.toc import LOG_ENTRIES


class World:
    def __init__(self, seed: int = 0, faults: FaultSchedule | None = None) -> None:
        self.seed = seed
        self.faults = faults if faults is not None else FaultSchedule()
        self.params = ParamStore()
        self.t_s = 0.0
        self.lock = threading.RLock()

    def advance_to(self, t_s: float) -> None:
        with self.lock:
            self.t_s = max(self.t_s, t_s)

    def handle_command(self, packet: CrtpPacket, now_s: float) -> list[CrtpPacket]:
        return []

    def telemetry(self) -> Mapping[str, float]:
        return {entry.full_name: 0.0 for entry in LOG_ENTRIES}
