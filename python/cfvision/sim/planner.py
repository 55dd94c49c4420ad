"""The high-level commander's planner (planner.c): take-off, land and go-to as one polynomial
piece per axis (x, y, z, yaw), 7th order with zero velocity, acceleration and jerk at the goal,
or a straight line for a linear go-to. States as the firmware names them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum

import numpy as np
import numpy.typing as npt

F64 = npt.NDArray[np.float64]


class PlanState(IntEnum):
    IDLE = 0  # motors off: the commander sends null setpoints
    FLYING = 1  # follow the piece, then hover at its end
    LANDING = 3  # follow the piece, then cut the motors
    DISABLED = 4  # produce no setpoints at all


@dataclass(frozen=True)
class TrajectoryPoint:
    """Position (x, y, z in m, yaw in rad), velocity and acceleration, per axis."""

    pos: F64
    vel: F64
    acc: F64


def _seventh_order(p0: F64, v0: F64, a0: F64, p1: F64, duration_s: float) -> F64:
    """Coefficients c[axis, k] of p(t) = sum c_k t^k with the given start (jerk 0) and a rest
    stop at `p1` after `duration_s` (velocity, acceleration and jerk 0)."""
    T = duration_s
    coeffs = np.zeros((p0.size, 8))
    coeffs[:, 0], coeffs[:, 1], coeffs[:, 2] = p0, v0, a0 / 2.0
    # End conditions on position and its first three derivatives, for c4..c7.
    A = np.array(
        [
            [T**4, T**5, T**6, T**7],
            [4 * T**3, 5 * T**4, 6 * T**5, 7 * T**6],
            [12 * T**2, 20 * T**3, 30 * T**4, 42 * T**5],
            [24 * T, 60 * T**2, 120 * T**3, 210 * T**4],
        ]
    )
    for axis in range(p0.size):
        c0, c1, c2 = coeffs[axis, 0], coeffs[axis, 1], coeffs[axis, 2]
        b = np.array(
            [
                p1[axis] - (c0 + c1 * T + c2 * T**2),
                -(c1 + 2 * c2 * T),
                -(2 * c2),
                0.0,
            ]
        )
        coeffs[axis, 4:] = np.linalg.solve(A, b)
    return coeffs


@dataclass(frozen=True)
class Piece:
    """One polynomial piece per axis, starting at `t0_s`."""

    coeffs: F64  # (4, 8)
    t0_s: float
    duration_s: float

    def evaluate(self, t_s: float) -> TrajectoryPoint:
        tau = min(max(t_s - self.t0_s, 0.0), self.duration_s)
        powers = np.array([tau**k for k in range(8)])
        d1 = np.array([k * tau ** (k - 1) if k >= 1 else 0.0 for k in range(8)])
        d2 = np.array([k * (k - 1) * tau ** (k - 2) if k >= 2 else 0.0 for k in range(8)])
        return TrajectoryPoint(self.coeffs @ powers, self.coeffs @ d1, self.coeffs @ d2)

    def finished(self, t_s: float) -> bool:
        return t_s >= self.t0_s + self.duration_s


def shortest_yaw_goal(current_rad: float, target_rad: float) -> float:
    """The goal yaw reached by the shortest turn from `current_rad` toward `target_rad`."""
    delta = (target_rad - current_rad + math.pi) % (2.0 * math.pi) - math.pi
    return current_rad + delta


class Planner:
    """The firmware planner: one piece at a time, its state, and its current goal."""

    def __init__(self) -> None:
        self.state = PlanState.IDLE
        self._piece: Piece | None = None

    def plan(
        self,
        start: TrajectoryPoint,
        goal: F64,
        duration_s: float,
        t_s: float,
        *,
        state: PlanState,
        linear: bool = False,
    ) -> None:
        duration = max(duration_s, 1e-3)
        if linear:
            coeffs = np.zeros((4, 8))
            coeffs[:, 0] = start.pos
            coeffs[:, 1] = (goal - start.pos) / duration
        else:
            coeffs = _seventh_order(start.pos, start.vel, start.acc, goal, duration)
        self._piece = Piece(coeffs, t_s, duration)
        self.state = state

    def stop(self) -> None:
        self.state = PlanState.IDLE

    def disable(self) -> None:
        self.state = PlanState.DISABLED

    def is_finished(self, t_s: float) -> bool:
        return self._piece is None or self._piece.finished(t_s)

    def current_goal(self, t_s: float) -> TrajectoryPoint | None:
        """The setpoint to follow now, or None when the planner produces none (IDLE/DISABLED).
        A finished landing goes IDLE: the motors stop."""
        if self.state == PlanState.LANDING and self.is_finished(t_s):
            self.state = PlanState.IDLE
            piece = self._piece
            return piece.evaluate(t_s) if piece is not None else None
        if self.state in (PlanState.FLYING, PlanState.LANDING) and self._piece is not None:
            return self._piece.evaluate(t_s)
        return None
