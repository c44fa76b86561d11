"""Turn a robot's bag into an observation folder: frames, one measured cloud, intrinsics, odometry.

``extract(bag, out)`` writes::

    out/frames/NNNNNN.png   every image in the time window (RGB, grey, or 16-bit depth in mm)
    out/frames.json         their stamps (ns) and times t (s) from the first image
    out/measured.ply        the cloud closest in time to the first image, frame tag ``sensor``
    out/measured.json       that cloud's topic, frame_id, stamp, fields and filtering counts
    out/camera.json         intrinsics, when a CameraInfo topic exists
    out/odometry.json       odometry poses in the window, when an Odometry topic exists
    out/extract.json        what was read and decided (topics, window, notes)

Times: message *header stamps* identify sensor time (the log time is used when a stamp is 0);
the window (``start_s``, ``duration_s``) is in log time from the bag's first message. Every
``t`` in the JSON files is seconds from the first image's stamp (``time_origin_ns``).

Everything is written into a temporary sibling folder that is renamed to ``out`` at the end,
so a failure never leaves a half-written ``out``; a non-empty ``out`` is replaced only with
``force``, and never when it holds the bag.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from tadreamer.errors import InputFileError, ValidationError
from tadreamer.io.atomic import prepare_output_dir, staged_directory, write_json_atomic
from tadreamer.io.clouds import write_cloud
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
from tadreamer.io.rosbag import Bag, BagMessage, TopicSummary
from tadreamer.types import PointCloud

__all__ = [
    "CAMERA_INFO_TYPES",
    "CLOUD_TYPES",
    "DEFAULT_CLOUD_TOPIC",
    "DEFAULT_IMAGE_TOPICS",
    "DEFAULT_MIN_CONFIDENCE",
    "DEFAULT_ODOM_TOPIC",
    "IMAGE_TYPES",
    "ODOMETRY_TYPES",
    "ExtractOptions",
    "ExtractSummary",
    "extract",
]

#: Topics of the Odin1 module (the sensor in the paper's experiments).
DEFAULT_CLOUD_TOPIC = "/odin1/cloud_raw"
DEFAULT_IMAGE_TOPICS = ("/odin1/image_undistort", "/odin1/image")
DEFAULT_ODOM_TOPIC = "/odin1/odometry"
#: Odin1 points below this confidence are mostly multipath and edge noise.
DEFAULT_MIN_CONFIDENCE = 30.0
#: How far (log time) around the first image to look for its cloud before searching the window.
CLOUD_SEARCH_S = 2.0
#: A cloud further than this from the first image gets a note.
CLOUD_GAP_NOTE_S = 0.2

CLOUD_TYPES = frozenset({"sensor_msgs/msg/PointCloud2"})
IMAGE_TYPES = frozenset({"sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage"})
CAMERA_INFO_TYPES = frozenset({"sensor_msgs/msg/CameraInfo"})
ODOMETRY_TYPES = frozenset({"nav_msgs/msg/Odometry"})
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
    #: Replace a non-empty output folder.
    force: bool = False

    def __post_init__(self) -> None:
        if not (math.isfinite(self.start_s) and self.start_s >= 0):
            raise ValidationError(f"start must be ≥ 0 s, but got {self.start_s}")
        if self.duration_s is not None and not (math.isfinite(self.duration_s) and self.duration_s > 0):
            raise ValidationError(f"duration must be > 0 s, but got {self.duration_s}")
        if self.min_confidence is not None and not math.isfinite(self.min_confidence):
            raise ValidationError(f"min confidence must be finite, but got {self.min_confidence}")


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
            "notes": list(self.notes),
        }


def extract(bag_path: str | Path, out: str | Path, options: ExtractOptions | None = None) -> ExtractSummary:
    """Extract the observation in ``bag_path`` into the folder ``out`` (see the module docstring).

    Raises InputFileError (naming the bag) for unreadable bags, missing or empty image/cloud
    topics (listing the topics that exist), undecodable messages and an empty window.
    """
    opts = options or ExtractOptions()
    out_dir = Path(out)
    with Bag(bag_path) as bag:
        prepare_output_dir(out_dir, force=opts.force, inputs=[("bag", bag.path), ("bag", bag.source)])
        notes: list[str] = []
        image_topic = _pick_topic(bag, opts.image_topic, DEFAULT_IMAGE_TOPICS, IMAGE_TYPES, "image")
        cloud_topic = _pick_topic(bag, opts.cloud_topic, (DEFAULT_CLOUD_TOPIC,), CLOUD_TYPES, "cloud")
        info_topic = _optional_camera_info(bag, opts.camera_info_topic, image_topic.name, notes)
        odom_topic = _optional_odometry(bag, opts.odom_topic, notes)
        window = _window(bag, opts)
        with staged_directory(out_dir) as tmp:
            # 1. Frames: decode and write each image of the window as it streams past.
            frames = _write_frames(bag, image_topic, window, tmp)
            origin = frames.records[0]["stamp_ns"]
            # 2. The cloud nearest the first image (sensor time), filtered, as measured.ply.
            cloud = _write_cloud(bag, cloud_topic, window, frames, origin, opts.min_confidence, tmp, notes)
            # 3. Optional topics.
            if info_topic is not None:
                _write_camera(bag, info_topic, frames, origin, tmp, notes)
            odom_count = 0
            if odom_topic is not None:
                odom_count = _write_odometry(bag, odom_topic, window, origin, tmp, notes)
            summary = ExtractSummary(
                bag=Path(bag_path),
                out=out_dir,
                bag_kind=bag.kind,
                window_ns=window,
                time_origin_ns=origin,
                image_topic=image_topic.name,
                frame_count=len(frames.records),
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
                notes=tuple(notes),
            )
            write_json_atomic(tmp / "extract.json", summary.to_dict())
    return summary


# --------------------------------------------------------------------------- topics


def _pick_topic(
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


def _optional_camera_info(
    bag: Bag, chosen: str | None, image_topic: str, notes: list[str]
) -> TopicSummary | None:
    if chosen is not None:
        return bag.require_topic(chosen, CAMERA_INFO_TYPES, "camera info topic")
    candidates = [t.name for t in bag.topics_of_type(CAMERA_INFO_TYPES) if t.count > 0]
    name = camera_info_candidate(image_topic, candidates)
    if name is None:
        which = f"several ({', '.join(candidates)}) and none beside {image_topic!r}" if candidates else "none"
        notes.append(f"no camera.json: CameraInfo topics in the bag: {which}")
        return None
    return bag.topics[name]


def _window(bag: Bag, opts: ExtractOptions) -> tuple[int, int]:
    """[start, stop) in log-time ns."""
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


def _sensor_time(stamp: int, log_time: int) -> int:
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
    depth_scale: float | None
    records: list[dict[str, Any]]
    first_log_ns: int


def _write_frames(bag: Bag, topic: TopicSummary, window: tuple[int, int], tmp: Path) -> _Frames:
    from PIL import Image

    (tmp / "frames").mkdir()
    frames: _Frames | None = None
    for message in bag.messages([topic.name], *window):
        image: ImageMessage = _decoded(bag, message, _IMAGE_DECODERS[message.msgtype], "image topic")
        if frames is None:
            depth_scale = 1000.0 if image.kind == "depth" else None
            frames = _Frames(
                topic, image.kind, image.encoding, image.width, image.height, image.frame_id,
                depth_scale, [], message.log_time_ns,
            )  # fmt: skip
        elif (image.width, image.height) != (frames.width, frames.height):
            raise InputFileError(
                bag.path,
                f"image topic {topic.name!r} changes size from {frames.width}×{frames.height} "
                f"to {image.width}×{image.height} at message {len(frames.records)}",
            )
        index = len(frames.records)
        name = f"frames/{index:06d}.png"
        Image.fromarray(_png_array(image)).save(tmp / name, compress_level=1)
        frames.records.append(
            {
                "index": index,
                "file": name,
                "stamp_ns": _sensor_time(image.stamp_ns, message.log_time_ns),
                "log_time_ns": message.log_time_ns,
            }
        )
    if frames is None:
        raise InputFileError(
            bag.path, f"image topic {topic.name!r} has no messages {_window_text(bag, window)}"
        )
    origin = frames.records[0]["stamp_ns"]
    for record in frames.records:
        record["t"] = (record["stamp_ns"] - origin) / _NS
    payload = {
        "topic": topic.name,
        "msgtype": topic.msgtype,
        "encoding": frames.encoding,
        "kind": frames.kind,
        "frame_id": frames.frame_id,
        "width": frames.width,
        "height": frames.height,
        "time_origin_ns": origin,
        "frames": frames.records,
    }
    if frames.depth_scale is not None:
        payload["depth_scale"] = frames.depth_scale  # PNG value / depth_scale = metres
    write_json_atomic(tmp / "frames.json", payload)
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
    origin: int,
    min_confidence: float | None,
    tmp: Path,
    notes: list[str],
) -> dict[str, Any]:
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
    write_cloud(tmp / "measured.ply", cloud)
    stamp = _sensor_time(decoded.stamp_ns, message.log_time_ns)
    offset = (stamp - origin) / _NS
    if abs(offset) > CLOUD_GAP_NOTE_S:
        notes.append(f"the cloud nearest the first image is {offset:+.3f} s away from it")
    info = {
        "file": "measured.ply",
        "frame": cloud.frame.value,
        "topic": topic.name,
        "msgtype": topic.msgtype,
        "frame_id": decoded.frame_id,
        "stamp_ns": stamp,
        "log_time_ns": message.log_time_ns,
        "t": offset,  # seconds from the first image (negative: before it)
        "fields": [
            {
                "name": f.name,
                "offset": f.offset,
                "datatype": DATATYPES.get(f.datatype, ("?",))[0],
                "count": f.count,
            }
            for f in decoded.fields
        ],
        "points_in_message": decoded.total_points,
        "nonfinite_dropped": decoded.nonfinite_dropped,
        "min_confidence": threshold,
        "low_confidence_dropped": dropped,
        "points": len(cloud),
        "attributes": sorted(cloud.attributes),
    }
    write_json_atomic(tmp / "measured.json", info)
    return info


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
            gap = abs(_sensor_time(_stamp_or_zero(message.msg), message.log_time_ns) - origin)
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


# --------------------------------------------------------------------------- camera and odometry


def _write_camera(
    bag: Bag, topic: TopicSummary, frames: _Frames, origin: int, tmp: Path, notes: list[str]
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
    payload = {
        **K.to_dict(),
        "K": K.K.tolist(),
        "topic": topic.name,
        "image_topic": frames.topic.name,
        "frame_id": info.frame_id,
        "stamp_ns": _sensor_time(info.stamp_ns, message.log_time_ns),
    }
    write_json_atomic(tmp / "camera.json", payload)


def _write_odometry(
    bag: Bag, topic: TopicSummary, window: tuple[int, int], origin: int, tmp: Path, notes: list[str]
) -> int:
    samples = [
        _decoded(bag, m, decode_odometry, "odometry topic") for m in bag.messages([topic.name], *window)
    ]
    if not samples:
        notes.append(
            f"no odometry.json: odometry topic {topic.name!r} has no messages {_window_text(bag, window)}"
        )
        return 0
    try:
        track = OdometryTrack.from_samples(samples)
    except MessageDecodeError as exc:
        raise InputFileError(bag.path, f"odometry topic {topic.name!r}: {exc}") from None
    payload = {
        "topic": topic.name,
        "frame_id": track.frame_id,
        "child_frame_id": track.child_frame_id,
        "convention": "pose = T_frame_child (position m, orientation quaternion x y z w); "
        "twist in child_frame_id (m/s, rad/s)",
        "time_origin_ns": origin,
        "samples": [
            {
                "stamp_ns": int(track.stamp_ns[i]),
                "t": (int(track.stamp_ns[i]) - origin) / _NS,
                "position": track.positions[i].tolist(),
                "orientation_xyzw": track.orientations_xyzw[i].tolist(),
                "linear_velocity": track.linear_velocities[i].tolist(),
                "angular_velocity": track.angular_velocities[i].tolist(),
            }
            for i in range(len(track))
        ],
    }
    write_json_atomic(tmp / "odometry.json", payload)
    return len(track)
