"""A recorded bag behind the loop's :class:`~tadreamer.mission.world.World`: the robot's own motion.

The mission loop runs unchanged; only the world differs. :class:`ReplayWorld` keeps a replay clock
(seconds of header stamps from the first usable cloud):

- ``observe()`` gives what was recorded up to the clock: every cloud since the last observation,
  each moved through the odometry at its own stamp into the newest one's sensor frame (as the ROS
  node merges the clouds that queued during a replan), with the newest one's pose, the odometry's
  velocity there and the image nearest it (within :data:`IMAGE_WINDOW_S`). The first observation
  is the first cloud the odometry covers with an image near it (the imagination starts from it).
  No new cloud since the last one: an empty cloud at the clock's pose.
- ``execute(trajectory, until)`` advances the clock by ``until`` (at most the trajectory's
  length) and gives back the odometry's recorded states in that window, not the trajectory: the
  loop then re-calibrates and replans from where the robot really went (it plans from the robot's
  state once the recording leaves the command, ``OFF_COMMAND_M`` in the loop). A recording has
  no mode: each state carries the command's mode at its time (the controller follows the modes it
  is given, as the ROS node assumes). At the end of the odometry the execution stops there, with
  ``stopped`` saying so, and the loop ends the mission with that reason.

There is no ground truth in a recording: :func:`replay_summary` says what can be checked instead
(the replans, how far each plan's end lies from the calibrated goal, the waypoints' bounds).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterator
from typing import Any

import numpy as np

from tadreamer.errors import InputFileError, ValidationError
from tadreamer.frames import FloatArray, Frame, invert_transform, transform_points, yaw_from_rotation
from tadreamer.io.bag_replay import ODOM_GAP_S, BagRecording, RecordedCloud, RecordedImage
from tadreamer.mission.loop import MissionResult
from tadreamer.robot_state import Execution, RobotState, Sensing
from tadreamer.types import Mode, PointCloud, Trajectory

__all__ = ["IMAGE_WINDOW_S", "ReplayWorld", "replay_summary"]

#: An image this far (s) from a cloud's stamp still pairs with it.
IMAGE_WINDOW_S = 0.5
#: Images kept to pair with the next cloud.
IMAGES = 20
_NS = 1_000_000_000


class ReplayWorld:
    """The recording ``recording`` (open) replayed for the loop (see the module docstring)."""

    def __init__(self, recording: BagRecording) -> None:
        self.recording = recording
        self._stream: Iterator[RecordedCloud | RecordedImage] = recording.stream()
        self._exhausted = False
        self._clouds: deque[RecordedCloud] = deque()  # read, not observed yet
        self._images: deque[RecordedImage] = deque(maxlen=IMAGES)
        self._read_to_ns: int | None = None  # the newest stamp read from the stream
        self.epoch_ns: int | None = None  # the replay clock's zero: the first observation's stamp
        self.clock_ns: int | None = None
        self._mode = Mode.GROUND
        self.clouds_used = 0
        self.clouds_dropped = 0
        self.ended: str | None = None
        self.notes: list[str] = []

    # ------------------------------------------------------------------ World protocol

    def observe(self) -> Sensing:
        if self.clock_ns is None:
            return self._first()
        self._read_until(self.clock_ns + round(IMAGE_WINDOW_S * _NS))
        due = [c for c in self._clouds if c.stamp_ns <= self.clock_ns]
        for c in due:
            self._clouds.remove(c)
        usable = [c for c in due if self._covered(c.stamp_ns)]
        self._drop(len(due) - len(usable), "the odometry does not reach it")
        if not usable:  # nothing new was recorded: the robot's pose now, no returns
            return self._sensing(self.clock_ns, np.zeros((0, 3)), self.clock_ns)
        newest = usable[-1].stamp_ns
        T_sensor_world = invert_transform(self.recording.T_world_sensor(newest))
        parts = [
            transform_points(T_sensor_world @ self.recording.T_world_sensor(c.stamp_ns), c.points)
            for c in usable
        ]
        self.clouds_used += len(usable)
        return self._sensing(newest, np.vstack(parts), newest)

    def execute(self, trajectory: Trajectory, until: float) -> Execution:
        if self.clock_ns is None:
            raise ValidationError("the replay executes only after its first observation")
        t = np.asarray(trajectory.t, dtype=np.float64)
        span = float(min(max(until, 0.0), t[-1] - t[0])) if len(t) else 0.0
        start = self.clock_ns
        end = start + round(span * _NS)
        last = self.recording.odometry_span_ns[1]
        stopped = None
        if end > last:
            end = max(start, last)
            self.ended = stopped = f"the recording ends at {self._seconds(last):.2f} s"
        stamps = self.recording.odometry_between(start, end)
        if len(stamps) == 0 or stamps[-1] != end:
            stamps = np.append(stamps, end).astype(np.int64) if end > start else stamps
        times, positions, modes = [], [], []
        for stamp in stamps:
            T, _ = self.recording.body_pose(int(stamp))
            times.append(self._seconds(int(stamp)))
            positions.append(T[:3, 3])
            modes.append(_mode_at(trajectory, (int(stamp) - start) / _NS))
        if modes:
            self._mode = modes[-1]
        self.clock_ns = end
        return Execution(
            np.array(times, dtype=np.float64),
            np.array(positions, dtype=np.float64).reshape(-1, 3),
            tuple(modes),
            self._state(end),
            stopped,
        )

    # ------------------------------------------------------------------ what the summary reads

    @property
    def replayed_s(self) -> float:
        """Seconds of the recording replayed so far."""
        return 0.0 if self.clock_ns is None else self._seconds(self.clock_ns)

    # ------------------------------------------------------------------ internals

    def _first(self) -> Sensing:
        """The first cloud with odometry and an image near it; clouds before it are skipped."""
        window = round(IMAGE_WINDOW_S * _NS)
        skipped = {"odometry": 0, "image": 0}
        while True:
            while not self._clouds and not self._exhausted:
                self._pull()
            if not self._clouds:
                raise InputFileError(
                    self.recording.path,
                    f"no cloud on {self.recording.cloud_topic!r} has odometry within {ODOM_GAP_S:g} s "
                    f"and an image on {self.recording.image_topic!r} within {IMAGE_WINDOW_S:g} s "
                    f"({skipped['odometry']} without odometry, {skipped['image']} without an image)",
                )
            cloud = self._clouds[0]
            self._read_until(cloud.stamp_ns + window)
            self._clouds.popleft()
            if not self._covered(cloud.stamp_ns):
                skipped["odometry"] += 1
                continue
            if self._image_near(cloud.stamp_ns) is None:
                skipped["image"] += 1
                continue
            break
        if any(skipped.values()):
            self.notes.append(
                f"the replay starts at the first cloud with odometry and an image near it: "
                f"{skipped['odometry']} cloud(s) before it had no odometry, {skipped['image']} no image"
            )
        self.epoch_ns = self.clock_ns = cloud.stamp_ns
        self.clouds_used += 1
        return self._sensing(cloud.stamp_ns, cloud.points, cloud.stamp_ns)

    def _sensing(self, stamp: int, points: FloatArray, image_stamp: int) -> Sensing:
        T_world_body, _ = self.recording.body_pose(stamp)
        rgb = self._image_near(image_stamp)
        return Sensing(
            self._seconds(stamp),
            PointCloud(np.asarray(points, dtype=np.float64).reshape(-1, 3), {}, Frame.SENSOR),
            T_world_body,
            self.recording.T_body_sensor,
            self._state(stamp),
            None if rgb is None else rgb.rgb,
        )

    def _state(self, stamp: int) -> RobotState:
        T, _ = self.recording.body_pose(stamp)
        return RobotState(
            self._seconds(stamp),
            T[:3, 3],
            self.recording.velocity(stamp),
            yaw_from_rotation(T[:3, :3]),
            self._mode,
        )

    def _covered(self, stamp: int) -> bool:
        _, gap = self.recording.body_pose(stamp)
        return gap <= ODOM_GAP_S

    def _image_near(self, stamp: int) -> RecordedImage | None:
        if not self._images:
            return None
        best = min(self._images, key=lambda im: abs(im.stamp_ns - stamp))
        return best if abs(best.stamp_ns - stamp) <= round(IMAGE_WINDOW_S * _NS) else None

    def _read_until(self, stamp: int) -> None:
        """Read the stream until a message newer than ``stamp`` (or its end)."""
        while not self._exhausted and (self._read_to_ns is None or self._read_to_ns <= stamp):
            self._pull()

    def _pull(self) -> None:
        item = next(self._stream, None)
        if item is None:
            self._exhausted = True
            return
        self._read_to_ns = item.stamp_ns if self._read_to_ns is None else max(self._read_to_ns, item.stamp_ns)
        if isinstance(item, RecordedCloud):
            self._clouds.append(item)
        else:
            self._images.append(item)

    def _drop(self, count: int, why: str) -> None:
        if count:
            self.clouds_dropped += count
            self.notes.append(f"{count} cloud(s) skipped: {why}")

    def _seconds(self, stamp: int) -> float:
        return 0.0 if self.epoch_ns is None else (int(stamp) - self.epoch_ns) / _NS


def _mode_at(trajectory: Trajectory, t: float) -> Mode:
    """The commanded mode ``t`` s after the trajectory's first sample."""
    rel = np.asarray(trajectory.t) - float(trajectory.t[0])
    i = max(0, int(np.searchsorted(rel, t, side="right")) - 1)
    return trajectory.modes[min(i, len(trajectory.modes) - 1)]


def replay_summary(result: MissionResult, world: ReplayWorld) -> dict[str, Any]:
    """What a replay can check without ground truth: each plan's end against the calibrated goal
    of its iteration (``end_to_goal_m``, horizontal and vertical), the goal's stated bound and the
    largest bound of the route ahead (``uncertainty_m``, None where the calibration states none),
    the replans, how much of the recording was replayed. ``verdict`` is None: nothing here knows
    where the goal truly is."""
    plans = []
    for it in result.iterations:
        if it.plan is None or it.route is None or len(it.route) == 0:
            continue
        end = np.asarray(it.plan.trajectory.position[-1], dtype=np.float64)
        goal = np.asarray(it.route[-1].position, dtype=np.float64)
        bounds = [w.uncertainty_m for w in it.route if w.uncertainty_m is not None]
        bounds = [b for b in bounds if math.isfinite(b)]
        plans.append(
            {
                "iteration": it.index,
                "t": it.t,
                "end": [float(v) for v in end],
                "goal": [float(v) for v in goal],
                "end_to_goal_m": float(np.linalg.norm(end - goal)),
                "end_to_goal_xy_m": float(np.hypot(*(end - goal)[:2])),
                "end_to_goal_z_m": float(abs(end[2] - goal[2])),
                "goal_bound_m": _finite(it.route[-1].uncertainty_m),
                "max_bound_m": max(bounds) if bounds else None,
            }
        )
    _, positions, _ = result.executed_samples()
    robot_to_goal = float(np.linalg.norm(positions[-1] - result.goal)) if len(positions) else None
    read = world.recording.describe()
    return {
        "verdict": None,
        "why_no_verdict": "a recording has no ground truth; these are what can be checked",
        **read,
        "notes": [*read["notes"], *world.notes],
        "replayed_s": world.replayed_s,
        "recording_ended": world.ended is not None,
        "clouds_used": world.clouds_used,
        "clouds_skipped": world.clouds_dropped,
        "replans": len(plans),
        "plans": plans,
        "last_plan_end_to_goal_m": plans[-1]["end_to_goal_m"] if plans else None,
        "robot_end_to_goal_m": robot_to_goal,
        "modes": "the command's: a recording has no locomotion mode",
    }


def _finite(value: float | None) -> float | None:
    return None if value is None or not math.isfinite(value) else float(value)
