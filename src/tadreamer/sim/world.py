"""A simulated robot in a scenario's world, behind the mission loop's :class:`World` interface.

The robot has a true state (known only here) and an odometry estimate (what it reports):

- **Tracking** (``execute``): the controller follows the commanded trajectory in the robot's
  estimated frame with a bounded error: on the ground a lateral offset of at most
  ``lateral_error_m`` across the heading while the body follows the true terrain (its height is
  the ground's plus the ride height); in the air a position offset of at most ``air_error_m``,
  its vertical part fading out over the last metre above the ride height (near the ground the
  altitude comes from a downward rangefinder: at 5 cm too low, a landing at the ride height put
  the 0.2 m body on the ground, which the judge counts as a crash).
  Each take-off and landing holds the robot for ``takeoff_s`` / ``landing_s`` more (spool-up,
  touch-down). A vertical descent stops where the landing gear meets the true ground (the body
  at the ride height), however low the command goes: a landing on a floor the planner believes
  lower touches down early, as a real one does.
- **Odometry**: every step's motion is integrated with noise growing with the step's length
  (``OdometryConfig``: horizontal position σ per metre, yaw σ per metre; the height is measured,
  not integrated), so the estimate drifts from the truth as the robot moves; the true motion is
  the one that makes the estimate follow the command.
- **Sensing** (``observe``): the ToF frame is rendered from the true sensor pose
  (:func:`tadreamer.sim.tof.measure`) and given in the sensor's frame with the *estimated* pose;
  an RGB frame is rendered from the same true pose.
- **Collisions** are judged at every executed sample against the exact scene (never a map): the
  body sphere (``robot_radius``) reaching a non-ground primitive, or a flying body reaching the
  ground, stops the robot there (``Execution.stopped = "collision"``).

Every draw comes from ``numpy.random.SeedSequence(seed)``'s children, one per stream, so a mission
is reproducible from its seed. Everything here is simulation (``source: "sim"``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from tadreamer.errors import ValidationError
from tadreamer.frames import M_START_CAM, FloatArray, Frame, invert_transform, transform_points
from tadreamer.robot_state import Execution, Imagination, RobotState, Sensing
from tadreamer.sim.camera import CameraConfig, body_pose, camera_pose
from tadreamer.sim.odometry import OdometryConfig
from tadreamer.sim.render import render
from tadreamer.sim.route import densify
from tadreamer.sim.scenarios import Scenario, get_scenario
from tadreamer.sim.scene import Box, Cylinder, Primitive, Scene
from tadreamer.sim.tof import ToFConfig, measure
from tadreamer.types import Event, Mode, PointCloud, Trajectory

__all__ = [
    "DYNAMIC_VARIANTS",
    "SimImaginer",
    "SimWorld",
    "SimWorldConfig",
    "TrueLog",
    "dynamic_variant",
    "split_variant",
]

#: A flying command slower than this horizontally (m/s) is a vertical descent or a hover: it
#: meets the ground on the landing gear (see :meth:`SimWorld._touch_down`).
VERTICAL_MPS = 0.05
#: Seed streams (children of SeedSequence(seed)).
_TOF, _ODOMETRY, _TRACKING, _IMAGINE = range(4)


@dataclass(frozen=True)
class SimWorldConfig:
    """The simulated robot: tracking bounds (m), mode-change times (s), odometry drift, sensors."""

    lateral_error_m: float = 0.05
    air_error_m: float = 0.08
    error_period_s: float = 4.0
    takeoff_s: float = 0.8
    landing_s: float = 0.6
    odometry: OdometryConfig = field(default_factory=OdometryConfig)
    tof: ToFConfig = field(default_factory=ToFConfig)
    camera: CameraConfig = field(default_factory=lambda: CameraConfig(96, 72, 80.0))
    rgb: bool = True

    def __post_init__(self) -> None:
        for name in ("lateral_error_m", "air_error_m", "takeoff_s", "landing_s"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) >= 0):
                raise ValidationError(f"sim world {name} must be >= 0, got {getattr(self, name)}")
        if not self.error_period_s > 0:
            raise ValidationError(f"sim world error_period_s must be > 0, got {self.error_period_s}")

    def to_dict(self) -> dict[str, Any]:
        return {
            "lateral_error_m": self.lateral_error_m,
            "air_error_m": self.air_error_m,
            "error_period_s": self.error_period_s,
            "takeoff_s": self.takeoff_s,
            "landing_s": self.landing_s,
            "odometry": dict(self.odometry.__dict__),
            "tof": dict(self.tof.__dict__),
            "camera": dict(self.camera.__dict__),
        }


@dataclass(frozen=True, eq=False)
class TrueLog:
    """The true executed path: times (N,), body positions (N, 3) in ``world``, modes, and each
    sample's distance to the nearest non-ground primitive of the world as it was then (N,)."""

    t: FloatArray
    position: FloatArray
    modes: tuple[Mode, ...]
    clearance: FloatArray


class SimWorld:
    """The robot in ``scenario``'s world, at its start pose, ``seed`` for every draw.

    ``arrivals`` ((robot time s, primitive), …) change the world during the mission (a dynamic
    variant: an obstacle enters after the observation the imagination was made from); sensing and
    collisions use the world as it is at each moment."""

    def __init__(
        self,
        scenario: Scenario,
        seed: int = 0,
        config: SimWorldConfig | None = None,
        arrivals: tuple[tuple[float, Primitive], ...] = (),
    ) -> None:
        self.scenario = scenario
        self.arrivals = tuple(sorted(arrivals, key=lambda a: a[0]))
        self.config = config or SimWorldConfig()
        streams = np.random.SeedSequence(seed).spawn(4)
        self._rng = {k: np.random.default_rng(s) for k, s in enumerate(streams)}
        T0 = scenario.T_world_start
        self._true = np.array(T0[:3, 3], dtype=np.float64)
        self._est = self._true.copy()
        self._yaw_true = self._yaw_est = math.atan2(T0[1, 0], T0[0, 0])
        self._velocity = np.zeros(3)
        self._mode = Mode.GROUND
        self._t = 0.0
        self._log_t: list[FloatArray] = [np.zeros(1)]
        self._log_p: list[FloatArray] = [self._true[None, :].copy()]
        self._log_m: list[Mode] = [Mode.GROUND]
        self._log_c: list[FloatArray] = [self.scene_at(0.0).obstacle_distance(self._true[None, :])]
        self.collided = False
        self._phase = self._rng[_TRACKING].uniform(0.0, 2 * math.pi, 4)

    @property
    def scene(self) -> Scene:
        """The world as it is now."""
        return self.scene_at(self._t)

    def scene_at(self, t: float) -> Scene:
        """The world at robot time ``t``: the scenario's scene with what has arrived by then."""
        added = [p for ta, p in self.arrivals if ta <= t]
        return self.scenario.scene.with_primitives(added) if added else self.scenario.scene

    # ------------------------------------------------------------------ World protocol

    def observe(self) -> Sensing:
        T_true = camera_pose(body_pose(self._true, self._yaw_true))
        tof = measure(self.scene, T_true, self.config.tof, self._rng[_TOF])
        in_sensor = transform_points(invert_transform(T_true), tof.cloud.points)
        cloud = PointCloud(in_sensor, {}, Frame.SENSOR)
        image = None
        if self.config.rgb:
            view = render(self.scene, self.config.camera.intrinsics, T_true)
            image = view.rgb
        T_est = body_pose(self._est, self._yaw_est)
        T_body_sensor = np.eye(4)
        T_body_sensor[:3, :3] = M_START_CAM  # the ToF looks along the body's x axis, as the camera
        return Sensing(self._t, cloud, T_est, T_body_sensor, self._state(), image)

    def execute(self, trajectory: Trajectory, until: float) -> Execution:
        if self.collided:
            return Execution(np.zeros(0), np.zeros((0, 3)), (), self._state(), "collision")
        cmd_t, cmd_p, cmd_v, cmd_yaw, modes = _command(trajectory, until, self.config)
        if len(cmd_t) < 2:
            return Execution(np.zeros(0), np.zeros((0, 3)), (), self._state(), None)
        est = cmd_p + self._tracking_error(cmd_t + self._t, cmd_p, cmd_yaw, modes)
        est[0] = self._est
        true, yaw_true = self._true_motion(est, cmd_yaw, modes)
        true = self._touch_down(true, cmd_v, modes)
        est = self._reported(true, est)
        clearance = self._clearance(self._t + cmd_t, true)
        stop = self._first_collision(true, modes, clearance)
        n = len(cmd_t) if stop is None else stop + 1
        t_abs = self._t + cmd_t[:n]
        self._log_t.append(t_abs[1:])
        self._log_p.append(true[1:n])
        self._log_c.append(clearance[1:n])
        self._log_m.extend(modes[1:n])
        self._true, self._est = true[n - 1].copy(), est[n - 1].copy()
        self._yaw_true, self._yaw_est = float(yaw_true[n - 1]), float(cmd_yaw[n - 1])
        self._velocity = cmd_v[n - 1] if stop is None else np.zeros(3)
        self._mode = modes[n - 1]
        self._t = float(t_abs[-1])
        if stop is not None:
            self.collided = True
        return Execution(
            t_abs, est[:n], tuple(modes[:n]), self._state(), "collision" if stop is not None else None
        )

    # ------------------------------------------------------------------ ground truth

    def truth(self) -> TrueLog:
        """The true path so far (for judging; the loop never sees it)."""
        return TrueLog(
            np.concatenate(self._log_t),
            np.vstack(self._log_p),
            tuple(self._log_m),
            np.concatenate(self._log_c),
        )

    @property
    def true_position(self) -> FloatArray:
        return np.array(self._true, dtype=np.float64)

    @property
    def true_yaw(self) -> float:
        return float(self._yaw_true)

    # ------------------------------------------------------------------ internals

    def _state(self) -> RobotState:
        return RobotState(self._t, self._est, self._velocity, self._yaw_est, self._mode)

    def _tracking_error(self, t: FloatArray, p: FloatArray, yaw: FloatArray, modes: list[Mode]) -> FloatArray:
        """Bounded smooth offsets at robot times ``t``: lateral on the ground, 3-D in the air."""
        cfg = self.config
        w = 2 * math.pi / cfg.error_period_s
        ph = self._phase
        ground = np.array([m is Mode.GROUND for m in modes])
        lateral = cfg.lateral_error_m * np.sin(w * t + ph[0])
        across = np.stack([-np.sin(yaw), np.cos(yaw), np.zeros_like(yaw)], axis=1)
        air = cfg.air_error_m / math.sqrt(3) * np.stack([np.sin(w * t + ph[k + 1]) for k in range(3)], axis=1)
        # near the ground the altitude comes from the downward rangefinder: the vertical error
        # fades out over the last metre above the ride height (a landing touches down level)
        floor = self.scenario.scene.ground_height(p[:, 0], p[:, 1]) + self.scenario.camera_height
        air[:, 2] *= np.clip(np.nan_to_num(p[:, 2] - floor, nan=1.0, neginf=1.0), 0.0, 1.0)
        err = np.where(ground[:, None], lateral[:, None] * across, air)
        faded = err * (1.0 - np.exp(-t / cfg.error_period_s))[:, None]  # none at the start
        return np.asarray(faded, dtype=np.float64)

    def _true_motion(
        self, est: FloatArray, yaw: FloatArray, modes: list[Mode]
    ) -> tuple[FloatArray, FloatArray]:
        """The true path that makes the drifting odometry read ``est``; rolling bodies on the ground."""
        cfg = self.config.odometry
        rng = self._rng[_ODOMETRY]
        d_est = np.diff(est, axis=0)
        length = np.linalg.norm(d_est, axis=1)
        noise = rng.standard_normal((len(d_est), 4))
        dtheta = math.radians(cfg.yaw_noise_deg_per_m) * length * noise[:, 3]
        theta = self._yaw_est - self._yaw_true + np.concatenate([[0.0], np.cumsum(dtheta)])  # est − true yaw
        noise[:, 2] = 0.0  # height is measured (rangefinder, barometer), not integrated
        dp = d_est - cfg.translation_noise_per_m * length[:, None] * noise[:, :3]
        c, s = np.cos(-theta[:-1]), np.sin(-theta[:-1])
        d_true = np.stack([c * dp[:, 0] - s * dp[:, 1], s * dp[:, 0] + c * dp[:, 1], dp[:, 2]], axis=1)
        true = self._true + np.vstack([np.zeros(3), np.cumsum(d_true, axis=0)])
        ground = np.array([m is Mode.GROUND for m in modes])
        if ground.any():
            z = self.scene.ground_height(true[ground, 0], true[ground, 1]) + self.scenario.camera_height
            true[ground, 2] = np.where(np.isfinite(z), z, true[ground, 2])
        return true, yaw - theta

    def _touch_down(self, true: FloatArray, velocity: FloatArray, modes: list[Mode]) -> FloatArray:
        """A vertical descent (flying, commanded horizontal speed under :data:`VERTICAL_MPS`)
        ends on the landing gear: the body stops at the true ground plus the ride height, as a
        real landing does at contact, however low the command goes (a landing cell on imagined
        floor 0.17 m too low sent the body 0.1 m into the floor). Flying into the ground along
        the way, and coming down onto an obstacle, are still collisions."""
        air = np.array([m is Mode.AIR for m in modes])
        vertical = air & (np.hypot(velocity[:, 0], velocity[:, 1]) < VERTICAL_MPS)
        vertical[0] = False
        if not vertical.any():
            return true
        floor = self.scene.ground_height(true[vertical, 0], true[vertical, 1]) + self.scenario.camera_height
        out: FloatArray = true.copy()
        out[vertical, 2] = np.where(
            np.isfinite(floor), np.maximum(true[vertical, 2], floor), true[vertical, 2]
        )
        return out

    def _reported(self, true: FloatArray, est: FloatArray) -> FloatArray:
        """The odometry's height on the ground follows the true terrain (it measures it); x, y and
        the flying height are the tracked command."""
        out = est.copy()
        out[1:, 2] = self._est[2] + np.cumsum(np.diff(true[:, 2]))
        return np.asarray(out, dtype=np.float64)

    def _clearance(self, t: FloatArray, true: FloatArray) -> FloatArray:
        """Distance of each sample to the obstacles of the world at its time."""
        out = self.scenario.scene.obstacle_distance(true)
        for ta, prim in self.arrivals:
            later = t >= ta
            if later.any():
                out[later] = np.minimum(out[later], prim.signed_distance(true[later]))
        return out

    def _first_collision(self, true: FloatArray, modes: list[Mode], clearance: FloatArray) -> int | None:
        r = self.scenario.robot_radius
        air = np.array([m is Mode.AIR for m in modes])
        above = self.scenario.scene.height_above_ground(true)
        bad = (clearance < r) | (air & (above < r))
        bad[0] = False
        return int(np.argmax(bad)) if bad.any() else None


def _command(
    traj: Trajectory, until: float, cfg: SimWorldConfig
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, list[Mode]]:
    """The commanded samples up to ``until`` (interpolated there), with each take-off and landing
    held for its time (the samples after it are later by that much)."""
    t = traj.t - traj.t[0]
    until = float(min(max(until, 0.0), t[-1]))
    keep = np.flatnonzero(t < until - 1e-9)
    idx = list(keep)
    P = [traj.position[i] for i in idx]
    V = [traj.velocity[i] for i in idx]
    Y = [float(traj.yaw[i]) for i in idx]
    M = [traj.modes[i] for i in idx]
    T = [float(t[i]) for i in idx]
    E = [traj.events[i] for i in idx]
    end = [float(np.interp(until, t, traj.position[:, k])) for k in range(3)]
    j = max(0, int(np.searchsorted(t, until, side="right")) - 1)
    T.append(until)
    P.append(np.array(end))
    V.append(np.array([float(np.interp(until, t, traj.velocity[:, k])) for k in range(3)]))
    Y.append(float(np.interp(until, t, np.unwrap(traj.yaw))))
    M.append(traj.modes[j])
    E.append(None)
    times = np.array(T)
    hold = np.zeros(len(times))
    for i, e in enumerate(E):
        if e is Event.TAKEOFF:
            hold[i:] += cfg.takeoff_s
        elif e is Event.LAND:
            hold[i:] += cfg.landing_s
    # a held sample: the robot waits at the event's position before the rest follows
    out_t, out_p, out_v, out_y, out_m = [], [], [], [], []
    for i in range(len(times)):
        if i and hold[i] > hold[i - 1]:
            out_t.append(times[i] + hold[i - 1])
            out_p.append(P[i])
            out_v.append(np.zeros(3))
            out_y.append(Y[i])
            out_m.append(M[i])
        out_t.append(times[i] + hold[i])
        out_p.append(P[i])
        out_v.append(V[i])
        out_y.append(Y[i])
        out_m.append(M[i])
    ot = np.array(out_t)
    good = np.concatenate([[True], np.diff(ot) > 1e-9])
    return (
        ot[good],
        np.array(out_p)[good],
        np.array(out_v)[good],
        np.array(out_y)[good],
        [m for m, g in zip(out_m, good, strict=True) if g],
    )


class SimImaginer:
    """The sim video and reconstruction backends behind the loop's ``Imaginer``: one candidate of
    the scenario's imagination model (:func:`tadreamer.sim.imagination.simulate_candidate`, a
    distorted world rendered along the true route) per round.

    Each round renders from the robot's current pose (:func:`tadreamer.sim.rebase.rebase_scenario`:
    the rest of the true route from there, in the world as it is now): the true pose and scene
    when ``world`` is given (the frame the robot sees was taken there), else the odometry's motion
    since the first observation, put at the scenario's start, in the scenario's scene (a bag's or
    a robot's odometry frame is not the scenario's world). The first round at the start pose is the
    scenario's own candidate from ``seed``; round k > 0 draws its distortion from
    ``seed + ROUND_SEED_STEP · k`` (a new video, not the same one again)."""

    #: The seed offset of each further round.
    ROUND_SEED_STEP = 100_003

    def __init__(
        self,
        scenario: Scenario,
        seed: int = 0,
        camera: CameraConfig | None = None,
        world: SimWorld | None = None,
    ) -> None:
        self.scenario = scenario
        self.seed = seed
        self.camera = camera or CameraConfig(96, 72, 80.0)
        self.world = world
        self.rounds = 0
        self._T_first_world: FloatArray | None = None  # the first observation's pose, inverted

    def imagine(self, observation: Sensing, instruction: str) -> Imagination:
        from tadreamer.sim.distortion import distortion_preset
        from tadreamer.sim.imagination import ImaginationConfig, simulate_candidate
        from tadreamer.sim.rebase import rebase_scenario

        if self.world is not None:
            pose = body_pose(self.world.true_position, self.world.true_yaw)
            scenario = rebase_scenario(self.scenario, pose, observation.state.mode, self.world.scene)
        else:
            if self._T_first_world is None:
                self._T_first_world = invert_transform(observation.T_world_body)
            pose = self.scenario.T_world_start @ self._T_first_world @ observation.T_world_body
            scenario = rebase_scenario(self.scenario, pose, observation.state.mode)
        seed = self.seed + self.ROUND_SEED_STEP * self.rounds
        self.rounds += 1
        candidate = simulate_candidate(  # the route untied, as the pipeline's sim video (its note)
            scenario,
            seed=seed,
            config=ImaginationConfig(camera=self.camera),
            distortion=distortion_preset("independent"),
        )
        return Imagination(
            candidate.reconstruction, candidate.timeline, math.radians(self.camera.hfov_deg), "sim", 1
        )


# --------------------------------------------------------------------------- dynamic variants

#: name → (scenario, what enters, when (robot s), where along the true route (share of its length)).
DYNAMIC_VARIANTS: dict[str, tuple[str, str, float, float]] = {
    "red-box-1+box": ("red-box-1", "box", 2.0, 0.7),
    "square+person": ("square", "person", 3.0, 0.55),
}


def split_variant(name: str) -> tuple[str, str | None]:
    """(scenario, variant name or None) of a bench scenario name such as ``red-box-1+box``."""
    if name in DYNAMIC_VARIANTS:
        return DYNAMIC_VARIANTS[name][0], name
    return name, None


def dynamic_variant(name: str) -> tuple[Scenario, tuple[tuple[float, Primitive], ...]]:
    """The scenario of a dynamic variant and its arrival: a box put on the ground route, or a
    person (a 1.7 m cylinder) stepping onto it, at a point of the true route, after the start (the
    imagination and the first frame do not show it: only a loop that keeps looking avoids it)."""
    if name not in DYNAMIC_VARIANTS:
        raise ValidationError(
            f"unknown dynamic variant {name!r}; expected one of: {', '.join(DYNAMIC_VARIANTS)}"
        )
    base, kind, at_s, share = DYNAMIC_VARIANTS[name]
    sc = get_scenario(base)
    pts, _ = densify(sc.route, 0.05)
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
    x, y, _ = pts[int(np.searchsorted(s, share * s[-1]))]
    z0 = float(sc.scene.ground_height(np.array([x]), np.array([y]))[0])
    prim: Primitive
    if kind == "box":
        prim = Box(name="arrival/box", center=(x, y, z0 + 0.25), size=(0.5, 0.5, 0.5), color=(0.3, 0.5, 0.8))
    else:
        prim = Cylinder(
            name="arrival/person", center_xy=(x, y), radius=0.25, z0=z0, z1=z0 + 1.7, color=(0.6, 0.4, 0.3)
        )
    return sc, ((at_s, prim),)
