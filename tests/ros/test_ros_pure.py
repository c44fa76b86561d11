"""The ROS adapter's ROS-free parts: the tf buffer, the conversions and the live world (no rospy)."""

from __future__ import annotations

import json
import math
import threading
import time

import numpy as np
import pytest

from tadreamer.errors import ConfigError
from tadreamer.frames import M_START_CAM, make_transform, rotation_from_yaw, transform_points
from tadreamer.io.ros_messages.tf import StampedTransform
from tadreamer.ros.convert import T_CAMERA_BODY, marker_specs, modes_json, path_poses, status_json
from tadreamer.ros.live_world import LiveWorld, LiveWorldConfig, ObservationTimeoutError, ShutdownError
from tadreamer.ros.node import world_config_from_params
from tadreamer.ros.tf_buffer import TfBuffer, TransformUnavailableError
from tadreamer.types import Event, Mode, Trajectory, Waypoint, Waypoints

S = 1_000_000_000
T_MAP_ODOM = make_transform(rotation_from_yaw(math.pi / 2), [10.0, -5.0, 0.0])
T_BASE_CAM = make_transform(M_START_CAM, [0.04, 0.0, 0.12])
T_BASE_LIDAR = make_transform(None, [0.02, 0.0, 0.17])


def odom_at(t: float) -> np.ndarray:
    """The base in odom: 1 m/s along x."""
    return make_transform(None, [t, 0.0, 0.0])


def trajectory(n: int = 5, events: tuple = ()) -> Trajectory:
    t = np.linspace(0.0, 2.0, n)
    p = np.stack([t, np.zeros(n), np.zeros(n)], axis=1)
    modes = tuple(Mode.AIR if i >= n // 2 else Mode.GROUND for i in range(n))
    ev = tuple(events) if events else (None,) * n
    return Trajectory(t + 7.0, p, np.zeros((n, 3)), np.zeros((n, 3)), np.full(n, math.pi / 2), modes, ev)


# --------------------------------------------------------------------------- tf buffer


def test_tf_buffer_chains_static_and_dynamic_edges_and_interpolates():
    buf = TfBuffer()
    buf.add(StampedTransform("map", "odom", 0, T_MAP_ODOM), static=True)
    buf.add(StampedTransform("odom", "base", 1 * S, odom_at(1.0)))
    buf.add(StampedTransform("odom", "base", 2 * S, odom_at(2.0)))
    buf.add(StampedTransform("/base", "cam", 0, T_BASE_CAM), static=True)
    T = buf.lookup("map", "cam", 1_500_000_000)
    np.testing.assert_allclose(T, T_MAP_ODOM @ odom_at(1.5) @ T_BASE_CAM, atol=1e-12)
    # the inverse direction at another stamp: the camera 0.5 m back, in its own axes
    back = np.linalg.inv(T_BASE_CAM) @ odom_at(-0.5) @ T_BASE_CAM
    np.testing.assert_allclose(buf.lookup("cam", "map", 2 * S) @ T, back, atol=1e-12)


def test_tf_buffer_says_stale_expired_and_missing():
    buf = TfBuffer(history_ns=5 * S, tolerance_ns=S // 10)
    for k in range(10):
        buf.add(StampedTransform("odom", "base", k * S, odom_at(k)))
    with pytest.raises(TransformUnavailableError, match="older than the stamp") as stale:
        buf.lookup("odom", "base", 10 * S)
    assert stale.value.reason == "stale"
    with pytest.raises(TransformUnavailableError) as expired:
        buf.lookup("odom", "base", 1 * S)  # the history keeps the last 5 s
    assert expired.value.reason == "expired"
    with pytest.raises(TransformUnavailableError, match="no transform map") as missing:
        buf.lookup("map", "base", 9 * S)
    assert missing.value.reason == "missing"
    np.testing.assert_allclose(buf.lookup("odom", "base", 9 * S + S // 20), odom_at(9.0))  # within tolerance


# --------------------------------------------------------------------------- conversions


def test_path_poses_are_stamped_from_the_command_start_with_the_yaw():
    traj = trajectory()
    poses = path_poses(traj, 100 * S)
    assert [p.stamp_ns for p in poses] == [100 * S + k * S // 2 for k in range(5)]
    assert poses[2].position == (1.0, 0.0, 0.0)
    np.testing.assert_allclose(
        poses[0].orientation_xyzw, [0, 0, math.sin(math.pi / 4), math.cos(math.pi / 4)]
    )
    assert json.loads(modes_json(traj)) == ["ground", "ground", "air", "air", "air"]
    assert len(json.loads(modes_json(traj))) == len(poses)


def test_status_json_has_the_contract_keys_and_no_nan():
    doc = json.loads(status_json("iteration", 2, ["w"], [], seconds={"plan_s": float("nan")}))
    assert doc == {
        "stage": "iteration",
        "iteration": 2,
        "warnings": ["w"],
        "errors": [],
        "seconds": {"plan_s": None},
    }


def test_markers_show_waypoint_bounds_and_the_mode_changes():
    route = Waypoints("world", (Waypoint(0.0, [0, 0, 0]), Waypoint(1.0, [1, 0, 1], mode=Mode.AIR)))
    object.__setattr__(route[1], "uncertainty_m", 0.4)  # the bound a calibrated waypoint carries
    traj = trajectory(events=(None, None, Event.TAKEOFF, None, Event.LAND))
    specs = marker_specs(traj, route)
    by_ns = {(s.ns, s.id): s for s in specs}
    assert by_ns[("waypoints", 0)].scale == pytest.approx(0.15)
    assert by_ns[("waypoints", 1)].scale == pytest.approx(0.8) and "±0.40 m" in by_ns[("waypoints", 1)].text
    assert by_ns[("takeoff", 0)].position == (1.0, 0.0, 0.0)
    assert by_ns[("landing", 1)].kind == "cylinder"


def test_world_config_from_params_checks_each_parameter():
    params = {"~map_frame": "/map", "~queue": 5}
    cfg = world_config_from_params(lambda name, default: params.get(name, default))
    assert cfg.map_frame == "map" and cfg.queue == 5 and cfg.execute_timeout_s == 10.0
    with pytest.raises(ConfigError, match="~tf_tolerance_s: must be a number > 0"):
        world_config_from_params(lambda name, default: -1 if name == "~tf_tolerance_s" else default)


# --------------------------------------------------------------------------- the live world


def fed_world(**kw) -> tuple[LiveWorld, list]:
    reports: list = []
    published: list = []
    config = LiveWorldConfig(camera_frame="cam", execute_timeout_s=0.3, poll_s=0.01, **kw)
    world = LiveWorld(config, publish=lambda tr, ns: published.append((tr, ns)),
                      report=lambda stage, **f: reports.append((stage, f)))  # fmt: skip
    world.add_transform(StampedTransform("map", "odom", 0, T_MAP_ODOM), static=True)
    world.add_transform(StampedTransform("base", "cam", 0, T_BASE_CAM), static=True)
    world.add_transform(StampedTransform("base", "lidar", 0, T_BASE_LIDAR), static=True)
    world.published = published  # type: ignore[attr-defined]
    return world, reports


def feed_odometry(world: LiveWorld, t0: float, t1: float) -> None:
    for t in np.arange(t0, t1 + 1e-9, 0.1):
        world.add_odometry(
            StampedTransform("odom", "base", round(t * S), odom_at(float(t))), np.array([1.0, 0, 0])
        )


def test_observe_merges_every_queued_cloud_through_its_own_pose():
    world, _ = fed_world()
    feed_odometry(world, 0.0, 2.0)
    wall = np.array([[5.0, 0.0, 0.0], [5.0, 1.0, 0.0]])  # the same points in odom, seen from two poses
    for t in (0.5, 1.0):
        T_odom_lidar = odom_at(t) @ T_BASE_LIDAR
        world.add_cloud(round(t * S), "lidar", transform_points(np.linalg.inv(T_odom_lidar), wall))
    for k, t in enumerate((0.2, 0.97, 1.5)):  # the image nearest the newest cloud goes with it
        world.add_image(round(t * S), "cam", np.full((2, 2, 3), k, np.uint8))
    seen = world.observe()
    assert seen.image is not None and seen.image[0, 0, 0] == 1
    assert seen.stamp == 0.0  # the mission's clock starts at its first observation
    np.testing.assert_allclose(
        seen.cloud_in_world(), np.vstack([transform_points(T_MAP_ODOM, wall)] * 2), atol=1e-9
    )
    np.testing.assert_allclose(
        seen.T_world_body, T_MAP_ODOM @ odom_at(1.0) @ T_BASE_CAM @ T_CAMERA_BODY, atol=1e-12
    )
    np.testing.assert_allclose(seen.state.velocity, T_MAP_ODOM[:3, :3] @ [1.0, 0, 0], atol=1e-12)
    assert world.clouds_received == 2 and world.clouds_dropped == 0


def test_a_cloud_ahead_of_tf_waits_and_is_not_lost():
    world, reports = fed_world()
    feed_odometry(world, 0.0, 1.0)
    world.add_cloud(2 * S, "lidar", np.array([[1.0, 0.0, 0.0]]))
    world.add_image(2 * S, "cam", np.zeros((2, 2, 3), np.uint8))
    out: list = []
    worker = threading.Thread(target=lambda: out.append(world.observe()))
    worker.start()
    time.sleep(0.2)
    assert not out  # tf has not caught up: retried, not dropped, not a crash
    assert any("older than the stamp" in str(f.get("warning")) for _, f in reports)
    feed_odometry(world, 1.1, 2.5)
    worker.join(5.0)
    assert out and len(out[0].cloud) == 1


def test_the_first_observation_waits_for_an_image_near_its_cloud():
    world, reports = fed_world()
    feed_odometry(world, 0.0, 2.0)
    world.add_image(0, "cam", np.zeros((2, 2, 3), np.uint8))  # 1 s before the cloud: too far
    world.add_cloud(S, "lidar", np.array([[1.0, 0.0, 0.0]]))
    out: list = []
    worker = threading.Thread(target=lambda: out.append(world.observe()))
    worker.start()
    time.sleep(0.2)
    assert not out and any("waiting for an image" in str(f.get("warning")) for _, f in reports)
    world.add_image(S + S // 20, "cam", np.full((2, 2, 3), 7, np.uint8))
    worker.join(5.0)
    assert out and out[0].image is not None and out[0].image[0, 0, 0] == 7


def test_a_missing_transform_is_reported_and_stop_ends_the_wait():
    world, reports = fed_world()
    world.add_cloud(S, "lidar", np.array([[1.0, 0.0, 0.0]]))  # no odometry: odom → base is missing
    world.add_image(S, "cam", np.zeros((2, 2, 3), np.uint8))
    errors: list = []

    def observe() -> None:
        try:
            world.observe()
        except ShutdownError as exc:
            errors.append(exc)

    worker = threading.Thread(target=observe)
    worker.start()
    time.sleep(0.2)
    world.stop()
    worker.join(5.0)
    assert errors and any("no transform" in str(f.get("warning")) for _, f in reports)


def test_an_observation_that_never_resolves_ends_the_mission_with_the_reason():
    world, _ = fed_world(observe_timeout_s=0.3)
    world.add_cloud(S, "lidar", np.array([[1.0, 0.0, 0.0]]))
    world.add_image(S, "cam", np.zeros((2, 2, 3), np.uint8))
    with pytest.raises(ObservationTimeoutError, match=r"no usable observation for 0.3 s \(no transform map"):
        world.observe()


def test_execute_publishes_and_gives_back_the_odometry_states_in_its_window():
    world, reports = fed_world()
    feed_odometry(world, 0.0, 3.0)
    world.add_cloud(S, "lidar", np.array([[1.0, 0.0, 0.0]]))
    world.add_image(S, "cam", np.zeros((2, 2, 3), np.uint8))
    world.observe()
    traj = trajectory()
    done = world.execute(traj, 1.0)
    assert world.published[0][1] == S  # the command starts at the robot's clock  # type: ignore[attr-defined]
    np.testing.assert_allclose(done.t, np.arange(1, 11) / 10)
    body = (T_MAP_ODOM @ odom_at(2.0) @ T_BASE_CAM)[:3, 3]
    np.testing.assert_allclose(done.final.position, body, atol=1e-9)
    assert done.modes[-1] is Mode.AIR  # the command's mode 1 s in (the controller follows it)
    # beyond the stream: waits execute_timeout_s, reports it, returns what it got
    more = world.execute(traj, 2.0)
    assert len(more.t) == 10 and any("no odometry up to" in str(f.get("warning")) for _, f in reports)


def test_without_rospy_the_error_names_the_debian_packages(monkeypatch):
    import sys

    from tadreamer.errors import MissingDependencyError
    from tadreamer.ros import node

    monkeypatch.setitem(sys.modules, "rospy", None)  # import rospy raises ImportError
    monkeypatch.setattr(node, "DEBIAN_DIST", "/nonexistent/dist-packages")
    with pytest.raises(MissingDependencyError, match="apt-get install ros-core python3-rospy"):
        node.import_rospy()


def test_the_install_hint_the_makefile_and_ci_name_the_same_debian_packages():
    from pathlib import Path

    from tadreamer.ros.node import ROS_PACKAGES

    root = Path(__file__).resolve().parents[2]
    make = root.joinpath("Makefile").read_text().split("ROS_DEBS :=")[1].split("\nros:")[0]
    ci = root.joinpath(".ci", "run").read_text().split('ROS_DEBS="')[1].split('"')[0]
    want = set(ROS_PACKAGES.split())
    assert set(make.replace("\\", " ").split()) == want
    assert set(ci.split()) == want
