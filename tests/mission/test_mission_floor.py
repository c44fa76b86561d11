"""Floor no return fell on, seen empty above (issue 20): the ToF's blind ring in front of a robot
on the ground closed it in on red-box-2 seed 0; under a hover the rays never come low enough."""

from __future__ import annotations

import numpy as np

from tadreamer.mission.floor import plan_with_seen_floor, seen_floor, with_floor
from tadreamer.mission.measured_map import MeasuredMap
from tadreamer.planning import RobotConfig, build_map, plan
from tadreamer.planning.grid import Grid
from tadreamer.planning.visibility import carve_free, seen_from_below
from tadreamer.sim.fixtures.box_worlds import boxes_world
from tadreamer.types import Mode, PointCloud, Waypoints

ROBOT = RobotConfig()  # radius 0.3, ride height 0.2: its start footprint covers 0.5 m
#: A 1 m box beside the route (the map needs an obstacle to classify the floor against).
BOX = [[5.0, 3.8, 0.0, 5.6, 4.4, 1.0]]


def _scan(eye: np.ndarray, blind: float) -> MeasuredMap:
    """The box world's floor and box as a ToF at ``eye`` looking along +x measures them: within
    ±35° of its heading, none within ``blind`` (m, x-y) of it (what it misses in front of it or
    under it)."""
    world = boxes_world(BOX, size=(8.0, 6.0), rng=5)
    d = world.cloud.points - eye
    seen = (np.hypot(d[:, 0], d[:, 1]) > blind) & (np.abs(np.arctan2(d[:, 1], d[:, 0])) < np.radians(35))
    return MeasuredMap.empty(0.01, 400_000).add(world.cloud.points[seen], eye)[0]


def _mission(start: np.ndarray) -> Waypoints:
    return Waypoints.from_arrays(
        "world", np.arange(2.0), np.array([start, [7.0, 3.0, 0.2]]), modes=["ground", "ground"]
    )


def _map(measured: MeasuredMap, wps: Waypoints):
    return build_map(
        measured.cloud(), ROBOT, include=wps.positions, viewpoints=measured.viewpoints, start=wps[0].position
    )


def test_the_ring_in_front_of_a_robot_on_the_ground_is_floor_seen_empty_above():
    start = np.array([2.0, 3.0, 0.2])
    measured = _scan(start, blind=0.7)  # the camera at the ride height sees the floor from 0.7 m on
    world = _map(measured, _mission(start))
    floor, note = seen_floor(world, ROBOT, start[None], 1.5)
    r = np.hypot(floor[:, 0] - start[0], floor[:, 1] - start[1])
    ahead = floor[:, 0] > start[0]
    # the unmeasured ring ahead, beyond the start's footprint, at the measured floor's level
    assert ahead.sum() >= 40 and r.min() > 0.4 and r.max() <= 1.5 + 0.1
    assert np.all(np.abs(floor[:, 2]) < 0.02) and note is not None and "seen empty above" in note
    # no measured column is touched
    cells = world.terrain.grid.index(world.to_local(floor))
    assert not world.terrain.observed[cells[:, 0], cells[:, 1]].any()


def test_the_floor_under_a_hover_is_not_taken():
    eye = np.array([2.0, 3.0, 1.2])  # hovering: the rays pass 0.5 m and more above the floor below
    measured = _scan(eye, blind=0.9)
    wps = _mission(np.array([2.0, 3.0, 1.2]))
    world = build_map(measured.cloud(), ROBOT, include=wps.positions, viewpoints=measured.viewpoints)
    floor, _ = seen_floor(world, ROBOT, eye[None], 1.5)
    r = np.hypot(floor[:, 0] - eye[0], floor[:, 1] - eye[1])
    assert not np.any(r < 0.5)  # nothing under the robot: a landing there stays on measured floor


def test_the_added_floor_carves_nothing_and_a_working_plan_is_kept():
    start = np.array([2.0, 3.0, 0.2])
    measured = _scan(start, blind=0.7)
    wps = _mission(start)
    world = _map(measured, wps)
    floor, _ = seen_floor(world, ROBOT, start[None], 1.5)
    cloud, viewpoints = with_floor(measured.cloud(), measured.viewpoints, floor)
    added = np.arange(len(measured), len(cloud))
    assert np.array_equal(cloud.points[added], floor)
    origin = np.asarray(cloud.attributes["viewpoint"])[added]
    assert np.array_equal(viewpoints[origin], floor)  # each its own viewpoint: a zero-length ray
    grid = Grid.covering(floor.min(axis=0) - 1.0, floor.max(axis=0) + 1.0, 0.1)
    assert not carve_free(grid, floor, viewpoints, origin, 0.15).any()
    below, _ = seen_from_below(floor, viewpoints[origin], 0.1)
    assert not below.any()
    notes: list[str] = []
    empty = PointCloud(np.zeros((0, 3)), {}, "world")
    result = plan_with_seen_floor(world, measured, wps, empty, ROBOT, "strict", Mode.GROUND, None, notes)
    assert np.array_equal(result.trajectory.position, plan(world, wps, ROBOT).trajectory.position)
    assert notes == []  # the plan worked on the map as it was: no floor added
