"""What the state machine speaks: its states and outcomes, one tick's inputs (the filtered
estimate, frame and link status, telemetry) and the command it answers with, in SI units."""

from __future__ import annotations

import enum
from dataclasses import dataclass

from cfvision.link.base import LinkHealth, Telemetry


class State(enum.Enum):
    PREFLIGHT = "preflight"
    TAKEOFF = "takeoff"
    SEARCH = "search"
    ALIGN = "align"
    LOCK = "lock"
    APPROACH = "approach"
    FINAL = "final"  # the blind stretch to the stand-off on the flow deck's odometry
    HOLD = "hold"  # marker lost: hold position (lost close in: back away first)
    RESEARCH = "research"  # marker lost: search again
    LAND = "land"
    DONE = "done"
    # Precision landing on a floor marker (mission.precland; its search is SEARCH)
    CONVERGE = "converge"  # over the marker at the search height
    DESCEND = "descend"  # down over it, within the acceptance radius


FLYING = frozenset(
    {State.TAKEOFF, State.SEARCH, State.ALIGN, State.LOCK, State.APPROACH, State.FINAL,
     State.HOLD, State.RESEARCH, State.CONVERGE, State.DESCEND}
)  # fmt: skip
SERVOING = frozenset({State.ALIGN, State.LOCK, State.APPROACH})
# The states that fly the core's loop commands; in the others the core's loops are held (no
# integrator winds up on errors nothing acts on: a take-off beside a marker 30 deg off would
# start ALIGN with a yaw integral that holds the yaw 8 deg off for seconds).
CORE_LOOPS = SERVOING | {State.CONVERGE, State.DESCEND}


class Outcome(enum.Enum):
    LANDED = "landed"  # landed at the target after a completed approach
    ABORTED = "aborted"  # ended early, landed or motors stopped
    CRASHED = "crashed"  # tumbled, or the simulator says it crashed


class FrameEvent(enum.Enum):
    NEW = "new"  # a good new frame was processed this tick
    NONE = "none"  # no new frame (a setpoint-only tick)
    CORRUPT = "corrupt"  # a new frame that could not be used
    FROZEN = "frozen"  # a new frame identical to the previous one


@dataclass(frozen=True)
class Estimate:
    """The filtered relative pose (docs/frames.md) at the tick's send time, and the core's
    command for it (body frame)."""

    yaw_rel_rad: float
    lateral_m: float
    forward_m: float
    up_m: float
    yaw_rate_rad_s: float = 0.0
    lateral_mps: float = 0.0
    forward_mps: float = 0.0
    cmd_vx_body_mps: float = 0.0
    cmd_vy_body_mps: float = 0.0
    cmd_yaw_rate_rad_s: float = 0.0
    # The integral terms of the forward and lateral loops (M frame, m/s): the velocity offset
    # they command, which in a steady state cancels a steady push (wind, a draft).
    offset_forward_mps: float = 0.0
    offset_lateral_mps: float = 0.0


HEALTHY = LinkHealth(True)


@dataclass(frozen=True)
class TickInputs:
    t_s: float
    frame: FrameEvent
    detected: bool = False  # the target marker was seen in this tick's frame
    accepted: bool = False  # and the filter accepted the measurement
    estimate: Estimate | None = None  # None until the filter has been initialised
    filter_lost: bool = False  # the filter's own verdict (too many predictions)
    frame_problem: str = ""  # why a CORRUPT/FROZEN frame was refused
    telemetry: Telemetry | None = None
    health: LinkHealth = HEALTHY


class CommandKind(enum.Enum):
    NOTHING = "nothing"  # the high-level commander is flying a trajectory: send nothing
    TAKEOFF = "takeoff"
    HOVER = "hover"
    LAND = "land"
    STOP = "stop"


@dataclass(frozen=True)
class Command:
    kind: CommandKind
    vx_body_mps: float = 0.0
    vy_body_mps: float = 0.0
    yaw_rate_rad_s: float = 0.0
    z_m: float = 0.0
    duration_s: float = 0.0


NOTHING = Command(CommandKind.NOTHING)


@dataclass(frozen=True)
class Transition:
    t_s: float
    from_state: State
    to_state: State
    reason: str
