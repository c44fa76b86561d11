"""The simulated robot behind the mission's World interface: tracking within its bounds, the body
on the true terrain, take-off time, drift, sensing from the true pose, collisions on the exact scene."""

from __future__ import annotations

import numpy as np
import pytest

from tadreamer.frames import Frame
from tadreamer.mission import World
from tadreamer.sim.scenarios import get_scenario
from tadreamer.sim.world import SimWorld, SimWorldConfig, dynamic_variant
from tadreamer.types import Event, Mode, Trajectory


def _line(start, end, speed=0.5, dt=0.05, mode=Mode.GROUND, event_at=None) -> Trajectory:
    start, end = np.asarray(start, float), np.asarray(end, float)
    length = float(np.linalg.norm(end - start))
    t = np.arange(0.0, length / speed + dt / 2, dt)
    u = np.clip(t * speed / length, 0, 1)[:, None]
    p = start + u * (end - start)
    v = np.gradient(p, t, axis=0)
    yaw = np.full(len(t), np.arctan2(*(end - start)[1::-1]))
    events = [None] * len(t)
    if event_at is not None:
        events[event_at] = Event.TAKEOFF
    return Trajectory(t, p, v, np.zeros_like(p), yaw, (mode,) * len(t), tuple(events))


@pytest.fixture(scope="module")
def scenario():
    return get_scenario("red-box-2")


def test_it_is_a_world_and_senses_from_the_true_pose(scenario):
    world = SimWorld(scenario, seed=1)
    assert isinstance(world, World)
    seen = world.observe()
    assert seen.cloud.frame is Frame.SENSOR and len(seen.cloud) > 1000
    assert seen.image is not None and seen.image.shape == (72, 96, 3)
    assert np.allclose(seen.T_world_body, scenario.T_world_start)  # the odometry starts exact
    # at the start the estimate is the truth: the returns lie on the scene's surfaces
    pts = seen.cloud_in_world()
    scene = scenario.scene
    near = np.minimum(np.abs(scene.obstacle_distance(pts)), np.abs(scene.height_above_ground(pts)))
    assert np.median(near) < 0.05


def test_ground_tracking_is_bounded_and_rides_on_the_terrain(scenario):
    cfg = SimWorldConfig(lateral_error_m=0.05)
    world = SimWorld(scenario, seed=2, config=cfg)
    z = scenario.T_world_start[2, 3]
    cmd = _line([0, 0, z], [2.0, 0, z])
    done = world.execute(cmd, until=10.0)
    assert done.stopped is None and done.final.mode is Mode.GROUND
    assert done.t[-1] == pytest.approx(cmd.t[-1])
    lateral = np.abs(done.position[:, 1])
    assert lateral.max() <= cfg.lateral_error_m + 1e-9 and lateral.max() > 0.005  # bounded, not zero
    truth = world.truth()
    assert np.allclose(truth.position[:, 2], scenario.camera_height, atol=1e-9)  # on the floor
    drift = np.linalg.norm(truth.position[-1] - done.position[-1])
    assert 0 < drift < 0.2  # the odometry drifts, a little over 2 m


def test_a_take_off_takes_its_time_and_half_a_plan_is_half_executed(scenario):
    cfg = SimWorldConfig(takeoff_s=0.8)
    world = SimWorld(scenario, seed=3, config=cfg)
    z = scenario.T_world_start[2, 3]
    up = _line([0, 0, z], [0, 0, z + 1.0], mode=Mode.AIR, event_at=0)
    done = world.execute(up, until=float(up.t[-1]))
    assert done.t[-1] == pytest.approx(up.t[-1] + 0.8)
    world2 = SimWorld(scenario, seed=3, config=cfg)
    part = world2.execute(_line([0, 0, z], [2.0, 0, z]), until=1.0)
    assert part.t[-1] == pytest.approx(1.0) and part.final.position[0] == pytest.approx(0.5, abs=0.06)


def test_a_collision_with_the_exact_scene_stops_the_robot(scenario):
    world = SimWorld(scenario, seed=4)
    z = scenario.T_world_start[2, 3]
    done = world.execute(_line([0, 0, z], [4.0, 0, z]), until=100.0)  # into the barrier at x = 2.8
    assert done.stopped == "collision" and world.collided
    truth = world.truth()
    assert truth.position[-1, 0] < 2.8 and truth.clearance[-1] < scenario.robot_radius
    again = world.execute(_line([0, 0, z], [1.0, 0, z]), until=1.0)
    assert again.stopped == "collision" and len(again.t) == 0  # a crashed robot does not move


def test_a_dynamic_variant_puts_an_obstacle_on_the_route_after_the_start():
    sc, arrivals = dynamic_variant("red-box-1+box")
    ((at, box),) = arrivals
    assert at > 0 and sc.scene.obstacle_distance(np.array([box.center]))[0] > 0  # not in the scenario
    world = SimWorld(sc, seed=0, arrivals=arrivals)
    assert len(world.scene.primitives) == len(sc.scene.primitives)
    p0 = sc.T_world_start[:3, 3]
    world.execute(_line(p0, p0 + 0.5 * sc.T_world_start[:3, 0], speed=0.1), until=at + 0.5)
    assert world.scene.primitives[-1] is box


def test_a_landing_commanded_below_the_floor_touches_down_on_it_and_one_onto_a_box_still_hits_it(
    scenario,
):
    # red-box-2 seed 1: a landing cell on imagined floor 0.17 m too low; the descent touches
    # down at contact (the body at the ride height) instead of driving 0.1 m into the floor
    world = SimWorld(scenario, seed=5)
    z = scenario.T_world_start[2, 3]
    world.execute(_line([0, 0, z], [0, 0, z + 1.0], mode=Mode.AIR, event_at=0), until=100.0)
    down = _line([0, 0, z + 1.0], [0, 0, z - 0.17], speed=0.3, mode=Mode.AIR)
    done = world.execute(down, until=100.0)
    assert done.stopped is None and not world.collided
    truth = world.truth()
    assert truth.position[:, 2].min() == pytest.approx(scenario.camera_height, abs=1e-9)
    # flying low across the floor is still a crash
    world2 = SimWorld(scenario, seed=5)
    world2.execute(_line([0, 0, z], [0, 0, z + 0.3], mode=Mode.AIR, event_at=0), until=100.0)
    low = world2.execute(_line([0, 0, z + 0.3], [1.5, 0, 0.05], speed=0.5, mode=Mode.AIR), until=100.0)
    assert low.stopped == "collision"
    # and a descent onto the red box (5.2, 0.2; 0.55 m) hits the box
    world3 = SimWorld(scenario, seed=5)
    box_top = 0.55 + scenario.camera_height
    world3.execute(_line([0, 0, z], [0, 0, 1.5], mode=Mode.AIR, event_at=0), until=100.0)
    world3.execute(_line([0, 0, 1.5], [5.2, 0.2, 1.5], speed=1.0, mode=Mode.AIR), until=100.0)
    onto = world3.execute(
        _line([5.2, 0.2, 1.5], [5.2, 0.2, box_top - 0.1], speed=0.3, mode=Mode.AIR), until=100.0
    )
    assert onto.stopped == "collision"
