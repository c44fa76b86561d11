"""The stop of an object goal, refined once the object is measured (issue 20, item 6)."""

from __future__ import annotations

import numpy as np
import pytest

from tadreamer.mission.stop import refine_stop
from tadreamer.planning import RobotConfig
from tadreamer.types import Waypoints

ROBOT = RobotConfig()


def _floor(x0: float, x1: float) -> np.ndarray:
    gx, gy = np.meshgrid(np.arange(x0, x1, 0.05), np.arange(-1.0, 1.0, 0.05), indexing="ij")
    return np.column_stack([gx.ravel(), gy.ravel(), np.zeros(gx.size)])


def _box(x0: float, x1: float, height: float = 0.55) -> np.ndarray:
    """A box's surface points from x0 to x1 (y ±0.3, on the floor at z = 0)."""
    xs, ys, zs = np.arange(x0, x1, 0.05), np.arange(-0.3, 0.31, 0.05), np.arange(0.0, height, 0.05)
    faces = [np.stack(np.meshgrid([x], ys, zs, indexing="ij"), -1).reshape(-1, 3) for x in (x0, x1)]
    top = np.stack(np.meshgrid(xs, ys, [height], indexing="ij"), -1).reshape(-1, 3)
    return np.concatenate([*faces, top])


def _route(stop_x: float) -> Waypoints:
    z = ROBOT.ride_height
    pos = np.array([[0.0, 0.0, z], [2.0, 0.0, z], [stop_x, 0.0, z]])
    return Waypoints.from_arrays("world", np.arange(3.0), pos, modes=["ground"] * 3)


def test_a_stop_on_the_imagined_object_goes_to_the_measured_objects_approach_side():
    route = _route(4.2)  # the calibrated stop lies in the imagined box (4.1-4.6)
    imagined = np.concatenate([_floor(0.0, 6.0), _box(4.1, 4.6)])
    measured = np.concatenate([_floor(0.0, 6.0), _box(4.8, 5.3)])  # the box is 0.7 m farther
    out, note = refine_stop(route, route, measured, imagined, ROBOT)
    stop = out[-1].position
    clearance = ROBOT.radius + ROBOT.planner.safety_margin
    assert note is not None and "object goal" in note
    assert stop[0] == pytest.approx(4.8 - clearance, abs=0.06)  # next to it, on the side it comes from
    assert stop[1] == pytest.approx(0.0, abs=1e-9)
    assert stop[2] == route[-1].position[2]
    assert len(out) == len(route) and np.allclose(out.positions[:-1], route.positions[:-1])


def test_the_imagined_standoff_is_kept_in_front_of_the_measured_object():
    route = _route(3.6)  # 1.0 m in front of the imagined box
    imagined = np.concatenate([_floor(0.0, 6.0), _box(4.6, 5.1)])
    measured = np.concatenate([_floor(0.0, 6.0), _box(4.2, 4.7)])  # 0.4 m nearer
    out, note = refine_stop(route, route, measured, imagined, ROBOT)
    assert note is not None
    assert out[-1].position[0] == pytest.approx(3.2, abs=0.06)


@pytest.mark.parametrize(
    ("imagined_box", "measured_box"),
    [((4.1, 4.6), None), (None, (4.8, 5.3)), ((4.1, 4.6), (6.5, 7.0))],
    ids=["object not measured yet", "a place, not an object", "the measured object is another one"],
)
def test_the_stop_stays_where_nothing_says_where_the_object_is(imagined_box, measured_box):
    route = _route(4.2)
    imagined = np.concatenate([_floor(0.0, 8.0), *([_box(*imagined_box)] if imagined_box else [])])
    measured = np.concatenate([_floor(0.0, 8.0), *([_box(*measured_box)] if measured_box else [])])
    out, note = refine_stop(route, route, measured, imagined, ROBOT)
    assert note is None and out is route
