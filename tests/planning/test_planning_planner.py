"""End-to-end planning on a small seeded wall world (the wall forces one flight)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from tadreamer.errors import ValidationError
from tadreamer.io.trajectory import read_trajectory, write_trajectory
from tadreamer.planning import (
    PieceKind,
    PlanningInfeasibleError,
    RobotConfig,
    TrajectoryMetrics,
    build_map,
    plan,
    robot_config_from_dict,
)
from tadreamer.planning.checks import planar_curvature
from tadreamer.sim.fixtures.box_worlds import boxes_world
from tadreamer.types import Event, Mode, Waypoints


@pytest.fixture(scope="module")
def result(wall_map):
    pos = np.array([[1.5, 2.0, 0.2], [3.5, 3.0, 0.2], [6.0, 4.0, 2.6], [8.5, 5.0, 0.2], [10.5, 6.0, 0.2]])
    wps = Waypoints.from_arrays(
        "world",
        np.arange(5.0),
        pos,
        yaws=[0.3, np.nan, 1.0, np.nan, np.nan],
        modes=["ground", "ground", "air", "ground", "ground"],
    )
    return plan(wall_map, wps)


def test_mission_structure(result):
    traj = result.trajectory
    kinds = [p.kind for p in result.pieces]
    assert kinds == ["ground", "takeoff", "air", "land", "ground"]
    assert result.metrics.takeoffs == 1 and result.metrics.landings == 1
    k_take = traj.events.index(Event.TAKEOFF)
    k_land = traj.events.index(Event.LAND)
    assert traj.modes[k_take] is Mode.AIR and traj.modes[k_land] is Mode.GROUND
    assert all(m is Mode.GROUND for m in traj.modes[:k_take])
    assert all(m is Mode.AIR for m in traj.modes[k_take:k_land])
    # stopped at take-off and touchdown; the climb is vertical
    assert np.allclose(traj.velocity[[k_take, k_land]], 0.0, atol=1e-9)
    climb = result.pieces[1].motion
    assert np.allclose(climb.start[:2], climb.end[:2])
    assert np.all(np.diff(traj.t) > 0) and traj.t[0] == 0.0
    d = result.to_dict()
    assert set(d) == {"robot", "samples", "metrics"}
    contract = {"t", "position", "velocity", "acceleration", "yaw", "mode", "event"}
    assert set(d["samples"][0]) == contract | {"unobserved"}  # + the planner's per-sample flag
    assert d["robot"]["radius"] == 0.3 and d["robot"]["ride_height"] == 0.2


def test_collision_free_against_exact_geometry(result, wall_world):
    exact = wall_world.clearance(result.trajectory.position)
    assert exact.min() >= result.robot.radius


def test_limits_terrain_and_slip(result, wall_world):
    m, r = result.metrics, result.robot
    assert m.max_speed_mps.ground <= r.ground.max_speed * 1.01
    assert m.max_speed_mps.air <= r.air.max_speed * 1.01
    assert m.max_acceleration_mps2.air <= r.air.max_acceleration * 1.01
    assert m.max_ground_curvature_inv_m <= r.ground.max_curvature * 1.05
    assert m.max_side_slip_deg <= 5.0
    traj = result.trajectory
    ground = np.array([mm is Mode.GROUND for mm in traj.modes])
    floor = wall_world.floor(traj.position[ground, :2])
    assert np.max(np.abs(traj.position[ground, 2] - floor - r.ride_height)) < 0.05
    air = ~ground
    yaw_rate = np.abs(np.diff(np.unwrap(traj.yaw)) / np.diff(traj.t))
    assert yaw_rate[air[:-1]].max() <= r.air.max_yaw_rate * 1.01
    assert m.energy_j > 0 and m.waypoint_deviation_m.max < 0.5


def test_yaw_meets_ground_heading_at_touchdown_and_starts_at_waypoint_yaw(result):
    traj = result.trajectory
    assert traj.yaw[0] == pytest.approx(0.3)
    k = traj.events.index(Event.LAND)
    after = next(i for i in range(k, len(traj)) if np.hypot(*traj.velocity[i, :2]) > 0.1)
    heading = math.atan2(traj.velocity[after, 1], traj.velocity[after, 0])
    assert abs(math.remainder(traj.yaw[k] - heading, 2 * math.pi)) < math.radians(5)


def test_mode_tagged_control_points(result):
    pts, modes = result.control_points
    assert len(pts) == len(modes) and {Mode.GROUND, Mode.AIR} == set(modes)


def test_ground_only_mission_across_the_wall_is_infeasible(wall_map):
    pos = np.array([[1.5, 2.0, 0.0], [3.5, 3.0, 0.0], [8.5, 5.0, 0.0]])
    wps = Waypoints.from_arrays("world", [0, 1, 2], pos, modes=["ground"] * 3)
    with pytest.raises(
        PlanningInfeasibleError,
        match=r"segment 0 \(ground, waypoints 0→2\) is blocked: no traversable ground path",
    ):
        plan(wall_map, wps)


def test_start_frame_waypoints_are_refused(wall_map):
    wps = Waypoints.from_arrays("start", [0, 1], [[1, 1, 0], [2, 2, 0]])
    with pytest.raises(ValidationError, match="'world' frame"):
        plan(wall_map, wps)


def test_ground_waypoint_inside_an_obstacle_is_snapped(wall_map, wall_world):
    box = wall_world.boxes[0]
    inside = [box[0] + 0.1, (box[1] + box[4]) / 2, 0.0]  # just inside the box's west face
    pos = np.array([[1.5, 2.0, 0.0], inside])
    wps = Waypoints.from_arrays("world", [0, 1], pos, modes=["ground"] * 2)
    robot = RobotConfig()
    res = plan(wall_map, wps, robot)
    assert res.waypoints[1].moved > 0.1
    assert wall_world.clearance(res.trajectory.position).min() >= robot.radius


@pytest.mark.slow
def test_curvature_is_a_hard_limit_a_u_turn_too_tight_stops_and_turns_in_place():
    # a wall splits a 10 × 4 m floor; going round its end needs a turn radius of ~0.5 m, but
    # κ_max = 0.5 (radius 2 m): no smooth curve fits, so the robot stops at corners of the guide
    world = boxes_world([[-0.5, 1.9, -0.3, 8.0, 2.1, 1.0]], (10.0, 4.0))
    robot = dataclasses.replace(
        RobotConfig(), ground=dataclasses.replace(RobotConfig().ground, max_curvature=0.5)
    )
    result = plan(
        build_map(world.cloud, robot), Waypoints.from_arrays("world", [0, 1], [[1, 1, 0], [1, 3, 0]]), robot
    )
    assert len(result.pieces) > 1 and any("turns in place" in w for w in result.warnings)
    traj = result.trajectory
    V, A = traj.velocity, traj.acceleration
    assert np.max(planar_curvature(V, A, robot.planner.moving_speed)) <= robot.ground.max_curvature * 1.001
    assert result.metrics.max_ground_curvature_inv_m <= robot.ground.max_curvature * 1.001
    assert result.metrics.max_side_slip_deg <= 5.0
    assert world.clearance(traj.position).min() >= robot.radius
    assert np.linalg.norm(traj.position[-1, :2] - [1, 3]) < 0.05


def test_yaw_meets_the_ground_heading_even_when_the_flight_is_too_short_to_turn(wall_map):
    # land, then roll back towards −x: a 150° turn that a 0.1 rad/s yaw limit cannot make in
    # the air, so the robot finishes it hovering above the landing cell, then descends
    pos = np.array([[1.5, 2.0, 0.2], [3.5, 3.0, 0.2], [6.0, 4.0, 2.6], [8.5, 5.0, 0.2], [7.5, 6.5, 0.2]])
    modes = ["ground", "ground", "air", "ground", "ground"]
    wps = Waypoints.from_arrays("world", np.arange(5.0), pos, yaws=[0.3, *[np.nan] * 3, -2.0], modes=modes)
    slow = dataclasses.replace(RobotConfig(), air=dataclasses.replace(RobotConfig().air, max_yaw_rate=0.1))
    for robot in (RobotConfig(), slow):
        traj = plan(wall_map, wps, robot).trajectory
        k = traj.events.index(Event.LAND)
        after = next(i for i in range(k, len(traj)) if np.hypot(*traj.velocity[i, :2]) > 0.1)
        heading = math.atan2(traj.velocity[after, 1], traj.velocity[after, 0])
        assert abs(math.remainder(traj.yaw[k] - heading, 2 * math.pi)) < math.radians(3)
        air = np.array([m is Mode.AIR for m in traj.modes])
        rate = np.abs(np.diff(np.unwrap(traj.yaw)) / np.diff(traj.t))
        assert rate[air[:-1]].max() <= robot.air.max_yaw_rate * 1.01
        assert math.remainder(traj.yaw[-1] + 2.0, 2 * math.pi) == pytest.approx(
            0.0, abs=1e-6
        )  # faces its yaw
        assert np.all(np.diff(traj.t) > 0)


def test_a_blocked_leg_says_what_closes_it_off(wall_map):
    pos = np.array([[1.5, 2.0, 0.0], [8.5, 5.0, 0.0]])
    with pytest.raises(PlanningInfeasibleError) as info:
        plan(wall_map, Waypoints.from_arrays("world", [0, 1], pos))
    msg = str(info.value)
    assert "obstacles in the body's height band" in msg and "m² the robot can reach" in msg
    assert "no closer than" in msg


def test_a_ground_waypoint_that_cannot_be_placed_says_why(wall_world):
    # Outside the scan: the map is grown to include the waypoint but has no ground there.
    pos = np.array([[1.5, 2.0, 0.0], [20.0, 4.0, 0.0]])
    with pytest.raises(PlanningInfeasibleError, match=r"waypoint 1 at .* no measured ground"):
        plan(wall_world.cloud, Waypoints.from_arrays("world", [0, 1], pos))


def test_explain_ground_cell_names_the_cause(wall_map, wall_world):
    from tadreamer.planning.diagnose import explain_ground_cell

    robot = RobotConfig()
    wall_x = wall_world.wall_x

    def why(x: float, y: float) -> str:  # the map works in its local frame
        return explain_ground_cell(wall_map, wall_map.to_local(np.array([x, y])), 0.35, robot)

    assert why(wall_x, 4.0) == "is inside an obstacle"
    near = why(wall_x - 0.4, 4.0)
    assert near.startswith("is 0.") and "from an obstacle, closer than the body's 0.35 m clearance" in near
    assert "no measured ground" in why(-0.8, 4.0)


#: The trajectory JSON's metrics keys, in order (a file contract: extend, don't break).
METRICS_KEYS = [
    "length_m", "duration_s", "energy_j", "time_ground_s", "time_air_s", "min_clearance_m",
    "min_clearance_ground_m", "min_clearance_air_m", "max_speed_mps", "max_acceleration_mps2",
    "max_yaw_rate_radps", "max_ground_curvature_inv_m", "max_side_slip_deg", "max_ground_height_error_m",
    "takeoffs", "landings", "waypoint_deviation_m", "max_waypoint_shift_m", "optimizer_iterations",
    "samples", "unobserved_length_m", "unobserved_fraction", "imagined_length_m", "planning_time_s",
    "warnings",
]  # fmt: skip


def test_typed_pieces_and_metrics_and_the_file_they_give(result, tmp_path):
    assert [p.kind for p in result.pieces] == [
        PieceKind.GROUND, PieceKind.TAKEOFF, PieceKind.AIR, PieceKind.LAND, PieceKind.GROUND
    ]  # fmt: skip
    assert [p.kind.mode for p in result.pieces] == [p.mode for p in result.pieces]
    m = result.metrics
    assert isinstance(m, TrajectoryMetrics) and m.samples == len(result.trajectory)
    with pytest.raises(dataclasses.FrozenInstanceError):
        m.length_m = 0.0  # type: ignore[misc]
    doc = result.to_dict()
    assert list(doc["metrics"]) == METRICS_KEYS
    assert doc["metrics"]["max_speed_mps"] == {"ground": m.max_speed_mps.ground, "air": m.max_speed_mps.air}
    assert doc["metrics"]["waypoint_deviation_m"] == {"max": m.waypoint_deviation_m.max,
                                                      "mean": m.waypoint_deviation_m.mean}  # fmt: skip
    assert doc["metrics"]["planning_time_s"] == result.timing
    # the map has no sensor viewpoints: the flight (and only it) is reported as unobserved
    (warning,) = doc["metrics"]["warnings"]
    assert warning.startswith("segment 1 (air, waypoint 2): ") and "no sensor viewpoints" in warning
    assert 0 < m.unobserved_length_m < m.length_m and m.imagined_length_m == 0.0
    back = read_trajectory(write_trajectory(tmp_path / "t.json", result.to_document()))
    assert back.metrics == doc["metrics"]
    # the file records every parameter used: the robot comes back equal, fallback options included
    assert robot_config_from_dict(back.robot) == result.robot
    assert back.robot["planner"]["fallback"]["iterations_factor"] == 4


def test_waypoints_whose_stated_bound_exceeds_the_clearance_are_flagged(wall_map):
    """Issue 21: a calibrated waypoint's ``uncertainty_m`` reaches the planner; one larger than
    radius + safety margin is named in a warning (the path itself is unchanged)."""
    pos = np.array([[1.5, 2.0, 0.2], [3.5, 2.2, 0.2]])
    plain = Waypoints.from_arrays("world", [0.0, 1.0], pos)
    bounded = Waypoints.from_arrays("world", [0.0, 1.0], pos, uncertainties=[0.02, 0.9])
    a, b = plan(wall_map, plain), plan(wall_map, bounded)
    assert not any("states them only to within" in w for w in a.warnings)
    (flag,) = [w for w in b.warnings if "states them only to within" in w]
    assert flag.startswith("waypoints 1:") and "0.90 m" in flag
    np.testing.assert_array_equal(a.trajectory.position, b.trajectory.position)
