"""Replanning from the robot's state: progress along the route, decision points off mode changes,
replans joined continuously (position, velocity, acceleration, mode), obstacles found ahead."""

from __future__ import annotations

import numpy as np
import pytest

from tadreamer.frames import Frame
from tadreamer.mission.replan import (
    brake,
    contradictions,
    decision_time,
    ground_on_map,
    join,
    remaining_waypoints,
    state_at,
)
from tadreamer.planning import plan, robot_config_from_dict
from tadreamer.types import Event, Mode, PointCloud, Trajectory, Waypoints

ROBOT = robot_config_from_dict({"radius": 0.2, "ride_height": 0.25, "body_height": 0.4})


def _floor(x0: float = -2.0, x1: float = 8.0, y: float = 3.0) -> PointCloud:
    xs, ys = np.meshgrid(np.arange(x0, x1, 0.05), np.arange(-y, y, 0.05))
    pts = np.stack([xs.ravel(), ys.ravel(), np.zeros(xs.size)], axis=1)
    return PointCloud(pts, {}, Frame.WORLD)


def _ground_plan(points, cloud=None):
    wps = Waypoints.from_arrays("world", np.arange(len(points)), points, modes=[Mode.GROUND] * len(points))
    return plan(cloud or _floor(), wps, ROBOT).trajectory


@pytest.fixture(scope="module")
def old_and_new():
    old = _ground_plan([[0, 0, 0.25], [3, 0, 0.25], [6, 0, 0.25]])
    at = 0.45 * float(old.t[-1])
    p, v, _, _, mode = state_at(old, at)
    assert np.linalg.norm(v) > 0.1 and mode is Mode.GROUND  # the robot is moving there
    new = _ground_plan([p, [4.0, 1.5, 0.25], [6.0, 1.5, 0.25]])
    return old, at, new


def test_a_replan_joins_the_executing_trajectory_without_a_jump(old_and_new):
    old, at, _ = old_and_new
    p, v, _, _, mode = state_at(old, at)
    stopping = brake(old, at, 0.8)
    assert np.allclose(stopping.position[0], p) and np.allclose(stopping.velocity[0], v)
    stop = stopping.position[-1]
    assert np.linalg.norm(stopping.velocity[-1]) == 0.0
    assert np.linalg.norm(stop - p) == pytest.approx(0.5 * np.linalg.norm(v) ** 2 / 0.8, rel=0.05)
    new = _ground_plan([stop, [4.5, 1.5, 0.25], [6.0, 1.5, 0.25]])
    assert np.linalg.norm(new.velocity[0]) < 1e-9  # a plan starts at rest
    joined = join(stopping, new)
    assert np.allclose(joined.position[0], p) and np.allclose(joined.velocity[0], v)
    assert all(m is mode for m in joined.modes[: len(stopping)])
    # no jump anywhere: positions move as the velocities say, velocities within the limit
    dt = np.diff(joined.t)[:, None]
    assert np.all(dt > 0)
    drift = np.diff(joined.position, axis=0) - 0.5 * (joined.velocity[1:] + joined.velocity[:-1]) * dt
    assert np.abs(drift).max() < 0.005
    accel = np.linalg.norm(np.diff(joined.velocity, axis=0) / dt, axis=1)
    assert accel.max() <= ROBOT.ground.max_acceleration + 0.05
    # braking stays on the path being executed
    s_old = old.position[(old.t >= at)]
    gap = np.min(np.linalg.norm(stopping.position[:, None, :] - s_old[None, :, :], axis=2), axis=1)
    assert gap.max() < 0.05


def test_no_braking_is_needed_when_the_robot_is_at_rest(old_and_new):
    old, _, _ = old_and_new
    stopping = brake(old, float(old.t[-1]), 0.8)
    assert len(stopping) == 1
    from_here = _ground_plan([stopping.position[-1], [6.0, 1.5, 0.25]])
    assert np.allclose(from_here.position[0], stopping.position[-1])
    assert join(stopping, from_here) is from_here


def test_a_plan_that_starts_a_little_elsewhere_is_reached_by_a_connector(old_and_new):
    old, _, new = old_and_new
    stopping = brake(old, float(old.t[-1]), 0.8)  # at rest at the old plan's end
    gap = np.linalg.norm(new.position[0] - stopping.position[-1])
    assert gap > 0.5
    joined = join(stopping, new, speed=0.3)
    assert np.allclose(joined.position[0], stopping.position[-1]) and np.allclose(joined.velocity[0], 0)
    dt = np.diff(joined.t)[:, None]
    drift = np.diff(joined.position, axis=0) - 0.5 * (joined.velocity[1:] + joined.velocity[:-1]) * dt
    assert np.abs(drift).max() < 0.005  # no jump: it moves there
    assert (
        np.linalg.norm(joined.velocity, axis=1).max()
        <= max(0.3, np.linalg.norm(new.velocity, axis=1).max()) + 1e-9
    )
    assert np.allclose(joined.position[-1], new.position[-1])


def test_progress_along_the_route_never_goes_back():
    route = Waypoints.from_arrays(
        "world", [0, 1, 2, 3], [[0, 0, 0], [2, 0, 0], [4, 0, 0], [6, 0, 0]], modes=[Mode.GROUND] * 4
    )
    rest, k = remaining_waypoints(route, np.array([2.5, 0.2, 0.0]), Mode.GROUND, 0)
    assert k == 1 and len(rest) == 3 and np.allclose(rest[0].position, [2.5, 0.2, 0.0])
    assert np.allclose(rest.positions[1:], [[4, 0, 0], [6, 0, 0]])
    back, k2 = remaining_waypoints(route, np.array([0.5, 0.0, 0.0]), Mode.GROUND, k)
    assert k2 == 1 and len(back) == 3  # behind the last one reached: the route ahead is kept
    end, k3 = remaining_waypoints(route, np.array([6.2, 0.0, 0.0]), Mode.GROUND, k2)
    assert k3 == 3 and len(end) == 2 and np.allclose(end[1].position, [6, 0, 0])


def test_a_decision_point_is_moved_off_a_take_off():
    floor = _floor()
    wps = Waypoints.from_arrays(
        "world",
        [0, 1, 2, 3],
        [[0, 0, 0.25], [1.0, 0, 0.25], [1.0, 0, 1.2], [4.0, 0, 1.2]],
        modes=[Mode.GROUND, Mode.GROUND, Mode.AIR, Mode.AIR],
    )
    traj = plan(floor, wps, ROBOT).trajectory
    takeoff = float(traj.t[next(i for i, e in enumerate(traj.events) if e is not None)])
    until = decision_time(traj, horizon_m=100.0, horizon_s=takeoff + 0.1 - float(traj.t[0]), settle_s=1.0)
    assert until > takeoff + 0.1  # not inside the vertical rise
    _, v, _, _, mode = state_at(traj, until)
    assert mode is Mode.AIR and np.linalg.norm(v) < 1e-2  # at rest after it
    before = decision_time(traj, horizon_m=100.0, horizon_s=takeoff - 0.5, settle_s=1.0)
    assert before >= takeoff  # within settle_s before the event: moved past it too
    short = decision_time(traj, horizon_m=0.5, horizon_s=100.0, settle_s=0.2)
    s = np.concatenate([[0], np.cumsum(np.linalg.norm(np.diff(traj.position, axis=0), axis=1))])
    assert np.interp(short, traj.t, s) == pytest.approx(0.5, abs=0.02)


def test_an_obstacle_ahead_on_new_returns_is_found_and_the_ground_is_not():
    traj = _ground_plan([[0, 0, 0.25], [3, 0, 0.25], [6, 0, 0.25]])
    xs, ys = np.meshgrid(np.arange(0, 6, 0.05), np.arange(-1, 1, 0.05))
    ground = np.stack([xs.ravel(), ys.ravel(), np.zeros(xs.size)], axis=1)
    assert len(contradictions(traj, ground, 0.2, 0.25, 0.1)) == 0
    box = np.array([[4.0, y, z] for y in np.arange(-0.3, 0.3, 0.05) for z in np.arange(0.0, 0.5, 0.05)])
    hits = contradictions(traj, np.vstack([ground, box]), 0.2, 0.25, 0.1)
    assert len(hits) and np.all(np.abs(traj.position[hits, 0] - 4.0) < 0.3)


def test_ground_waypoints_ride_on_the_measured_floor_not_a_box_beside_it():
    floor = _floor().points
    box = np.array([[2.2, y, 0.5] for y in np.arange(-0.2, 0.2, 0.05)])
    route = Waypoints.from_arrays(
        "world", [0, 1, 2, 3], [[1, 0, 0.05], [2, 0, -0.3], [2, 0, 1.5], [20, 0, 0.0]],
        modes=[Mode.GROUND, Mode.GROUND, Mode.AIR, Mode.GROUND],
    )  # fmt: skip
    moved = ground_on_map(route, np.vstack([floor, box]), ride_height=0.25)
    lifted = route.with_positions(route.positions + np.array([0, 0, 1.0]))
    high = ground_on_map(lifted, floor, ride_height=0.25)
    assert high.positions[3, 2] == 1.0  # above it: kept
    assert np.allclose(moved.positions[:2, 2], 0.25)
    assert moved.positions[2, 2] == 1.5  # flying waypoints keep their height
    assert moved.positions[3, 2] == 0.25  # nothing measured there: not below the last floor


def test_imagined_surfaces_above_what_was_measured_are_dropped_and_fillers_kept():
    from tadreamer.mission.loop import unmeasured

    floor = _floor(0.5, 4.0).points
    imagined = np.array([[1.0, 0.0, 0.15], [1.0, 0.0, -0.1], [0.1, 0.0, 0.02], [6.0, 0.0, 0.5]])
    kept = unmeasured(imagined, floor, 0.3)
    # above the measured floor: a phantom; below it, beside the measured area, or where nothing
    # was measured: kept
    assert kept.tolist() == imagined[1:].tolist()


def _takeoff_plan():
    wps = Waypoints.from_arrays(
        "world",
        [0, 1, 2, 3, 4],
        [[0, 0, 0.25], [1.0, 0, 0.25], [1.0, 0, 1.2], [4.0, 0, 1.2], [4.0, 0, 0.25]],
        modes=[Mode.GROUND, Mode.GROUND, Mode.AIR, Mode.AIR, Mode.GROUND],
    )
    return plan(_floor(), wps, ROBOT).trajectory


def test_a_decision_at_the_take_off_event_waits_for_the_climb_and_one_in_a_descent_for_touch_down():
    planned = _takeoff_plan()
    events = [i for i, e in enumerate(planned.events) if e is not None]
    i = events[0]
    # the sampler puts an event between two grid samples, the climb starting at rest after it
    # (kfc seed 1): the event's sample again, at rest, 2 ms later
    traj = Trajectory(
        np.insert(planned.t, i + 1, planned.t[i] + 0.002),
        np.insert(planned.position, i + 1, planned.position[i], axis=0),
        np.insert(planned.velocity, i + 1, 0.0, axis=0),
        np.insert(planned.acceleration, i + 1, 0.0, axis=0),
        np.insert(planned.yaw, i + 1, planned.yaw[i]),
        (*planned.modes[: i + 1], planned.modes[i], *planned.modes[i + 1 :]),
        (*planned.events[: i + 1], None, *planned.events[i + 1 :]),
    )
    takeoff, land = float(traj.t[i]), float(traj.t[events[1] + 1])
    until = decision_time(traj, horizon_m=100.0, horizon_s=takeoff - float(traj.t[0]), settle_s=0.2)
    p, v, _, _, mode = state_at(traj, until)
    # at the top of the climb, not at the lift-off point "flying" at the ride height
    assert mode is Mode.AIR and p[2] > 0.25 + 0.5 and np.linalg.norm(v) < 1e-2
    zs = traj.position[:, 2]
    high = np.flatnonzero((traj.t < land) & (zs > 0.7) & (zs < 0.8))
    mid_descent = float(traj.t[high[-1]])  # half way down to the landing cell
    assert land - mid_descent > 0.5
    until = decision_time(traj, horizon_m=100.0, horizon_s=mid_descent - float(traj.t[0]), settle_s=0.2)
    _, _, _, _, mode = state_at(traj, until)
    assert until == pytest.approx(land, abs=0.06) and mode is Mode.GROUND


def test_a_replan_in_the_air_short_of_the_lift_off_waypoint_adds_no_landing():
    route = Waypoints.from_arrays(
        "world",
        [0, 1, 2, 3, 4, 5],
        [[0, 0, 0.25], [1.0, 0, 0.25], [2.0, 0, 0.25], [2.5, 0, 1.2], [5.0, 0, 1.2], [6.0, 0, 0.25]],
        modes=[Mode.GROUND, Mode.GROUND, Mode.GROUND, Mode.AIR, Mode.AIR, Mode.GROUND],
    )
    # the robot took off a hair before the route's lift-off waypoint and is in the air there
    rest, k = remaining_waypoints(route, np.array([1.99, 0.0, 0.25]), Mode.AIR, 0)
    assert k == 2 and [w.mode for w in rest] == [Mode.AIR, Mode.AIR, Mode.AIR, Mode.GROUND]
    traj = plan(_floor(), rest, ROBOT).trajectory
    landings = [e for e in traj.events if e is not None]
    assert landings == [Event.LAND]  # the route's one landing, at its end, and no take-off
    rolling, k2 = remaining_waypoints(route, np.array([1.99, 0.0, 0.25]), Mode.GROUND, 0)
    assert k2 == 1 and rolling[1].mode is Mode.GROUND  # rolling there, the lift-off is still ahead


def test_a_ceiling_over_an_unseen_floor_is_not_the_ground_of_a_waypoint():
    floor = _floor(-2.0, 2.0).points  # the floor seen near the start only
    xs, ys = np.meshgrid(np.arange(4.0, 8.0, 0.05), np.arange(-1.0, 1.0, 0.05))
    ceiling = np.stack([xs.ravel(), ys.ravel(), np.full(xs.size, 2.8)], axis=1)
    route = Waypoints.from_arrays(
        "world", [0, 1], [[1, 0, 0.25], [6.0, 0, 0.3]], modes=[Mode.GROUND, Mode.GROUND]
    )
    moved = ground_on_map(route, np.vstack([floor, ceiling]), ride_height=0.25)
    assert moved.positions[0, 2] == pytest.approx(0.25)
    assert moved.positions[1, 2] == pytest.approx(0.3)  # not 2.8 + 0.25: its floor is not measured
    seen = ground_on_map(route, np.vstack([floor, ceiling, _floor(5.0, 7.0, 1.0).points]), 0.25)
    assert seen.positions[1, 2] == pytest.approx(0.25)  # the floor under it, once measured
