"""A route's waypoints in the simulated world, from the scenario's true marker poses, and how
far from them the vehicle really was (the `route` part of a flight's summary)."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from cfvision.frames import R_M_O, rot_z, wrap_angle
from cfvision.mission.route import Leg
from cfvision.sim.physics.vehicle import TruePose
from cfvision.sim.world.scenario import Scenario


def spot_in_world(
    scenario: Scenario, marker_id: int, forward_m: float, lateral_m: float
) -> tuple[float, float, float]:
    """(x, y, yaw) in W of the point `forward_m` in front of marker `marker_id` and
    `lateral_m` along its y of M, and the heading that faces the marker from there."""
    poses = scenario.true_marker_poses()
    if marker_id not in poses:
        raise ValueError(f"marker: {marker_id} is not in scenario {scenario.name!r}")
    R_O_Oi, t_O_Oi = poses[marker_id]
    # the main marker's frame O in W, as true_marker_poses places it
    R_W_O = rot_z(math.radians(scenario.marker.yaw_deg)) @ R_M_O
    p_W_O = np.array([0.0, 0.0, scenario.marker.height_m])
    R_W_Mi = R_W_O @ R_O_Oi @ R_M_O.T
    p = R_W_O @ np.asarray(t_O_Oi) + p_W_O + R_W_Mi @ np.array([forward_m, lateral_m, 0.0])
    axis = R_W_Mi[:, 0]  # the marker's normal; the body faces it head-on along -axis
    return float(p[0]), float(p[1]), math.atan2(-axis[1], -axis[0])


def waypoint_error(
    scenario: Scenario, leg: Leg, pose: TruePose, forward_m: float
) -> dict[str, float]:
    """The true pose against the leg's spot: in W (x, y, horizontal distance), in the
    marker's frame M (forward: positive farther from the marker than the spot; lateral
    along M's y), height and yaw."""
    x, y, yaw = spot_in_world(scenario, leg.marker_id, forward_m, leg.lateral_m)
    dx, dy = pose.x_m - x, pose.y_m - y
    # the marker's axis in W points opposite the facing heading
    ax, ay = -math.cos(yaw), -math.sin(yaw)
    return {
        "x_m": dx,
        "y_m": dy,
        "error_m": math.hypot(dx, dy),
        "forward_m": dx * ax + dy * ay,
        "lateral_m": -dx * ay + dy * ax,
        "z_m": pose.z_m - leg.height_m,
        "yaw_error_deg": math.degrees(wrap_angle(pose.yaw_rad - yaw)),
    }


def route_summary(
    scenario: Scenario | None,
    legs: Sequence[Leg],
    reached: Sequence[dict[str, Any]],
    truths: Mapping[int, TruePose],
    landing_pose: TruePose | None,
    landing_forward_m: float,
    landed: bool,
) -> dict[str, Any]:
    """The summary's `route`: each waypoint reached (mission time, the mission's estimate
    and, in the simulator, the true error as `truth`), and the landing leg."""
    waypoints = []
    for entry in reached:
        item = dict(entry)
        index = int(entry["leg"])
        if scenario is not None and index in truths:
            leg = legs[index]
            item["truth"] = waypoint_error(scenario, leg, truths[index], leg.servo_standoff_m)
        waypoints.append(item)
    land = legs[-1]
    landing: dict[str, Any] = {"marker": land.marker_id, "landed": landed}
    if scenario is not None and landing_pose is not None:
        err = waypoint_error(scenario, land, landing_pose, landing_forward_m)
        err.pop("z_m")  # on the ground
        landing["truth"] = err
    return {
        "legs": [{"leg": leg.index, "marker": leg.marker_id, "lands": leg.lands} for leg in legs],
        "waypoints_planned": len(legs) - 1,
        "waypoints_reached": len(reached),
        "waypoints": waypoints,
        "landing": landing,
    }
