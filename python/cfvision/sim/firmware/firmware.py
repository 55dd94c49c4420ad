"""The on-board firmware around the controllers: the commander and its priorities, the
high-level commander (with its uploaded trajectories), the supervisor, the power monitor, the
memory subsystem, and the estimator reset.

`Firmware.step` runs once per physics step with the simulated time and the vehicle's current
estimate, and returns the setpoint the controllers follow and whether the motors may run.
Packets reach it through `handle_command`. No sockets, no wall clock.
"""

from __future__ import annotations

import contextlib
import math
import struct
from dataclasses import dataclass

import numpy as np

from cfvision.sim.firmware.planner import (
    PiecewiseTrajectory,
    Planner,
    PlanState,
    TrajectoryPoint,
    shortest_yaw_goal,
    unpack_compressed,
    unpack_poly4d,
)
from cfvision.sim.firmware.supervisor import Supervisor, SupervisorInputs, SupervisorState
from cfvision.sim.physics.battery import FIRMWARE_CHARGE_CURVE_V as _CHARGE_CURVE_V
from cfvision.sim.physics.vehicle import OnboardEstimate
from cfvision.sim.wire.crtp import CrtpPacket, GenericChannel, Port, SupervisorChannel
from cfvision.sim.wire.memory import MemorySubsystem
from cfvision.sim.wire.params import ParamStore
from cfvision.sim.wire.setpoint import (
    META_NOTIFY_SETPOINT_STOP,
    NULL_SETPOINT,
    LegacyDecoder,
    Mode,
    Setpoint,
    all_finite,
    decode_generic,
)

# commander.h
PRIORITY_DISABLE = 0
PRIORITY_LOWEST = 1
PRIORITY_HIGHLEVEL = 1
PRIORITY_CRTP = 2

# High-level commander commands (crtp_commander_high_level.c, TrajectoryCommand_e).
_HL_SET_GROUP_MASK = 0
_HL_TAKEOFF = 1
_HL_LAND = 2
_HL_STOP = 3
_HL_GO_TO = 4
_HL_START_TRAJECTORY = 5
_HL_DEFINE_TRAJECTORY = 6
_HL_TAKEOFF_2 = 7
_HL_LAND_2 = 8
_HL_TAKEOFF_WITH_VELOCITY = 9
_HL_LAND_WITH_VELOCITY = 10
_HL_GO_TO_2 = 12
_HL_START_TRAJECTORY_2 = 13
_ALL_GROUPS = 0
# Uploaded trajectories (crtp_commander_high_level.h): 31 definitions, each in the trajectory
# memory (location 1) as poly4d pieces (type 0) or compressed (type 1).
NUM_TRAJECTORY_DEFINITIONS = 31
TRAJECTORY_LOCATION_MEM = 1
TRAJECTORY_TYPE_POLY4D = 0
TRAJECTORY_TYPE_POLY4D_COMPRESSED = 1

# Supervisor port commands (crtp_supervisor.c) and the reply flag.
_SUP_ARM = 0x01
_SUP_RECOVER = 0x02
_SUP_EMERGENCY_STOP = 0x03
_SUP_EMERGENCY_STOP_WATCHDOG = 0x04
_SUP_GET_STATE_BITFIELD = 0x0C
_SUP_REPLY = 0x80
_EMERGENCY_STOP_WATCHDOG_S = 1.0
# Platform commands (platformservice.c): legacy arming and crash recovery.
_PLATFORM_REQUEST_ARMING = 1
_PLATFORM_REQUEST_CRASH_RECOVERY = 2

# Power monitor (pm_stm32f4.c): thresholds must hold this long; firmware charge curve.
_BATTERY_LOW_DURATION_S = 5.0
# pm.state (PMStates in pm.h).
PM_BATTERY = 0
PM_CHARGING = 1
PM_CHARGED = 2
PM_LOW_POWER = 3
PM_SHUT_DOWN = 4
PM_STATE_NAMES = {
    PM_BATTERY: "battery",
    PM_CHARGING: "charging",
    PM_CHARGED: "charged",
    PM_LOW_POWER: "lowPower",
    PM_SHUT_DOWN: "shutDown",
}


def battery_level_percent(voltage_v: float) -> int:
    """pm.batteryLevel as the firmware computes it: the charge curve's tens of percent."""
    if voltage_v < _CHARGE_CURVE_V[0]:
        return 0
    if voltage_v > _CHARGE_CURVE_V[-1]:
        return 90
    charge = 0
    while voltage_v > _CHARGE_CURVE_V[charge]:
        charge += 1
    return charge * 10


class PowerMonitor:
    """pm.state as pmUpdateState (pm_stm32f4.c) decides it: charged while the charger's input
    is powered and it has stopped charging, charging while it charges, otherwise battery, or
    low power once below pm.lowVoltage for 5 s (never on a powered charger). The critical
    level only lights LEDs in the default build (no automatic shutdown), so nothing else
    happens."""

    def __init__(self) -> None:
        self.state = PM_BATTERY
        self._above_low_t = 0.0
        self._above_critical_t = 0.0
        self.critical = False

    def update(
        self,
        t_s: float,
        voltage_v: float,
        low_v: float,
        critical_v: float,
        *,
        input_powered: bool = False,
        charging: bool = False,
    ) -> None:
        if voltage_v > low_v:
            self._above_low_t = t_s
        if voltage_v > critical_v:
            self._above_critical_t = t_s
        if input_powered:
            self.state = PM_CHARGING if charging else PM_CHARGED
        elif t_s - self._above_low_t > _BATTERY_LOW_DURATION_S:
            self.state = PM_LOW_POWER
        else:
            self.state = PM_BATTERY
        self.critical = t_s - self._above_critical_t > _BATTERY_LOW_DURATION_S


class Commander:
    """One setpoint slot and its priority (commander.c)."""

    def __init__(self) -> None:
        self.setpoint: Setpoint = NULL_SETPOINT
        self.priority = PRIORITY_DISABLE
        self.timestamp_s = 0.0

    def offer(self, setpoint: Setpoint, priority: int, t_s: float) -> bool:
        if priority < self.priority:
            return False
        self.setpoint = setpoint
        self.priority = priority
        self.timestamp_s = t_s
        return True


@dataclass(frozen=True)
class VehicleStatus:
    """What the firmware sees of the vehicle each step."""

    estimate: OnboardEstimate
    motors_running: bool
    tilted: bool
    battery_v: float
    charger_powered: bool = False  # the charger's input (a Qi pad under the deck)
    charging: bool = False  # and it is charging (not done)


@dataclass(frozen=True)
class TrajectoryDescription:
    """A define_trajectory entry: where the trajectory lies and in which format. Stored as sent;
    checked only when a trajectory is started."""

    location: int
    trajectory_type: int
    offset: int
    n_pieces: int


class Firmware:
    def __init__(self, params: ParamStore, memory: MemorySubsystem | None = None) -> None:
        self.params = params
        self.memory = memory if memory is not None else MemorySubsystem.crazyflie_21()
        self.commander = Commander()
        self.planner = Planner()
        self.trajectories: list[TrajectoryDescription | None] = [None] * NUM_TRAJECTORY_DEFINITIONS
        self.supervisor = Supervisor()
        self.power = PowerMonitor()
        self._legacy = LegacyDecoder()
        self._group_mask = 0
        self._hl_blocked = False
        # The high-level commander's "last setpoint" (pos, vel, yaw), its planning start.
        self._hl_pos = np.zeros(3)
        self._hl_vel = np.zeros(3)
        self._hl_acc = np.zeros(3)
        self._hl_yaw = 0.0
        self._emergency_stop = False
        self._estop_watchdog_t: float | None = None
        self._reset_requested = False
        self._last_estimate = OnboardEstimate()
        self.t_s = 0.0
        self.active_setpoint: Setpoint = NULL_SETPOINT
        # Setpoints and trajectory commands dropped for non-finite numbers.
        self.setpoints_dropped = 0
        params.on_change(self._param_changed)

    # -- parameters ----------------------------------------------------------------------------

    def _param_changed(self, full_name: str, value: float) -> None:
        if full_name == "kalman.resetEstimation" and value != 0.0:
            self._reset_requested = True
        elif full_name == "supervisor.tmblChckEn":
            self.supervisor.tumble_check_enabled = value != 0.0

    def take_reset_request(self) -> tuple[float, float, float] | None:
        """A pending estimator reset: (x, y, yaw_rad) to restart from. Clears the parameter,
        as the firmware does once it has reset."""
        if not self._reset_requested:
            return None
        self._reset_requested = False
        self.params.set("kalman.resetEstimation", 0)
        return (
            self.params.get("kalman.initialX"),
            self.params.get("kalman.initialY"),
            self.params.get("kalman.initialYaw"),  # radians (estimator_kalman.c)
        )

    # -- packets -------------------------------------------------------------------------------

    def handle_command(self, packet: CrtpPacket, now_s: float) -> list[CrtpPacket]:
        if packet.port == Port.COMMANDER and packet.channel == 0:
            if self.commander.priority == PRIORITY_DISABLE:
                self._legacy.lock()
            self._offer_crtp(self._legacy.decode(packet.data), now_s)
        elif packet.port == Port.COMMANDER_GENERIC:
            if packet.channel == GenericChannel.SETPOINT:
                self._offer_crtp(decode_generic(packet.data), now_s)
            elif packet.channel == GenericChannel.META and packet.data[:1] == bytes(
                (META_NOTIFY_SETPOINT_STOP,)
            ):
                self._relax_priority()
        elif packet.port == Port.SETPOINT_HL and packet.channel == 0:
            self._high_level(packet.data, now_s)
        elif packet.port == Port.SUPERVISOR:
            return self._supervisor_packet(packet, now_s)
        elif packet.port == Port.MEM:
            return self.memory.handle(packet)
        elif packet.port == Port.PLATFORM and packet.channel == 0 and packet.data:
            if packet.data[0] == _PLATFORM_REQUEST_ARMING and len(packet.data) > 1:
                self._arm(bool(packet.data[1]))
            elif packet.data[0] == _PLATFORM_REQUEST_CRASH_RECOVERY:
                self.supervisor.request_crash_recovery()
        return []

    def _offer_crtp(self, setpoint: Setpoint | None, t_s: float) -> None:
        if setpoint is None:  # non-finite: dropped before the commander sees it
            self.setpoints_dropped += 1
            return
        # Accepted even when flying is not allowed (the stabilizer then flies the null
        # setpoint instead), which keeps the commander's timestamp fresh.
        if self.commander.offer(setpoint, PRIORITY_CRTP, t_s):
            # A low-level setpoint stops the planner so it forgets its trajectory.
            self._hl_command(_HL_STOP, b"\x00", t_s)

    def _relax_priority(self) -> None:
        est = self._last_estimate
        self._hl_pos = np.array([est.x_m, est.y_m, est.z_m])
        self._hl_vel = np.array([est.vx_mps, est.vy_mps, est.vz_mps])
        self._hl_yaw = est.yaw_rad
        self.commander.priority = PRIORITY_LOWEST

    def _arm(self, do_arm: bool) -> bool:
        sup = self.supervisor
        if do_arm == sup.is_armed:
            return True
        if do_arm and sup.state != SupervisorState.PRE_FLIGHT_CHECKS_PASSED:
            return False
        sup.is_armed = do_arm
        return True

    def _supervisor_packet(self, packet: CrtpPacket, now_s: float) -> list[CrtpPacket]:
        if not packet.data:
            return []
        cmd = packet.data[0]
        if packet.channel == SupervisorChannel.INFO:
            if cmd == _SUP_GET_STATE_BITFIELD:
                payload = struct.pack("<BH", cmd | _SUP_REPLY, self.info_bits())
                return [CrtpPacket(Port.SUPERVISOR, SupervisorChannel.INFO, payload)]
            return []
        if cmd == _SUP_EMERGENCY_STOP:
            self._emergency_stop = True
        elif cmd == _SUP_EMERGENCY_STOP_WATCHDOG:
            self._estop_watchdog_t = now_s
        elif cmd == _SUP_ARM and len(packet.data) > 1:
            ok = self._arm(bool(packet.data[1]))
            payload = bytes((cmd | _SUP_REPLY, ok, self.supervisor.is_armed))
            return [CrtpPacket(Port.SUPERVISOR, SupervisorChannel.COMMAND, payload)]
        elif cmd == _SUP_RECOVER:
            ok = self.supervisor.request_crash_recovery()
            payload = bytes((cmd | _SUP_REPLY, ok, not self.supervisor.is_crashed))
            return [CrtpPacket(Port.SUPERVISOR, SupervisorChannel.COMMAND, payload)]
        return []

    # -- high-level commander ------------------------------------------------------------------

    def _high_level(self, data: bytes, t_s: float) -> None:
        if data:
            self._hl_command(data[0], data[1:], t_s)

    def _in_group(self, group: int) -> bool:
        return group == _ALL_GROUPS or (group & self._group_mask) != 0

    def _start_point(self) -> TrajectoryPoint:
        return TrajectoryPoint(
            np.append(self._hl_pos, self._hl_yaw),
            np.append(self._hl_vel, 0.0),
            np.append(self._hl_acc, 0.0),
        )

    def _hl_command(self, cmd: int, body: bytes, t_s: float) -> None:
        # A short packet: the firmware would read garbage; we ignore it.
        with contextlib.suppress(struct.error, IndexError):
            self._hl_dispatch(cmd, body, t_s)

    def _hl_dispatch(self, cmd: int, body: bytes, t_s: float) -> None:
        planner = self.planner
        if cmd == _HL_SET_GROUP_MASK:
            self._group_mask = body[0]
            return
        if cmd == _HL_STOP:
            if self._in_group(body[0]):
                planner.stop()
            return
        if cmd == _HL_DEFINE_TRAJECTORY:  # not blocked by the supervisor
            self._define_trajectory(body)
            return
        if self._hl_blocked:
            return  # EBUSY
        if cmd in (_HL_START_TRAJECTORY, _HL_START_TRAJECTORY_2):
            self._start_trajectory(cmd, body, t_s)
            return
        if cmd in (_HL_TAKEOFF, _HL_TAKEOFF_2, _HL_TAKEOFF_WITH_VELOCITY):
            height, yaw, duration, group = self._takeoff_args(cmd, body, landing=False)
            if not self._plannable(height, yaw, duration):
                return
            if self._in_group(group) and planner.state == PlanState.IDLE:
                self._plan_vertical(height, yaw, duration, t_s, PlanState.FLYING)
        elif cmd in (_HL_LAND, _HL_LAND_2, _HL_LAND_WITH_VELOCITY):
            height, yaw, duration, group = self._takeoff_args(cmd, body, landing=True)
            if not self._plannable(height, yaw, duration):
                return
            if self._in_group(group) and planner.state != PlanState.LANDING:
                self._plan_vertical(height, yaw, duration, t_s, PlanState.LANDING)
        elif cmd in (_HL_GO_TO, _HL_GO_TO_2):
            if cmd == _HL_GO_TO:
                group, relative, x, y, z, yaw, duration = struct.unpack_from("<BBfffff", body)
                linear = 0
            else:
                group, relative, linear, x, y, z, yaw, duration = struct.unpack_from(
                    "<BBBfffff", body
                )
            if not self._in_group(group) or not self._plannable(x, y, z, yaw, duration):
                return
            start = self._start_point()
            if planner.state in (PlanState.FLYING, PlanState.LANDING):
                goal_now = planner.current_goal(t_s)
                if goal_now is not None:
                    start = goal_now
            goal = np.array([x, y, z, yaw], dtype=np.float64)
            if relative:
                goal = goal + start.pos
            else:
                goal[3] = shortest_yaw_goal(float(start.pos[3]), float(yaw))
            planner.plan(start, goal, duration, t_s, state=PlanState.FLYING, linear=bool(linear))

    def _define_trajectory(self, body: bytes) -> None:
        trajectory_id, location, trajectory_type, offset, n_pieces = struct.unpack_from(
            "<BBBIB", body
        )
        if trajectory_id < NUM_TRAJECTORY_DEFINITIONS:  # else ENOEXEC
            self.trajectories[trajectory_id] = TrajectoryDescription(
                location, trajectory_type, offset, n_pieces
            )

    def _start_trajectory(self, cmd: int, body: bytes, t_s: float) -> None:
        if cmd == _HL_START_TRAJECTORY:
            group, relative, reversed_, trajectory_id, timescale = struct.unpack_from(
                "<BBBBf", body
            )
            relative_yaw = 0
        else:
            group, relative, relative_yaw, reversed_, trajectory_id, timescale = struct.unpack_from(
                "<BBBBBf", body
            )
        if not self._in_group(group) or trajectory_id >= NUM_TRAJECTORY_DEFINITIONS:
            return
        description = self.trajectories[trajectory_id]
        if description is None or description.location != TRAJECTORY_LOCATION_MEM:
            return
        memory = bytes(self.memory.trajectory.data)  # a snapshot: later uploads do not change it
        if description.trajectory_type == TRAJECTORY_TYPE_POLY4D:
            pieces = unpack_poly4d(memory, description.offset, description.n_pieces)
        elif description.trajectory_type == TRAJECTORY_TYPE_POLY4D_COMPRESSED:
            if timescale != 1.0 or reversed_:
                return  # ENOEXEC: compressed trajectories fly forwards at their own pace
            pieces = unpack_compressed(memory, description.offset)
            relative_yaw = 0  # the compressed form has no relative yaw
        else:
            return
        # Pieces out of the memory or with non-finite numbers, or a time scale that is not a
        # positive number: the firmware would fly NaN or garbage, the simulator drops it.
        if pieces is None or not (math.isfinite(timescale) and timescale > 0.0):
            self.setpoints_dropped += 1
            return
        trajectory = PiecewiseTrajectory(
            pieces, t_s, timescale=timescale, reversed_=bool(reversed_)
        )
        # The last setpoint is the start (the firmware's `pos` and `yaw`).
        self.planner.start_trajectory(
            trajectory,
            relative_position=bool(relative),
            relative_yaw=bool(relative_yaw),
            start_pos=self._hl_pos,
            start_yaw=self._hl_yaw,
        )

    def _plannable(self, *values: float) -> bool:
        """Whether a trajectory command's numbers can be planned: all finite and a positive
        duration (the last). The firmware plans whatever it gets (planner.c); a NaN or a zero
        duration there is a NaN or infinite setpoint, so the simulator drops the command."""
        if all_finite(*values) and values[-1] > 0.0:
            return True
        self.setpoints_dropped += 1
        return False

    def _takeoff_args(
        self, cmd: int, body: bytes, *, landing: bool
    ) -> tuple[float, float, float, int]:
        """(height_m, yaw_rad, duration_s, group) of a take-off or landing command."""
        z_now = float(self._hl_pos[2])
        if cmd in (_HL_TAKEOFF, _HL_LAND):
            group, height, duration = struct.unpack_from("<Bff", body)
            return height, 0.0, duration, group
        if cmd in (_HL_TAKEOFF_2, _HL_LAND_2):
            group, height, yaw, use_current, duration = struct.unpack_from("<Bff?f", body)
            return height, (self._hl_yaw if use_current else yaw), duration, group
        group, height, relative, yaw, use_current, velocity = struct.unpack_from("<Bf?f?f", body)
        name = "hlCommander.vland" if landing else "hlCommander.vtoff"
        speed = velocity if velocity > 0.0 else self.params.get(name)
        if relative:
            height = z_now - height if landing else z_now + height
        duration = abs(height - z_now) / max(speed, 1e-3)
        return height, (self._hl_yaw if use_current else yaw), duration, group

    def _plan_vertical(
        self, height: float, yaw: float, duration: float, t_s: float, state: PlanState
    ) -> None:
        start = self._start_point()
        goal = start.pos.copy()
        goal[2] = height
        goal[3] = shortest_yaw_goal(self._hl_yaw, yaw)
        # Take-off and landing start at rest from the last setpoint (planner.c).
        rest = TrajectoryPoint(start.pos, np.zeros(4), np.zeros(4))
        self.planner.plan(rest, goal, duration, t_s, state=state)

    def _high_level_tick(self, t_s: float, est: OnboardEstimate) -> None:
        planner = self.planner
        goal = planner.current_goal(t_s)
        if planner.state in (PlanState.DISABLED, PlanState.IDLE):
            self._hl_pos = np.array([est.x_m, est.y_m, est.z_m])
            self._hl_vel = np.array([est.vx_mps, est.vy_mps, est.vz_mps])
            self._hl_acc = np.zeros(3)
            self._hl_yaw = est.yaw_rad
            if planner.state == PlanState.IDLE:
                self.commander.offer(NULL_SETPOINT, PRIORITY_HIGHLEVEL, t_s)
            return
        if goal is None:
            planner.disable()
            return
        if not (np.all(np.isfinite(goal.pos)) and np.all(np.isfinite(goal.vel))):
            # An uploaded trajectory that evaluates to NaN (or, in the simulator, inf): the
            # firmware disables the planner on an invalid evaluation.
            self.setpoints_dropped += 1
            planner.disable()
            return
        self._hl_pos, self._hl_vel, self._hl_acc = goal.pos[:3], goal.vel[:3], goal.acc[:3]
        self._hl_yaw = float(goal.pos[3])
        setpoint = Setpoint(
            mode_xy=Mode.ABS,
            mode_z=Mode.ABS,
            mode_yaw=Mode.ABS,
            x_m=float(goal.pos[0]),
            y_m=float(goal.pos[1]),
            z_m=float(goal.pos[2]),
            vx_mps=float(goal.vel[0]),
            vy_mps=float(goal.vel[1]),
            vz_mps=float(goal.vel[2]),
            yaw_deg=math.degrees(float(goal.pos[3])),
        )
        self.commander.offer(setpoint, PRIORITY_HIGHLEVEL, t_s)

    @property
    def high_level_active(self) -> bool:
        return self.planner.state in (PlanState.FLYING, PlanState.LANDING)

    def info_bits(self) -> int:
        return self.supervisor.info(
            hl_active=self.high_level_active,
            hl_finished=self.planner.is_finished(self.t_s),
            hl_disabled=self.planner.state == PlanState.DISABLED,
        )

    # -- the stabilizer loop -------------------------------------------------------------------

    def step(self, t_s: float, status: VehicleStatus) -> tuple[Setpoint, bool]:
        """One stabilizer iteration: the setpoint to fly and whether the motors may run."""
        self.t_s = t_s
        self._last_estimate = status.estimate
        sup = self.supervisor
        can_fly = sup.can_fly
        if not can_fly and self.planner.state not in (PlanState.DISABLED, PlanState.IDLE):
            self.planner.stop()
        self._hl_blocked = not can_fly
        if can_fly:
            self._high_level_tick(t_s, status.estimate)
        setpoint = self.commander.setpoint if can_fly else NULL_SETPOINT
        estop = self._emergency_stop or self.params.get("stabilizer.stop") != 0.0
        if self._estop_watchdog_t is not None:
            estop |= t_s > self._estop_watchdog_t + _EMERGENCY_STOP_WATCHDOG_S
        sup.update(
            SupervisorInputs(
                t_s=t_s,
                setpoint_age_s=t_s - self.commander.timestamp_s,
                motors_running=status.motors_running,
                tilted=status.tilted,
                emergency_stop=estop,
            )
        )
        if sup.level_out:
            setpoint = setpoint.levelled_out()
        elif sup.state not in (
            SupervisorState.ARMING,
            SupervisorState.READY_TO_FLY,
            SupervisorState.LANDED,
            SupervisorState.FLYING,
        ):
            setpoint = NULL_SETPOINT
        self.power.update(
            t_s,
            status.battery_v,
            self.params.get("pm.lowVoltage"),
            self.params.get("pm.criticalLowVoltage"),
            input_powered=status.charger_powered,
            charging=status.charging,
        )
        self.active_setpoint = setpoint
        return setpoint, sup.motors_allowed
