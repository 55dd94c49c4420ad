"""The high-level commander's planner (planner.c): take-off, land and go-to as one polynomial
piece per axis (x, y, z, yaw), 7th order with zero velocity, acceleration and jerk at the goal,
or a straight line for a linear go-to; and uploaded trajectories, piecewise 7th-order polynomials
(pptraj.c) or their compressed Bezier form (pptraj_compressed.c). States as the firmware names
them.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Sequence
from dataclasses import dataclass
from enum import IntEnum
from typing import Protocol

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


_POWERS = np.arange(8)


def _evaluate(coeffs: F64, tau: float) -> tuple[F64, F64, F64]:
    """Value, first and second derivative at `tau` of each row of `coeffs` (ascending powers)."""
    # Uploaded coefficients and time scales are the client's: they may overflow to inf or NaN,
    # which the caller treats as an invalid evaluation, as the firmware does.
    with np.errstate(over="ignore", invalid="ignore"):
        powers = float(tau) ** _POWERS
        d1 = np.zeros(8)
        d1[1:] = _POWERS[1:] * powers[:-1]
        d2 = np.zeros(8)
        d2[2:] = _POWERS[2:] * _POWERS[1:-1] * powers[:-2]
        return coeffs @ powers, coeffs @ d1, coeffs @ d2


def _stretch(coeffs: F64, scale: float) -> F64:
    """The polynomials stretched in time: p(t / scale) (polystretchtime)."""
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        return coeffs / float(scale) ** _POWERS


def normalize_radians(angle: float) -> float:
    """The angle in (-pi, pi] (math3d.h normalize_radians)."""
    return math.atan2(math.sin(angle), math.cos(angle))


@dataclass(frozen=True)
class Piece:
    """One polynomial piece per axis, starting at `t0_s`."""

    coeffs: F64  # (4, 8)
    t0_s: float
    duration_s: float

    def evaluate(self, t_s: float) -> TrajectoryPoint:
        tau = min(max(t_s - self.t0_s, 0.0), self.duration_s)
        return TrajectoryPoint(*_evaluate(self.coeffs, tau))

    def finished(self, t_s: float) -> bool:
        return t_s >= self.t0_s + self.duration_s


def shortest_yaw_goal(current_rad: float, target_rad: float) -> float:
    """The goal yaw reached by the shortest turn from `current_rad` toward `target_rad`."""
    delta = (target_rad - current_rad + math.pi) % (2.0 * math.pi) - math.pi
    return current_rad + delta


# -- uploaded trajectories ---------------------------------------------------------------------

# struct poly4d (pptraj.h): 8 coefficients each for x, y, z and yaw, then the duration; floats.
_POLY4D = struct.Struct("<33f")
POLY4D_BYTES = _POLY4D.size


@dataclass(frozen=True)
class Poly4d:
    """One piece of an uploaded trajectory: x, y, z (m) and yaw (rad) as 7th-order polynomials
    in the time since the piece began (ascending powers), and its duration (s)."""

    coeffs: F64  # (4, 8)
    duration_s: float


def unpack_poly4d(memory: bytes, offset: int, n_pieces: int) -> list[Poly4d] | None:
    """The `n_pieces` poly4d pieces stored at `offset`, or None when they do not lie within the
    memory or hold a non-finite number. The firmware reads them wherever they point and flies
    what it finds; the simulator refuses what would be a read past the memory or a NaN setpoint."""
    if n_pieces < 1 or offset < 0 or offset + n_pieces * POLY4D_BYTES > len(memory):
        return None
    pieces = []
    for i in range(n_pieces):
        values = np.array(_POLY4D.unpack_from(memory, offset + i * POLY4D_BYTES))
        if not np.all(np.isfinite(values)):
            return None
        pieces.append(Poly4d(values[:32].reshape(4, 8), float(values[32])))
    return pieces


# pptraj_compressed.c: control points stored per axis and storage type (constant, linear, cubic
# Bezier, 7th-order Bezier), one fewer than the curve has since each piece starts where the last
# ended; distances in mm, yaw in tenths of a degree, durations in ms, as little-endian int16.
_CONTROL_POINTS = (0, 1, 3, 7)
_MM_PER_M = 1000.0
_DECIDEG_PER_RAD = 1800.0 / math.pi


def _bezier_polynomial(points: Sequence[float], duration_s: float) -> F64:
    """The polynomial (ascending powers, in time) of the Bezier curve through `points` over
    `duration_s` (polybezier)."""
    coeffs = np.zeros(8)
    n = len(points)
    if n == 1:
        coeffs[0] = points[0]
    elif n == 2:
        coeffs[0] = points[0]
        coeffs[1] = (points[1] - points[0]) / duration_s
    else:
        degree = n - 1
        for j in range(n):
            total = sum(
                (-1) ** (i + j) * points[i] / (math.factorial(i) * math.factorial(j - i))
                for i in range(j + 1)
            )
            coeffs[j] = total * math.factorial(degree) / math.factorial(degree - j)
        coeffs = _stretch(coeffs, duration_s)
    return coeffs


def unpack_compressed(memory: bytes, offset: int) -> list[Poly4d] | None:
    """The pieces of a compressed trajectory stored at `offset`: a start point (x, y, z, yaw),
    then pieces until one of zero duration. None when even the start lies outside the memory; a
    piece running past the memory ends the trajectory there (the firmware would read on)."""
    if offset < 0 or offset + 8 > len(memory):
        return None
    x, y, z, yaw = struct.unpack_from("<4h", memory, offset)
    end = np.array([x / _MM_PER_M, y / _MM_PER_M, z / _MM_PER_M, yaw / _DECIDEG_PER_RAD])
    pieces: list[Poly4d] = []
    ptr = offset + 8
    while ptr + 3 <= len(memory):
        header = memory[ptr]
        (duration_ms,) = struct.unpack_from("<H", memory, ptr + 1)
        types = [(header >> (2 * axis)) & 0x03 for axis in range(4)]
        count = sum(_CONTROL_POINTS[t] for t in types)
        body = ptr + 3
        if duration_ms == 0 or body + 2 * count > len(memory):
            break
        values = struct.unpack_from(f"<{count}h", memory, body)
        duration = duration_ms / 1000.0
        coeffs = np.zeros((4, 8))
        used = 0
        for axis, storage in enumerate(types):
            n = _CONTROL_POINTS[storage]
            scale = _MM_PER_M if axis < 3 else _DECIDEG_PER_RAD
            points = [float(end[axis])] + [v / scale for v in values[used : used + n]]
            coeffs[axis] = _bezier_polynomial(points, duration)
            used += n
        pieces.append(Poly4d(coeffs, duration))
        end = _evaluate(coeffs, duration)[0]
        ptr = body + 2 * count
    if not pieces:  # nothing to fly: hold the start point
        hold = np.zeros((4, 8))
        hold[:, 0] = end
        pieces.append(Poly4d(hold, 0.0))
    return pieces


class PiecewiseTrajectory:
    """An uploaded trajectory started at `t_begin_s` (struct piecewise_traj): its pieces run one
    after the other, stretched by `timescale`, forwards or reversed, rotated about the z axis by
    `shift_yaw` and then translated by `shift` (relative starts); after the last piece it holds
    the end point at rest (piecewise_eval, piecewise_eval_reversed)."""

    def __init__(
        self,
        pieces: Sequence[Poly4d],
        t_begin_s: float,
        *,
        timescale: float = 1.0,
        reversed_: bool = False,
    ) -> None:
        if not pieces:
            raise ValueError("pieces: a trajectory needs at least one")
        if not (math.isfinite(timescale) and timescale > 0.0):
            raise ValueError(f"timescale: must be finite and positive, got {timescale}")
        self.pieces = list(pieces)
        self.t_begin_s = t_begin_s
        self.timescale = timescale
        self.reversed = reversed_
        self.shift = np.zeros(3)
        self.shift_yaw = 0.0
        self.duration_s = sum(p.duration_s for p in self.pieces) * timescale

    def finished(self, t_s: float) -> bool:
        return t_s - self.t_begin_s >= self.duration_s

    def evaluate(self, t_s: float) -> TrajectoryPoint:
        return self._backward(t_s) if self.reversed else self._forward(t_s)

    def _forward(self, t_s: float) -> TrajectoryPoint:
        t = t_s - self.t_begin_s
        for piece in self.pieces:
            span = piece.duration_s * self.timescale
            if t <= span:
                return self._transform(*_evaluate(_stretch(piece.coeffs, self.timescale), t))
            t -= span
        last = self.pieces[-1]
        pos = _evaluate(last.coeffs, last.duration_s)[0]
        return self._transform(pos, np.zeros(4), np.zeros(4))

    def _transform(self, pos: F64, vel: F64, acc: F64) -> TrajectoryPoint:
        # traj_eval_transform: rotate position, velocity and acceleration, then shift.
        rotation = normalize_radians(self.shift_yaw)
        c, s = math.cos(rotation), math.sin(rotation)
        out = []
        for v in (pos, vel, acc):
            r = v.copy()
            r[0], r[1] = c * v[0] - s * v[1], s * v[0] + c * v[1]
            out.append(r)
        out[0][:3] += self.shift
        out[0][3] += rotation
        return TrajectoryPoint(out[0], out[1], out[2])

    def _backward(self, t_s: float) -> TrajectoryPoint:
        # The pieces from last to first, each reflected in time; the firmware shifts position
        # here but does not rotate.
        t = t_s - self.t_begin_s
        for piece in reversed(self.pieces):
            span = piece.duration_s * self.timescale
            if t <= span:
                coeffs = piece.coeffs.copy()
                coeffs[:3, 0] += self.shift
                pos, vel, acc = _evaluate(_stretch(coeffs, self.timescale), span - t)
                return TrajectoryPoint(pos, -vel, acc)
            t -= span
        pos = _evaluate(self.pieces[0].coeffs, 0.0)[0]
        pos[:3] += self.shift
        return TrajectoryPoint(pos, np.zeros(4), np.zeros(4))


class _Plan(Protocol):
    def evaluate(self, t_s: float) -> TrajectoryPoint: ...

    def finished(self, t_s: float) -> bool: ...


class Planner:
    """The firmware planner: one plan at a time (a planned piece or an uploaded trajectory), its
    state, and its current goal."""

    def __init__(self) -> None:
        self.state = PlanState.IDLE
        self._piece: _Plan | None = None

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

    def start_trajectory(
        self,
        trajectory: PiecewiseTrajectory,
        *,
        relative_position: bool,
        relative_yaw: bool,
        start_pos: F64,
        start_yaw: float,
    ) -> None:
        """Fly an uploaded trajectory (plan_start_trajectory). A relative start translates it so
        that it begins at `start_pos` (the last setpoint) and, with `relative_yaw`, turns it by
        the shortest angle from its start yaw to `start_yaw`; the translation is computed before
        the turn, as the firmware does."""
        trajectory.shift = np.zeros(3)
        trajectory.shift_yaw = 0.0
        if relative_position:
            first = trajectory.evaluate(trajectory.t_begin_s)
            trajectory.shift = np.asarray(start_pos, dtype=np.float64)[:3] - first.pos[:3]
            if relative_yaw:
                trajectory.shift_yaw = normalize_radians(
                    normalize_radians(start_yaw) - normalize_radians(float(first.pos[3]))
                )
        self._piece = trajectory
        self.state = PlanState.FLYING

    def stop(self) -> None:
        self.state = PlanState.IDLE

    def disable(self) -> None:
        self.state = PlanState.DISABLED

    @property
    def trajectory(self) -> PiecewiseTrajectory | None:
        """The uploaded trajectory being flown (or last flown), if the current plan is one."""
        piece = self._piece
        return piece if isinstance(piece, PiecewiseTrajectory) else None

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
