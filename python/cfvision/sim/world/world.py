"""The simulated world: vehicle, on-board firmware and faults, stepped at a fixed internal rate
with explicit simulated time. No sockets and no wall clock, so the real-time driver
(`drivers.simulator.Simulator`) and a lockstep runner step the same object.

Ground truth lives here too: the true pose (and a short history of it for the camera, which
renders the past), touchdowns, crashes and the landing error. So does where the marker stand
is (`stand_offset`): the camera draws it, the vehicle collides with it and the landing is
graded against it at that one place.
"""

from __future__ import annotations

import math
import threading
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from cfvision.frames import wrap_angle
from cfvision.sim.faults import FaultSchedule
from cfvision.sim.firmware.firmware import Firmware, VehicleStatus, battery_level_percent
from cfvision.sim.physics.battery import Battery
from cfvision.sim.physics.charger import Charger
from cfvision.sim.physics.vehicle import G_MPS2, Touchdown, TruePose, Vehicle
from cfvision.sim.physics.wind import Wind
from cfvision.sim.stand import StandOffset, stand_offset
from cfvision.sim.wire.crtp import CrtpPacket
from cfvision.sim.wire.params import ParamStore
from cfvision.sim.wire.setpoint import Mode
from cfvision.sim.world.scenario import Scenario

# How much true-pose history to keep for renderers that look into the past (video latency,
# motion blur).
# Long enough for the slowest response the fidelity table measures (the height step, 5 s).
POSE_HISTORY_S = 8.0
# pm.vbat is the terminal voltage through the firmware's light filtering.
_VBAT_TAU_S = 0.05
# The wind's turbulence draws from a stream of its own (seed, this tag): turning it on leaves
# the vehicle's sensor noise as it was.
_WIND_STREAM = 0x57494E44


@dataclass(frozen=True)
class LandingError:
    """Where the vehicle came to rest relative to a target spot, in W (metres), and its yaw
    relative to facing the marker (docs/frames.md: 0 when the body x axis points at -x_M; on a
    floor marker 0 when it runs along x_M)."""

    dx_m: float
    dy_m: float
    yaw_rel_rad: float

    @property
    def distance_m(self) -> float:
        return math.hypot(self.dx_m, self.dy_m)


class World:
    def __init__(self, scenario: Scenario | None = None, seed: int = 0) -> None:
        self.scenario = scenario if scenario is not None else Scenario()
        self.seed = seed
        self.dt_s = 1.0 / self.scenario.physics_rate_hz
        self.faults: FaultSchedule = self.scenario.fault_schedule()
        self.params = ParamStore()
        self.firmware = Firmware(self.params)
        self.battery = Battery(self.scenario.battery)
        pad = self.scenario.charger
        self.charger = Charger(pad) if pad.enabled else None
        self.battery.charger = self.charger
        self.pad_xy_m = pad.pad_xy_m(math.radians(self.scenario.marker.yaw_deg))
        start = self.scenario.start
        self.vehicle = Vehicle(
            self.scenario.vehicle,
            self.scenario.geometry(),
            x_m=start.x_m,
            y_m=start.y_m,
            yaw_rad=math.radians(start.yaw_deg),
            dt_s=self.dt_s,
            rng=np.random.default_rng(seed),
            battery=self.battery,
        )
        self.wind = Wind(
            self.scenario.wind, np.random.default_rng(np.random.SeedSequence([seed, _WIND_STREAM]))
        )
        self.wind_mps = self.wind.velocity_mps()  # truth: the air at the vehicle, gusts included
        self._geometry = self.vehicle.geometry  # with the stand at home
        self._stand_placed = self.stand_offset(0.0)
        if not self._stand_placed.still:
            self.vehicle.geometry = self._geometry.with_stand_at(self._stand_placed)
        self.t_s = 0.0
        self._steps = 0
        self.vbat_v = self.battery.voltage_v
        self.lock = threading.RLock()
        self._history: deque[TruePose] = deque(maxlen=int(POSE_HISTORY_S / self.dt_s) + 1)
        self._history.append(self.vehicle.truth(0.0))

    # -- stepping -------------------------------------------------------------------------------

    def step(self) -> None:
        """One physics step of `dt_s`."""
        with self.lock:
            self._steps += 1
            t = self._steps * self.dt_s
            vehicle, firmware = self.vehicle, self.firmware
            reset = firmware.take_reset_request()
            if reset is not None:
                vehicle.reset_estimator(*reset)
            sag = self.faults.active("battery_sag", t)
            self.battery.extra_sag_v = sag.param("volts") if sag is not None else 0.0
            charger = self.charger
            self.battery.input_powered = self._rests_on_pad()
            status = VehicleStatus(
                estimate=vehicle.estimate,
                motors_running=vehicle.motor_command > 0.0,
                tilted=vehicle.tumbled,
                battery_v=self.vbat_v,
                charger_powered=charger is not None and charger.powered,
                charging=charger is not None and charger.charging,
            )
            setpoint, motors_allowed = firmware.step(t, status)
            self._place_stand(t)
            wx, wy, wz = self.wind.step(self.dt_s)
            gust = self.faults.active("gust", t)
            if gust is not None:
                wx += gust.param("vx_mps")
                wy += gust.param("vy_mps")
                wz += gust.param("vz_mps")
            self.wind_mps = (wx, wy, wz)
            vehicle.step(setpoint, motors_allowed, t, wind_mps=self.wind_mps)
            k = self.dt_s / (_VBAT_TAU_S + self.dt_s)
            self.vbat_v += k * (self.battery.voltage_v - self.vbat_v)
            self.t_s = t
            self._history.append(vehicle.truth(t))

    def _rests_on_pad(self) -> bool:
        """The pad powers the deck: on the ground within its tolerance, motors off."""
        if self.charger is None or self.vehicle.motor_command > 0.0:
            return False
        pose = self._history[-1]
        return pose.on_ground and self.pad_distance_m() <= self.charger.config.tolerance_m

    def pad_distance_m(self) -> float:
        """Ground truth: the vehicle's centre from the pad centre, horizontally."""
        with self.lock:
            pose = self._history[-1]
            return math.hypot(pose.x_m - self.pad_xy_m[0], pose.y_m - self.pad_xy_m[1])

    def stand_offset(self, t_s: float) -> StandOffset:
        """Where the marker stand is at `t_s`: moved along the scenario's path and by any
        `marker_moved` fault (STILL: at home, W's origin)."""
        return stand_offset(self.scenario.marker.path, self.faults, t_s)

    def _place_stand(self, t_s: float) -> None:
        offset = self.stand_offset(t_s)
        if offset != self._stand_placed:
            self._stand_placed = offset
            self.vehicle.geometry = self._geometry.with_stand_at(offset)

    def advance_to(self, t_s: float) -> None:
        """Steps until the next step would pass `t_s` (time never goes back)."""
        with self.lock:
            while (self._steps + 1) * self.dt_s <= t_s + 1e-12:
                self.step()

    def run_for(self, duration_s: float) -> None:
        self.advance_to(self.t_s + duration_s)

    # -- the link side (protocol.Onboard) ---------------------------------------------------------

    def handle_command(self, packet: CrtpPacket, now_s: float) -> list[CrtpPacket]:
        with self.lock:
            return self.firmware.handle_command(packet, now_s)

    def telemetry(self) -> Mapping[str, float]:
        """Every log variable of the TOC, as the firmware would log it now."""
        with self.lock:
            return self._telemetry()

    def _telemetry(self) -> dict[str, float]:
        v, fw, est = self.vehicle, self.firmware, self.vehicle.estimate
        roll_deg, pitch_deg = math.degrees(v.roll), -math.degrees(v.pitch)  # firmware: nose-up +
        yaw_deg = math.degrees(est.yaw_rad)
        c, s = math.cos(est.yaw_rad), math.sin(est.yaw_rad)
        fbx, fby, fbz = v.specific_force_body
        sp = fw.active_setpoint
        info = fw.info_bits()
        sup = fw.supervisor
        values = {
            "stabilizer.roll": roll_deg,
            "stabilizer.pitch": pitch_deg,
            "stabilizer.yaw": yaw_deg,
            "stabilizer.thrust": v.motor_command,
            "stateEstimate.x": est.x_m,
            "stateEstimate.y": est.y_m,
            "stateEstimate.z": est.z_m,
            "stateEstimate.vx": est.vx_mps,
            "stateEstimate.vy": est.vy_mps,
            "stateEstimate.vz": est.vz_mps,
            "stateEstimate.ax": (c * fbx - s * fby) / G_MPS2,
            "stateEstimate.ay": (s * fbx + c * fby) / G_MPS2,
            "stateEstimate.az": fbz / G_MPS2 - 1.0 if not v.on_ground else 0.0,
            "stateEstimate.roll": roll_deg,
            "stateEstimate.pitch": pitch_deg,
            "stateEstimate.yaw": yaw_deg,
            "kalman.stateX": est.x_m,
            "kalman.stateY": est.y_m,
            "kalman.stateZ": est.z_m,
            "kalman.statePX": c * est.vx_mps + s * est.vy_mps,
            "kalman.statePY": -s * est.vx_mps + c * est.vy_mps,
            "kalman.statePZ": est.vz_mps,
            "ctrltarget.x": sp.x_m if sp.mode_xy == Mode.ABS else 0.0,
            "ctrltarget.y": sp.y_m if sp.mode_xy == Mode.ABS else 0.0,
            "ctrltarget.z": sp.z_m if sp.mode_z == Mode.ABS else 0.0,
            "ctrltarget.vx": sp.vx_mps,
            "ctrltarget.vy": sp.vy_mps,
            "ctrltarget.vz": sp.vz_mps,
            "ctrltarget.yaw": sp.yaw_deg if sp.mode_yaw == Mode.ABS else sp.yaw_rate_deg_s,
            "range.zrange": v.range_m * 1000.0,
            "acc.x": fbx / G_MPS2,
            "acc.y": fby / G_MPS2,
            "acc.z": fbz / G_MPS2,
            "gyro.x": math.degrees(v.roll_rate),
            "gyro.y": math.degrees(v.pitch_rate),
            "gyro.z": math.degrees(v.yaw_rate),
            "pm.vbat": self.vbat_v,
            "pm.vbatMV": self.vbat_v * 1000.0,
            "pm.batteryLevel": float(battery_level_percent(self.vbat_v)),
            "pm.state": float(fw.power.state),
            "pm.chargeCurrent": 0.0 if self.charger is None else self.charger.current_now_a,
            "supervisor.info": float(info),
            "sys.canfly": float(sup.can_fly),
            "sys.isFlying": float(sup.is_flying),
            "sys.isTumbled": float(sup.is_tumbled),
        }
        return values

    # -- ground truth ---------------------------------------------------------------------------

    def truth(self) -> TruePose:
        with self.lock:
            return self._history[-1]

    def pose_at(self, t_s: float) -> TruePose:
        """The true pose at simulated time `t_s`, interpolated between physics steps; clamped
        to the history kept (the last POSE_HISTORY_S seconds)."""
        with self.lock:
            first, last = self._history[0], self._history[-1]
            if t_s <= first.t_s:
                return first
            if t_s >= last.t_s:
                return last
            # One sample per physics step: evenly spaced by dt_s.
            i = min(int((t_s - first.t_s) / self.dt_s), len(self._history) - 2)
            a, b = self._history[i], self._history[i + 1]
        return _interpolate(a, b, t_s)

    @property
    def touchdown(self) -> Touchdown | None:
        """The latest touchdown (time, position, speed), if the vehicle has touched down."""
        with self.lock:
            return self.vehicle.touchdowns[-1] if self.vehicle.touchdowns else None

    @property
    def crashed(self) -> bool:
        return self.vehicle.crashed

    @property
    def crash_reason(self) -> str:
        return self.vehicle.crash_reason

    def landing_spot(self, target_x_m: float, target_y_m: float) -> tuple[float, float]:
        """The target spot, given in the stand's home frame (W while the stand is home), in
        W where the stand was at the last touchdown (now, before any)."""
        with self.lock:
            t = self.vehicle.touchdowns[-1].t_s if self.vehicle.touchdowns else self.t_s
            return self.stand_offset(t).to_world(target_x_m, target_y_m)

    def landing_error(self, target_x_m: float, target_y_m: float) -> LandingError | None:
        """Where the vehicle rests (or last touched down) relative to the target spot (in the
        stand's home frame; graded where the stand was at touchdown); None while it has
        never touched down. The yaw is relative to facing the marker there."""
        with self.lock:
            if not self.vehicle.touchdowns:
                return None
            pose = self._history[-1]
            if not pose.on_ground:
                td = self.vehicle.touchdowns[-1]
                x, y = td.x_m, td.y_m
            else:
                x, y = pose.x_m, pose.y_m
            spot_x, spot_y = self.landing_spot(target_x_m, target_y_m)
            turned = math.radians(self.stand_offset(self.vehicle.touchdowns[-1].t_s).dyaw_deg)
            # On a floor marker the relative yaw is the yaw in W itself (docs/frames.md).
            facing = 0.0 if self.scenario.marker.on_floor else math.pi
            yaw_rel = wrap_angle(pose.yaw_rad - turned - facing)
            return LandingError(x - spot_x, y - spot_y, yaw_rel)


def _interpolate(a: TruePose, b: TruePose, t_s: float) -> TruePose:
    span = b.t_s - a.t_s
    w = 0.0 if span <= 0.0 else min(max((t_s - a.t_s) / span, 0.0), 1.0)

    def lerp(p: float, q: float) -> float:
        return p + w * (q - p)

    dyaw = wrap_angle(b.yaw_rad - a.yaw_rad)
    return TruePose(
        t_s=t_s,
        x_m=lerp(a.x_m, b.x_m),
        y_m=lerp(a.y_m, b.y_m),
        z_m=lerp(a.z_m, b.z_m),
        vx_mps=lerp(a.vx_mps, b.vx_mps),
        vy_mps=lerp(a.vy_mps, b.vy_mps),
        vz_mps=lerp(a.vz_mps, b.vz_mps),
        roll_rad=lerp(a.roll_rad, b.roll_rad),
        pitch_rad=lerp(a.pitch_rad, b.pitch_rad),
        yaw_rad=a.yaw_rad + w * dyaw,
        on_ground=a.on_ground if w < 0.5 else b.on_ground,
    )
