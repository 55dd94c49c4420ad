"""The mission state machine driven tick by tick with synthetic inputs and a fake clock.

A tiny kinematic world stands in for vehicle + vision: the relative pose moves with the
commanded velocity, the "core" is a proportional law on the true pose. Each test checks one
path through thesis Fig. 4.6 (extended) or one exit, and that every exit ends landed or with
the motors stopped.
"""

from __future__ import annotations

import inspect
import itertools
import math
from dataclasses import dataclass, field

import pytest

from cfvision.frames import body_velocity_from_marker_velocity
from cfvision.link.base import LinkHealth, Telemetry
from cfvision.mission.config import MissionConfig, load_config
from cfvision.mission.states import (
    CommandKind,
    Estimate,
    FrameEvent,
    Mission,
    Outcome,
    State,
    StateHandler,
    TickInputs,
)

DT = 1.0 / 30.0


@dataclass
class World:
    """Relative pose of the body to the marker, moved by the commands (marker frame M)."""

    yaw_rel_rad: float = math.radians(30.0)
    lateral_m: float = 0.4
    forward_m: float = 1.3
    z_m: float = 0.0
    climb_m: float = 0.0  # an unwanted climb the commands do not explain (telemetry only)
    battery_v: float = 4.0
    visible: bool = True
    tilt_deg: float = 0.0
    health: LinkHealth = field(default_factory=lambda: LinkHealth(True))
    frames: FrameEvent = FrameEvent.NEW
    vx_M: float = 0.0
    vy_M: float = 0.0
    odometry_jitter_m: float = 0.0  # added to odometry x with alternating sign, tick by tick
    nearest_m: float = -math.inf  # an obstacle: the body gets no closer to the marker
    farthest_m: float = math.inf  # one behind it: the body gets no farther

    def apply(self, kind: CommandKind, vx_b: float, vy_b: float, yaw_rate_rad_s: float,
              z: float, dt: float) -> None:  # fmt: skip
        if kind is CommandKind.HOVER:
            # body -> marker frame (inverse of frames.body_velocity_from_marker_velocity)
            yaw = self.yaw_rel_rad + math.pi
            c, s = math.cos(yaw), math.sin(yaw)
            self.vx_M, self.vy_M = c * vx_b - s * vy_b, s * vx_b + c * vy_b
            self.forward_m = min(
                self.farthest_m, max(self.nearest_m, self.forward_m + self.vx_M * dt)
            )
            self.lateral_m += self.vy_M * dt
            self.yaw_rel_rad += yaw_rate_rad_s * dt
            self.z_m = z
        elif kind is CommandKind.TAKEOFF:
            self.z_m = z
        elif kind in (CommandKind.LAND, CommandKind.STOP):
            self.vx_M = self.vy_M = 0.0
            self.z_m = 0.0

    def estimate(self, forward_enabled: bool, standoff_m: float) -> Estimate:
        # A proportional "core" in the marker frame, limited like the real one.
        vx_M = -0.8 * (self.forward_m - standoff_m) if forward_enabled else 0.0
        vy_M = -0.8 * self.lateral_m
        vx_M, vy_M = (max(-0.2, min(0.2, v)) for v in (vx_M, vy_M))
        vx_b, vy_b = body_velocity_from_marker_velocity(vx_M, vy_M, self.yaw_rel_rad)
        return Estimate(
            self.yaw_rel_rad, self.lateral_m, self.forward_m, 0.0,
            lateral_mps=self.vy_M, forward_mps=self.vx_M,
            cmd_vx_body_mps=vx_b, cmd_vy_body_mps=vy_b,
            cmd_yaw_rate_rad_s=-1.5 * self.yaw_rel_rad,
        )  # fmt: skip


@dataclass
class Run:
    mission: Mission
    world: World
    t: float = 0.0
    commands: list[tuple[float, CommandKind]] = field(default_factory=list)
    forward_while_misaligned: int = 0

    def tick(self) -> None:
        w, m = self.world, self.mission
        seen = w.visible and w.frames is FrameEvent.NEW and w.z_m > 0.1
        est = w.estimate(m.forward_enabled, m.cfg.approach.vision_standoff_m)
        # odometry in the marker frame: take-off point and axes are those of M
        tel = Telemetry(self.t, battery_v=w.battery_v, roll_rad=math.radians(w.tilt_deg),
                        pitch_rad=0.0, yaw_rad=w.yaw_rel_rad + math.pi,
                        x_m=w.forward_m + w.odometry_jitter_m * (-1) ** round(self.t / DT),
                        y_m=w.lateral_m, z_m=w.z_m + w.climb_m)  # fmt: skip
        inp = TickInputs(
            t_s=self.t, frame=w.frames, detected=seen, accepted=seen,
            estimate=est if (seen or m.state not in (State.SEARCH, State.TAKEOFF)) else None,
            frame_problem="truncated" if w.frames is FrameEvent.CORRUPT else "",
            telemetry=tel, health=w.health,
        )  # fmt: skip
        cmd = m.step(inp)
        if cmd.kind is not CommandKind.NOTHING:
            self.commands.append((self.t, cmd.kind))
        yaw_err_deg = abs(math.degrees(w.yaw_rel_rad))
        lat_err_m = abs(w.lateral_m)
        w.apply(cmd.kind, cmd.vx_body_mps, cmd.vy_body_mps, cmd.yaw_rate_rad_s, cmd.z_m, DT)
        gates = m.cfg.approach
        misaligned = (
            yaw_err_deg > gates.forward_yaw_gate_deg or lat_err_m > gates.forward_lateral_gate_m
        )
        if misaligned and abs(w.vx_M) > 1e-9 and cmd.kind is CommandKind.HOVER:
            self.forward_while_misaligned += 1
        self.t += DT

    def until(self, pred: object, max_s: float = 200.0) -> None:
        end = self.t + max_s
        while not self.mission.finished and self.t < end:
            if callable(pred) and pred(self):
                return
            self.tick()

    def kinds(self) -> list[CommandKind]:
        return [k for _, k in self.commands]


def start(config: MissionConfig | None = None, **world: object) -> Run:
    m = Mission(config or load_config())
    m.start(0.0)
    return Run(m, World(**world))  # type: ignore[arg-type]


def states_visited(m: Mission) -> list[State]:
    return [m.transitions[0].from_state] + [tr.to_state for tr in m.transitions]


def test_nominal_flight_visits_every_state_in_order_and_lands_at_the_standoff() -> None:
    run = start()
    run.until(None)
    m = run.mission
    assert m.outcome is Outcome.LANDED, m.reason
    assert states_visited(m) == [
        State.PREFLIGHT, State.TAKEOFF, State.SEARCH, State.ALIGN, State.LOCK,
        State.APPROACH, State.FINAL, State.LAND, State.DONE,
    ]  # fmt: skip
    cfg = m.cfg
    # the blind stretch ends at the stand-off itself
    assert abs(run.world.forward_m - cfg.approach.standoff_m) <= cfg.approach.final_tol_m
    assert abs(run.world.lateral_m) <= cfg.approach.final_tol_m
    assert abs(run.world.yaw_rel_rad) <= math.radians(cfg.approach.arrive_yaw_tol_deg)
    kinds = run.kinds()
    assert kinds[0] is CommandKind.TAKEOFF
    assert kinds[-2:] == [CommandKind.LAND, CommandKind.STOP]
    assert run.forward_while_misaligned == 0
    # Locked for the full lock time before approaching.
    lock = next(tr for tr in m.transitions if tr.to_state is State.LOCK)
    appr = next(tr for tr in m.transitions if tr.to_state is State.APPROACH)
    assert appr.t_s - lock.t_s >= cfg.align.lock_time_s - 1e-9


def test_no_forward_motion_while_yaw_error_is_large() -> None:
    run = start()
    run.until(lambda r: r.mission.state is State.APPROACH)
    run.world.yaw_rel_rad = math.radians(25.0)  # a disturbance during the approach
    run.tick()
    run.tick()
    assert not run.mission.forward_enabled
    run.until(None)
    assert run.mission.outcome is Outcome.LANDED
    assert run.forward_while_misaligned == 0


def test_hover_setpoints_are_streamed_every_tick_between_takeoff_and_landing() -> None:
    run = start()
    run.until(None)
    t_hover = [t for t, k in run.commands if k is CommandKind.HOVER]
    gaps = [b - a for a, b in itertools.pairwise(t_hover)]
    assert max(gaps) <= DT + 1e-9


def test_search_times_out_and_lands() -> None:
    cfg = load_config().replace("search", timeout_s=5.0)
    run = start(cfg, visible=False)
    run.until(None)
    m = run.mission
    assert m.outcome is Outcome.ABORTED
    assert "not found within 5 s" in m.reason
    assert run.kinds()[-2:] == [CommandKind.LAND, CommandKind.STOP]
    # It swept in yaw while searching.
    assert abs(run.world.yaw_rel_rad - math.radians(30.0)) > math.radians(60.0)


def test_a_blind_stretch_a_few_mm_out_on_noisy_odometry_lands_as_arrived() -> None:
    cfg = load_config()
    p = cfg.approach
    # odometry that never reads within the tolerance twice in a row, around the right place
    run = start(cfg, odometry_jitter_m=1.2 * p.final_tol_m)
    run.until(None)
    m = run.mission
    final = next(tr.t_s for tr in m.transitions if tr.to_state is State.FINAL)
    land = next(tr.t_s for tr in m.transitions if tr.to_state is State.LAND)
    assert land - final == pytest.approx(p.final_timeout_s, abs=2 * DT)
    assert m.outcome is Outcome.LANDED, m.reason
    assert "near the stand-off" in m.reason
    assert abs(run.world.forward_m - p.standoff_m) < 2 * p.final_tol_m


def test_a_blind_stretch_held_short_lands_short_and_says_so() -> None:
    cfg = load_config()
    p = cfg.approach
    held = p.standoff_m + 2 * p.final_accept_m  # something stops it short of the stand-off
    run = start(cfg, nearest_m=held)
    run.until(None)
    m = run.mission
    assert m.outcome is Outcome.ABORTED
    assert f"blind stretch: {held - p.standoff_m:.3f} m short after" in m.reason
    assert run.kinds()[-2:] == [CommandKind.LAND, CommandKind.STOP]


def test_marker_lost_briefly_holds_then_resumes_and_lands() -> None:
    run = start()
    run.until(lambda r: r.mission.state is State.APPROACH)
    run.world.visible = False
    run.until(lambda r: r.t > 100.0 or r.mission.state is State.RESEARCH)
    assert run.mission.state is State.RESEARCH
    run.world.visible = True
    run.until(None)
    m = run.mission
    assert m.outcome is Outcome.LANDED, m.reason
    seq = states_visited(m)
    i = seq.index(State.HOLD)
    assert seq[i - 1] is State.APPROACH and seq[i + 1] is State.RESEARCH
    assert seq[i + 2] is State.ALIGN


def test_a_marker_lost_near_the_stand_off_is_flown_onto_it_on_odometry() -> None:
    """Close in the corners leave the frame first: within approach.lost_handover_m of the
    stand-off, aligned, the rest is flown on odometry from where vision last placed it, as
    the thesis's blind move was, not searched for beside the stand."""
    run = start()
    cfg = run.mission.cfg
    servo_m = run.mission.servo_standoff_m
    run.until(lambda r: r.mission.state is State.APPROACH and r.world.forward_m < servo_m + 0.05)
    run.world.visible = False
    run.until(None)
    m = run.mission
    assert m.outcome is Outcome.LANDED, m.reason
    seq = states_visited(m)
    assert State.HOLD not in seq and State.RESEARCH not in seq
    handover = next(tr for tr in m.transitions if tr.to_state is State.FINAL)
    assert handover.from_state is State.APPROACH and "out of view at" in handover.reason
    # the odometry took it onto the stand-off vision had placed (this world's odometry is M)
    assert run.world.forward_m == pytest.approx(cfg.approach.standoff_m, abs=0.01)
    assert abs(run.world.lateral_m) < 0.02


@pytest.mark.parametrize("yaw_off_deg", [0.0, 25.0])
def test_a_marker_lost_close_in_is_backed_away_from_before_any_search_turn(
    yaw_off_deg: float,
) -> None:
    """A close loss that is not handed over (here the handover is off; in flight the marker
    may turn or move) backs away from the marker along its axis on the odometry to
    lost.back_off_m first, whichever way the body faces: a search turn beside the stand
    would swing the vehicle into it. Only there the hold and the search begin, and a marker
    seen again is flown onto."""
    cfg = load_config().replace("approach", lost_handover_m=0.0)
    run = start(cfg)
    servo_m = run.mission.servo_standoff_m
    run.until(lambda r: r.mission.state is State.APPROACH and r.world.forward_m < servo_m + 0.05)
    assert run.world.forward_m < cfg.lost.back_off_m - 0.1
    run.world.visible = False
    run.world.yaw_rel_rad += math.radians(yaw_off_deg)  # a gust turns it as the marker goes
    run.until(lambda r: r.mission.state is State.HOLD)
    hold, held_from_m = run.mission.transitions[-1], run.world.forward_m
    lateral_m, yaw_rad = run.world.lateral_m, run.world.yaw_rel_rad
    assert abs(math.degrees(yaw_rad)) >= yaw_off_deg / 3  # still turned away at the loss
    run.until(lambda r: r.mission.state is not State.HOLD)
    m = run.mission
    assert m.state is State.RESEARCH
    # straight back, no turn, and then held for the full hold time
    assert run.world.forward_m == pytest.approx(cfg.lost.back_off_m, abs=0.01)
    assert run.world.lateral_m == pytest.approx(lateral_m, abs=0.01)
    assert run.world.yaw_rel_rad == pytest.approx(yaw_rad, abs=math.radians(1.0))
    backing_s = (cfg.lost.back_off_m - held_from_m) / cfg.lost.back_off_speed_mps
    assert m.transitions[-1].t_s - hold.t_s >= backing_s + cfg.lost.hold_s - 0.1
    run.world.visible = True
    run.until(None)
    assert m.outcome is Outcome.LANDED, m.reason
    seq = states_visited(m)
    assert seq[seq.index(State.RESEARCH) + 1] is State.ALIGN


def test_a_marker_seen_again_while_backing_off_is_flown_onto_again() -> None:
    """Its corners back in the frame a few centimetres back: align again from there."""
    cfg = load_config().replace("approach", lost_handover_m=0.0)
    run = start(cfg)
    servo_m = run.mission.servo_standoff_m
    run.until(lambda r: r.mission.state is State.APPROACH and r.world.forward_m < servo_m + 0.05)
    run.world.visible = False
    run.until(lambda r: r.mission.state is State.HOLD)
    t_lost, lost_m = run.t, run.world.forward_m
    run.until(lambda r: r.world.forward_m > lost_m + 0.05 or r.t > t_lost + 10.0)
    run.world.visible = True
    run.until(lambda r: r.mission.state is not State.HOLD)
    m = run.mission
    assert m.state is State.ALIGN
    assert m.transitions[-1].reason == "marker back in view as it backed off"
    assert run.world.forward_m < cfg.lost.back_off_m


def test_a_back_off_that_cannot_move_ends_at_its_bound_and_the_search_still_runs() -> None:
    """Blocked behind (or an odometry that does not move), the back-off gives up at its time
    bound; the lost timeout counts from there, so the search still gets its time."""
    cfg = load_config().replace("approach", lost_handover_m=0.0)
    run = start(cfg)
    servo_m = run.mission.servo_standoff_m
    run.until(lambda r: r.mission.state is State.APPROACH and r.world.forward_m < servo_m + 0.05)
    run.world.visible = False
    run.world.farthest_m = run.world.forward_m
    run.until(lambda r: r.mission.state is State.HOLD)
    t_lost = run.t
    yaw_rad, short_m = run.world.yaw_rel_rad, cfg.lost.back_off_m - run.world.forward_m
    run.until(lambda r: r.mission.state is State.RESEARCH)
    m = run.mission
    bound_s = 2.0 * short_m / cfg.lost.back_off_speed_mps + 1.0
    assert run.t - t_lost == pytest.approx(bound_s + cfg.lost.hold_s, abs=3 * DT)
    run.until(None)
    assert m.outcome is Outcome.ABORTED
    assert "backing off" in m.reason and f"(> {cfg.lost.timeout_s:g} s)" in m.reason
    # the search turned the vehicle (a sweep of lost.timeout_s less the hold)
    assert abs(run.world.yaw_rel_rad - yaw_rad) > math.radians(90.0)
    t_land = next(tr.t_s for tr in m.transitions if tr.to_state is State.LAND)
    assert t_land - t_lost == pytest.approx(bound_s + cfg.lost.timeout_s, abs=3 * DT)


def test_a_marker_lost_far_out_is_held_where_it_was_lost() -> None:
    run = start()
    run.until(lambda r: r.mission.state is State.ALIGN)
    assert run.world.forward_m > run.mission.cfg.lost.back_off_m
    forward_m = run.world.forward_m
    run.world.visible = False
    run.until(lambda r: r.mission.state is State.RESEARCH)
    assert run.world.forward_m == pytest.approx(forward_m, abs=0.01)


def test_a_lock_that_keeps_breaking_lands_at_the_align_timeout() -> None:
    cfg = load_config().replace("align", timeout_s=10.0, lock_time_s=1.0)
    run = start(cfg)
    run.until(lambda r: r.mission.state is State.ALIGN)
    t_align = run.t
    while not run.mission.finished and run.t < 60.0:
        # A gust every 0.8 s, shorter than the lock time, that turns the vehicle away for
        # 0.4 s (a real misalignment, not one noisy frame): the lock breaks before it holds.
        if run.mission.state is State.LOCK and run.t % 0.8 < 0.4:
            run.world.yaw_rel_rad = math.radians(15.0)
        run.tick()
    m = run.mission
    assert State.LOCK in states_visited(m)
    assert "not locked on within 10 s" in m.reason
    t_landing = next(tr.t_s for tr in m.transitions if tr.to_state is State.LAND)
    assert t_landing - t_align == pytest.approx(10.0, abs=2 * DT)


def test_marker_removed_lands_after_the_lost_timeout() -> None:
    run = start()
    run.until(lambda r: r.mission.state is State.LOCK)
    t_removed = run.t
    run.world.visible = False
    run.until(None)
    m = run.mission
    assert m.outcome is Outcome.ABORTED
    assert m.reason.startswith("marker lost for")
    t_land = next(tr.t_s for tr in m.transitions if tr.to_state is State.LAND)
    cfg = m.cfg
    assert t_land - t_removed == pytest.approx(
        cfg.lost.timeout_s + cfg.lost.lost_after_s, abs=3 * DT
    )
    assert run.kinds()[-2:] == [CommandKind.LAND, CommandKind.STOP]


@pytest.mark.parametrize(
    ("change", "reason"),
    [
        ({"battery_v": 3.0}, "low battery"),
        ({"health": LinkHealth(False, "link silent: no telemetry for 0.60 s")}, "link lost"),
        ({"frames": FrameEvent.NONE}, "camera: no frame"),
        ({"frames": FrameEvent.CORRUPT}, "10 corrupt frames in the last 30, last: truncated"),
        ({"frames": FrameEvent.FROZEN}, "camera: frozen"),
        ({"climb_m": 2.0}, "left the allowed volume"),
    ],
)
def test_every_fault_lands_and_says_why(change: dict[str, object], reason: str) -> None:
    run = start()
    run.until(lambda r: r.mission.state is State.ALIGN)
    for key, value in change.items():
        setattr(run.world, key, value)
    run.until(None, max_s=30.0)
    m = run.mission
    assert m.finished
    assert m.outcome is Outcome.ABORTED
    assert reason in m.reason
    assert run.kinds()[-2:] == [CommandKind.LAND, CommandKind.STOP]


def test_tumble_stops_the_motors_and_counts_as_a_crash() -> None:
    run = start()
    run.until(lambda r: r.mission.state is State.ALIGN)
    run.world.tilt_deg = 80.0
    run.tick()
    m = run.mission
    assert m.finished and m.outcome is Outcome.CRASHED
    assert "tilt 80 deg" in m.reason and "motors stopped" in m.reason
    assert run.kinds()[-1] is CommandKind.STOP


def test_abort_lands_and_a_second_abort_stops_the_motors() -> None:
    run = start()
    run.until(lambda r: r.mission.state is State.LOCK)
    run.mission.abort("interrupted (Ctrl-C)", run.t)
    run.tick()
    assert run.mission.state is State.LAND
    assert run.kinds()[-1] is CommandKind.LAND
    run.mission.abort("interrupted again (Ctrl-C)", run.t)
    run.tick()
    m = run.mission
    assert m.finished and m.outcome is Outcome.ABORTED
    assert m.reason == "interrupted (Ctrl-C); then interrupted again (Ctrl-C): motors stopped"
    assert run.kinds()[-1] is CommandKind.STOP


def test_preflight_refusal_never_takes_off() -> None:
    m = Mission(load_config())
    m.refuse("battery 3.30 V < 3.5 V", 0.0)
    assert m.finished and m.outcome is Outcome.ABORTED
    assert m.reason == "preflight: battery 3.30 V < 3.5 V"
    assert m.step(TickInputs(0.1, FrameEvent.NEW)).kind is CommandKind.NOTHING


def test_takeoff_waits_for_the_trajectory_then_hovers() -> None:
    run = start()
    cfg = run.mission.cfg
    run.until(lambda r: r.t >= cfg.flight.takeoff_duration_s - DT)
    assert run.kinds() == [CommandKind.TAKEOFF]
    run.until(lambda r: r.mission.state is State.SEARCH)
    assert run.t >= cfg.flight.takeoff_duration_s + cfg.flight.takeoff_settle_s - DT
    assert set(run.kinds()[1:]) == {CommandKind.HOVER}


@pytest.mark.parametrize("side", [1.0, -1.0])
def test_research_sweeps_toward_where_the_marker_was_last_seen(side: float) -> None:
    # Lost at the image edge: a small yaw error (whose yaw command turns one way) but a large
    # lateral offset, so the marker centre lies the other way. The sweep must turn toward it.
    run = start()
    run.until(lambda r: r.mission.state is State.ALIGN)
    w = run.world
    w.yaw_rel_rad, w.lateral_m, w.forward_m = side * math.radians(3.0), side * 0.6, 1.0
    last_seen = w.estimate(False, 0.5)
    assert math.copysign(1.0, last_seen.cmd_yaw_rate_rad_s) == -side  # the old rule's choice
    # the marker centre in the body frame: on the +y (left) side for a positive turn
    yaw_M_B = w.yaw_rel_rad + math.pi
    c, s = math.cos(yaw_M_B), math.sin(yaw_M_B)
    y_B = -s * (0.0 - w.forward_m) + c * (0.0 - w.lateral_m)
    assert math.copysign(1.0, y_B) == side
    run.tick()
    w.visible = False
    run.until(lambda r: r.mission.state is State.RESEARCH, max_s=30.0)
    assert run.mission.state is State.RESEARCH
    yaw0 = w.yaw_rel_rad
    for _ in range(10):
        run.tick()
    assert run.mission.state is State.RESEARCH
    assert (w.yaw_rel_rad - yaw0) * side > math.radians(5.0)


def test_every_state_has_its_own_handler() -> None:
    handlers = Mission(load_config()).handlers
    assert set(handlers) == set(State)
    assert all(isinstance(h, StateHandler) for h in handlers.values())
    assert len({id(h) for h in handlers.values()}) == len(State)  # no two share timers


def _own_values(h: StateHandler) -> dict[str, object]:
    """A handler's timers, counters and flags (not its links to other states), NaN as text so
    that two fresh values compare equal."""
    return {
        k: "nan" if isinstance(v, float) and math.isnan(v) else v
        for k, v in vars(h).items()
        if not isinstance(v, StateHandler)
    }


@pytest.mark.parametrize("state", list(State))
def test_entering_a_state_again_resets_the_timers_it_owns(state: State) -> None:
    """Whatever an earlier visit left in a state's handler, a new entry starts it afresh."""
    fresh = Mission(load_config()).handlers[state]
    fresh.enter(9.0, State.TAKEOFF)
    used = Mission(load_config()).handlers[state]
    used.enter(1.0, State.TAKEOFF)
    owned = _own_values(used)
    # every value the handler's class declares is set by its entry (none only later)
    declared = {n for cls in type(used).__mro__ for n in inspect.get_annotations(cls)}
    assert "t_entered_s" in declared and declared <= set(vars(used))
    for name, value in owned.items():  # an earlier visit that changed everything it owns
        if isinstance(value, bool):
            setattr(used, name, not value)
        elif isinstance(value, int):
            setattr(used, name, 7)
        elif isinstance(value, tuple):
            setattr(used, name, (4.5,) * len(value))
        else:
            setattr(used, name, 4.5)
    used.enter(9.0, State.TAKEOFF)
    assert _own_values(used) == _own_values(fresh)


def test_a_broken_lock_restarts_the_lock_time_on_its_next_entry() -> None:
    # a lock time longer than the half-second error window, so a gust can break it
    run = start(load_config().replace("align", lock_time_s=1.0))
    cfg = run.mission.cfg
    run.until(lambda r: r.mission.state is State.LOCK)
    t_lock = run.t
    run.until(lambda r: r.t >= t_lock + 0.6 * cfg.align.lock_time_s)
    assert run.mission.state is State.LOCK
    t_gust = run.t
    while run.t < t_gust + 0.5:  # a gust holds the vehicle turned away: the lock breaks
        run.world.yaw_rel_rad = math.radians(15.0)
        run.tick()
    run.until(lambda r: r.mission.state is State.APPROACH, max_s=30.0)
    m = run.mission
    locks = [tr.t_s for tr in m.transitions if tr.to_state is State.LOCK]
    assert len(locks) == 2
    approach = next(tr.t_s for tr in m.transitions if tr.to_state is State.APPROACH)
    assert approach - locks[1] == pytest.approx(cfg.align.lock_time_s, abs=2 * DT)


def test_a_second_loss_holds_for_the_whole_hold_time_again() -> None:
    run = start()
    hold_s = run.mission.cfg.lost.hold_s
    run.until(lambda r: r.mission.state is State.LOCK)
    run.world.visible = False
    run.until(lambda r: r.mission.state is State.HOLD)
    run.world.visible = True  # back in view well within the hold
    run.until(lambda r: r.mission.state is State.ALIGN)
    run.world.visible = False
    run.until(lambda r: r.mission.state is State.RESEARCH, max_s=30.0)
    m = run.mission
    holds = [tr.t_s for tr in m.transitions if tr.to_state is State.HOLD]
    assert len(holds) == 2 and holds[1] - holds[0] < hold_s
    research = next(tr.t_s for tr in m.transitions if tr.to_state is State.RESEARCH)
    assert research - holds[1] == pytest.approx(hold_s, abs=2 * DT)
