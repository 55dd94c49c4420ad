"""Adapters from the real detector and per-frame core to the runner's Protocols.

`VisionDetector` wraps `vision.detector.MarkerDetector` (OpenCV candidates, ROI tracking,
sub-pixel refinement) and reports the target marker and, with a marker map
(`marker.map_file`), the map's other markers. `FrameCoreAdapter` wraps the
per-frame core of either backend (`cfvision.core.frame.make_frame_core`) and turns its
`FrameOutput` into the runner's `CoreResult`.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, Protocol

import numpy as np
import numpy.typing as npt

from cfvision.mission.config import MissionConfig, load_marker_map
from cfvision.mission.pipeline import CoreResult, Measured, Sighting
from cfvision.mission.route import Leg
from cfvision.mission.states import Estimate
from cfvision.vision.calibration import CameraCalibration

if TYPE_CHECKING:
    from cfvision.core.frame import FrameCoreConfig
    from cfvision.vision.marker_map import MarkerMap

F64 = npt.NDArray[np.float64]
U8 = npt.NDArray[np.uint8]

# FrameOutput.state order: (yaw, yaw rate, lateral, lateral rate, forward, forward rate, up,
# up rate), the filter's axes in docs/frames.md order.
YAW, LATERAL, FORWARD, UP = 0, 1, 2, 3
PID_LOOPS = ("yaw", "lateral", "forward")


class VisionDetector:
    """The target marker in a gray frame (and the map's others), or None."""

    def __init__(self, config: MissionConfig, calibration: CameraCalibration, backend: str) -> None:
        from cfvision.vision.detector import MarkerDetector

        self.marker_id = config.marker.id
        mapped = load_marker_map(config.marker)
        self._all_ids = frozenset(mapped.ids if mapped is not None else ())
        self.map_ids = self._all_ids - {self.marker_id}
        self._detector = MarkerDetector(
            config.marker.dictionary,  # DICT_ prefix and case are the detector's concern
            config.marker.length_m,
            calibration,
            backend,
            target_id=config.marker.id,
            also_ids=self.map_ids,
        )
        self._last_centre: F64 | None = None

    def retarget(self, leg: Leg) -> None:
        """A route's next leg: its marker is the target, the map's others come along. The
        same detector goes on (its tracks of the markers in view are kept)."""
        self.marker_id = leg.marker_id
        self.map_ids = self._all_ids - {leg.marker_id}
        self._detector.target_id = leg.marker_id
        self._detector.also_ids = self.map_ids
        self._detector.search_without_target = True
        self._last_centre = None

    def locate(self, gray: U8) -> Sighting | None:
        """The target marker; of several with its id, the one nearest where the last one
        flown to was (the filter's prediction in the image), else the largest. The map's
        other markers come along (of several with one id, the largest); with only those in
        view the sighting has no target corners."""
        found = self._detector.detect(gray)
        dets = [d for d in found if d.id == self.marker_id]
        others: dict[int, tuple[float, F64]] = {}
        for d in found:
            if d.id in self.map_ids and d.side_px > others.get(d.id, (-1.0, None))[0]:
                others[d.id] = (d.side_px, np.asarray(d.corners, dtype=np.float64))
        seen = tuple((i, c) for i, (_, c) in sorted(others.items()))
        if not dets:
            return Sighting(None, others=seen) if seen else None
        if self._last_centre is not None:
            last = self._last_centre
            det = min(dets, key=lambda d: float(np.linalg.norm(d.corners.mean(axis=0) - last)))
        else:
            det = max(dets, key=lambda d: d.side_px)
        self._last_centre = det.corners.mean(axis=0)
        q = det.quality
        rms = max(q.edge_rms_px) if q.refined else math.nan
        centre = (float(self._last_centre[0]), float(self._last_centre[1]))
        corners = np.asarray(det.corners, dtype=np.float64)
        return Sighting(corners, rms, len(dets), centre, seen)


class CoreOutput(Protocol):
    """What one frame of either backend's FrameCore returns (`FrameOutput` in _cfcore.pyi
    and core.twin.frame), as far as the runner reads it."""

    @property
    def has_measurement(self) -> bool: ...
    @property
    def accepted(self) -> bool: ...
    @property
    def lost(self) -> bool: ...
    @property
    def ambiguous(self) -> bool: ...
    @property
    def nis(self) -> float: ...
    @property
    def reprojection_error_px(self) -> float: ...
    @property
    def markers_used(self) -> int: ...
    @property
    def measured(self) -> F64: ...
    @property
    def state(self) -> F64: ...
    @property
    def pid(self) -> F64: ...
    @property
    def vx_body_mps(self) -> float: ...
    @property
    def vy_body_mps(self) -> float: ...
    @property
    def yaw_rate_rad_s(self) -> float: ...


def frame_core_config(config: MissionConfig) -> FrameCoreConfig:
    """FrameCoreConfig from the mission config: every `[control]` key passed through
    unchanged; the core servos to where the blind stretch begins (stand-off + blind_final)."""
    from cfvision.core.frame import FrameCoreConfig

    values = {**config.control, "standoff_m": config.approach.vision_standoff_m}
    if config.precland.enabled:
        values["marker_geometry"] = "floor"  # the precision landing's marker lies on the floor
    return FrameCoreConfig(**values)


class FrameCoreAdapter:
    """`Core` over the per-frame core of one backend."""

    def __init__(self, config: MissionConfig, calibration: CameraCalibration, backend: str) -> None:
        from cfvision.core.frame import make_frame_core

        self.backend = backend
        self.core_config = frame_core_config(config)
        self._make = lambda core_config, length_m: make_frame_core(
            core_config,
            backend,
            camera_matrix=np.asarray(calibration.camera_matrix, dtype=np.float64),
            dist_coeffs=np.asarray(calibration.dist_coeffs, dtype=np.float64),
            marker_length_m=length_m,
            lens_model=calibration.model,
        )
        self._core = self._make(self.core_config, config.marker.length_m)
        self.marker_id = config.marker.id
        self._marker_length_m = config.marker.length_m
        self._lateral_m = 0.0
        mapped = load_marker_map(config.marker)
        self.uses_map = mapped is not None
        self._map = mapped
        if mapped is not None:
            self._set_map(mapped, 0.0)

    def reset(self) -> None:
        """A fresh core: filter and loops as at the start (a new mission cycle), on the
        target it flies to now."""
        self._core = self._make(self.core_config, self._marker_length_m)
        if self._map is not None:
            self._set_map(self._map, self._lateral_m)

    def _set_map(self, mapped: MarkerMap, lateral_m: float) -> None:
        """The map (relative to the target) in the core, its frame moved `lateral_m` along
        the target's y of M (x of O, docs/frames.md): the core's lateral setpoint 0 is then
        that offset from the marker's axis."""
        ms = mapped.markers
        shift = np.array([lateral_m, 0.0, 0.0])
        self._core.set_marker_map(
            [m.marker_id for m in ms],
            np.array([m.length_m / 2.0 for m in ms]),
            np.array([m.R_map_O for m in ms]).reshape(-1, 3, 3),
            np.array([m.t_map_O - shift for m in ms]).reshape(-1, 3),
        )

    def retarget(self, leg: Leg) -> None:
        """A route's next leg: a fresh core (the relative pose jumps to another marker, so
        the filter and the loops start anew) servoing to the leg's stand-off, with the map
        relative to the leg's marker and shifted by its lateral offset."""
        if self._map is None:
            raise ValueError("retarget: a route needs marker.map_file")
        mapped = self._map.relative_to(leg.marker_id)
        self.core_config = dataclasses.replace(self.core_config, standoff_m=leg.servo_standoff_m)
        self._marker_length_m = mapped.marker(leg.marker_id).length_m
        self._core = self._make(self.core_config, self._marker_length_m)
        self.marker_id = leg.marker_id
        self._map = mapped
        self._lateral_m = leg.lateral_m
        self._set_map(mapped, leg.lateral_m)

    def process(
        self,
        corners_px: F64 | None,
        t_capture_s: float,
        t_now_s: float,
        enable_forward: bool,
        others: Sequence[tuple[int, F64]] = (),
        *,
        servo: bool = True,
        standoff_m: float | None = None,
    ) -> CoreResult:
        standoff = self.core_config.standoff_m if standoff_m is None else standoff_m
        if standoff != self._core.standoff_m:
            self._core.set_standoff(standoff)
        if not self.uses_map:
            out = self._core.process(corners_px, t_capture_s, t_now_s, enable_forward, servo=servo)
            return result_from_output(out)
        seen = ([(self.marker_id, corners_px)] if corners_px is not None else []) + list(others)
        quads = np.array([c for _, c in seen], dtype=np.float64).reshape(-1, 4, 2)
        out = self._core.process_markers(
            [i for i, _ in seen], quads, t_capture_s, t_now_s, enable_forward, servo=servo
        )
        return result_from_output(out)


def result_from_output(out: CoreOutput) -> CoreResult:
    """CoreResult from a FrameOutput of either backend."""
    measured = None
    if out.has_measurement:
        m = [float(v) for v in out.measured]
        measured = Measured(m[YAW], m[LATERAL], m[FORWARD], m[UP])
    pid = {
        name: (float(t[0]), float(t[1]), float(t[2]))
        for name, t in zip(PID_LOOPS, out.pid, strict=True)
    }
    x = [float(v) for v in out.state]
    estimate = None
    up_rate = 0.0
    if all(math.isfinite(v) for v in x):
        estimate = Estimate(
            yaw_rel_rad=x[2 * YAW],
            lateral_m=x[2 * LATERAL],
            forward_m=x[2 * FORWARD],
            up_m=x[2 * UP],
            yaw_rate_rad_s=x[2 * YAW + 1],
            lateral_mps=x[2 * LATERAL + 1],
            forward_mps=x[2 * FORWARD + 1],
            cmd_vx_body_mps=float(out.vx_body_mps),
            cmd_vy_body_mps=float(out.vy_body_mps),
            cmd_yaw_rate_rad_s=float(out.yaw_rate_rad_s),
            offset_forward_mps=pid["forward"][1],
            offset_lateral_mps=pid["lateral"][1],
        )
        up_rate = x[2 * UP + 1]
    return CoreResult(
        measured=measured,
        estimate=estimate,
        up_mps=up_rate,
        nis=float(out.nis),
        accepted=bool(out.accepted),
        lost=bool(out.lost),
        ambiguous=bool(out.ambiguous),
        reprojection_px=float(out.reprojection_error_px),
        markers_used=int(out.markers_used),
        pid=pid,
    )


def config_for_lens(config: MissionConfig, calibration: CameraCalibration) -> MissionConfig:
    """With `approach.blind_from_lens`, the blind stretch as the lens needs it: none (vision
    to the stand-off) when the calibration measures the marker there, face on and centred;
    the configured one when it cannot (a model that folds inside the frame), or when the file
    set it. A marker on the floor is landed on from above, without the stretch's geometry."""
    a = config.approach
    if not a.blind_from_lens:
        return config
    if "approach.blind_final_m" in config.explicit or a.blind_final_m == 0.0:
        return config
    if config.control.get("marker_geometry", "wall") != "wall":
        return config
    if not calibration.sees_square(config.marker.length_m, a.standoff_m):
        return config
    return config.replace("approach", blind_final_m=0.0)
