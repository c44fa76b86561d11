"""Turn a robot's bag into an observation folder (:mod:`tadreamer.io.observation`).

``extract(bag, out)`` writes, through :class:`~tadreamer.io.observation.ObservationWriter`::

    out/frames/NNNNNN.png   every image in the time window (RGB, grey, or 16-bit depth in mm)
    out/frames.json         their stamps (ns) and times t (s) from the first image
    out/measured.ply        the cloud closest in time to the first image, in its sensor frame
    out/measured.json       that cloud's topic, frame_id, stamp, fields and filtering counts
    out/measured_start.ply  the same cloud in ``start``
    out/camera.json         intrinsics, when a CameraInfo topic exists
    out/observation.json    T_start_sensor, T_world_start, where each came from, notes
    out/instruction.txt     the instruction, when one is given
    out/odometry.json       odometry poses in the window, when an Odometry topic exists
    out/extract.json        what was read and decided (topics, window, notes)

Sensor extrinsics ``T_cam_sensor`` (camera optical frame ← cloud frame) come from the user
(a transform file or seven numbers), else from the bag's ``/tf_static`` chained between the
image's and the cloud's ``frame_id``, else the identity with a loud note. ``T_world_start`` is
the odometry pose at the first image's stamp (interpolated), carried from the odometry's child
frame to the camera through ``/tf_static``; the world frame is the odometry frame. When the
odometry also covers the cloud's stamp, the camera's motion between the first image and the
cloud goes into ``T_start_sensor`` (points of one PointCloud2 are not de-skewed).

Times: message *header stamps* identify sensor time (the log time is used when a stamp is 0);
the window (``start_s``, ``duration_s``) is in log time from the bag's first message. Every
``t`` in the JSON files is seconds from the first image's stamp (``time_origin_ns``).

Everything is written into a temporary sibling folder that is renamed to ``out`` at the end,
so a failure never leaves a half-written ``out``; a non-empty ``out`` is replaced only with
``force``, and never when it holds the bag.

The choices above are public functions (``pick_topic``, ``pick_camera_info_topic``,
``pick_tf_topic``, ``log_window``, ``bag_provenance``, ``sensor_time``, ``static_transform_graph``,
``given_extrinsics``, ``resolve_extrinsics``, ``odometry_child_to_camera``) because
:mod:`tadreamer.io.bag_replay` reads the same bag as a recording and must decide the same way.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from tadreamer.errors import ConfigError, InputFileError, ValidationError
from tadreamer.frames import invert_transform, make_transform, rotation_from_quaternion
from tadreamer.io.atomic import prepare_output_dir, write_json_atomic
from tadreamer.io.observation import T_CAM_START, T_START_CAM, ObservationWriter
from tadreamer.io.odometry import ODOMETRY_FILE, OdometryLog, write_odometry
from tadreamer.io.ros_messages import (
    DATATYPES,
    CameraInfoMessage,
    ImageMessage,
    MessageDecodeError,
    OdometryTrack,
    decode_camera_info,
    decode_compressed_image,
    decode_image,
    decode_odometry,
    decode_pointcloud2,
    stamp_ns,
)
from tadreamer.io.ros_messages.tf import TF_MSGTYPE, decode_tf_message, static_graph, tf_frame_name
from tadreamer.io.rosbag import Bag, BagMessage, TopicSummary
from tadreamer.io.transforms import TransformGraph, interpolate_pose, read_transform_file
from tadreamer.types import PointCloud

__all__ = [
    "CAMERA_INFO_TYPES",
    "CLOUD_TYPES",
    "DEFAULT_CLOUD_TOPIC",
    "DEFAULT_IMAGE_TOPICS",
    "DEFAULT_MIN_CONFIDENCE",
    "DEFAULT_ODOM_TOPIC",
    "DEFAULT_TF_TOPIC",
    "IMAGE_TYPES",
    "ODOMETRY_TYPES",
    "ExtractOptions",
    "ExtractSummary",
    "GivenExtrinsics",
    "bag_provenance",
    "extract",
    "given_extrinsics",
    "log_window",
    "odometry_child_to_camera",
    "pick_camera_info_topic",
    "pick_tf_topic",
    "pick_topic",
    "read_extrinsics_file",
    "resolve_extrinsics",
    "sensor_time",
    "static_transform_graph",
]

#: Topics of the Odin1 module (the sensor in the paper's experiments).
DEFAULT_CLOUD_TOPIC = "/odin1/cloud_raw"
DEFAULT_IMAGE_TOPICS = ("/odin1/image_undistort", "/odin1/image")
DEFAULT_ODOM_TOPIC = "/odin1/odometry"
#: Static transforms (sensor extrinsics), the usual ROS way.
DEFAULT_TF_TOPIC = "/tf_static"
#: A std_msgs/String saying where a bag came from (tadreamer's sample bags say "sim: …").
PROVENANCE_TOPIC = "/tadreamer/provenance"
#: Odin1 points below this confidence are mostly multipath and edge noise.
DEFAULT_MIN_CONFIDENCE = 30.0
#: How far (log time) around the first image to look for its cloud before searching the window.
CLOUD_SEARCH_S = 2.0
#: A cloud further than this from the first image gets a note.
CLOUD_GAP_NOTE_S = 0.2
#: Odometry is read this far (log time) before the window, so the first image can be interpolated.
ODOM_MARGIN_S = 1.0
#: An odometry sample this close to a stamp outside the track stands in for it; farther is unusable.
ODOM_GAP_S = 0.2

CLOUD_TYPES = frozenset({"sensor_msgs/msg/PointCloud2"})
IMAGE_TYPES = frozenset({"sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage"})
CAMERA_INFO_TYPES = frozenset({"sensor_msgs/msg/CameraInfo"})
ODOMETRY_TYPES = frozenset({"nav_msgs/msg/Odometry"})
TF_TYPES = frozenset({TF_MSGTYPE})
_NS = 1_000_000_000


@dataclass(frozen=True)
class ExtractOptions:
    """What to read. ``None`` topics mean the defaults described on each field."""

    #: PointCloud2 topic (default /odin1/cloud_raw).
    cloud_topic: str | None = None
    #: Image or CompressedImage topic (default /odin1/image_undistort, else /odin1/image).
    image_topic: str | None = None
    #: Odometry topic (default /odin1/odometry; optional: absent means a note).
    odom_topic: str | None = None
    #: CameraInfo topic (default: the CameraInfo topic beside the image topic, see
    #: :func:`camera_info_candidate`; optional).
    camera_info_topic: str | None = None
    #: Window start, seconds after the bag's first message (log time).
    start_s: float = 0.0
    #: Window length in seconds (None: to the end of the bag).
    duration_s: float | None = None
    #: Drop points whose confidence is below this (None: 30 when the cloud has confidence).
    min_confidence: float | None = None
    #: TFMessage topic with the sensor extrinsics (default /tf_static; optional: absent means a note).
    tf_topic: str | None = None
    #: Transform file with T_cam_sensor (see :func:`read_extrinsics_file`); overrides /tf_static.
    extrinsics_file: Path | None = None
    #: T_cam_sensor given directly (4×4); overrides /tf_static. Not together with extrinsics_file.
    T_cam_sensor: np.ndarray | None = None
    #: The language instruction, written to instruction.txt.
    instruction: str | None = None
    #: Replace a non-empty output folder.
    force: bool = False

    def __post_init__(self) -> None:
        if not (math.isfinite(self.start_s) and self.start_s >= 0):
            raise ValidationError(f"start must be ≥ 0 s, but got {self.start_s}")
        if self.duration_s is not None and not (math.isfinite(self.duration_s) and self.duration_s > 0):
            raise ValidationError(f"duration must be > 0 s, but got {self.duration_s}")
        if self.min_confidence is not None and not math.isfinite(self.min_confidence):
            raise ValidationError(f"min confidence must be finite, but got {self.min_confidence}")
        if self.extrinsics_file is not None and self.T_cam_sensor is not None:
            raise ConfigError("give the extrinsics once: a file or T_cam_sensor, not both")
        if self.instruction is not None and not self.instruction.strip():
            raise ConfigError("the instruction is empty")


@dataclass(frozen=True)
class ExtractSummary:
    """What :func:`extract` wrote (also saved as ``extract.json``)."""

    bag: Path
    out: Path
    bag_kind: str
    window_ns: tuple[int, int]
    time_origin_ns: int
    image_topic: str
    frame_count: int
    image_kind: str
    image_size: tuple[int, int]
    cloud_topic: str
    cloud_frame_id: str
    cloud_stamp_ns: int
    cloud_offset_s: float
    cloud_points: int
    camera_info_topic: str | None
    odom_topic: str | None
    odom_count: int
    source: str = "bag"
    tf_topic: str | None = None
    extrinsics_source: str = "identity-assumed"
    extrinsics_detail: str = ""
    world_source: str = "identity-assumed"
    world_frame_id: str | None = None
    instruction: bool = False
    notes: tuple[str, ...] = field(default_factory=tuple)

    def to_dict(self) -> dict[str, Any]:
        return {
            "bag": str(self.bag),
            "bag_kind": self.bag_kind,
            "window_ns": list(self.window_ns),
            "time_origin_ns": self.time_origin_ns,
            "image_topic": self.image_topic,
            "frame_count": self.frame_count,
            "image_kind": self.image_kind,
            "image_size": list(self.image_size),
            "cloud_topic": self.cloud_topic,
            "cloud_frame_id": self.cloud_frame_id,
            "cloud_stamp_ns": self.cloud_stamp_ns,
            "cloud_offset_s": self.cloud_offset_s,
            "cloud_points": self.cloud_points,
            "camera_info_topic": self.camera_info_topic,
            "odom_topic": self.odom_topic,
            "odom_count": self.odom_count,
            "source": self.source,
            "tf_topic": self.tf_topic,
            "extrinsics_source": self.extrinsics_source,
            "extrinsics_detail": self.extrinsics_detail,
            "world_source": self.world_source,
            "world_frame_id": self.world_frame_id,
            "instruction": self.instruction,
            "notes": list(self.notes),
        }


def extract(
    bag_path: str | Path,
    out: str | Path,
    options: ExtractOptions | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> ExtractSummary:
    """Extract the observation in ``bag_path`` into the folder ``out`` (see the module docstring).

    ``progress(frames_written, image_messages)`` is called after each frame (the second number
    counts the topic's messages in the whole bag, an upper bound for a window).

    Raises InputFileError (naming the bag) for unreadable bags, missing or empty image/cloud
    topics (listing the topics that exist), undecodable messages and an empty window, and
    (naming the file) for an unusable extrinsics file, before anything is written.
    """
    opts = options or ExtractOptions()
    out_dir = Path(out)
    user_extrinsics = given_extrinsics(opts)
    with Bag(bag_path) as bag:
        inputs = [("bag", bag.path), ("bag", bag.source)]
        prepare_output_dir(out_dir, force=opts.force, inputs=inputs)
        notes: list[str] = []
        image_topic = pick_topic(bag, opts.image_topic, DEFAULT_IMAGE_TOPICS, IMAGE_TYPES, "image")
        cloud_topic = pick_topic(bag, opts.cloud_topic, (DEFAULT_CLOUD_TOPIC,), CLOUD_TYPES, "cloud")
        info_topic = pick_camera_info_topic(bag, opts.camera_info_topic, image_topic.name, notes)
        odom_topic = _optional_odometry(bag, opts.odom_topic, notes)
        tf_topic = pick_tf_topic(bag, opts.tf_topic, notes, needed=user_extrinsics is None)
        window = log_window(bag, opts)
        source, provenance = bag_provenance(bag, notes)
        graph = static_transform_graph(bag, tf_topic)  # small, and a bad one fails before the frames
        with ObservationWriter(out_dir, source=source, force=opts.force, inputs=inputs) as writer:
            # 1. Frames: decode and write each image of the window as it streams past.
            frames = _write_frames(bag, image_topic, window, writer, progress)
            origin = writer.first_stamp_ns
            # 2. The cloud nearest the first image (sensor time), filtered, as measured.ply.
            cloud = _write_cloud(bag, cloud_topic, window, frames, opts.min_confidence, writer, notes)
            # 3. Intrinsics.
            if info_topic is not None:
                _write_camera(bag, info_topic, frames, writer, notes)
            # 4. Extrinsics: the user's, else /tf_static between the image's and the cloud's frames.
            T_cam_sensor, ext_source, ext_detail = resolve_extrinsics(
                graph, user_extrinsics, frames.frame_id, cloud["frame_id"], tf_topic, notes
            )
            writer.set_extrinsics(T_cam_sensor, ext_source, ext_detail)
            # 5. Odometry: odometry.json, T_world_start at the first image, motion until the cloud.
            odom_count, world_frame = 0, None
            if odom_topic is not None:
                odom_count, world_frame = _odometry(
                    bag, odom_topic, window, origin, cloud, frames.frame_id, graph, T_cam_sensor,
                    writer, notes,
                )  # fmt: skip
            if opts.instruction is not None:
                writer.set_instruction(opts.instruction)
            for note in notes:
                writer.note(note)
            world_source = "odometry" if world_frame is not None else "identity-assumed"
            summary = ExtractSummary(
                bag=Path(bag_path),
                out=out_dir,
                bag_kind=bag.kind,
                window_ns=window,
                time_origin_ns=origin,
                image_topic=image_topic.name,
                frame_count=writer.frame_count,
                image_kind=frames.kind,
                image_size=(frames.width, frames.height),
                cloud_topic=cloud_topic.name,
                cloud_frame_id=cloud["frame_id"],
                cloud_stamp_ns=cloud["stamp_ns"],
                cloud_offset_s=cloud["t"],
                cloud_points=cloud["points"],
                camera_info_topic=info_topic.name if info_topic else None,
                odom_topic=odom_topic.name if odom_topic else None,
                odom_count=odom_count,
                source=source,
                tf_topic=tf_topic.name if tf_topic else None,
                extrinsics_source=ext_source,
                extrinsics_detail=ext_detail,
                world_source=world_source,
                world_frame_id=world_frame,
                instruction=opts.instruction is not None,
                notes=tuple(writer.notes()),
            )
            record = summary.to_dict()
            if provenance is not None:
                record["provenance"] = provenance
            write_json_atomic(writer.folder / "extract.json", record)
    return summary


# --------------------------------------------------------------------------- topics


def pick_topic(
    bag: Bag, chosen: str | None, defaults: tuple[str, ...], msgtypes: frozenset[str], what: str
) -> TopicSummary:
    """The user's topic, else the first default present; missing → error listing the bag's topics."""
    role = f"{what} topic"
    if chosen is not None:
        return bag.require_topic(chosen, msgtypes, role)
    for name in defaults:
        if name in bag.topics:
            return bag.require_topic(name, msgtypes, role)
    tried = " or ".join(repr(n) for n in defaults)
    raise InputFileError(
        bag.path,
        f"default {role} {tried} is not in the bag; choose one with --{what}-topic; {bag.describe_topics()}",
    )


def _optional_odometry(bag: Bag, chosen: str | None, notes: list[str]) -> TopicSummary | None:
    """The user's odometry topic (must exist), else the default when usable, else a note."""
    if chosen is not None:
        return bag.require_topic(chosen, ODOMETRY_TYPES, "odometry topic")
    topic = bag.topics.get(DEFAULT_ODOM_TOPIC)
    if topic is not None and topic.msgtype in ODOMETRY_TYPES and topic.count > 0:
        return topic
    if topic is None:
        why = "is not in the bag"
    elif topic.msgtype not in ODOMETRY_TYPES:
        why = f"has type {topic.msgtype}"
    else:
        why = "has no messages"
    others = [t.name for t in bag.topics_of_type(ODOMETRY_TYPES) if t.name != DEFAULT_ODOM_TOPIC]
    hint = f" (the bag has {', '.join(others)}; choose one with --odom-topic)" if others else ""
    notes.append(f"no odometry.json: topic {DEFAULT_ODOM_TOPIC!r} {why}{hint}")
    return None


def pick_tf_topic(bag: Bag, chosen: str | None, notes: list[str], *, needed: bool) -> TopicSummary | None:
    """The user's TFMessage topic (must exist), else /tf_static when usable, else None."""
    if chosen is not None:
        return bag.require_topic(chosen, TF_TYPES, "tf topic")
    topic = bag.topics.get(DEFAULT_TF_TOPIC)
    if topic is not None and topic.msgtype in TF_TYPES and topic.count > 0:
        return topic
    if topic is not None and needed:
        why = f"has type {topic.msgtype}" if topic.msgtype not in TF_TYPES else "has no messages"
        notes.append(f"topic {DEFAULT_TF_TOPIC!r} {why}; no static transforms read")
    return None


def bag_provenance(bag: Bag, notes: list[str]) -> tuple[str, str | None]:
    """("sim" | "bag", the text of /tadreamer/provenance when the bag has one)."""
    topic = bag.topics.get(PROVENANCE_TOPIC)
    if topic is None or topic.msgtype != "std_msgs/msg/String" or topic.count == 0:
        return "bag", None
    message = next(iter(bag.messages([topic.name])))
    text = str(message.msg.data)
    simulated = text.strip().lower().startswith("sim")
    if simulated:
        notes.append(f"this bag is simulated ({PROVENANCE_TOPIC}: {text})")
    return ("sim" if simulated else "bag"), text


#: image_transport sub-topics: /cam/image_raw/compressed is a transport of /cam/image_raw.
_IMAGE_TRANSPORTS = frozenset({"compressed", "compressedDepth", "theora", "zstd", "ffmpeg"})


def camera_info_candidate(image_topic: str, candidates: list[str]) -> str | None:
    """The CameraInfo topic that belongs to ``image_topic``, or None when it is ambiguous.

    image_transport publishes ``camera_info`` beside the image, so ``/a/b/image_raw`` and
    ``/a/b/image_raw/compressed`` pair with ``/a/b/camera_info``. Otherwise a single candidate
    is used, else the one sharing the longest namespace with the image topic (ties → None).
    """
    if not candidates:
        return None
    parts = [p for p in image_topic.split("/") if p]
    if parts and parts[-1] in _IMAGE_TRANSPORTS:
        parts = parts[:-1]
    namespace = parts[:-1]
    beside = "/" + "/".join([*namespace, "camera_info"])
    if beside in candidates:
        return beside
    if len(candidates) == 1:
        return candidates[0]

    def shared(topic: str) -> int:
        other = [p for p in topic.split("/") if p][:-1]
        n = 0
        while n < min(len(namespace), len(other)) and namespace[n] == other[n]:
            n += 1
        return n

    (best, name), (runner_up, _) = sorted(((shared(c), c) for c in candidates), reverse=True)[:2]
    return name if best > runner_up else None


def pick_camera_info_topic(
    bag: Bag, chosen: str | None, image_topic: str, notes: list[str]
) -> TopicSummary | None:
    """The user's CameraInfo topic (must exist), else the one :func:`camera_info_candidate` pairs
    with ``image_topic``; None, with a note naming the candidates, when there is none."""
    if chosen is not None:
        return bag.require_topic(chosen, CAMERA_INFO_TYPES, "camera info topic")
    candidates = [t.name for t in bag.topics_of_type(CAMERA_INFO_TYPES) if t.count > 0]
    name = camera_info_candidate(image_topic, candidates)
    if name is None:
        which = f"several ({', '.join(candidates)}) and none beside {image_topic!r}" if candidates else "none"
        notes.append(f"no camera.json: CameraInfo topics in the bag: {which}")
        return None
    return bag.topics[name]


def log_window(bag: Bag, opts: ExtractOptions) -> tuple[int, int]:
    """[start, stop) in log-time ns: ``opts.start_s`` and ``opts.duration_s`` from the bag's first
    message; a start past the end is an error naming the bag."""
    start = bag.start_ns + round(opts.start_s * _NS)
    if start >= bag.end_ns:
        length = (bag.end_ns - bag.start_ns) / _NS
        raise InputFileError(
            bag.path, f"start {opts.start_s} s is past the end of the bag ({length:.3f} s long)"
        )
    stop = bag.end_ns if opts.duration_s is None else min(bag.end_ns, start + round(opts.duration_s * _NS))
    return start, stop


def _decoded(bag: Bag, message: BagMessage, decode: Any, role: str) -> Any:
    try:
        return decode(message.msg)
    except MessageDecodeError as exc:
        raise InputFileError(bag.path, f"{role} {message.topic!r}: {exc}") from None


def sensor_time(stamp: int, log_time: int) -> int:
    """Header stamp, or the log time for drivers that leave stamps at 0."""
    return stamp if stamp > 0 else log_time


def _window_text(bag: Bag, window: tuple[int, int]) -> str:
    a, b = ((t - bag.start_ns) / _NS for t in window)
    return f"between {a:.3f} s and {b:.3f} s after the bag start"


# --------------------------------------------------------------------------- frames


@dataclass
class _Frames:
    topic: TopicSummary
    kind: str
    encoding: str
    width: int
    height: int
    frame_id: str
    first_log_ns: int


def _write_frames(
    bag: Bag,
    topic: TopicSummary,
    window: tuple[int, int],
    writer: ObservationWriter,
    progress: Callable[[int, int], None] | None = None,
) -> _Frames:
    frames: _Frames | None = None
    for message in bag.messages([topic.name], *window):
        image: ImageMessage = _decoded(bag, message, _IMAGE_DECODERS[message.msgtype], "image topic")
        if frames is None:
            frames = _Frames(
                topic, image.kind, image.encoding, image.width, image.height,
                tf_frame_name(image.frame_id), message.log_time_ns,
            )  # fmt: skip
            extra: dict[str, Any] = {"topic": topic.name, "msgtype": topic.msgtype}
            if image.kind == "depth":
                extra["depth_scale"] = 1000.0  # PNG value / depth_scale = metres
            writer.describe_frames(
                kind=image.kind, frame_id=frames.frame_id, encoding=image.encoding, **extra
            )
        elif (image.width, image.height) != (frames.width, frames.height):
            raise InputFileError(
                bag.path,
                f"image topic {topic.name!r} changes size from {frames.width}×{frames.height} "
                f"to {image.width}×{image.height} at message {writer.frame_count}",
            )
        writer.add_frame(
            _png_array(image),
            sensor_time(image.stamp_ns, message.log_time_ns),
            log_time_ns=message.log_time_ns,
        )
        if progress is not None:
            progress(writer.frame_count, topic.count)
    if frames is None:
        raise InputFileError(
            bag.path, f"image topic {topic.name!r} has no messages {_window_text(bag, window)}"
        )
    return frames


_IMAGE_DECODERS = {
    "sensor_msgs/msg/Image": decode_image,
    "sensor_msgs/msg/CompressedImage": decode_compressed_image,
}


def _png_array(image: ImageMessage) -> np.ndarray:
    """RGB/grey as is; depth as uint16 millimetres (0 = no measurement)."""
    if image.kind != "depth":
        return image.array
    if image.array.dtype == np.uint16:
        return image.array
    mm = np.rint(image.depth_m() * 1000.0)
    return np.clip(mm, 0, 65535).astype(np.uint16)


# --------------------------------------------------------------------------- cloud


def _write_cloud(
    bag: Bag,
    topic: TopicSummary,
    window: tuple[int, int],
    frames: _Frames,
    min_confidence: float | None,
    writer: ObservationWriter,
    notes: list[str],
) -> dict[str, Any]:
    origin = writer.first_stamp_ns
    best = _nearest_cloud(bag, topic, window, frames.first_log_ns, origin)
    if best is None:
        raise InputFileError(
            bag.path, f"cloud topic {topic.name!r} has no messages {_window_text(bag, window)}"
        )
    message = best
    decoded = _decoded(bag, message, decode_pointcloud2, "cloud topic")
    cloud: PointCloud = decoded.cloud
    if len(cloud) == 0:
        raise InputFileError(
            bag.path, f"cloud topic {topic.name!r}: the message nearest the first image has no finite points"
        )
    threshold, dropped = None, 0
    confidence = cloud.attribute("confidence")
    if confidence is not None:
        threshold = DEFAULT_MIN_CONFIDENCE if min_confidence is None else float(min_confidence)
        keep = confidence >= threshold
        dropped = int((~keep).sum())
        if not keep.any():
            raise InputFileError(
                bag.path,
                f"cloud topic {topic.name!r}: no point has confidence ≥ {threshold:g} "
                f"(range {confidence.min()}–{confidence.max()}); lower the minimum confidence",
            )
        cloud = cloud.select(keep)
    elif min_confidence is not None:
        notes.append(f"minimum confidence ignored: cloud topic {topic.name!r} has no confidence field")
    stamp = sensor_time(decoded.stamp_ns, message.log_time_ns)
    offset = (stamp - origin) / _NS
    if abs(offset) > CLOUD_GAP_NOTE_S:
        notes.append(f"the cloud nearest the first image is {offset:+.3f} s away from it")
    frame_id = tf_frame_name(decoded.frame_id)
    writer.set_measured(
        cloud,
        frame_id=frame_id,
        stamp_ns=stamp,
        topic=topic.name,
        msgtype=topic.msgtype,
        log_time_ns=message.log_time_ns,
        fields=[
            {
                "name": f.name,
                "offset": f.offset,
                "datatype": DATATYPES.get(f.datatype, ("?",))[0],
                "count": f.count,
            }
            for f in decoded.fields
        ],
        points_in_message=decoded.total_points,
        nonfinite_dropped=decoded.nonfinite_dropped,
        min_confidence=threshold,
        low_confidence_dropped=dropped,
    )
    return {"frame_id": frame_id, "stamp_ns": stamp, "t": offset, "points": len(cloud)}


def _nearest_cloud(
    bag: Bag, topic: TopicSummary, window: tuple[int, int], first_log_ns: int, origin: int
) -> BagMessage | None:
    """The cloud message whose sensor time is nearest ``origin``.

    Looks first within ±CLOUD_SEARCH_S (log time) of the first image, clipped to the window,
    and only scans the whole window if nothing is there. Only the winner is decoded.
    """
    margin = round(CLOUD_SEARCH_S * _NS)
    near = (max(window[0], first_log_ns - margin), min(window[1], first_log_ns + margin))
    for span in (near, window):
        best: BagMessage | None = None
        best_gap = math.inf
        for message in bag.messages([topic.name], *span):
            gap = abs(sensor_time(_stamp_or_zero(message.msg), message.log_time_ns) - origin)
            if gap < best_gap:
                best, best_gap = message, gap
        if best is not None:
            return best
    return None


def _stamp_or_zero(msg: Any) -> int:
    try:
        return stamp_ns(msg)
    except AttributeError:
        return 0


# --------------------------------------------------------------------------- camera


def _write_camera(
    bag: Bag, topic: TopicSummary, frames: _Frames, writer: ObservationWriter, notes: list[str]
) -> None:
    """Intrinsics from the topic's first message (CameraInfo is usually static and latched)."""
    message = next(iter(bag.messages([topic.name])), None)
    if message is None:
        notes.append(f"no camera.json: camera info topic {topic.name!r} has no messages")
        return
    info: CameraInfoMessage = _decoded(bag, message, decode_camera_info, "camera info topic")
    K = info.intrinsics
    if (K.width, K.height) != (frames.width, frames.height):
        notes.append(
            f"camera info {topic.name!r} is for {K.width}×{K.height} images but "
            f"{frames.topic.name!r} is {frames.width}×{frames.height}"
        )
    if info.frame_id and frames.frame_id and tf_frame_name(info.frame_id) != frames.frame_id:
        notes.append(
            f"camera info frame_id {info.frame_id!r} differs from the images' {frames.frame_id!r}; "
            "the images' frame is the camera frame"
        )
    writer.set_camera(
        K,
        topic=topic.name,
        image_topic=frames.topic.name,
        frame_id=info.frame_id,
        stamp_ns=sensor_time(info.stamp_ns, message.log_time_ns),
    )


# --------------------------------------------------------------------------- extrinsics


def read_extrinsics_file(path: str | Path) -> np.ndarray:
    """``T_cam_sensor`` from a transform file (:mod:`tadreamer.io.transforms`).

    The file names the direction by its key: ``T_cam_sensor`` maps points of the cloud's sensor
    frame into the camera's optical frame (OpenCV axes: x right, y down, z forward), i.e. it is
    the sensor's pose in the camera frame; ``T_sensor_cam`` is its inverse. ``T_start_sensor``
    (or ``T_sensor_start``) is accepted too: ``start`` is the camera frame with FLU axes, so
    ``T_cam_sensor = T_cam_start · T_start_sensor``. An ``observation.json`` therefore works.
    """
    p = Path(path)
    graph = TransformGraph()
    try:
        for transform in read_transform_file(p):
            graph.add(transform)
        if graph.connected("cam", "sensor"):
            return graph.lookup("cam", "sensor")
        if graph.connected("start", "sensor"):
            return T_CAM_START @ graph.lookup("start", "sensor")
    except ValidationError as exc:
        raise InputFileError(p, str(exc)) from None
    names = ", ".join(t.name for t in graph.transforms)
    raise InputFileError(
        p,
        f"holds no sensor extrinsics: expected T_cam_sensor (or T_sensor_cam, T_start_sensor), got {names}",
    )


@dataclass(frozen=True)
class GivenExtrinsics:
    """T_cam_sensor the user gave (a file or seven numbers): ``source`` ``"file"`` or ``"given"``,
    ``detail`` the note for observation.json."""

    T_cam_sensor: np.ndarray
    source: str
    detail: str


def given_extrinsics(opts: ExtractOptions) -> GivenExtrinsics | None:
    """The user's extrinsics, read before the bag is opened (a bad file fails first); None: take
    them from the bag."""
    if opts.extrinsics_file is not None:
        T = read_extrinsics_file(opts.extrinsics_file)
        return GivenExtrinsics(T, "file", f"T_cam_sensor from {opts.extrinsics_file}")
    if opts.T_cam_sensor is not None:
        from tadreamer.frames import as_transform

        try:
            T = as_transform(opts.T_cam_sensor, "T_cam_sensor")
        except ValidationError as exc:
            raise ConfigError(f"--t-cam-sensor: {exc}") from None
        return GivenExtrinsics(T, "given", "T_cam_sensor given on the command line")
    return None


def static_transform_graph(bag: Bag, topic: TopicSummary | None) -> TransformGraph | None:
    """Every static transform of ``topic`` joined into one graph (None without a topic)."""
    if topic is None:
        return None
    transforms = []
    for message in bag.messages([topic.name]):
        transforms.extend(_decoded(bag, message, decode_tf_message, "tf topic"))
    try:
        return static_graph(transforms, topic.name)
    except ValidationError as exc:
        raise InputFileError(bag.path, f"tf topic {topic.name!r}: {exc}") from None


def resolve_extrinsics(
    graph: TransformGraph | None,
    user: GivenExtrinsics | None,
    camera_frame: str,
    sensor_frame: str,
    tf_topic: TopicSummary | None,
    notes: list[str],
) -> tuple[np.ndarray, str, str]:
    """(T_cam_sensor, source, detail): the user's, the same frame, /tf_static's chain, or identity."""
    if user is not None:
        if graph is not None and camera_frame and graph.connected(camera_frame, sensor_frame):
            notes.append(f"{user.detail} overrides the chain in {tf_topic.name if tf_topic else 'the bag'}")
        return user.T_cam_sensor, user.source, user.detail
    if camera_frame and camera_frame == sensor_frame:
        return np.eye(4), "same-frame", f"the images and the cloud share frame_id {camera_frame!r}"
    if not camera_frame or not sensor_frame:
        which = "the images have" if not camera_frame else "the cloud has"
        why = f"{which} no frame_id, so no transform can be looked up"
    elif graph is None:
        why = f"the bag has no {DEFAULT_TF_TOPIC}"
    else:
        route = graph.path(camera_frame, sensor_frame)
        if route is not None:
            return graph.lookup(camera_frame, sensor_frame), "tf_static", " → ".join(route)
        assert tf_topic is not None
        missing = [f for f in (camera_frame, sensor_frame) if f not in graph]
        known = ", ".join(graph.frames)
        absent = f" ({', '.join(map(repr, missing))} not among its frames: {known})" if missing else ""
        why = (
            f"{tf_topic.name} does not connect the camera frame {camera_frame!r} and the cloud frame "
            f"{sensor_frame!r}{absent}"
        )
    notes.append(
        f"WARNING: sensor extrinsics unknown: {why}; T_cam_sensor is assumed to be the identity "
        "(pass --extrinsics FILE or --t-cam-sensor)"
    )
    return np.eye(4), "identity-assumed", why


# --------------------------------------------------------------------------- odometry


def _odometry(
    bag: Bag,
    topic: TopicSummary,
    window: tuple[int, int],
    origin: int,
    cloud: dict[str, Any],
    camera_frame: str,
    graph: TransformGraph | None,
    T_cam_sensor: np.ndarray,
    writer: ObservationWriter,
    notes: list[str],
) -> tuple[int, str | None]:
    """Write odometry.json; set T_world_start and the motion until the cloud. Returns (samples in
    the window, world frame_id or None when the odometry could not place the start)."""
    span = (max(bag.start_ns, window[0] - round(ODOM_MARGIN_S * _NS)), window[1])
    samples, in_window = [], []
    for message in bag.messages([topic.name], *span):
        samples.append(_decoded(bag, message, decode_odometry, "odometry topic"))
        in_window.append(message.log_time_ns >= window[0])
    if not any(in_window):
        notes.append(
            f"no odometry.json: odometry topic {topic.name!r} has no messages {_window_text(bag, window)}"
        )
        return 0, None
    try:
        track = OdometryTrack.from_samples(samples)
    except MessageDecodeError as exc:
        raise InputFileError(bag.path, f"odometry topic {topic.name!r}: {exc}") from None
    keep = np.flatnonzero(in_window)
    log = OdometryLog(
        source="bag",
        frame_id=track.frame_id,
        child_frame_id=track.child_frame_id,
        time_origin_ns=origin,
        stamp_ns=track.stamp_ns[keep],
        positions=track.positions[keep],
        orientations_xyzw=track.orientations_xyzw[keep],
        linear_velocities=track.linear_velocities[keep],
        angular_velocities=track.angular_velocities[keep],
        topic=topic.name,
    )
    write_odometry(writer.folder / ODOMETRY_FILE, log)
    count = len(keep)

    # T_world_start: the child's pose at the first image, carried to the camera's start frame.
    order = np.argsort(track.stamp_ns, kind="stable")
    stamps = track.stamp_ns[order]
    poses = np.stack(
        [make_transform(rotation_from_quaternion(q), p) for q, p in
         zip(track.orientations_xyzw[order], track.positions[order], strict=True)]
    )  # fmt: skip
    T_world_child, gap = interpolate_pose(stamps, poses, origin)
    if gap > ODOM_GAP_S:
        notes.append(
            f"odometry {topic.name!r} does not reach the first image (nearest sample {gap:.3f} s away): "
            "T_world_start is the identity"
        )
        return count, None
    child = tf_frame_name(track.child_frame_id)
    T_child_cam, via = odometry_child_to_camera(
        child, camera_frame, cloud["frame_id"], graph, T_cam_sensor, notes
    )
    T_child_start = T_child_cam @ T_CAM_START
    T_world_start = T_world_child @ T_child_start
    when = "interpolated at the first image" if gap == 0 else f"nearest sample, {gap:.3f} s off"
    writer.set_world(
        T_world_start, "odometry", frame_id=track.frame_id,
        detail=f"{topic.name} ({track.frame_id} ← {child}), {when}; {child} → camera: {via}",
    )  # fmt: skip
    if gap > 0:
        notes.append(f"T_world_start uses the odometry sample {gap:.3f} s from the first image")
    # The camera's motion between the first image and the cloud's stamp.
    if cloud["stamp_ns"] != origin:
        T_world_child_c, gap_c = interpolate_pose(stamps, poses, cloud["stamp_ns"])
        if gap_c <= ODOM_GAP_S:
            T_start_cloud = invert_transform(T_world_start) @ T_world_child_c @ T_child_start
            moved = float(np.linalg.norm(T_start_cloud[:3, 3]))
            turned = float(np.degrees(np.arccos(np.clip((np.trace(T_start_cloud[:3, :3]) - 1) / 2, -1, 1))))
            writer.set_motion(
                T_start_cloud, "odometry",
                f"the camera moved {moved:.3f} m and turned {turned:.2f}° in the {cloud['t']:+.3f} s "
                "from the first image to the cloud",
            )  # fmt: skip
        else:
            notes.append(
                f"odometry does not reach the cloud's stamp ({gap_c:.3f} s away): the camera's motion "
                "between the first image and the cloud is not compensated"
            )
    return count, track.frame_id


def odometry_child_to_camera(
    child: str,
    camera_frame: str,
    sensor_frame: str,
    graph: TransformGraph | None,
    T_cam_sensor: np.ndarray,
    notes: list[str],
) -> tuple[np.ndarray, str]:
    """T_child_cam: the odometry's child frame ← the camera's optical frame, and how it was found."""
    if child == camera_frame:
        return np.eye(4), "the same frame"
    if graph is not None and camera_frame and graph.connected(child, camera_frame):
        return graph.lookup(child, camera_frame), " → ".join(graph.path(child, camera_frame) or [])
    if child == sensor_frame:
        return invert_transform(T_cam_sensor), "the inverse of T_cam_sensor (the child is the cloud's frame)"
    notes.append(
        f"no transform between the odometry's child frame {child!r} and the camera frame "
        f"{camera_frame!r}: the child frame is taken to be the camera's start frame (FLU at the camera)"
    )
    return T_START_CAM.copy(), "assumed: the child frame is start (FLU at the camera)"
