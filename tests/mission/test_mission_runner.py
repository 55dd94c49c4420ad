"""The per-tick loop on a fake clock, with a lockstep-style feed (its `wait` advances time).

The vehicle is a kinematic point moved by the hover setpoints the runner sends through a
Link; the "camera" delivers a noisy frame every 1/30 s (with a video latency), the "detector"
sees the marker unless the test hides it, and the "core" is a proportional law on the true
pose. This checks the loop itself: a tick per frame, no frame twice, setpoints at least every
100 ms without frames, prediction time, exits on Ctrl-C and exceptions, and a complete log.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import pytest

from cfvision.camera.slot import Frame, FrameCounts
from cfvision.flightlog.writer import FlightLogWriter
from cfvision.frames import body_velocity_from_marker_velocity
from cfvision.link.base import Telemetry
from cfvision.link.fake import FakeLink
from cfvision.mission.config import load_config
from cfvision.mission.pipeline import CoreResult, Measured, Sighting
from cfvision.mission.runner import MissionRunner
from cfvision.mission.states import Estimate, Outcome, State

FPS = 30.0
LATENCY_S = 0.05
CORNERS = np.array([[300.0, 200.0], [340.0, 200.0], [340.0, 240.0], [300.0, 240.0]])


class FakeClock:
    def __init__(self) -> None:
        self.t = 100.0

    def now_s(self) -> float:
        return self.t


@dataclass
class Pose:
    yaw_rel_rad: float = math.radians(30.0)
    lateral_m: float = 0.3
    forward_m: float = 1.3


class KinematicLink(FakeLink):
    """FakeLink whose hover setpoints move `pose` until the next setpoint."""

    pose: Pose

    def send_hover(self, vx: float, vy: float, yaw_rate_rad_s: float, z_m: float) -> None:
        super().send_hover(vx, vy, yaw_rate_rad_s, z_m)
        self.cmd = (vx, vy, yaw_rate_rad_s)

    def telemetry(self) -> Telemetry | None:
        tel = super().telemetry()
        if tel is None:
            return None
        # odometry whose frame is the marker frame (as if taking off at its origin)
        p = self.pose
        return replace(tel, x_m=p.forward_m, y_m=p.lateral_m, yaw_rad=p.yaw_rel_rad + math.pi)

    def advance(self, dt: float) -> None:
        vx, vy, wz = getattr(self, "cmd", (0.0, 0.0, 0.0))
        if self.names() and self.names()[-1] in ("land", "stop"):
            return
        p = self.pose
        yaw = p.yaw_rel_rad + math.pi
        c, s = math.cos(yaw), math.sin(yaw)
        p.forward_m += (c * vx - s * vy) * dt
        p.lateral_m += (s * vx + c * vy) * dt
        p.yaw_rel_rad += wz * dt


@dataclass
class Feed:
    """Frames every 1/FPS; `wait` advances the fake clock (as a lockstep simulator would)."""

    clock: FakeClock
    link: KinematicLink
    blackout: tuple[float, float] = (math.inf, math.inf)
    seq: int = 0
    next_t: float = 0.0
    received: int = 0
    rng: np.random.Generator = field(default_factory=lambda: np.random.default_rng(1))

    def __post_init__(self) -> None:
        self.next_t = self.clock.t + 1.0 / FPS

    def wait(self, timeout_s: float) -> Frame | None:
        deadline = self.clock.t + timeout_s
        while True:
            t_arrival = self.next_t + LATENCY_S
            if t_arrival > deadline:
                self._advance_to(max(deadline, self.clock.t))
                return None
            self._advance_to(t_arrival)
            t_cap = self.next_t
            self.next_t += 1.0 / FPS
            if self.blackout[0] <= t_cap - 100.0 < self.blackout[1]:
                continue
            self.seq += 1
            self.received += 1
            # a smooth picture with sensor noise (pure noise would count as corrupt)
            ramp = np.add.outer(np.arange(48), np.arange(64)).astype(np.uint8)
            img = ramp + self.rng.integers(0, 4, (48, 64), dtype=np.uint8)
            return Frame(img, t_cap, t_arrival, self.seq)

    def _advance_to(self, t: float) -> None:
        if t > self.clock.t:
            self.link.advance(t - self.clock.t)
            self.clock.t = t

    def counts(self) -> FrameCounts:
        return FrameCounts(self.received, self.received, 0)


@dataclass
class Detector:
    visible: bool = True
    raise_at: int = -1
    exc: BaseException | None = None
    calls: int = 0

    def locate(self, gray: np.ndarray) -> Sighting | None:
        self.calls += 1
        if self.calls == self.raise_at and self.exc is not None:
            raise self.exc
        return Sighting(CORNERS, 1.0) if self.visible else None


@dataclass
class Core:
    link: KinematicLink
    clock: FakeClock
    standoff_m: float
    predicted_to: list[tuple[float, float]] = field(default_factory=list)
    servo: list[bool] = field(default_factory=list)  # the flag of each frame, in order

    def process(
        self,
        corners: np.ndarray | None,
        t_capture_s: float,
        t_now_s: float,
        enable_forward: bool,
        others: Sequence[tuple[int, np.ndarray]] = (),
        *,
        servo: bool = True,
        standoff_m: float | None = None,
    ) -> CoreResult:
        self.predicted_to.append((t_capture_s, t_now_s))
        self.servo.append(servo)
        p = self.link.pose
        if corners is None:
            return CoreResult(None, None, lost=True)
        vx_M = -0.8 * (p.forward_m - self.standoff_m) if enable_forward else 0.0
        vy_M = -0.8 * p.lateral_m
        vx_M, vy_M = (max(-0.15, min(0.15, v)) for v in (vx_M, vy_M))
        vx_b, vy_b = body_velocity_from_marker_velocity(vx_M, vy_M, p.yaw_rel_rad)
        est = Estimate(
            p.yaw_rel_rad, p.lateral_m, p.forward_m, 0.0,
            cmd_vx_body_mps=vx_b, cmd_vy_body_mps=vy_b, cmd_yaw_rate_rad_s=-1.5 * p.yaw_rel_rad,
        )  # fmt: skip
        meas = Measured(p.yaw_rel_rad, p.lateral_m, p.forward_m, 0.0)
        return CoreResult(meas, est, nis=1.0, accepted=True, lost=False,
                          pid={"yaw": (1.0, 0.0, 0.0)})  # fmt: skip


def make(tmp_path: Path, **kw: object) -> tuple[MissionRunner, KinematicLink, Feed, Detector]:
    cfg = load_config()
    clock = FakeClock()
    link = KinematicLink(clock)
    link.pose = Pose()
    feed = Feed(clock, link, **{k: v for k, v in kw.items() if k == "blackout"})  # type: ignore[arg-type]
    det = Detector(**{k: v for k, v in kw.items() if k in ("raise_at", "exc")})  # type: ignore[arg-type]
    core = Core(link, clock, cfg.approach.vision_standoff_m)
    runner = MissionRunner(cfg, link, feed, det, core, clock,
                           flight_log=FlightLogWriter(tmp_path))  # fmt: skip
    return runner, link, feed, det


def rows(runner: MissionRunner) -> list[dict[str, str]]:
    assert runner.flight_log is not None
    runner.flight_log.close()
    with runner.flight_log.csv_path.open(newline="") as f:
        return list(csv.DictReader(f))


def test_a_nominal_flight_ticks_once_per_frame_and_lands(tmp_path: Path) -> None:
    runner, link, feed, _ = make(tmp_path)
    result = runner.run()
    assert result.outcome is Outcome.LANDED, result.reason
    assert abs(link.pose.forward_m - 0.15) < 0.02 and abs(link.pose.lateral_m) < 0.02
    assert runner.stats.duplicates == 0
    assert result.loop["rate_hz_mean"] == pytest.approx(FPS, rel=1e-6)
    assert result.loop["video_latency_ms"] == pytest.approx(1000 * LATENCY_S)
    log = rows(runner)
    # every frame after the preflight one got its own tick, in order, none twice ...
    seqs = [int(r["frame_seq"]) for r in log if r["frame_seq"]]
    assert seqs == sorted(set(seqs)) and len(seqs) == feed.received - 1
    # ... and each one before the landing went through the core once
    flying = [r for r in log if r["frame_seq"] and r["state"] not in ("land", "done")]
    assert all(r["nis"] != "" for r in flying)
    assert result.frames["processed"] == sum(r["nis"] != "" for r in log) == len(flying) + 1
    assert log[-1]["state"] == "done" and len(log) == result.log_rows


def test_the_core_predicts_to_the_send_time_from_the_capture_time(tmp_path: Path) -> None:
    runner, *_ = make(tmp_path)
    runner.run()
    pairs = runner.core.predicted_to  # type: ignore[attr-defined]
    # measured at capture, predicted over the video latency to "now" (the fake clock stands
    # still during a tick, so the send time is the arrival time)
    assert pairs
    assert all(now - cap == pytest.approx(LATENCY_S) for cap, now in pairs)


def test_the_core_servos_only_in_the_states_that_fly_its_commands(tmp_path: Path) -> None:
    """Take-off and search run the estimate alone (no integrator winds up on errors nothing
    acts on); align, lock and approach run the loops."""
    runner, *_ = make(tmp_path)
    runner.run()
    flags = runner.core.servo  # type: ignore[attr-defined]
    states = [r["state"] for r in rows(runner) if r["nis"] != ""]
    assert len(flags) == len(states)
    # each frame's flag is the state before its tick's step
    for before, flag in zip(["preflight", *states], flags, strict=False):
        assert flag is (before in ("align", "lock", "approach")), before
    assert any(flags) and not all(flags)


def test_setpoints_keep_coming_during_a_camera_blackout(tmp_path: Path) -> None:
    runner, link, *_ = make(tmp_path, blackout=(8.0, 8.6))
    result = runner.run()
    assert result.outcome is Outcome.LANDED, result.reason
    hover_t = [t for t, name, _ in link.calls if name == "hover"]
    assert max(np.diff(hover_t)) <= 0.1 + 1e-9
    assert result.max_setpoint_gap_s <= 0.1 + 1e-9


def test_a_long_blackout_lands_and_says_why(tmp_path: Path) -> None:
    runner, link, *_ = make(tmp_path, blackout=(8.0, math.inf))
    result = runner.run()
    assert result.outcome is Outcome.ABORTED
    assert result.reason.startswith("camera: no frame for")
    assert link.names()[-2:] == ["land", "stop"]
    assert rows(runner)[-1]["state"] == "done"


def test_ctrl_c_lands(tmp_path: Path) -> None:
    runner, link, *_ = make(tmp_path, raise_at=200, exc=KeyboardInterrupt())
    result = runner.run()
    assert result.outcome is Outcome.ABORTED
    assert result.reason == "interrupted by the user (Ctrl-C)"
    assert link.names()[-2:] == ["land", "stop"]


def test_an_exception_lands_and_is_reported(tmp_path: Path) -> None:
    runner, link, *_ = make(tmp_path, raise_at=150, exc=RuntimeError("detector broke"))
    result = runner.run()
    assert result.outcome is Outcome.ABORTED
    assert result.reason == "exception: RuntimeError: detector broke"
    assert link.names()[-2:] == ["land", "stop"]
    assert any(r["state"] == "land" for r in rows(runner))


def test_low_battery_at_preflight_never_takes_off(tmp_path: Path) -> None:
    runner, link, *_ = make(tmp_path)
    link.battery_v = 3.3
    result = runner.run()
    assert result.outcome is Outcome.ABORTED
    assert result.reason == "preflight: battery 3.30 V < 3.5 V"
    assert "take_off" not in link.names()
    assert rows(runner)[-1]["state"] == "done"


def test_preflight_problems_stop_before_connecting(tmp_path: Path) -> None:
    runner, link, *_ = make(tmp_path)
    runner.preflight_problems = ["calibration: bad.yaml: camera_matrix missing"]
    result = runner.run()
    assert result.reason == "preflight: calibration: bad.yaml: camera_matrix missing"
    assert link.calls == []


def test_link_lost_in_flight_lands_and_stops(tmp_path: Path) -> None:
    runner, link, *_ = make(tmp_path)
    assert runner.preflight()
    while runner.mission.state is not State.APPROACH:
        assert runner.tick()
    link.lost_reason = "connection lost (socket closed)"
    while runner.tick():
        pass
    result = runner.finish()
    assert result.outcome is Outcome.ABORTED
    assert result.reason == "link lost: connection lost (socket closed)"
    assert link.names()[-2:] == ["land", "stop"]


def test_frame_checks_name_what_is_wrong(tmp_path: Path) -> None:
    runner, *_ = make(tmp_path)
    runner.image_size = (64, 48)
    rng = np.random.default_rng(5)
    ramp = np.add.outer(np.arange(48), np.arange(64)).astype(np.uint8)
    good = ramp + rng.integers(0, 4, (48, 64), dtype=np.uint8)
    truncated = good.copy()
    truncated[30:] = 0
    cases = [
        (good, "new", ""),
        (good.copy(), "frozen", "identical to the previous frame"),
        (rng.integers(0, 256, (48, 64), dtype=np.uint8), "corrupt", "noise, no picture"),
        (truncated, "corrupt", "truncated frame"),
        (np.zeros((48, 64), np.uint8), "corrupt", "blank frame"),
        (good[::2, ::2].copy(), "corrupt", "size 32x24, expected 64x48"),
        (np.repeat(good[:, :, None], 3, axis=2), "corrupt", "not a gray uint8 image"),
        (np.zeros((0, 64), np.uint8), "corrupt", "size 64x0"),
    ]
    for i, (img, event, why) in enumerate(cases):
        got_event, got_why = runner._check_frame(Frame(img, float(i), float(i), i))
        assert (got_event.value, got_why[: len(why)]) == (event, why), i
    runner.flight_log.close()  # type: ignore[union-attr]
