"""The parameter values of the simulated firmware, typed as in its param TOC."""

from __future__ import annotations

import math
import threading
from collections.abc import Callable

from cfvision.sim.wire.toc import PARAM_SPECS, Toc, param_toc


class ParamStore:
    """Values by full name ("group.name"), stored as the wire type would hold them.

    Writers (the CRTP link, tests) call `set`; the firmware reads with `get` or subscribes with
    `on_change` to act on writes such as `kalman.resetEstimation`.
    """

    def __init__(self, toc: Toc | None = None) -> None:
        self.toc = toc if toc is not None else param_toc()
        self._lock = threading.Lock()
        self._values: dict[str, float] = {}
        self._listeners: list[Callable[[str, float], None]] = []
        # The EEPROM's persistent params ("prm/group.name" in the firmware's storage), kept for
        # the simulator's lifetime.
        self._stored: dict[str, float] = {}
        defaults = {f"{s.group}.{s.name}": float(s.default) for s in PARAM_SPECS}
        for entry in self.toc.entries:
            self._values[entry.full_name] = defaults.get(entry.full_name, 0.0)

    def get(self, full_name: str) -> float:
        with self._lock:
            try:
                return self._values[full_name]
            except KeyError:
                raise KeyError(f"{full_name!r} is not a parameter") from None

    def get_by_id(self, ident: int) -> bytes:
        entry = self.toc.entries[ident]
        return entry.var_type.pack(self.get(entry.full_name))

    def set(self, full_name: str, value: float) -> None:
        entry = self.toc.entries[self.toc.id_of(full_name)]
        # Round-trip through the wire type so the stored value is what the firmware would hold.
        stored = entry.var_type.unpack(entry.var_type.pack(value))
        with self._lock:
            self._values[full_name] = stored
            listeners = list(self._listeners)
        for listener in listeners:
            listener(full_name, stored)

    def set_from_wire(self, ident: int, raw: bytes) -> bool:
        """A write from the link; False if the id is unknown, the param is read-only, the value
        is short, or it is NaN or infinite. The firmware would store a non-finite float; here
        one NaN initial position would make the estimator's state NaN for good."""
        if not 0 <= ident < len(self.toc):
            return False
        entry = self.toc.entries[ident]
        if entry.read_only or len(raw) < entry.var_type.size:
            return False
        value = entry.var_type.unpack(raw)
        if not math.isfinite(value):
            return False
        self.set(entry.full_name, value)
        return True

    def store(self, ident: int) -> bool:
        """Stores a persistent param's current value; False if it is not persistent."""
        entry = self.toc.entries[ident]
        if not entry.persistent:
            return False
        value = self.get(entry.full_name)
        with self._lock:
            self._stored[entry.full_name] = value
        return True

    def clear_stored(self, ident: int) -> bool:
        """Forgets a stored value; False if none was stored (the firmware's storageDelete)."""
        with self._lock:
            return self._stored.pop(self.toc.entries[ident].full_name, None) is not None

    def stored(self, ident: int) -> bytes | None:
        """The stored value as the wire type packs it, or None."""
        entry = self.toc.entries[ident]
        with self._lock:
            value = self._stored.get(entry.full_name)
        return None if value is None else entry.var_type.pack(value)

    def on_change(self, listener: Callable[[str, float], None]) -> None:
        with self._lock:
            self._listeners.append(listener)
