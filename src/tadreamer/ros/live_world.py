"""The mission loop's :class:`~tadreamer.mission.World` on a live sensor stream (no ROS here).

The node's callbacks feed it (:meth:`LiveWorld.add_cloud`, ``add_odometry``, ``add_transform``,
``add_image``) and return at once; the mission runs in a worker thread and calls ``observe`` and
``execute``, which wait on the stream:

- **observe** takes every cloud queued since the last call (none is lost while the loop replans),
  each moved through its own transform ``map ← cloud frame`` at its stamp into the newest one's
  sensor frame, and returns them as one :class:`Sensing` with the newest cloud's body pose. A cloud
  whose transform is *stale* (tf has not caught up yet) or *missing* stays queued and is retried;
  one that can never be resolved (*expired*) is dropped with a warning. Each wait is reported.
- **execute** hands the command to the controller (``publish``: the Path, modes and markers) and
  waits until the odometry's clock has passed the command's ``until`` (or ``execute_timeout_s``
  of wall time when the stream stops); it gives back the odometry's states in that window.

The robot clock of the loop is the stream's (header stamps) from the mission's first cloud, in
seconds. The body is the camera's centre with FLU axes (the loop's ``start`` convention).
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from tadreamer.errors import TadreamerError
from tadreamer.frames import FloatArray, Frame, invert_transform, transform_points, yaw_from_rotation
from tadreamer.io.ros_messages.tf import StampedTransform
from tadreamer.robot_state import Execution, RobotState, Sensing
from tadreamer.ros.convert import T_CAMERA_BODY
from tadreamer.ros.tf_buffer import TfBuffer, TransformUnavailableError
from tadreamer.types import Mode, PointCloud, Trajectory

__all__ = ["LiveWorld", "LiveWorldConfig", "ObservationTimeoutError", "ShutdownError"]


class ShutdownError(TadreamerError):
    """The node is shutting down: the worker's wait ends here."""


class ObservationTimeoutError(TadreamerError):
    """No usable observation came in time (the stream stopped, or tf never connected it)."""


@dataclass(frozen=True)
class LiveWorldConfig:
    """Frames and waits: ``map_frame`` (where plans live), ``camera_frame`` (the body; empty: the
    images' frame_id), ``queue`` (clouds kept between observations; the oldest goes first, with
    a warning), ``execute_timeout_s`` (wall seconds an execute waits for odometry beyond its
    robot time), ``observe_timeout_s`` (wall seconds an observe waits for a usable cloud before
    the mission ends with that error), ``poll_s`` (how often a wait re-checks the stream)."""

    map_frame: str = "map"
    camera_frame: str = ""
    queue: int = 100
    execute_timeout_s: float = 10.0
    observe_timeout_s: float = 60.0
    poll_s: float = 0.05
    tolerance_s: float = 0.1


@dataclass(frozen=True, eq=False)
class _Cloud:
    stamp_ns: int
    frame_id: str
    points: FloatArray
    received: float = field(default_factory=time.monotonic)


#: Images kept to pair with the next observation's cloud, and how far apart (ns) they may be.
#: The first observation of a mission waits for one (the imagination starts from it).
IMAGES = 10
IMAGE_WINDOW_NS = 500_000_000

Publish = Callable[[Trajectory, int], None]
Report = Callable[..., None]


class LiveWorld:
    """Fed by callbacks, read by the mission's worker (see the module docstring)."""

    def __init__(
        self,
        config: LiveWorldConfig | None = None,
        publish: Publish | None = None,
        report: Report | None = None,
    ) -> None:
        self.config = config or LiveWorldConfig()
        self.tf = TfBuffer(tolerance_ns=round(self.config.tolerance_s * 1e9))
        self._publish = publish or (lambda trajectory, start_ns: None)
        self._report = report or (lambda stage, **kw: None)
        self._cond = threading.Condition()
        self._clouds: deque[_Cloud] = deque()
        self._odom: list[tuple[int, str, FloatArray]] = []  # stamp, child frame, linear velocity (child)
        self._images: deque[tuple[int, str, np.ndarray]] = deque(maxlen=IMAGES)
        self._stopped = False
        self._epoch_ns: int | None = None
        self._now_ns: int | None = None  # the robot's clock: the last observed stamp or executed state
        self._mode = Mode.GROUND
        self._last_state: RobotState | None = None
        self._camera_hint = ""
        self.camera: object | None = None
        self.clouds_received = 0
        self.clouds_dropped = 0
        self.last_cloud_stamp_ns: int | None = None

    # ------------------------------------------------------------------ callbacks (never block)

    def add_cloud(self, stamp_ns: int, frame_id: str, points: FloatArray) -> None:
        with self._cond:
            self.clouds_received += 1
            if len(self._clouds) >= self.config.queue:
                self._clouds.popleft()
                self.clouds_dropped += 1
            self._clouds.append(_Cloud(int(stamp_ns), frame_id, np.asarray(points, dtype=np.float64)))
            self._cond.notify_all()

    def add_odometry(self, transform: StampedTransform, linear_velocity: FloatArray) -> None:
        self.tf.add(transform)
        with self._cond:
            self._odom.append((transform.stamp_ns, transform.child, np.asarray(linear_velocity, float)))
            if len(self._odom) > 20_000:
                del self._odom[:10_000]
            self._cond.notify_all()

    def add_transform(self, transform: StampedTransform, static: bool) -> None:
        self.tf.add(transform, static=static)
        with self._cond:
            self._cond.notify_all()

    def add_image(self, stamp_ns: int, frame_id: str, rgb: np.ndarray) -> None:
        with self._cond:
            self._images.append((int(stamp_ns), frame_id, rgb))

    def add_camera_info(self, frame_id: str, intrinsics: object) -> None:
        """The camera's frame (the body, when no image has named it yet) and intrinsics."""
        with self._cond:
            self._camera_hint = frame_id
            self.camera = intrinsics

    def stop(self) -> None:
        """End every wait (the worker raises :class:`ShutdownError`)."""
        with self._cond:
            self._stopped = True
            self._cond.notify_all()

    def start_mission(self) -> None:
        """A new mission: its clock starts at the next cloud; clouds queued before it are dropped
        except the newest (the first observation is the freshest view)."""
        with self._cond:
            while len(self._clouds) > 1:
                self._clouds.popleft()
            self._epoch_ns = None
            self._now_ns = None
            self._last_state = None
            self._mode = Mode.GROUND

    # ------------------------------------------------------------------ World protocol

    def observe(self) -> Sensing:
        warned: set[str] = set()
        self._report("observing")
        deadline = time.monotonic() + self.config.observe_timeout_s
        problem = ""
        while True:
            with self._cond:
                self._check_stopped()
                queued = list(self._clouds)
                images = list(self._images)
            camera = self._camera_frame()
            first = self._epoch_ns is None
            if queued and camera and first and _nearest(images, queued[-1].stamp_ns) is None:
                problem = "waiting for an image near the first cloud (the mission imagines from it)"
            elif queued and camera:
                sensing, used, dropped, problem = self._resolve(queued, camera, images)
                with self._cond:
                    for c in used + dropped:
                        if c in self._clouds:
                            self._clouds.remove(c)
                    self.clouds_dropped += len(dropped)
                for c in dropped:
                    self._report("observing", warning=f"cloud at {c.stamp_ns / 1e9:.3f} s dropped: {problem}")
                if sensing is not None:
                    return sensing
            else:
                problem = (
                    "waiting for a cloud"
                    if not queued
                    else "waiting for an image or camera_info to name the camera frame"
                )
            if problem and problem not in warned:
                warned.add(problem)
                self._report("observing", warning=problem)
            if time.monotonic() > deadline:
                waited = f"{self.config.observe_timeout_s:g} s"
                raise ObservationTimeoutError(
                    f"no usable observation for {waited} ({problem or 'no cloud'}); the mission ends"
                )
            with self._cond:
                self._check_stopped()
                self._cond.wait(self.config.poll_s)

    def execute(self, trajectory: Trajectory, until: float) -> Execution:
        start_ns = self._now()
        t = np.asarray(trajectory.t, dtype=np.float64)
        span = float(min(max(until, 0.0), t[-1] - t[0])) if len(t) else 0.0
        end_ns = start_ns + round(span * 1e9)
        self._publish(trajectory, start_ns)
        self._report("executing")
        deadline = time.monotonic() + self.config.execute_timeout_s + span
        timed_out = False
        while True:
            with self._cond:
                self._check_stopped()
                newest = self._odom[-1][0] if self._odom else None
                if newest is not None and newest >= end_ns:
                    break
                if time.monotonic() > deadline:
                    timed_out = True
                    break
                self._cond.wait(self.config.poll_s)
        if timed_out:
            self._report(
                "executing",
                warning=f"no odometry up to {end_ns / 1e9:.3f} s within "
                f"{self.config.execute_timeout_s:g} s; the command is taken as far as it got",
            )
        with self._cond:
            window = [o for o in self._odom if start_ns < o[0] <= end_ns]
        times, positions, modes, last = [], [], [], None
        for stamp, child, velocity in window:
            try:
                T = self._body(stamp, self._camera_frame())
                R_map_child = self.tf.lookup(self.config.map_frame, child, stamp)[:3, :3]
            except TransformUnavailableError:
                continue
            rel = (stamp - start_ns) / 1e9
            mode = _mode_at(trajectory, rel)
            times.append(self._seconds(stamp))
            positions.append(T[:3, 3])
            modes.append(mode)
            last = (stamp, T, R_map_child @ velocity, mode)
        if last is None or self._last_state is None:
            if self._last_state is None:
                raise TadreamerError("execute before any observation")
            return Execution(np.zeros(0), np.zeros((0, 3)), (), self._last_state, None)
        stamp, T, velocity, mode = last
        self._mode = mode
        with self._cond:
            self._now_ns = max(self._now_ns or stamp, stamp)
        state = RobotState(self._seconds(stamp), T[:3, 3], velocity, yaw_from_rotation(T[:3, :3]), mode)
        self._last_state = state
        return Execution(np.array(times), np.array(positions), tuple(modes), state, None)

    # ------------------------------------------------------------------ internals

    def _check_stopped(self) -> None:
        if self._stopped:
            raise ShutdownError("the node is shutting down")

    def _camera_frame(self) -> str:
        if self.config.camera_frame:
            return self.config.camera_frame
        with self._cond:
            return self._images[-1][1] if self._images else self._camera_hint

    def _body(self, stamp_ns: int, camera: str) -> FloatArray:
        """T_map_body at ``stamp_ns`` (raises TransformUnavailableError)."""
        return self.tf.lookup(self.config.map_frame, camera, stamp_ns) @ T_CAMERA_BODY

    def _seconds(self, stamp_ns: int) -> float:
        return 0.0 if self._epoch_ns is None else (stamp_ns - self._epoch_ns) / 1e9

    def _now(self) -> int:
        with self._cond:
            return int(self._now_ns if self._now_ns is not None else (self._epoch_ns or 0))

    def _resolve(
        self, queued: list[_Cloud], camera: str, images: list[tuple[int, str, np.ndarray]]
    ) -> tuple[Sensing | None, list[_Cloud], list[_Cloud], str]:
        """The queued clouds that resolve, merged into the newest's sensor frame; those that never
        will (expired); the first problem met."""
        resolved: list[tuple[_Cloud, FloatArray]] = []
        dropped: list[_Cloud] = []
        problem = ""
        for c in queued:
            try:
                resolved.append((c, self.tf.lookup(self.config.map_frame, c.frame_id, c.stamp_ns)))
            except TransformUnavailableError as exc:
                problem = problem or str(exc)
                if exc.reason == "expired":
                    dropped.append(c)
                elif exc.reason == "stale":
                    break  # later clouds wait for tf too; keep the order
        if not resolved:
            return None, [], dropped, problem
        newest, T_map_sensor = resolved[-1]
        try:
            T_map_body = self._body(newest.stamp_ns, camera)
        except TransformUnavailableError as exc:
            return None, [], dropped, str(exc)
        T_sensor_map = invert_transform(T_map_sensor)
        parts = [transform_points(T_sensor_map @ T, c.points) for c, T in resolved]
        points = np.vstack(parts) if parts else np.zeros((0, 3))
        with self._cond:
            if self._epoch_ns is None:
                self._epoch_ns = newest.stamp_ns
            self._now_ns = max(self._now_ns or newest.stamp_ns, newest.stamp_ns)
            self.last_cloud_stamp_ns = newest.stamp_ns
        velocity = self._velocity_at(newest.stamp_ns)
        state = RobotState(
            self._seconds(newest.stamp_ns),
            T_map_body[:3, 3],
            velocity,
            yaw_from_rotation(T_map_body[:3, :3]),
            self._mode,
        )
        self._last_state = state
        # the image nearest the newest cloud in time (Odin1 takes them tens of ms apart), if near
        rgb = _nearest(images, newest.stamp_ns)
        sensing = Sensing(
            self._seconds(newest.stamp_ns),
            PointCloud(points, {}, Frame.SENSOR),
            T_map_body,
            invert_transform(T_map_body) @ T_map_sensor,
            state,
            rgb,
        )
        return sensing, [c for c, _ in resolved], dropped, problem

    def _velocity_at(self, stamp_ns: int) -> FloatArray:
        """The odometry's linear velocity (map) nearest ``stamp_ns``; zero without odometry."""
        with self._cond:
            if not self._odom:
                return np.zeros(3)
            stamps = np.array([o[0] for o in self._odom[-200:]])
            stamp, child, v = self._odom[-200:][int(np.argmin(np.abs(stamps - stamp_ns)))]
        try:
            return self.tf.lookup(self.config.map_frame, child, stamp)[:3, :3] @ v
        except TransformUnavailableError:
            return np.zeros(3)


def _nearest(images: list[tuple[int, str, np.ndarray]], stamp_ns: int) -> np.ndarray | None:
    """The image nearest ``stamp_ns`` when one is within :data:`IMAGE_WINDOW_NS` of it."""
    if not images:
        return None
    stamp, _, rgb = min(images, key=lambda im: abs(im[0] - stamp_ns))
    return rgb if abs(stamp - stamp_ns) <= IMAGE_WINDOW_NS else None


def _mode_at(trajectory: Trajectory, t: float) -> Mode:
    """The commanded mode ``t`` s after the trajectory's first sample (the controller follows it)."""
    rel = np.asarray(trajectory.t) - float(trajectory.t[0])
    i = max(0, int(np.searchsorted(rel, t, side="right")) - 1)
    return trajectory.modes[min(i, len(trajectory.modes) - 1)]
