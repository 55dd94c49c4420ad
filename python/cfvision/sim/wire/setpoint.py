"""Setpoints as the firmware's `setpoint_t` carries them, and the decoders of the CRTP setpoint
packets (crtp_commander_generic.c, crtp_commander_rpyt.c).

Units are the firmware's: metres, m/s, degrees and deg/s. Angles use the firmware's legacy
attitude convention: `pitch_deg` positive nose-up (the negative of the ZYX pitch).
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass, replace
from enum import IntEnum

# Generic setpoint types (crtp_commander_generic.c, packetDecoders).
TYPE_STOP = 0
TYPE_FULL_STATE = 6
TYPE_POSITION = 7
TYPE_VELOCITY_WORLD = 8
TYPE_ZDISTANCE = 9
TYPE_HOVER = 10
META_NOTIFY_SETPOINT_STOP = 0

# Legacy RPYT thrust limits (crtp_commander_rpyt.c) and the full-scale motor command.
_RPYT_MIN_THRUST = 1000
_RPYT_MAX_THRUST = 60000
THRUST_FULL_SCALE = 65535.0

_FOUR_FLOATS = struct.Struct("<ffff")
# fullStatePacket_s: position mm, velocity mm/s, acceleration mm/s^2 (int16 each), the
# compressed quaternion (uint32), body rates mrad/s (int16).
_FULL_STATE = struct.Struct("<9hI3h")
_LEGACY = struct.Struct("<fffH")


class Mode(IntEnum):
    DISABLE = 0
    ABS = 1
    VELOCITY = 2


@dataclass(frozen=True)
class Setpoint:
    """What the controller is asked for. The all-disabled default is the null setpoint: no
    thrust, motors off."""

    mode_xy: Mode = Mode.DISABLE
    mode_z: Mode = Mode.DISABLE
    mode_yaw: Mode = Mode.DISABLE
    x_m: float = 0.0
    y_m: float = 0.0
    z_m: float = 0.0
    vx_mps: float = 0.0
    vy_mps: float = 0.0
    vz_mps: float = 0.0
    velocity_body: bool = False
    roll_deg: float = 0.0
    pitch_deg: float = 0.0  # legacy convention: positive nose-up
    yaw_deg: float = 0.0
    yaw_rate_deg_s: float = 0.0
    thrust: float = 0.0  # raw motor command 0..65535 when mode_z is DISABLE

    def levelled_out(self) -> Setpoint:
        """The supervisor's level-out: attitude zero, yaw rate zero, z as it was."""
        return replace(
            self,
            mode_xy=Mode.DISABLE,
            roll_deg=0.0,
            pitch_deg=0.0,
            mode_yaw=Mode.VELOCITY,
            yaw_rate_deg_s=0.0,
        )


NULL_SETPOINT = Setpoint()


def all_finite(*values: float) -> bool:
    return all(math.isfinite(v) for v in values)


def decode_generic(data: bytes) -> Setpoint | None:
    """A port 7 channel 0 packet. Unknown or malformed types decode to the null setpoint, as the
    firmware's zero-initialised setpoint does.

    A setpoint with a NaN or infinite field is None: dropped, as if it never came, so the
    commander keeps the last good one and its watchdog runs on. The firmware does not check
    (only its PID zeroes a NaN derivative, pid.c), and one NaN velocity would poison the
    simulated state for good; a ground station that sends NaN should meet the watchdog."""
    if not data:
        return NULL_SETPOINT
    kind, body = data[0], data[1:]
    if kind == TYPE_FULL_STATE and len(body) >= _FULL_STATE.size:
        return _full_state(body)
    if kind == TYPE_STOP or len(body) < _FOUR_FLOATS.size:
        return NULL_SETPOINT
    a, b, c, d = _FOUR_FLOATS.unpack_from(body)
    if not all_finite(a, b, c, d):
        return None
    if kind == TYPE_POSITION:
        return Setpoint(
            mode_xy=Mode.ABS, mode_z=Mode.ABS, mode_yaw=Mode.ABS, x_m=a, y_m=b, z_m=c, yaw_deg=d
        )
    if kind == TYPE_VELOCITY_WORLD:
        return Setpoint(
            mode_xy=Mode.VELOCITY,
            mode_z=Mode.VELOCITY,
            mode_yaw=Mode.VELOCITY,
            vx_mps=a,
            vy_mps=b,
            vz_mps=c,
            yaw_rate_deg_s=d,
        )
    if kind == TYPE_ZDISTANCE:
        return Setpoint(
            mode_z=Mode.ABS,
            mode_yaw=Mode.VELOCITY,
            roll_deg=a,
            pitch_deg=b,
            yaw_rate_deg_s=c,
            z_m=d,
        )
    if kind == TYPE_HOVER:
        return Setpoint(
            mode_xy=Mode.VELOCITY,
            mode_z=Mode.ABS,
            mode_yaw=Mode.VELOCITY,
            vx_mps=a,
            vy_mps=b,
            yaw_rate_deg_s=c,
            z_m=d,
            velocity_body=True,
        )
    return NULL_SETPOINT


def quat_decompress(comp: int) -> tuple[float, float, float, float]:
    """(x, y, z, w) from the firmware's "smallest three" 32-bit quaternion (quatcompress.h):
    the index of the largest component in the top two bits, then three 10-bit fields of
    sign and 9-bit magnitude scaled to 1/sqrt(2), the last component first."""
    mask = (1 << 9) - 1
    largest = comp >> 30
    q = [0.0, 0.0, 0.0, 0.0]
    for i in (3, 2, 1, 0):
        if i == largest:
            continue
        magnitude = math.sqrt(0.5) * (comp & mask) / mask
        q[i] = -magnitude if (comp >> 9) & 1 else magnitude
        comp >>= 10
    q[largest] = math.sqrt(max(0.0, 1.0 - sum(v * v for i, v in enumerate(q) if i != largest)))
    return q[0], q[1], q[2], q[3]


def _full_state(body: bytes) -> Setpoint:
    """A full-state setpoint flown as the simulated controller can: position with its
    velocity, and the yaw of the attitude quaternion (the firmware's PID controller also flies
    position and yaw of it; acceleration and rates are feed-forward it does not model)."""
    x, y, z, vx, vy, vz, _ax, _ay, _az, quat, _p, _q, _r = _FULL_STATE.unpack_from(body)
    qx, qy, qz, qw = quat_decompress(quat)
    yaw = math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
    return Setpoint(
        mode_xy=Mode.ABS,
        mode_z=Mode.ABS,
        mode_yaw=Mode.ABS,
        x_m=x / 1000.0,
        y_m=y / 1000.0,
        z_m=z / 1000.0,
        vx_mps=vx / 1000.0,
        vy_mps=vy / 1000.0,
        vz_mps=vz / 1000.0,
        yaw_deg=math.degrees(yaw),
    )


class LegacyDecoder:
    """Port 3 roll/pitch/yawrate/thrust. Thrust stays locked until a zero-thrust packet has been
    seen, so a stray packet cannot start the motors; `close_link` sends all zeros, which only
    unlocks and asks for no thrust."""

    def __init__(self) -> None:
        self.thrust_locked = True

    def lock(self) -> None:
        self.thrust_locked = True

    def decode(self, data: bytes) -> Setpoint | None:
        """The setpoint, or None for one with a non-finite angle (dropped, see
        `decode_generic`)."""
        if len(data) < _LEGACY.size:
            return NULL_SETPOINT
        roll, pitch, yaw_rate, raw_thrust = _LEGACY.unpack_from(data)
        if not all_finite(roll, pitch, yaw_rate):
            return None
        if raw_thrust == 0:
            self.thrust_locked = False
        if self.thrust_locked or raw_thrust < _RPYT_MIN_THRUST:
            thrust = 0.0
        else:
            thrust = float(min(raw_thrust, _RPYT_MAX_THRUST))
        return Setpoint(
            mode_yaw=Mode.VELOCITY,
            roll_deg=roll,
            pitch_deg=pitch,  # cflib already sent -pitch: this is the firmware's convention
            yaw_rate_deg_s=-yaw_rate,  # the legacy packet counts yaw rate clockwise
            thrust=thrust,
        )
