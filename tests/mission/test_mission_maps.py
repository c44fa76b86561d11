"""One replan's maps built once each (issue 20, iteration time), and the map-wide KD-trees the
replan no longer builds: each gives what the formulation it replaces gives, exactly."""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from tadreamer.mission.floor import with_floor
from tadreamer.mission.loop import PHANTOM_M, unmeasured
from tadreamer.mission.maps import MapBuilds
from tadreamer.mission.measured_map import MeasuredMap
from tadreamer.mission.replan import ground_on_map, near_xy
from tadreamer.planning import RobotConfig, build_map, robot_config_from_dict
from tadreamer.sim.fixtures.box_worlds import boxes_world
from tadreamer.types import Waypoints

ROBOT = RobotConfig()


def _map() -> MeasuredMap:
    world = boxes_world([[5.0, 3.8, 0.0, 5.6, 4.4, 1.0]], size=(10.0, 8.0), rng=3)
    eye = np.array([0.5, 4.0, 0.3])
    return MeasuredMap.empty(0.01, 400_000).add(world.cloud.points, eye)[0]


def _route(*xy: tuple[float, float]) -> Waypoints:
    pos = np.array([[x, y, 0.2] for x, y in xy])
    return Waypoints.from_arrays("world", np.arange(float(len(pos))), pos, modes=["ground"] * len(pos))


def test_near_xy_keeps_every_point_within_reach_of_the_queries():
    rng = np.random.default_rng(0)
    points = rng.uniform(-5, 5, (20_000, 3))
    around = rng.uniform(-1, 1, (50, 3))
    kept = near_xy(points, around, 0.3)
    d, _ = cKDTree(around[:, :2]).query(points[:, :2])
    must = points[d <= 0.3]
    assert len(must) and {tuple(p) for p in must} <= {tuple(p) for p in kept}
    assert len(kept) < len(points) / 4  # and not the whole map


def test_unmeasured_is_the_whole_map_tree_answer():
    rng = np.random.default_rng(1)
    measured = np.column_stack([rng.uniform(0, 6, (30_000, 2)), rng.normal(0, 0.02, 30_000)])
    measured[:2000, 2] += 0.5  # a raised patch
    imagined = np.column_stack([rng.uniform(-2, 8, (4000, 2)), rng.normal(0.1, 0.1, 4000)])
    d, idx = cKDTree(measured[:, :2]).query(imagined[:, :2], k=8, distance_upper_bound=0.3)
    near = np.isfinite(d)
    z = np.where(near, measured[np.minimum(idx, len(measured) - 1), 2], -np.inf).max(axis=1)
    expected = imagined[~(near.any(axis=1) & (imagined[:, 2] > z + PHANTOM_M))]
    got = unmeasured(imagined, measured, 0.3)
    assert 0 < len(got) < len(imagined)
    assert np.array_equal(got, expected)


def test_ground_on_map_takes_the_ball_of_each_waypoint_as_the_tree_did():
    measured = _map()
    route = _route((1.0, 4.0), (3.0, 2.0), (5.3, 4.1), (9.0, 7.5))
    got = ground_on_map(route, measured.points, 0.25)
    tree = cKDTree(measured.points[:, :2])
    for w, g in zip(route.items, got.items, strict=True):
        below = measured.points[tree.query_ball_point(w.position[:2], 0.4), 2]
        below = below[below <= w.position[2] + 1.0]
        assert g.position[2] == float(np.percentile(below, 20)) + 0.25


def _arrays(m) -> list[np.ndarray]:
    return [m.terrain.height, m.esdf.grid.origin, m.ground_points, m.obstacle_points, m.seen_free, m.offset]


def test_a_prefix_that_selects_what_the_route_did_gets_the_same_map_built_once():
    measured = _map()
    robot = robot_config_from_dict({"planner": {"corridor": 2.0}})
    builds = MapBuilds(measured, None, robot)
    route = _route((1.0, 4.0), (4.0, 3.0), (4.0, 3.0))  # the last leg adds no corridor
    whole = builds.build(route.positions, route[0].position)
    prefix = builds.build(route.positions[:2], route[0].position)
    assert prefix is whole and (builds.built, builds.reused) == (1, 1)
    start = route[0].position
    direct = build_map(
        measured.cloud(), robot, include=route.positions[:2], viewpoints=measured.viewpoints, start=start
    )
    for a, b in zip(_arrays(prefix), _arrays(direct), strict=True):
        assert np.array_equal(a, b)
    shorter = builds.build(route.positions[:1], route[0].position)  # a corridor of its own
    assert shorter is not whole and builds.built == 2


def test_a_floor_map_is_built_once_per_floor_and_apart_from_the_plain_map():
    measured = _map()
    builds = MapBuilds(measured, None, ROBOT)
    route = _route((1.0, 4.0), (4.0, 3.0))
    plain = builds.build(route.positions, route[0].position)
    floor = np.array([[1.3, 4.0, 0.0], [1.35, 4.05, 0.0]])
    with_floor_args = (*with_floor(measured.cloud(), measured.viewpoints, floor), floor)
    first = builds.build(route.positions, route[0].position, with_floor_args)
    again = builds.build(route.positions, route[0].position, with_floor_args)
    assert first is not plain and again is first and (builds.built, builds.reused) == (2, 1)
    assert len(first.ground_points) > len(plain.ground_points)  # the floor is in it
