"""Every number the mission uses, from one TOML file with documented defaults.

The file has one table per section below (`[flight]`, `[search]`, ...). Each key has a default,
a unit in its name and an allowed range; an unknown key, a wrong type or a value out of range is
refused with a `ConfigError` that names the key (`search.yaw_rate_deg_s: ...`) before anything
flies. `[control]` is passed through to the per-frame core (`FrameCoreConfig`): its keys and
ranges are that class's, checked by building one. docs/mission-config.md is generated from
this module (`render_markdown`) and a test keeps the two equal.

Angles are in degrees in the file, as people write them (`_deg`, `_deg_s`); each has a `_rad`
(`_rad_s`) property, and the mission reads only those: its state machine works in SI units.
"""

from __future__ import annotations

import dataclasses
import inspect
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

from cfvision.config_fields import (
    check_ranged,
    documented,
    is_ranged,
    markdown_table,
    range_text,
    ranged,
)
from cfvision.config_files import MAX_FILE_BYTES, load_toml

if TYPE_CHECKING:
    from cfvision.vision.marker_map import MarkerMap

MAX_CONFIG_BYTES = MAX_FILE_BYTES

# `[control]` defaults the mission tuned in simulation where they differ from the per-frame
# core's own (cfvision.core.frame.FrameCoreConfig): the pose changes more smoothly than the
# core's generic process noise assumes, and a stiffer forward loop closes the last
# centimetres sooner. (The measurement noise is the core's distance model: far from a 20 cm
# marker its orientation, and with it the lateral offset, is the poorly measured part.) The
# forward loop integrates: a steady push (a head wind, a draft) otherwise holds it off the
# stand-off by the push's velocity over kp (0.3 m/s of wind: about 4.5 cm in the simulator);
# 0.3 against kp 1.2 keeps the loop just over-damped (the clamp anti-windup stops it
# integrating during the long saturated approach). 0.3 m/s is twice the core's cautious 0.15:
# with the integrators kept from winding up outside the servo (and in the deceleration) the
# lateral and forward loops stay well damped at it, and it takes the approach from about 10 s
# to about 6 (cfvision eval, README). Nor do the forward and lateral loops integrate while the
# vehicle moves faster than 5 cm/s relative to the marker: through the deceleration the
# forward integral wound up about 3 cm of overshoot and took 4 s to unwind it, and the
# lateral one held 1.5 cm off the axis for 2 s after a noisy far estimate; a push is met once
# the vehicle is (nearly) still.
DEFAULT_CONTROL: dict[str, float] = {
    "yaw_accel_std_rad_s2": 1.0,
    "lateral_accel_std_mps2": 0.5,
    "forward_accel_std_mps2": 0.5,
    "forward_kp": 1.2,
    "forward_ki": 0.3,
    "integrate_max_speed_mps": 0.05,
    "max_speed_mps": 0.3,
}


class ConfigError(ValueError):
    """A configuration key is unknown, of the wrong type or out of range."""


# Every numeric key is a `ranged` field; `documented` holds the string and boolean keys.
_num = _int = ranged
_str = documented


@dataclass(frozen=True)
class FlightConfig:
    """Take-off, hover and landing."""

    hover_height_m: float = _num(0.3, 0.1, 1.5, "height held by the flow deck (thesis 5.6: 0.3)")
    takeoff_duration_s: float = _num(
        1.5, 0.5, 10.0, "high-level take-off trajectory duration (0.2 m/s to the thesis's 0.3 m)"
    )
    takeoff_settle_s: float = _num(0.2, 0.0, 10.0, "hover after take-off before searching")
    land_duration_s: float = _num(2.0, 0.5, 10.0, "high-level landing trajectory duration")
    landed_height_m: float = _num(
        0.04, 0.0, 0.2, "telemetry height below which the vehicle counts as landed"
    )
    land_timeout_s: float = _num(
        3.0, 0.0, 20.0, "extra wait after the landing trajectory before the motors are stopped"
    )
    setpoint_period_s: float = _num(
        0.1, 0.01, 0.1, "longest gap between setpoints when no frame arrives (firmware watchdog)"
    )
    mission_timeout_s: float = _num(
        120.0, 5.0, 1800.0, "whole flight, take-off to landing; then land"
    )


@dataclass(frozen=True)
class SearchConfig:
    """Looking for the marker: a slow yaw sweep."""

    yaw_rate_deg_s: float = _num(20.0, 1.0, 90.0, "yaw rate of the sweep")
    timeout_s: float = _num(25.0, 1.0, 300.0, "sweep this long without finding it, then land")
    confirm_frames: int = _int(3, 1, 60, "consecutive detections that count as found")

    @property
    def yaw_rate_rad_s(self) -> float:
        return math.radians(self.yaw_rate_deg_s)


@dataclass(frozen=True)
class AlignConfig:
    """Align (yaw and lateral) and lock (stay within tolerance for the lock time)."""

    yaw_tol_deg: float = _num(
        2.0, 0.1, 30.0, "relative yaw within this (plus the next) counts as aligned"
    )
    yaw_tol_per_m_deg: float = _num(
        3.0, 0.0, 30.0, "added per metre from the marker (its orientation blurs with distance)"
    )
    lateral_tol_m: float = _num(
        0.02, 0.005, 0.5, "lateral offset within this (plus the next) counts as aligned"
    )
    lateral_tol_per_m: float = _num(
        0.04,
        0.0,
        0.5,
        "added per metre from the marker: a single marker's lateral error grows with distance",
    )
    median_window_s: float = _num(
        0.5,
        0.0,
        2.0,
        "aligned means: the median of the errors over this window within tolerance (noise"
        " centred on zero passes, a steady misalignment does not); 0: the latest estimate",
    )
    lock_time_s: float = _num(
        0.5,
        0.0,
        10.0,
        "aligned this long locks on (thesis 5.6: 1.0; the alignment test is already on a 0.5 s"
        " window's medians, so a second of it adds time, not certainty)",
    )
    lock_break_factor: float = _num(
        2.0, 1.0, 10.0, "once locked, only errors beyond this many tolerances break the lock"
    )
    timeout_s: float = _num(30.0, 1.0, 300.0, "align and lock within this, else land")
    hold_gain_per_s: float = _num(
        1.5,
        0.0,
        10.0,
        "while forward motion is not allowed (align, lock, the forward gate shut), the"
        " odometry's drift along the marker's axis is flown back at this speed per metre"
        " (a push does not carry the vehicle off); 0: let it drift",
    )
    hold_speed_mps: float = _num(0.1, 0.01, 0.5, "that hold's speed limit")

    @property
    def yaw_tol_rad(self) -> float:
        return math.radians(self.yaw_tol_deg)

    @property
    def yaw_tol_per_m_rad(self) -> float:
        return math.radians(self.yaw_tol_per_m_deg)


@dataclass(frozen=True)
class ApproachConfig:
    """Closing to the stand-off distance while still servoing yaw and lateral."""

    standoff_m: float = _num(
        0.15, 0.05, 1.5, "distance in front of the marker plane to land at (thesis 5.6: 0.15)"
    )
    blind_final_m: float = _num(
        0.1,
        0.0,
        1.0,
        "the last stretch to the stand-off flown on the flow deck's odometry: closer in, a lens"
        " model that folds inside the frame (the thesis's Brown fit) cannot measure the"
        " marker (thesis: a blind final move); see blind_from_lens",
    )
    blind_from_lens: bool = documented(
        True,
        "true: no blind stretch when the calibration measures the marker at the stand-off"
        " (its corners in the frame and inside the lens model's one-to-one field: the default"
        " whole-frame lens does, the thesis's Brown fit does not); false: blind_final_m as"
        " given. A marker on the move is held off at marker_motion.wait_standoff_m either way",
    )
    forward_yaw_gate_deg: float = _num(
        8.0, 0.5, 45.0, "no forward motion while the relative yaw error exceeds this"
    )
    forward_lateral_gate_m: float = _num(
        0.04, 0.005, 0.5, "no forward motion while the lateral error exceeds this (plus next)"
    )
    forward_lateral_gate_per_m: float = _num(
        0.06, 0.0, 0.5, "added to the lateral gate per metre from the marker"
    )
    arrive_forward_tol_m: float = _num(
        0.015, 0.002, 0.2, "forward error (at the start of the blind stretch) counted as arrived"
    )
    arrive_lateral_tol_m: float = _num(0.015, 0.002, 0.2, "lateral error counted as arrived")
    arrive_yaw_tol_deg: float = _num(3.0, 0.1, 30.0, "yaw error counted as arrived")
    arrive_window_s: float = _num(
        0.5,
        0.0,
        2.0,
        "the arrival tolerances apply to the median of the errors (and of the speed) over this"
        " window; 0: the latest estimate",
    )
    arrive_time_s: float = _num(0.4, 0.0, 10.0, "arrived this long, then the blind stretch")
    arrive_speed_mps: float = _num(
        0.03, 0.001, 0.5, "and the estimated speed below this (no landing on the move)"
    )
    final_gain_per_s: float = _num(
        1.5, 0.1, 10.0, "blind stretch: speed command per metre of remaining odometry error"
    )
    final_integral_per_s2: float = _num(
        0.8,
        0.0,
        10.0,
        "blind stretch: integral gain, speed command per metre-second of odometry error (a"
        " steady push leaves no offset); 0: proportional only",
    )
    final_integral_max_mps: float = _num(
        0.08,
        0.0,
        0.5,
        "blind stretch: the integral's speed command at most this (a push beyond it is not"
        " flown against); below final_speed_mps",
    )
    final_integral_speed_mps: float = _num(
        0.02,
        0.001,
        0.5,
        "blind stretch: the integral sums the error only while the odometry's speed is below"
        " this (stopped short by a push, not still on the way)",
    )
    final_speed_mps: float = _num(0.1, 0.01, 0.5, "blind stretch: speed limit")
    final_tol_m: float = _num(0.005, 0.001, 0.05, "blind stretch: done within this")
    final_timeout_s: float = _num(8.0, 0.5, 60.0, "blind stretch: land after this regardless")
    drift_compensation: bool = documented(
        True,
        "blind stretch: a still marker's apparent motion on the flow deck's odometry (below"
        " marker_motion.still_speed_mps) is the odometry's drift: the aim moves with it, and"
        " leads it by marker_motion.lead_s for the landing's descent; false: the aim stays"
        " where vision put it on the odometry",
    )
    final_accept_m: float = _num(
        0.02,
        0.001,
        0.2,
        "blind stretch: at its timeout, the landing still counts as arrived when the median"
        " odometry error over the arrival window is within this (a few mm short on a noisy"
        " odometry is a landing a pilot makes); farther, it is a landing short of the aim",
    )
    lost_handover_m: float = _num(
        0.1,
        0.0,
        1.0,
        "a marker that leaves the view within this of the stand-off (aligned as the forward"
        " gate asks) hands the rest over to the odometry, as the thesis's blind move did:"
        " close in, the corners leave the frame first; 0: back off (lost.back_off_m), hold"
        " and search again",
    )
    timeout_s: float = _num(60.0, 1.0, 600.0, "approach within this, else land")

    @property
    def vision_standoff_m(self) -> float:
        """Where the vision servo stops and the blind stretch begins."""
        return self.standoff_m + self.blind_final_m

    @property
    def forward_yaw_gate_rad(self) -> float:
        return math.radians(self.forward_yaw_gate_deg)

    @property
    def arrive_yaw_tol_rad(self) -> float:
        return math.radians(self.arrive_yaw_tol_deg)


@dataclass(frozen=True)
class LostConfig:
    """The marker lost after it was found: back away if it was lost close in, hold, search
    again, then land."""

    lost_after_s: float = _num(
        0.5, 0.05, 10.0, "no accepted measurement this long counts as lost (the filter coasts)"
    )
    hold_s: float = _num(
        1.5, 0.0, 30.0, "hold position this long after losing it (after any back-off)"
    )
    back_off_m: float = _num(
        0.45,
        0.0,
        3.0,
        "a marker lost nearer than this (its last estimate) is first backed away from, straight"
        " back on the odometry to this distance, and the hold and search begin there: close"
        " in the marker may not fit the frame, and a search turn swings the vehicle beside"
        " the stand; 0: hold where it was lost",
    )
    back_off_speed_mps: float = _num(0.1, 0.02, 0.5, "the speed of that back-off")
    timeout_s: float = _num(
        12.0, 0.5, 300.0, "lost this long in all (hold + search, after any back-off), then land"
    )


@dataclass(frozen=True)
class PrecLandConfig:
    """Precision landing on a marker lying on the floor, seen by a downward camera (after
    PX4's navigator/precland.cpp and its PLD_* parameters): search at the search height,
    converge over the marker, descend while within the acceptance radius, land; a marker lost
    on the way down climbs back to search again, up to `max_retries` times, then the fallback.
    Off by default: the forward-camera mission."""

    mode: str = _str(
        "off",
        "'off': the forward-camera mission (a marker on a wall stand); 'floor': precision"
        " landing on a floor marker (the core's marker_geometry becomes 'floor')",
    )
    search_height_m: float = _num(
        1.0, 0.2, 3.0, "height the search climbs to and holds (PLD_SRCH_ALT)"
    )
    search_timeout_s: float = _num(
        10.0,
        0.5,
        300.0,
        "search this long without finding the marker, then the fallback (PLD_SRCH_TOUT)",
    )
    search_yaw_rate_deg_s: float = _num(
        0.0, 0.0, 90.0, "yaw rate while searching; 0: hover (as PX4 does)"
    )
    climb_speed_mps: float = _num(0.2, 0.02, 0.5, "speed of the climb to the search height")
    acceptance_radius_m: float = _num(
        0.02,
        0.005,
        1.0,
        "horizontal offset from the marker centre within which the descent goes on (plus the"
        " next); outside it the height is held while converging (PLD_HACC_RAD)",
    )
    acceptance_radius_per_m: float = _num(
        0.05,
        0.0,
        1.0,
        "added per metre of height: the offset's estimate blurs with the height (the marker's"
        " tilt error times it)",
    )
    converge_time_s: float = _num(
        1.0, 0.0, 30.0, "within the acceptance radius this long before the descent begins"
    )
    converge_timeout_s: float = _num(
        30.0, 1.0, 300.0, "not converged within this, then the fallback"
    )
    descent_speed_mps: float = _num(0.1, 0.02, 0.5, "descent speed over the marker")
    final_height_m: float = _num(
        0.2,
        0.05,
        1.0,
        "at or below this height the firmware's landing finishes the descent straight down,"
        " without horizontal positioning, and a marker lost there no longer interrupts it:"
        " it then overfills the view (PX4's PLD_FAPPR_ALT)",
    )
    lost_timeout_s: float = _num(
        0.5, 0.05, 10.0, "no accepted measurement this long counts as lost (PLD_BTOUT)"
    )
    max_retries: int = _int(
        3,
        0,
        100,
        "marker lost in converge or descent: climb back and search again this"
        " many times, then the fallback (PLD_MAX_SRCH)",
    )
    fallback: str = _str(
        "land",
        "when the search times out or the retries are used up: 'land' in place (outcome"
        " landed, the reason says it was not on the marker, as PX4 lands) or 'abort'"
        " (land in place, outcome aborted)",
    )

    @property
    def enabled(self) -> bool:
        return self.mode == "floor"

    def acceptance_at(self, height_m: float) -> float:
        """The acceptance radius at `height_m` above the marker."""
        return self.acceptance_radius_m + self.acceptance_radius_per_m * max(height_m, 0.0)

    @property
    def search_yaw_rate_rad_s(self) -> float:
        return math.radians(self.search_yaw_rate_deg_s)


@dataclass(frozen=True)
class SafetyConfig:
    """Battery, link, frames and the allowed volume."""

    battery_min_takeoff_v: float = _num(3.5, 2.5, 4.5, "refuse to take off below this")
    battery_land_v: float = _num(
        3.2, 2.5, 4.5, "land when the averaged battery voltage falls below (firmware low 3.2 V)"
    )
    battery_window_s: float = _num(1.0, 0.0, 10.0, "moving-average window of battery voltage")
    link_stale_s: float = _num(
        0.5, 0.05, 10.0, "telemetry older than this means the link is lost (silent link)"
    )
    frame_timeout_s: float = _num(1.0, 0.1, 30.0, "no new camera frame this long (blackout): land")
    corrupt_frames_max: int = _int(
        10, 1, 1000, "this many corrupt frames among the last `corrupt_window_frames`: land"
    )
    corrupt_window_frames: int = _int(30, 1, 10000, "the window of frames counted above")
    frozen_frames_max: int = _int(15, 2, 1000, "this many identical frames in a row: land")
    max_height_m: float = _num(1.2, 0.2, 10.0, "allowed volume: height above the take-off point")
    max_radius_m: float = _num(
        3.0, 0.2, 50.0, "allowed volume: horizontal distance from the take-off point"
    )
    min_forward_m: float = _num(
        0.07, 0.0, 1.0, "allowed volume: closest approach to the marker plane"
    )
    max_tilt_deg: float = _num(45.0, 5.0, 90.0, "roll or pitch beyond this: motors stopped")

    @property
    def max_tilt_rad(self) -> float:
        return math.radians(self.max_tilt_deg)


@dataclass(frozen=True)
class MarkerConfig:
    """The fiducial marker to land at."""

    dictionary: str = _str("DICT_ARUCO_MIP_36H12", "OpenCV ArUco dictionary name (thesis 4.5)")
    id: int = _int(24, 0, 4095, "marker id (thesis 5.6: 24)")
    length_m: float = _num(0.2, 0.01, 2.0, "printed side length of the black square")
    map_file: str = _str(
        "",
        "marker map (YAML, as `cfvision map` writes it) holding the target: every mapped"
        " marker in view gives one pose; empty: the target alone",
    )


MARKER_MOTION_MODES = ("wait", "follow")


@dataclass(frozen=True)
class MarkerMotionConfig:
    """A marker that moves (a stand carried or rolled along): the mission estimates its
    velocity from the vision estimate and the odometry (reported in the flight log and the
    summary) and, in `wait` mode, holds the stand-off and lands only once it has stopped; in
    `follow` mode it adds the marker's velocity to its setpoints and lands in front of it while
    it moves slowly. Without odometry the marker's motion is unknown and it is flown as still."""

    mode: str = _str(
        "wait",
        "`wait`: hold the stand-off until the marker has stopped, then land; `follow`: follow"
        " it (its velocity fed forward) and land while it moves at up to follow_max_speed_mps"
        " (faster: wait until it is that slow)",
    )
    window_s: float = _num(
        2.0, 0.5, 10.0, "the velocity is the slope of the marker's track over this window"
    )
    still_speed_mps: float = _num(
        0.02, 0.002, 0.2, "the marker counts as stopped below this speed (and is not fed forward)"
    )
    follow_max_speed_mps: float = _num(
        0.1, 0.01, 0.5, "follow: land while the marker moves at up to this (above still_speed_mps)"
    )
    settle_s: float = _num(
        1.0, 0.0, 30.0, "that slow (stopped, in wait mode) for this long before the landing begins"
    )
    wait_standoff_m: float = _num(
        0.25,
        0.05,
        1.5,
        "while the marker moves too fast to land on, the vision servo holds at least this far"
        " off it (its forward setpoint; the stand-off itself is nearer still when vision flies"
        " all the way, approach.blind_from_lens): close to a moving stand its motion carries"
        " the marker out of view or the vehicle within safety.min_forward_m",
    )
    lead_s: float = _num(
        1.5,
        0.0,
        5.0,
        "follow: the blind stretch aims this far ahead along the marker's motion, where the"
        " stand-off will be when the landing touches down (the landing holds its place: in"
        " the simulator it touches down 1.5 s into a 2 s landing)",
    )

    @property
    def follows(self) -> bool:
        return self.mode == "follow"

    @property
    def land_speed_mps(self) -> float:
        """The fastest the marker may move for the landing to begin."""
        return self.follow_max_speed_mps if self.follows else self.still_speed_mps


@dataclass(frozen=True)
class CameraConfig:
    """The on-board camera's calibration and its video link."""

    calibration_file: str = _str(
        "",
        "OpenCV FileStorage or thesis-style YAML, or a built-in calibration's name (thesis, "
        "thesis_whole_frame); empty: the thesis camera over its whole frame (thesis_whole_frame;"
        " `thesis` is its own Brown fit, 5.1)",
    )
    video_latency_s: float = _num(
        0.1,
        0.0,
        1.0,
        "exposure-to-arrival delay of a real video link (thesis receiver ~0.1 s);"
        " the simulator reports its own",
    )


@dataclass(frozen=True)
class LinkConfig:
    """The cflib link."""

    connect_timeout_s: float = _num(10.0, 0.5, 120.0, "give up connecting after this")
    preflight_timeout_s: float = _num(5.0, 0.2, 60.0, "wait this long for first telemetry")
    log_period_ms: int = _int(20, 10, 1000, "telemetry log period")


@dataclass(frozen=True)
class RechargeConfig:
    """`cfvision fly --cycles N`: between missions, wait on a charging pad (the Qi deck)
    until the battery is charged enough, then fly again."""

    resume_v: float = _num(
        4.1,
        3.5,
        4.3,
        "take off again once pm.vbat (averaged, read while charging: above the resting voltage"
        " by the charge current through the cell) reaches this, or pm.state says charged",
    )
    resume_percent: int = _int(
        0, 0, 90, "instead, once pm.batteryLevel (tens of percent) reaches this; 0: use resume_v"
    )
    pad_tolerance_m: float = _num(
        0.03,
        0.001,
        0.5,
        "a landing counts as on the pad (at the stand-off) within this, measured by vision"
        " and the flow deck: the vision-set aim of the blind stretch against the odometry at"
        " rest",
    )
    max_retries: int = _int(2, 0, 20, "landings off the pad lift, re-align and try this often")
    charge_start_s: float = _num(
        5.0, 0.5, 60.0, "pm.state must say charging (or charged) this soon after landing"
    )
    charge_timeout_s: float = _num(
        3600.0, 10.0, 86400.0, "charging longer than this without reaching the level: stop"
    )
    poll_period_s: float = _num(
        0.5, 0.05, 10.0, "while waiting landed, the battery and pm.state are read this often"
    )
    back_off_m: float = _num(
        0.6,
        0.0,
        3.0,
        "taking off again from the landing spot, first back away from the marker this far on"
        " the odometry: at the stand-off the camera does not see the whole marker",
    )
    back_off_speed_mps: float = _num(0.2, 0.02, 1.0, "the speed of that back-off")


@dataclass(frozen=True)
class MissionConfig:
    flight: FlightConfig = field(default_factory=FlightConfig)
    search: SearchConfig = field(default_factory=SearchConfig)
    align: AlignConfig = field(default_factory=AlignConfig)
    approach: ApproachConfig = field(default_factory=ApproachConfig)
    lost: LostConfig = field(default_factory=LostConfig)
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    marker: MarkerConfig = field(default_factory=MarkerConfig)
    marker_motion: MarkerMotionConfig = field(default_factory=MarkerMotionConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)
    link: LinkConfig = field(default_factory=LinkConfig)
    recharge: RechargeConfig = field(default_factory=RechargeConfig)
    precland: PrecLandConfig = field(default_factory=PrecLandConfig)
    # Passed to FrameCoreConfig unchanged (gains, limits, filter noise); checked on load.
    control: Mapping[str, Any] = field(default_factory=lambda: dict(DEFAULT_CONTROL))
    # Keys the file set explicitly ("marker.length_m"), so a caller can tell a default from
    # a choice (the simulator's world fills in what the file left open).
    explicit: frozenset[str] = field(default_factory=frozenset)

    def replace(self, section: str, **values: Any) -> MissionConfig:
        """A copy with some keys of one section changed (validated like a file, and counted as
        set explicitly)."""
        explicit = self.explicit | {f"{section}.{key}" for key in values}
        if section == "control":
            merged = {**self.control, **values}
            check_control(merged)
            return dataclasses.replace(self, control=merged, explicit=explicit)
        current = getattr(self, section, None)
        if current is None or section not in SECTIONS:
            raise ConfigError(f"{section}: unknown section; one of {sorted(SECTIONS)}")
        new = _build_section(section, type(current), {**_as_dict(current), **values})
        config = dataclasses.replace(self, **{section: new}, explicit=explicit)
        cross_check(config)
        return config


SECTIONS: dict[str, type] = {
    "flight": FlightConfig,
    "search": SearchConfig,
    "align": AlignConfig,
    "approach": ApproachConfig,
    "lost": LostConfig,
    "safety": SafetyConfig,
    "marker": MarkerConfig,
    "marker_motion": MarkerMotionConfig,
    "camera": CameraConfig,
    "link": LinkConfig,
    "recharge": RechargeConfig,
    "precland": PrecLandConfig,
}

T = TypeVar("T")


def _as_dict(obj: Any) -> dict[str, Any]:
    return {f.name: getattr(obj, f.name) for f in dataclasses.fields(obj)}


def _check_value(key: str, f: dataclasses.Field[Any], value: Any) -> Any:
    if is_ranged(f):
        try:
            return check_ranged(key, f, value)
        except (TypeError, ValueError) as exc:
            raise ConfigError(str(exc)) from None
    if isinstance(f.default, bool):
        if not isinstance(value, bool):
            raise ConfigError(f"{key}: expected true or false, got {value!r}")
        return value
    if not isinstance(value, str):
        raise ConfigError(f"{key}: expected a string, got {value!r}")
    return value


def _build_section(name: str, cls: type[T], values: Mapping[str, Any]) -> T:
    fields = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    checked: dict[str, Any] = {}
    for key, value in values.items():
        if key not in fields:
            raise ConfigError(f"{name}.{key}: unknown key; known keys: {sorted(fields)}")
        checked[key] = _check_value(f"{name}.{key}", fields[key], value)
    return cls(**checked)


# Keys of FrameCoreConfig that have their home elsewhere in the mission file.
CONTROL_KEYS_ELSEWHERE = {"standoff_m": "approach.standoff_m and approach.blind_final_m"}


def check_control(control: Mapping[str, Any]) -> None:
    """Refuses `[control]` keys that FrameCoreConfig does not have or does not accept."""
    from cfvision.core.frame import FrameCoreConfig

    known = {f.name for f in dataclasses.fields(FrameCoreConfig)}
    for key in control:
        if key in CONTROL_KEYS_ELSEWHERE:
            raise ConfigError(f"control.{key}: set {CONTROL_KEYS_ELSEWHERE[key]} instead")
        if key not in known:
            raise ConfigError(f"control.{key}: unknown key; known keys: {sorted(known)}")
    try:
        FrameCoreConfig(**control)
    except (ValueError, TypeError) as exc:
        raise ConfigError(f"control.{exc}") from exc


def cross_check(config: MissionConfig) -> None:
    """Rules between keys that a per-key range cannot express."""
    s = config.safety
    if s.battery_land_v >= s.battery_min_takeoff_v:
        raise ConfigError(
            f"safety.battery_land_v: {s.battery_land_v} must be below "
            f"safety.battery_min_takeoff_v ({s.battery_min_takeoff_v})"
        )
    if s.max_height_m <= config.flight.hover_height_m:
        raise ConfigError(
            f"safety.max_height_m: {s.max_height_m} must exceed "
            f"flight.hover_height_m ({config.flight.hover_height_m})"
        )
    a = config.approach
    if s.min_forward_m >= a.vision_standoff_m:
        raise ConfigError(
            f"safety.min_forward_m: {s.min_forward_m} must be below "
            f"approach.standoff_m + approach.blind_final_m ({a.vision_standoff_m:g})"
        )
    if s.corrupt_frames_max > s.corrupt_window_frames:
        raise ConfigError(
            f"safety.corrupt_frames_max: {s.corrupt_frames_max} must not exceed "
            f"safety.corrupt_window_frames ({s.corrupt_window_frames})"
        )
    from cfvision.vision.dictionaries import aruco_dictionary

    try:
        ids = int(aruco_dictionary(config.marker.dictionary).bytesList.shape[0])
    except ValueError as exc:  # "dictionary: unknown dictionary ..."
        raise ConfigError(f"marker.{exc}") from None
    if config.marker.id >= ids:
        raise ConfigError(
            f"marker.id: {config.marker.id} is not in {config.marker.dictionary}"
            f" (ids 0 .. {ids - 1})"
        )
    if config.marker.map_file:
        load_marker_map(config.marker)
    if a.final_integral_max_mps >= a.final_speed_mps:
        raise ConfigError(
            f"approach.final_integral_max_mps: {a.final_integral_max_mps} must be below "
            f"approach.final_speed_mps ({a.final_speed_mps}): the proportional part needs room"
        )
    mm = config.marker_motion
    if mm.mode not in MARKER_MOTION_MODES:
        raise ConfigError(
            f"marker_motion.mode: expected one of {list(MARKER_MOTION_MODES)}, got {mm.mode!r}"
        )
    if mm.still_speed_mps >= mm.follow_max_speed_mps:
        raise ConfigError(
            f"marker_motion.still_speed_mps: {mm.still_speed_mps} must be below "
            f"marker_motion.follow_max_speed_mps ({mm.follow_max_speed_mps})"
        )
    _check_precland(config)
    if config.lost.hold_s >= config.lost.timeout_s:
        raise ConfigError(
            f"lost.hold_s: {config.lost.hold_s} must be below lost.timeout_s "
            f"({config.lost.timeout_s})"
        )


def _check_precland(config: MissionConfig) -> None:
    p = config.precland
    if p.mode not in ("off", "floor"):
        raise ConfigError(f"precland.mode: expected 'off' or 'floor', got {p.mode!r}")
    if p.fallback not in ("land", "abort"):
        raise ConfigError(f"precland.fallback: expected 'land' or 'abort', got {p.fallback!r}")
    if not p.enabled:
        return
    if p.search_height_m >= config.safety.max_height_m:
        raise ConfigError(
            f"precland.search_height_m: {p.search_height_m} must be below "
            f"safety.max_height_m ({config.safety.max_height_m})"
        )
    if p.final_height_m >= p.search_height_m:
        raise ConfigError(
            f"precland.final_height_m: {p.final_height_m} must be below "
            f"precland.search_height_m ({p.search_height_m})"
        )


# The target's side in the map and in `marker.length_m` may differ by this fraction (a map's
# lengths are rounded as the user typed them).
MAP_LENGTH_RTOL = 0.005


def load_marker_map(marker: MarkerConfig) -> MarkerMap | None:
    """The map of `marker.map_file` re-expressed in the target's frame (the per-frame core
    flies relative to the target), or None without a map file. ConfigError naming the key if
    the file cannot be read, does not hold the target, is of another dictionary or gives the
    target another size."""
    from cfvision.vision.dictionaries import dictionary_name
    from cfvision.vision.marker_map import MarkerMap, MarkerMapError

    path = marker.map_file
    if not path:
        return None
    try:
        mapped = MarkerMap.load(path)
    except MarkerMapError as exc:
        raise ConfigError(f"marker.map_file: {exc}") from None
    try:
        same = dictionary_name(mapped.dictionary) == dictionary_name(marker.dictionary)
    except ValueError:
        same = False
    if not same:
        raise ConfigError(
            f"marker.map_file: {path} is a map of {mapped.dictionary}, not of"
            f" marker.dictionary {marker.dictionary}"
        )
    if marker.id not in mapped.ids:
        raise ConfigError(
            f"marker.map_file: {path} does not hold the target marker.id {marker.id}"
            f" (ids {list(mapped.ids)})"
        )
    length = mapped.marker(marker.id).length_m
    if abs(length - marker.length_m) > MAP_LENGTH_RTOL * marker.length_m:
        raise ConfigError(
            f"marker.map_file: {path} gives the target {marker.id} a side of {length} m,"
            f" marker.length_m is {marker.length_m} m"
        )
    return mapped.relative_to(marker.id)


def config_from_mapping(data: Mapping[str, Any]) -> MissionConfig:
    """Builds and checks a MissionConfig from parsed TOML (tables of keys)."""
    sections: dict[str, Any] = {}
    explicit: set[str] = set()
    control: dict[str, Any] = {}
    for name, table in data.items():
        if name != "control" and name not in SECTIONS:
            raise ConfigError(
                f"{name}: unknown section; known sections: {[*sorted(SECTIONS), 'control']}"
            )
        if not isinstance(table, Mapping):
            raise ConfigError(f"{name}: expected a table [{name}], got {table!r}")
        if name == "control":
            control = dict(table)
            explicit.update(f"control.{key}" for key in control)
            continue
        sections[name] = _build_section(name, SECTIONS[name], table)
        explicit.update(f"{name}.{key}" for key in table)
    control = {**DEFAULT_CONTROL, **control}
    check_control(control)
    config = MissionConfig(**sections, control=control, explicit=frozenset(explicit))
    cross_check(config)
    return config


def load_config(path: str | Path | None = None) -> MissionConfig:
    """The defaults, or the defaults overridden by the TOML file at `path`. Any error (a
    missing, unreadable or malformed file, a bad key) is a ConfigError whose message starts
    with the path."""
    if path is None:
        return config_from_mapping({})
    p = Path(path)
    try:
        return config_from_mapping(load_toml(p, MAX_CONFIG_BYTES))
    except ValueError as exc:
        message = str(exc)
        if not message.startswith(f"{p}: "):
            message = f"{p}: {message}"
        raise ConfigError(message) from None


def render_markdown() -> str:
    """The reference tables of docs/mission-config.md, from the definitions above."""
    lines: list[str] = []
    for name, cls in SECTIONS.items():
        # dedented: a docstring's continuation lines keep the class body's indent
        lines += [f"### `[{name}]`", "", inspect.cleandoc(cls.__doc__ or ""), ""]
        lines += [*markdown_table(cls), ""]
    lines += _control_markdown()
    return "\n".join(lines)


def _control_markdown() -> list[str]:
    from cfvision.core.frame import FrameCoreConfig

    lines = [
        "### `[control]`",
        "",
        "Passed through to the per-frame core (`cfvision.core.frame.FrameCoreConfig`, where",
        "each default is explained): Kalman filter, PID loops and limits. Unlike the other",
        "sections, its angles are in radians (`_rad`, `_rad_s`), as the core takes them; the",
        "core's forward setpoint is `approach.standoff_m + approach.blind_final_m`. Defaults",
        "marked *mission* were tuned in simulation (see `DEFAULT_CONTROL` in",
        "`cfvision.mission.config`); the others are the core's.",
        "",
        "| key | default | range | meaning |",
        "| --- | --- | --- | --- |",
    ]
    for f in dataclasses.fields(FrameCoreConfig):
        if f.name in CONTROL_KEYS_ELSEWHERE:
            continue
        default = DEFAULT_CONTROL.get(f.name, f.default)
        mark = " *mission*" if f.name in DEFAULT_CONTROL else ""
        if isinstance(default, str):
            shown, rng = f'"{default}"', ""
        else:
            shown = f"{default:.6g}" if isinstance(default, float) else repr(default)
            rng = range_text(f, ".6g")
        lines.append(f"| `{f.name}` | `{shown}`{mark} | {rng} | {f.metadata['doc']} |")
    lines.append("")
    return lines
