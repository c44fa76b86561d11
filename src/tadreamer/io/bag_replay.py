"""A robot's bag opened for a replay: the recorded stream in order, with every frame resolved.

``tadreamer extract`` takes one observation out of a bag; a replay (:mod:`tadreamer.mission.replay`)
walks through all of it. :class:`BagRecording` picks the topics by the same rules and defaults as
extract (:mod:`tadreamer.io.extract`: the Odin1 cloud, image, odometry, CameraInfo and
/tf_static, each overridable through :class:`~tadreamer.io.extract.ExtractOptions`), resolves the
frames the same way (the user's extrinsics, else /tf_static between the images' and the cloud's
frame_id, else the identity with a warning; the odometry's child frame joined to the camera through
/tf_static), reads the whole odometry track (small: poses at 50 Hz) and then streams the clouds
and images in log-time order, decoding each once, so a long bag is never held in memory.

The odometry is required here (extract can do without it): a replay is the robot's recorded
motion, and the odometry is what recorded it. The world frame is the odometry's frame; the body is
the camera's centre with FLU axes (the ``start`` convention of :mod:`tadreamer.frames`).
Stamps are header stamps (the log time where a driver leaves them at 0).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tadreamer.errors import InputFileError
from tadreamer.frames import FloatArray
from tadreamer.io.extract import (
    CLOUD_TYPES,
    DEFAULT_CLOUD_TOPIC,
    DEFAULT_IMAGE_TOPICS,
    DEFAULT_MIN_CONFIDENCE,
    DEFAULT_ODOM_TOPIC,
    IMAGE_TYPES,
    ODOMETRY_TYPES,
    ExtractOptions,
    bag_provenance,
    given_extrinsics,
    log_window,
    odometry_child_to_camera,
    pick_camera_info_topic,
    pick_tf_topic,
    pick_topic,
    resolve_extrinsics,
    sensor_time,
    static_transform_graph,
)
from tadreamer.io.observation import T_CAM_START, T_START_CAM
from tadreamer.io.ros_messages import (
    MessageDecodeError,
    OdometryTrack,
    decode_camera_info,
    decode_image_message,
    decode_odometry,
    decode_pointcloud2,
)
from tadreamer.io.ros_messages.common import frame_id
from tadreamer.io.ros_messages.tf import tf_frame_name
from tadreamer.io.rosbag import Bag, TopicSummary
from tadreamer.io.transforms import interpolate_pose
from tadreamer.types import Intrinsics

__all__ = ["ODOM_GAP_S", "BagRecording", "RecordedCloud", "RecordedImage"]

#: A stamp this far (s) outside the odometry track still takes its nearest end; farther has no pose.
ODOM_GAP_S = 0.2
#: Odometry is read this far (log time) before the window, so its first cloud has a pose.
ODOM_MARGIN_S = 1.0
_NS = 1_000_000_000


@dataclass(frozen=True, eq=False)
class RecordedCloud:
    """One cloud message: its stamp (ns), frame_id and finite, confident returns (N, 3) in its frame."""

    stamp_ns: int
    frame_id: str
    points: FloatArray


@dataclass(frozen=True, eq=False)
class RecordedImage:
    """One image message: its stamp (ns) and the RGB frame (H, W, 3) uint8 (grey is repeated)."""

    stamp_ns: int
    rgb: NDArray[np.uint8]


class BagRecording:
    """The bag at ``path`` opened for a replay (a context manager; see the module docstring).

    After ``__enter__``: the topics used (``cloud_topic``, ``image_topic``, ``odom_topic``,
    ``camera_info_topic``, ``tf_topic``; the last two may be None), ``source`` ("sim" when the bag
    says it is simulated, else "bag"), ``camera`` (Intrinsics or None), ``world_frame`` (the
    odometry's frame), ``T_body_sensor`` (the cloud sensor's pose in the body), the odometry's
    time span (``odometry_span_ns``) and ``notes`` (what was assumed, as extract words it).
    Errors are one :class:`InputFileError` naming the bag: a needed topic missing (listing the
    topics there are), an undecodable message, an empty window."""

    def __init__(self, path: str | Path, options: ExtractOptions | None = None) -> None:
        self.path = Path(path)
        self.options = options or ExtractOptions()
        self._bag: Bag | None = None
        self.notes: list[str] = []
        self.camera: Intrinsics | None = None
        self.source = "bag"
        self.provenance: str | None = None

    # ------------------------------------------------------------------ life cycle

    def __enter__(self) -> BagRecording:
        user = given_extrinsics(self.options)
        bag = Bag(self.path).__enter__()
        try:
            self._open(bag, user)
        except BaseException:
            bag.__exit__(None, None, None)
            raise
        self._bag = bag
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        bag, self._bag = self._bag, None
        if bag is not None:
            bag.__exit__(exc_type, exc, tb)

    def _open(self, bag: Bag, user: Any) -> None:
        opts, notes = self.options, self.notes
        image = pick_topic(bag, opts.image_topic, DEFAULT_IMAGE_TOPICS, IMAGE_TYPES, "image")
        cloud = pick_topic(bag, opts.cloud_topic, (DEFAULT_CLOUD_TOPIC,), CLOUD_TYPES, "cloud")
        odom = pick_topic(bag, opts.odom_topic, (DEFAULT_ODOM_TOPIC,), ODOMETRY_TYPES, "odom")
        info = pick_camera_info_topic(bag, opts.camera_info_topic, image.name, notes)
        tf = pick_tf_topic(bag, opts.tf_topic, notes, needed=user is None)
        self.window_ns = log_window(bag, opts)
        self.source, self.provenance = bag_provenance(bag, notes)
        self.image_topic, self.cloud_topic, self.odom_topic = image.name, cloud.name, odom.name
        self.camera_info_topic = info.name if info is not None else None
        self.tf_topic = tf.name if tf is not None else None
        graph = static_transform_graph(bag, tf)
        camera_frame = self._first_frame_id(bag, image)
        sensor_frame = self._first_frame_id(bag, cloud)
        self.sensor_frame = sensor_frame
        T_cam_sensor, self.extrinsics_source, self.extrinsics_detail = resolve_extrinsics(
            graph, user, camera_frame, sensor_frame, tf, notes
        )
        if info is not None:
            message = next(iter(bag.messages([info.name])), None)
            if message is not None:
                self.camera = _decoded(bag, message.topic, decode_camera_info, message.msg).intrinsics
        # the odometry: the whole track (a pose per sample), in the world (= its own) frame
        span = (max(bag.start_ns, self.window_ns[0] - round(ODOM_MARGIN_S * _NS)), self.window_ns[1])
        samples = [_decoded(bag, odom.name, decode_odometry, m.msg) for m in bag.messages([odom.name], *span)]
        if not samples:
            raise InputFileError(bag.path, f"odometry topic {odom.name!r} has no messages in the window")
        try:
            track = OdometryTrack.from_samples(samples)
        except MessageDecodeError as exc:
            raise InputFileError(bag.path, f"odometry topic {odom.name!r}: {exc}") from None
        order = np.argsort(track.stamp_ns, kind="stable")
        self._stamps = track.stamp_ns[order]
        T_world_child = track.transforms()[order]
        self.world_frame = tf_frame_name(track.frame_id)
        child = tf_frame_name(track.child_frame_id)
        T_child_cam, self.child_to_camera = odometry_child_to_camera(
            child, camera_frame, sensor_frame, graph, T_cam_sensor, notes
        )
        T_child_body = T_child_cam @ T_CAM_START
        self._T_world_body = T_world_child @ T_child_body
        self.T_body_sensor = T_START_CAM @ T_cam_sensor
        self._velocity = np.einsum("nij,nj->ni", T_world_child[:, :3, :3], track.linear_velocities[order])
        self.odometry_span_ns = (int(self._stamps[0]), int(self._stamps[-1]))
        self._image, self._cloud = image, cloud

    # ------------------------------------------------------------------ poses

    def body_pose(self, stamp_ns: int) -> tuple[FloatArray, float]:
        """T_world_body at ``stamp_ns`` (interpolated) and how far (s) the stamp lies outside the
        odometry (0 inside; the caller decides, :data:`ODOM_GAP_S`)."""
        return interpolate_pose(self._stamps, self._T_world_body, int(stamp_ns))

    def velocity(self, stamp_ns: int) -> FloatArray:
        """The odometry's linear velocity (world) of the sample nearest ``stamp_ns``."""
        i = int(np.argmin(np.abs(self._stamps - int(stamp_ns))))
        return np.asarray(self._velocity[i], dtype=np.float64)

    def odometry_between(self, after_ns: int, until_ns: int) -> NDArray[np.int64]:
        """The odometry stamps in (``after_ns``, ``until_ns``]."""
        s = self._stamps
        return np.asarray(s[(s > after_ns) & (s <= until_ns)], dtype=np.int64)

    def T_world_sensor(self, stamp_ns: int) -> FloatArray:
        T, _ = self.body_pose(stamp_ns)
        return np.asarray(T @ self.T_body_sensor)

    # ------------------------------------------------------------------ the stream

    def stream(self) -> Iterator[RecordedCloud | RecordedImage]:
        """The window's clouds and images in log-time order, decoded (clouds filtered as extract
        filters its cloud: non-finite returns dropped; below the minimum confidence, 30 by
        default, when the cloud has a confidence field)."""
        bag = self._require()
        topics = [self._cloud.name, self._image.name]
        for message in bag.messages(topics, *self.window_ns):
            if message.topic == self._cloud.name:
                decoded = _decoded(bag, message.topic, decode_pointcloud2, message.msg)
                stamp = sensor_time(decoded.stamp_ns, message.log_time_ns)
                yield RecordedCloud(stamp, tf_frame_name(decoded.frame_id), self._confident(decoded.cloud))
            else:
                image = _decoded(bag, message.topic, lambda m, t=message.msgtype: decode_image_message(m, t),
                                 message.msg)  # fmt: skip
                if image.kind == "depth":
                    raise InputFileError(
                        bag.path, f"image topic {message.topic!r} holds depth images; the replay needs colour"
                    )
                rgb = image.array if image.array.ndim == 3 else np.repeat(image.array[:, :, None], 3, axis=2)
                if rgb.dtype != np.uint8:  # 16-bit grey: keep the high byte
                    rgb = (rgb >> 8).astype(np.uint8)
                yield RecordedImage(sensor_time(image.stamp_ns, message.log_time_ns), rgb)

    def _confident(self, cloud: Any) -> FloatArray:
        confidence = cloud.attribute("confidence")
        points = np.asarray(cloud.points, dtype=np.float64)
        if confidence is None:
            return points
        floor = self.options.min_confidence
        threshold = DEFAULT_MIN_CONFIDENCE if floor is None else float(floor)
        return np.asarray(points[confidence >= threshold], dtype=np.float64)

    def _first_frame_id(self, bag: Bag, topic: TopicSummary) -> str:
        """The frame_id of the topic's first message in the window (not decoded further)."""
        message = next(iter(bag.messages([topic.name], *self.window_ns)), None)
        if message is None:
            a, b = ((t - bag.start_ns) / _NS for t in self.window_ns)
            raise InputFileError(
                bag.path,
                f"topic {topic.name!r} has no messages between {a:.3f} s and {b:.3f} s after the bag start",
            )
        try:
            return tf_frame_name(frame_id(message.msg))
        except AttributeError:
            raise InputFileError(bag.path, f"topic {topic.name!r}: its messages have no header") from None

    def _require(self) -> Bag:
        if self._bag is None:
            raise RuntimeError("BagRecording is not open; use it as a context manager")
        return self._bag

    def describe(self) -> dict[str, Any]:
        """What was read and assumed (for the replay's summary)."""
        return {
            "bag": str(self.path),
            "source": self.source,
            "provenance": self.provenance,
            "topics": {
                "cloud": self.cloud_topic,
                "image": self.image_topic,
                "odometry": self.odom_topic,
                "camera_info": self.camera_info_topic,
                "tf": self.tf_topic,
            },
            "world_frame": self.world_frame,
            "sensor_frame": self.sensor_frame,
            "extrinsics": {"source": self.extrinsics_source, "detail": self.extrinsics_detail},
            "child_to_camera": self.child_to_camera,
            "T_body_sensor": [[float(v) for v in row] for row in self.T_body_sensor],
            "notes": list(self.notes),
        }


def _decoded(bag: Bag, topic: str, decode: Any, msg: Any) -> Any:
    try:
        return decode(msg)
    except MessageDecodeError as exc:
        raise InputFileError(bag.path, f"topic {topic!r}: {exc}") from None
