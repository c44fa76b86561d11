"""Safety on the robot's own map (issue 14, part 1): surfaces seen from below, unknown space,
landings on connected ground, and the start's footprint.

The sim cases use one ToF frame from the scenario's start pose, what the pipeline measures.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from tadreamer.errors import ConfigError, ValidationError
from tadreamer.experiments.planner_missions import (
    StandInImagination,
    run_start_frame,
    scenario_robot,
    start_frame_cloud,
)
from tadreamer.planning import PlanningInfeasibleError, RobotConfig, build_map, plan, robot_config_from_dict
from tadreamer.planning.segments import ground_components
from tadreamer.sim.fixtures.box_worlds import boxes_world
from tadreamer.sim.scenarios import get_scenario
from tadreamer.types import Mode, PointCloud, Waypoints

#: Ceiling heights of the two rooms whose routes fly over a barrier and land behind it.
CEILING = {"notice": 2.8, "red-box-2": 3.0}


@pytest.mark.parametrize("name", ["notice", "red-box-2"])
def test_without_a_viewpoint_the_ceiling_is_no_landing_place(name):
    # the reproduction: the start ToF frame in 'world', no viewpoint. The ceiling's
    # underside is the lowest surface behind the barrier; today the plan climbs above the
    # ceiling and lands on it. Now the last waypoint (on the floor) contradicts that "ground".
    scenario = get_scenario(name)
    cloud, _ = start_frame_cloud(scenario)
    # (the only free terrain near the last waypoint is the ceiling: another level, far above it)
    ceiling = r"(m below the map's ground there|on another level, [0-9.]+ m above) .* ceiling"
    with pytest.raises(PlanningInfeasibleError, match=ceiling):
        plan(cloud, scenario.route, scenario_robot(scenario))


@pytest.mark.parametrize("name", ["notice", "red-box-2"])
def test_a_ceiling_seen_from_below_is_an_overhead_obstacle(name):
    scenario = get_scenario(name)
    robot = scenario_robot(scenario)
    cloud, origin = start_frame_cloud(scenario)
    world = build_map(cloud, robot, include=scenario.route.positions, viewpoints=origin)
    top = world.to_world(world.overhead_points)  # the map's arrays are local
    assert len(top) > 100 and np.median(top[:, 2]) == pytest.approx(CEILING[name], abs=0.05)
    # the ceiling is not ground (a stray point or two where it meets a wall at most), and the
    # space above it (never seen) is occupied
    assert np.sum(world.to_world(world.ground_points)[:, 2] > CEILING[name] - 0.5) <= 2
    mid = top[np.abs(top[:, 1]) < 1.5]  # away from the side walls
    mid = mid[np.abs(mid[:, 0] - np.median(mid[:, 0])) < 0.5]  # and from the seen band's edges
    above = np.column_stack([mid[:, :2], np.full(len(mid), CEILING[name] + 0.5)])
    assert len(mid) > 20 and np.all(world.esdf.query(world.to_local(above))[0] < 0.0)
    # so the plan fails honestly (nothing measured behind the barrier) rather than land on top
    with pytest.raises(PlanningInfeasibleError, match="no measured ground"):
        plan(cloud, scenario.route, robot, viewpoints=origin)


@pytest.mark.parametrize("name", ["notice", "red-box-2"])
def test_the_route_behind_the_barrier_stays_under_the_ceiling_and_lands_on_the_floor(name):
    outcome = run_start_frame(name, StandInImagination())
    assert outcome.error is None, outcome.error
    assert all(outcome.checks.values()), outcome.checks  # exact world: collisions, ceilings, landings
    assert outcome.figures["max_z_m"] < CEILING[name] - outcome.result.robot.radius
    traj = outcome.result.trajectory
    assert traj.modes[-1] is Mode.GROUND and traj.position[-1, 2] < 0.5  # on the floor, not the ceiling


def test_the_trajectory_starts_where_the_robot_is():
    # notice: the ToF does not see the floor under the robot (its first floor point is ~0.5 m
    # ahead); today the first sample is 0.56–0.65 m ahead of the start
    outcome = run_start_frame("notice", StandInImagination())
    start = get_scenario("notice").route[0].position
    assert np.linalg.norm(outcome.result.trajectory.position[0] - start) < 0.01


def test_the_start_footprint_is_ground_even_where_the_sensor_does_not_look():
    # a forward-looking sensor: nothing measured behind the robot or within 0.5 m ahead of it,
    # so its own cell is no interpolation between measured rims (today: snapped 0.6 m ahead)
    world = boxes_world([], (8.0, 6.0))
    pts = world.cloud.points
    blind = pts[:, 0] < 1.5 + 0.5
    cloud = PointCloud(pts[~blind], frame="world")
    wps = Waypoints.from_arrays("world", [0, 1], [[1.5, 3.0, 0.2], [6.0, 3.0, 0.2]])
    result = plan(cloud, wps)
    assert np.allclose(result.trajectory.position[0], [1.5, 3.0, 0.2], atol=0.01)
    assert result.waypoints[0].moved < 1e-9
    # a start far above the measured ground around it is not made ground
    wps_high = Waypoints.from_arrays("world", [0, 1], [[1.5, 3.0, 1.7], [6.0, 3.0, 0.2]])
    with pytest.raises(ValidationError, match=r"1\.50 m above the measured ground around it"):
        plan(cloud, wps_high)


def test_unknown_space_is_an_explicit_policy():
    assert RobotConfig().planner.unknown == "free"
    with pytest.raises(ConfigError, match=r"planner.unknown: must be one of 'free', 'occupied'"):
        robot_config_from_dict({"planner": {"unknown": "maybe"}})
    scenario = get_scenario("notice")
    base = scenario_robot(scenario)
    strict = dataclasses.replace(base, planner=dataclasses.replace(base.planner, unknown="occupied"))
    cloud, _ = start_frame_cloud(scenario)
    with pytest.raises(ValidationError, match="needs the sensor viewpoints"):
        build_map(cloud, strict)
    # the landing behind the cabinets descends through space no ray crossed
    with pytest.raises(PlanningInfeasibleError, match=r"planner\.unknown = 'occupied'"):
        run_start_frame_with(strict, "notice")


def run_start_frame_with(robot: RobotConfig, name: str):
    from tadreamer.experiments.planner_missions import stand_in_imagination

    scenario = get_scenario(name)
    cloud, origin = start_frame_cloud(scenario)
    return plan(cloud, scenario.route, robot, viewpoints=origin, imagined=stand_in_imagination(scenario))


def test_the_result_says_how_much_runs_through_unobserved_space():
    result = run_start_frame("notice", StandInImagination()).result
    m = result.metrics
    assert 0 < m.unobserved_length_m < m.length_m and m.unobserved_fraction == pytest.approx(
        m.unobserved_length_m / m.length_m
    )
    legs = {leg.segment: leg for leg in result.legs}
    assert legs[1].mode is Mode.AIR and legs[1].unobserved_m > 0
    assert any(w.startswith("segment 1 (air") and "no sensor ray observed" in w for w in result.warnings)


def test_each_sample_says_whether_it_lies_in_unobserved_space_as_the_metric_counts():
    result = run_start_frame("notice", StandInImagination()).result
    flags = result.unobserved
    assert flags is not None and flags.shape == (len(result.trajectory),) and 0 < flags.sum() < len(flags)
    steps = np.linalg.norm(np.diff(result.trajectory.position, axis=0), axis=1)
    assert float(np.sum(steps[flags[:-1]])) == pytest.approx(result.metrics.unobserved_length_m, rel=1e-12)
    air = np.array([m is Mode.AIR for m in result.trajectory.modes])
    assert flags[air].any() and not flags[0]  # the landing behind the cabinets; the measured start
    samples = result.to_dict()["samples"]
    assert [s["unobserved"] for s in samples] == [bool(v) for v in flags]  # the file's per-sample flag


def _two_levels(ramp_slope_deg: float) -> PointCloud:
    """A 12 × 8 m lower floor inclined at 15° (rollable, too steep to land on) and a flat
    terrace 0.3 m up at x >= 7, joined to the floor at its far end (y > 7) by a ramp."""
    res = 0.05
    x, y = np.meshgrid(np.arange(0, 12, res), np.arange(0, 8, res), indexing="ij")
    floor = math.tan(math.radians(15)) * (7.0 - x)
    ramp_len = 0.3 / math.tan(math.radians(ramp_slope_deg))
    ramp = (y > 7.0) & (x > 7.0 - ramp_len) & (x < 7.0)
    z = np.where(x >= 7.0, 0.3, np.where(ramp, 0.3 * (x - 7.0 + ramp_len) / ramp_len, floor.clip(0)))
    z = np.where((x < 7.0) & ~ramp, floor, z)
    pts = [np.column_stack([x.ravel(), y.ravel(), z.ravel()])]
    face_y = np.arange(0, 7.0, res)
    face_z = np.arange(0, 0.3, res)
    fy, fz = np.meshgrid(face_y, face_z, indexing="ij")
    pts.append(np.column_stack([np.full(fy.size, 7.0), fy.ravel(), fz.ravel()]))  # the terrace's cliff
    return PointCloud(np.concatenate(pts), frame="world")


def test_ground_components_split_levels_joined_only_by_a_step_or_an_unrollable_ramp():
    robot = RobotConfig()
    world = build_map(_two_levels(35.0), robot)
    comp = ground_components(world, robot)
    lab = world.terrain.cell_values(comp, np.array([[4.0, 3.0], [9.0, 3.0], [4.0, 6.0]]))
    assert lab[0] == lab[2] != lab[1] and lab.min() > 0


def test_a_landing_is_only_on_ground_connected_to_the_next_ground_waypoint():
    # the floor near the goal is too steep to land on (15° > 12°); the nearest flat free cells
    # are on the terrace, which the robot cannot roll down from (0.3 m step, 35° ramp)
    robot = RobotConfig()
    world = build_map(_two_levels(35.0), robot, include=np.array([[1.0, 3.0, 0.0], [6.4, 3.0, 0.0]]))
    h = world.terrain.height_at(world.to_local(np.array([[1.0, 3.0], [6.4, 3.0]])))[0]
    h = h + world.offset[2] + robot.ride_height
    wps = Waypoints.from_arrays(
        "world",
        [0, 1, 2],
        [[1.0, 3.0, h[0]], [3.7, 3.0, 2.5], [6.4, 3.0, h[1]]],
        modes=["ground", "air", "ground"],
    )
    with pytest.raises(PlanningInfeasibleError, match="on ground connected to it"):
        plan(world, wps, robot)


def test_voxel_means_sum_as_add_at_did(rng):
    """The normals' voxel means: per-voxel sums by bincount, bit for bit the sums np.add.at made
    (both add each voxel's points in input order)."""
    from tadreamer.planning.visibility import _voxel_means

    for _ in range(10):
        pts = rng.normal(size=(int(rng.integers(1, 20000)), 3)) * rng.uniform(0.1, 20.0)
        inverse, means = _voxel_means(pts, 0.1)
        want = np.zeros_like(means)
        np.add.at(want, inverse, pts)
        want /= np.bincount(inverse, minlength=len(means))[:, None]
        assert np.array_equal(want.view(np.int64), means.view(np.int64))
