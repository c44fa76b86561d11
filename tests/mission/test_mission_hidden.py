"""Imagined floor behind a measured obstacle is not trusted (mission.hidden): the plan around an
obstacle seen from one side keeps the body's clearance from its unseen back (red-box-1+box seed 2
rounded the arrived box 0.10 m from its unseen corner, square+person seed 1 passed the person
0.15 m from its unseen back; the 0.2 m body touched both)."""

from __future__ import annotations

import numpy as np

from tadreamer.frames import Frame
from tadreamer.mission.hidden import HIDDEN_DEPTH_M, hidden_by_obstacles
from tadreamer.planning import RobotConfig, build_map, plan
from tadreamer.planning.clearance import body_clearance
from tadreamer.types import Mode, PointCloud, Waypoints

STEP, TOP = 0.1, 0.45
SENSOR = np.array([0.8, 0.25, 0.25])
#: The box: x 2.0-2.4, y 0.0-0.5, 0.5 m high (less deep than HIDDEN_DEPTH_M); the robot saw its
#: face at x = 2.0 only, from SENSOR.
BOX = (2.0, 2.4, 0.0, 0.5)


def _grid(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    a, b = np.meshgrid(x, y, indexing="ij")
    return np.stack([a.ravel(), b.ravel()], axis=1)


def _hidden(imagined: np.ndarray, measured: np.ndarray) -> np.ndarray:
    origins = np.tile(SENSOR, (len(measured), 1))
    return hidden_by_obstacles(imagined, measured, origins, step=STEP, band_top=TOP)


def _scene(step: float = 0.05) -> tuple[np.ndarray, np.ndarray]:
    """(measured, imagined) clouds: the floor measured up to the seen face (x < 2.0; beyond it the
    frames saw no floor), the face, and an imagined floor everywhere (the imagination had no box)."""
    xy = _grid(np.arange(0.0, 4.0, step), np.arange(-1.5, 2.0, step))
    x0, _, y0, y1 = BOX
    seen = xy[:, 0] < x0
    floor = np.column_stack([xy[seen], np.zeros(seen.sum())])
    zs = np.arange(0.0, 0.5, step)
    front = np.array([[x0, y, z] for y in np.arange(y0, y1, step) for z in zs])
    measured = np.vstack([floor, front])
    imagined = np.column_stack([xy, np.full(len(xy), 0.02)])
    return measured, imagined


def test_imagined_floor_just_behind_the_seen_faces_is_hidden_and_nowhere_else():
    measured, imagined = _scene()
    hidden = _hidden(imagined, measured)
    x0, x1, y0, y1 = BOX
    inside = (
        (imagined[:, 0] > x0 + 0.1)
        & (imagined[:, 0] < x1)
        & (imagined[:, 1] > y0 + 0.1)
        & (imagined[:, 1] < y1)
    )
    assert hidden[inside].mean() > 0.9  # the box's unseen inside, up to its back
    on_floor = np.hypot(*(imagined[:, :2] - [1.0, 1.0]).T) < 0.5  # measured floor in front
    assert not hidden[on_floor].any()
    far = imagined[:, 0] > x0 + HIDDEN_DEPTH_M + 0.15
    assert not hidden[far].any()  # deeper behind the face the imagination is kept
    high = imagined[inside] + [0.0, 0.0, 0.6]  # imagined above the body's band (an overhang) stays
    assert not _hidden(high, measured).any()
    beside = (imagined[:, 0] > x0) & (imagined[:, 0] < x1) & (imagined[:, 1] < y0 - 0.2)
    assert not hidden[beside].any()  # not behind the face as the sensor saw it


def test_a_plan_round_the_seen_corner_keeps_the_body_clear_of_the_unseen_back():
    measured, imagined = _scene()
    robot = RobotConfig(radius=0.2, ride_height=0.25, body_height=0.4)
    z = robot.ride_height
    wps = Waypoints.from_arrays(
        "world", [0, 1, 2], [[1.0, 1.3, z], [2.5, 0.7, z], [3.3, 0.2, z]], modes=["ground"] * 3
    )
    cloud = PointCloud(measured, {}, Frame.WORLD)

    def clearance(im: np.ndarray) -> float:
        world = build_map(cloud, robot, include=wps.positions, imagined=PointCloud(im, {}, Frame.WORLD))
        p = plan(world, wps, robot).trajectory.position
        x0, x1, y0, y1 = BOX
        dx = np.maximum(np.maximum(x0 - p[:, 0], p[:, 0] - x1), 0.0)
        dy = np.maximum(np.maximum(y0 - p[:, 1], p[:, 1] - y1), 0.0)
        return float(np.hypot(dx, dy).min())

    hidden = _hidden(imagined, measured)
    assert clearance(imagined) < robot.radius  # on the raw imagination: through the unseen box
    assert clearance(imagined[~hidden]) >= body_clearance(robot, Mode.GROUND) - 0.02
