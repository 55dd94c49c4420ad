"""Pure-Python twin of `crates/cfcore/src/frame.rs`: one call per frame, corners -> pose
(ambiguity resolved against the filter) -> Kalman -> PID velocity command.

This is the reference path: it uses `cfvision.frames` itself for the frame conversions, the
twin's pose solver, filter and controller, so the Rust per-frame core is checked against the
same code a reader can follow step by step (docs/frames.md).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import numpy.typing as npt

from cfvision import frames
from cfvision.core.frame import FrameCoreConfig
from cfvision.core.twin import checks, noise
from cfvision.core.twin.checks import f64_array
from cfvision.core.twin.geometry import CameraModel
from cfvision.core.twin.kalman import PoseKalman
from cfvision.core.twin.lens import LensDistortion
from cfvision.core.twin.marker_set import (
    MarkerPlacement,
    read_ids,
    read_placements,
    read_quads,
    solve_views,
)
from cfvision.core.twin.pid import ANTI_WINDUP, Pid
from cfvision.core.twin.pose import select_pose

F64 = npt.NDArray[np.float64]

AXES = ("yaw_rel_rad", "lateral_m", "forward_m", "up_m")
LOOPS = ("yaw", "lateral", "forward")
_YAW, _LATERAL, _FORWARD = 0, 1, 2
# Which loops a frame runs (the Rust core's `Loops`): none (the mission is not servoing, so
# no integrator winds up), yaw and lateral (the forward gate shut), or all three.
_LOOPS_OFF, _LOOPS_NO_FORWARD, _LOOPS_ALL = "off", "no_forward", "all"


def _loops(servo: bool, enable_forward: bool) -> str:
    if not servo:
        return _LOOPS_OFF
    return _LOOPS_ALL if enable_forward else _LOOPS_NO_FORWARD


class FrameOutput:
    """The result of one frame (see _cfcore.pyi)."""

    __slots__ = (
        "_measured",
        "_pid",
        "_state",
        "accepted",
        "ambiguous",
        "forced",
        "has_measurement",
        "lost",
        "markers_used",
        "nis",
        "pose_error",
        "reprojection_error_px",
        "vx_body_mps",
        "vx_marker_mps",
        "vy_body_mps",
        "vy_marker_mps",
        "yaw_rate_rad_s",
    )

    def __init__(self) -> None:
        self.has_measurement = False
        self.accepted = False
        self.forced = False
        self.nis = math.nan
        self.ambiguous = False
        self.reprojection_error_px = math.nan
        self.markers_used = 0
        self._measured = np.full(4, math.nan)
        self._state = np.full(8, math.nan)
        self.vx_marker_mps = 0.0
        self.vy_marker_mps = 0.0
        self.vx_body_mps = 0.0
        self.vy_body_mps = 0.0
        self.yaw_rate_rad_s = 0.0
        self._pid = np.zeros((3, 4))
        self.lost = True
        self.pose_error = ""

    @property
    def measured(self) -> F64:
        return self._measured.copy()

    @property
    def state(self) -> F64:
        return self._state.copy()

    @property
    def pid(self) -> F64:
        return self._pid.copy()

    def __repr__(self) -> str:
        return (
            f"FrameOutput(has_measurement={self.has_measurement}, accepted={self.accepted}, "
            f"lost={self.lost}, vx_body_mps={self.vx_body_mps:.4f}, "
            f"vy_body_mps={self.vy_body_mps:.4f}, yaw_rate_rad_s={self.yaw_rate_rad_s:.4f})"
        )


def _positive_limit(name: str, v: float) -> float:
    if math.isnan(v) or v <= 0.0:
        raise ValueError(f"{name}: must be positive (inf = none), got {v}")
    return v


def _positive(name: str, v: float) -> float:
    if not (math.isfinite(v) and v > 0.0):
        raise ValueError(f"{name}: must be positive and finite, got {v}")
    return v


def _blamed(name: str, err: ValueError) -> ValueError:
    """The error of a step this call drives, blamed on the caller's argument (as the Rust
    core's CoreError::renamed)."""
    return ValueError(f"{name}: {err}")


# The configuration's name of each loop's PID setting (`kp` of the yaw loop is `yaw_kp`), as
# the Rust core's frame::loop_field: an error of a loop's controller names the field.
_LOOP_FIELDS = {
    "kp": "kp",
    "tracking_time_s": "kp",
    "ki": "ki",
    "kd": "kd",
    "beta": "beta",
    "derivative_tau_s": "tau_s",
}


_GAINS = ("kp", "ki", "kd", "beta", "tau_s")


def _std_dev(name: str, value: object, positive: bool) -> float:
    """As the binding's std_dev: the square (the filter's variance) must be finite too."""
    v = checks.real(name, value)
    var = v * v
    if not (math.isfinite(v) and v >= 0.0 and math.isfinite(var) and (var > 0.0 or not positive)):
        raise ValueError(
            f"{name}: must be finite and {'> 0' if positive else '>= 0'}, its square too, got {v}"
        )
    return v


def _read_config(config: object) -> dict[str, object]:
    """The attributes of a `FrameCoreConfig` (or of any object that has them), unconverted."""
    names = [f.name for f in dataclasses.fields(FrameCoreConfig)]
    try:
        return {name: getattr(config, name) for name in names}
    except AttributeError as err:
        raise TypeError(
            f"config: expected a cfvision.core.frame.FrameCoreConfig, got "
            f"{type(config).__name__} ({err})"
        ) from None


class FrameCore:
    """One call per frame; see _cfcore.pyi and cfvision.core.frame for the arguments."""

    def __init__(
        self,
        config: FrameCoreConfig,
        *,
        camera_matrix: F64,
        dist_coeffs: F64,
        marker_length_m: float,
        lens_model: str | None = None,
    ) -> None:
        # Conversions first, in the binding's order (py/frame_config.rs), then ranges (as
        # the Rust constructor).
        K = f64_array("camera_matrix", camera_matrix, (3, 3)).copy()
        lens = LensDistortion.from_coeffs(dist_coeffs, lens_model)
        dist = lens.dist_coeffs
        marker_length_m = checks.real("marker_length_m", marker_length_m)
        c = _read_config(config)
        t_B_C = np.array([checks.finite(k, c[k]) for k in ("t_B_C_x_m", "t_B_C_y_m", "t_B_C_z_m")])
        accel = [
            "yaw_accel_std_rad_s2",
            "lateral_accel_std_mps2",
            "forward_accel_std_mps2",
            "up_accel_std_mps2",
        ]
        meas = ["yaw_meas_std_rad", "lateral_meas_std_m", "forward_meas_std_m", "up_meas_std_m"]
        q = np.array([_std_dev(k, c[k], positive=False) for k in accel]) ** 2
        r = np.array([_std_dev(k, c[k], positive=True) for k in meas]) ** 2
        per_loop = [
            {g: checks.real(f"{loop}_{g}", c[f"{loop}_{g}"]) for g in _GAINS} for loop in LOOPS
        ]
        gains = {g: np.array([loop[g] for loop in per_loop]) for g in _GAINS}
        standoff_m = checks.real("standoff_m", c["standoff_m"])
        pitch = checks.real("mount_pitch_up_rad", c["mount_pitch_up_rad"])
        ratio = checks.real("ambiguity_ratio", c["ambiguity_ratio"])
        gate_nis = checks.real("gate_nis", c["gate_nis"])
        max_rejections = checks.count("max_rejections", c["max_rejections"])
        decay_alpha = checks.real("decay_alpha", c["decay_alpha"])
        n_max = checks.count("n_max", c["n_max"])
        initial_var = checks.real("initial_var", c["initial_var"])
        anti_windup = checks.string("anti_windup", c["anti_windup"])
        if anti_windup not in ANTI_WINDUP:
            raise ValueError(
                f"anti_windup: expected 'clamp' or 'back_calculation', got '{anti_windup}'"
            )
        geometry_name = checks.string("marker_geometry", c["marker_geometry"])
        if geometry_name not in frames.MARKER_GEOMETRIES:
            raise ValueError(f"marker_geometry: expected 'wall' or 'floor', got '{geometry_name}'")
        self._geometry = frames.marker_geometry(geometry_name)
        meas_noise_model = checks.string("meas_noise_model", c["meas_noise_model"])
        if meas_noise_model not in noise.MODELS:
            raise ValueError(
                f"meas_noise_model: expected 'constant' or 'distance', got '{meas_noise_model}'"
            )
        self._meas_noise_model = meas_noise_model
        self._meas_var = r
        max_speed_mps = checks.real("max_speed_mps", c["max_speed_mps"])
        max_yaw_rate_rad_s = checks.real("max_yaw_rate_rad_s", c["max_yaw_rate_rad_s"])
        max_accel_mps2 = checks.real("max_accel_mps2", c["max_accel_mps2"])
        max_yaw_accel_rad_s2 = checks.real("max_yaw_accel_rad_s2", c["max_yaw_accel_rad_s2"])
        i_max_speed = checks.real("integrate_max_speed_mps", c["integrate_max_speed_mps"])
        CameraModel.from_arrays(
            K, dist, lens.model
        )  # validates the intrinsics as the Rust core does
        marker_length_m = _positive("marker_length_m", marker_length_m)
        standoff_m = _positive("standoff_m", standoff_m)
        if not (math.isfinite(pitch) and -math.pi / 2 <= pitch <= math.pi / 2):
            raise ValueError(
                f"mount_pitch_up_rad: must be in [{-math.pi / 2}, {math.pi / 2}], got {pitch}"
            )
        if not (math.isfinite(ratio) and 0.0 <= ratio <= 1.0):
            raise ValueError(f"ambiguity_ratio: must be in [0, 1], got {ratio}")
        max_speed_mps = _positive("max_speed_mps", max_speed_mps)
        max_yaw_rate_rad_s = _positive("max_yaw_rate_rad_s", max_yaw_rate_rad_s)
        max_accel_mps2 = _positive_limit("max_accel_mps2", max_accel_mps2)
        max_yaw_accel_rad_s2 = _positive_limit("max_yaw_accel_rad_s2", max_yaw_accel_rad_s2)
        self._i_max_speed = _positive_limit("integrate_max_speed_mps", i_max_speed)
        bad = np.flatnonzero(~(r > 0.0))
        if bad.size:
            # A zero measurement variance would let S become singular after one update.
            raise ValueError(f"meas_noise: must be > 0, element {bad[0]} is {r[bad[0]]}")
        self._kalman = PoseKalman(
            4,
            list(q),
            list(r),
            [True, False, False, False],
            gate_nis=gate_nis,
            max_rejections=max_rejections,
            decay_alpha=decay_alpha,
            n_max=n_max,
            initial_var=initial_var,
        )
        limits = (
            (max_yaw_rate_rad_s, max_yaw_accel_rad_s2),
            (max_speed_mps, max_accel_mps2),
            (max_speed_mps, max_accel_mps2),
        )
        self._pids = []
        for i, loop in enumerate(LOOPS):
            try:
                pid = Pid(
                    kp=float(gains["kp"][i]),
                    ki=float(gains["ki"][i]),
                    kd=float(gains["kd"][i]),
                    beta=float(gains["beta"][i]),
                    derivative_tau_s=float(gains["tau_s"][i]),
                    output_min=-limits[i][0],
                    output_max=limits[i][0],
                    rate_limit=limits[i][1],
                    anti_windup=anti_windup,
                )
            except ValueError as err:
                name, _, reason = str(err).partition(": ")
                if name not in _LOOP_FIELDS:
                    raise
                raise ValueError(f"{loop}_{_LOOP_FIELDS[name]}: {reason}") from None
            self._pids.append(pid)
        self._mount = frames.CameraMount(
            pitch_up_rad=pitch, t_B_C=(float(t_B_C[0]), float(t_B_C[1]), float(t_B_C[2]))
        )
        self._K, self._dist, self._length = K, dist, marker_length_m
        self._lens_model = lens.model
        self._standoff, self._ratio, self._max_speed = standoff_m, ratio, max_speed_mps
        self._config = config
        # The target's id is not the core's concern: it only names a marker in messages.
        self._target = MarkerPlacement.target(-1, marker_length_m)
        self._marker_map: list[MarkerPlacement] = []
        self._last_capture_s: float | None = None
        self._last_now_s: float | None = None

    @property
    def config(self) -> FrameCoreConfig:
        return self._config

    @property
    def marker_ids(self) -> list[int]:
        return [p.marker_id for p in self._marker_map]

    def set_standoff(self, standoff_m: float) -> None:
        self._standoff = _positive("standoff_m", checks.real("standoff_m", standoff_m))

    @property
    def standoff_m(self) -> float:
        return self._standoff

    def set_marker_map(
        self, ids: object, half_lengths: object, rotations: object, translations: object
    ) -> None:
        places = read_placements(ids, half_lengths, rotations, translations)
        for i, p in enumerate(places):
            p.check()
            if any(q.marker_id == p.marker_id for q in places[:i]):
                raise ValueError(f"ids: marker {p.marker_id} appears twice in the map")
        self._marker_map = places

    def reset(self) -> None:
        self._kalman.reset()
        for pid in self._pids:
            pid.reset()
        self._last_capture_s = None
        self._last_now_s = None

    def _check_times(self, t_cap: float, t_now: float) -> None:
        if not math.isfinite(t_cap):
            raise ValueError(f"t_capture_s: must be finite, element 0 is {t_cap}")
        if not math.isfinite(t_now):
            raise ValueError(f"t_now_s: must be finite, element 0 is {t_now}")
        if t_now < t_cap:
            raise ValueError(f"t_now_s: must not precede t_capture_s, got {t_now} < {t_cap}")
        if self._last_capture_s is not None and t_cap <= self._last_capture_s:
            raise ValueError(
                f"t_capture_s: must increase from frame to frame, got {t_cap} after "
                f"{self._last_capture_s}"
            )
        if self._last_now_s is not None and t_now <= self._last_now_s:
            raise ValueError(
                f"t_now_s: must increase from frame to frame, got {t_now} after {self._last_now_s}"
            )

    def _measure(
        self, views: list[tuple[MarkerPlacement, F64]], tracking: bool
    ) -> tuple[F64, bool, float, int]:
        cam = CameraModel.from_arrays(self._K, self._dist, self._lens_model)
        marker_set = solve_views(views, cam)
        solutions = marker_set.solutions
        reference = None
        if tracking:
            # The marker pose a level body at the predicted relative yaw would see.
            yaw_rel = float(self._kalman.x[2 * _YAW])
            reference = frames.expected_marker_rotation(yaw_rel, self._mount, self._geometry)
        index, ambiguous = select_pose(solutions, reference, self._ratio)
        chosen = solutions[index]
        rel = frames.relative_pose_from_marker_pose(
            chosen.rotation, chosen.tvec, self._mount, self._geometry
        )
        z = rel.as_measurement()
        checks.finite_result("corners_px", "relative pose", z)
        return z, ambiguous, chosen.reprojection_error_px, marker_set.markers_used

    def process(
        self,
        corners_px: F64 | None,
        t_capture_s: float,
        t_now_s: float,
        enable_forward: bool | None = True,
        *,
        servo: bool | None = True,
    ) -> FrameOutput:
        corners = None if corners_px is None else f64_array("corners_px", corners_px, (4, 2))
        t_cap = checks.real("t_capture_s", t_capture_s)
        t_now = checks.real("t_now_s", t_now_s)
        forward = checks.or_default("enable_forward", enable_forward, True, checks.boolean)
        loops = _loops(checks.or_default("servo", servo, True, checks.boolean), forward)
        views = [] if corners is None else [(self._target, corners)]
        return self._process_views(views, t_cap, t_now, loops)

    def process_markers(
        self,
        ids: object,
        corners_px: F64,
        t_capture_s: float,
        t_now_s: float,
        enable_forward: bool | None = True,
        *,
        servo: bool | None = True,
    ) -> FrameOutput:
        id_list = read_ids("ids", ids)
        quads = read_quads("corners_px", corners_px, len(id_list))
        t_cap = checks.real("t_capture_s", t_capture_s)
        t_now = checks.real("t_now_s", t_now_s)
        forward = checks.or_default("enable_forward", enable_forward, True, checks.boolean)
        loops = _loops(checks.or_default("servo", servo, True, checks.boolean), forward)
        for i, marker_id in enumerate(id_list):
            if marker_id in id_list[:i]:
                raise ValueError(f"ids: marker {marker_id} is observed twice")
        placed = {p.marker_id: p for p in self._marker_map}
        views = [
            (placed[marker_id], q)
            for marker_id, q in zip(id_list, quads, strict=True)
            if marker_id in placed
        ]
        return self._process_views(views, t_cap, t_now, loops)

    def _process_views(
        self, views: list[tuple[MarkerPlacement, F64]], t_cap: float, t_now: float, loops: str
    ) -> FrameOutput:
        self._check_times(t_cap, t_now)
        # On error nothing changes, as in the Rust core (finite times can still overflow the
        # filter or a loop; the error then names the time that drove it there).
        saved = [_state_of(o) for o in (self._kalman, *self._pids, self)]
        try:
            return self._process_steps(views, t_cap, t_now, loops)
        except ValueError:
            for o, state in zip((self._kalman, *self._pids, self), saved, strict=True):
                vars(o).update(state)
            raise

    def _process_steps(
        self,
        views: list[tuple[MarkerPlacement, F64]],
        t_cap: float,
        t_now: float,
        loops: str,
    ) -> FrameOutput:
        kf = self._kalman
        if self._last_capture_s is not None and kf.initialized:
            try:
                kf.predict(t_cap - self._last_capture_s)
            except ValueError as err:
                raise _blamed("t_capture_s", err) from None
        tracking = kf.initialized and not kf.lost
        out = FrameOutput()
        measurement = None
        if views:
            try:
                measurement = self._measure(views, tracking)
            except ValueError as err:
                out.pose_error = str(err)
        if measurement is not None:
            z, ambiguous, error_px, used = measurement
            out.has_measurement = True
            out.ambiguous = ambiguous
            out.reprojection_error_px = error_px
            out.markers_used = used
            out._measured = z
            if tracking:
                cov = noise.measurement_covariance(
                    self._meas_noise_model, self._meas_var, z, self._geometry.name
                )
                try:
                    res = kf._update_with_noise(z, None, cov)
                except ValueError as err:
                    raise _blamed("corners_px", err) from None
                out.accepted, out.forced, out.nis = res.accepted, res.forced, res.nis
            else:
                # First sight, or re-acquired after being lost: start from the measurement.
                try:
                    kf.reset(z)
                except ValueError as err:
                    raise _blamed("corners_px", err) from None
                out.accepted = True
        elif kf.initialized:
            kf.mark_missed()
        self._last_capture_s, self._last_now_s = t_cap, t_now
        out.lost = not kf.initialized or kf.lost
        if kf.initialized:
            try:
                out._state = kf.predicted_state(t_now - t_cap)
            except ValueError as err:
                raise _blamed("t_now_s", err) from None
        if out.lost:
            # No estimate to servo on: command nothing and start the loops afresh later.
            for pid in self._pids:
                pid.reset()
            return out
        try:
            self._control(out, t_now, loops)
        except ValueError as err:
            raise _blamed("t_now_s", err) from None
        return out

    def _control(self, out: FrameOutput, t_now: float, loops: str) -> None:
        state = out._state
        yaw_rel = float(state[2 * _YAW])
        lateral = float(state[2 * _LATERAL])
        forward = float(state[2 * _FORWARD])
        yaw_pid, lateral_pid, forward_pid = self._pids
        if loops == _LOOPS_OFF:
            for pid, measurement in zip(self._pids, (yaw_rel, lateral, forward), strict=True):
                pid.hold(measurement, t_now)
            return  # out's commands and PID rows stay the zeros they start as
        enable_forward = loops == _LOOPS_ALL
        yaw_rate = yaw_pid.step(0.0, yaw_rel, t_now)
        rel_speed = math.hypot(float(state[2 * _FORWARD + 1]), float(state[2 * _LATERAL + 1]))
        integrate = rel_speed <= self._i_max_speed
        vy_m = lateral_pid.step(0.0, lateral, t_now, integrate=integrate)
        if enable_forward:
            # Over a floor marker the forward setpoint is its centre; the stand-off is the
            # wall's.
            setpoint = self._standoff if self._geometry is frames.WALL else 0.0
            vx_m = forward_pid.step(setpoint, forward, t_now, integrate=integrate)
        else:
            forward_pid.hold(forward, t_now)
            vx_m = 0.0
        speed = math.hypot(vx_m, vy_m)
        scale = self._max_speed / speed if speed > self._max_speed else 1.0
        vx_m, vy_m = vx_m * scale, vy_m * scale
        out.vx_marker_mps, out.vy_marker_mps = vx_m, vy_m
        out.vx_body_mps, out.vy_body_mps = frames.body_velocity_from_marker_velocity(
            vx_m, vy_m, yaw_rel, self._geometry
        )
        out.yaw_rate_rad_s = yaw_rate
        out._pid = np.array([pid.components for pid in self._pids])


def _state_of(obj: object) -> dict[str, object]:
    """An object's attributes, arrays copied: what `process` puts back after a failed frame
    (cheaper than a deepcopy of the filter and loops every frame)."""
    return {k: v.copy() if isinstance(v, np.ndarray) else v for k, v in vars(obj).items()}
