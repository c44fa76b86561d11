"""sensor_msgs/PointCloud2 → PointCloud, from the message's own layout.

The layout is never assumed: a numpy structured dtype is built from ``fields`` (name, offset,
datatype, count), ``point_step`` (its itemsize) and ``is_bigendian``, and laid over the byte
buffer with strides ``(row_step, point_step)``, so packed layouts (the Odin1's 19-byte
x,y,z f32 + intensity u8 + confidence u16 + offset_time f32), padded layouts and organised
(height > 1) clouds with row padding all decode in one vectorised step.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from tadreamer.frames import Frame
from tadreamer.io.ros_messages.common import MessageDecodeError, byte_buffer, frame_id, stamp_ns
from tadreamer.types import PointCloud

__all__ = ["DATATYPES", "CloudMessage", "PointFieldSpec", "decode_pointcloud2", "pointcloud2_dtype"]

#: sensor_msgs/PointField datatype constants → (name, numpy type code).
DATATYPES: dict[int, tuple[str, str]] = {
    1: ("INT8", "i1"),
    2: ("UINT8", "u1"),
    3: ("INT16", "i2"),
    4: ("UINT16", "u2"),
    5: ("INT32", "i4"),
    6: ("UINT32", "u4"),
    7: ("FLOAT32", "f4"),
    8: ("FLOAT64", "f8"),
}
_PACKED_COLOR = ("rgb", "rgba")


@dataclass(frozen=True)
class PointFieldSpec:
    """One sensor_msgs/PointField: byte ``offset`` in a point, ``datatype`` code, element ``count``."""

    name: str
    offset: int
    datatype: int
    count: int = 1

    @classmethod
    def from_msg(cls, field: Any) -> PointFieldSpec:
        return cls(str(field.name), int(field.offset), int(field.datatype), int(field.count))


@dataclass(frozen=True)
class CloudMessage:
    """A decoded PointCloud2: the cloud (frame ``sensor``) and where it came from.

    ``total_points`` counts height×width; ``nonfinite_dropped`` of them had NaN/inf x, y or z
    (``is_dense=false`` placeholders) and were dropped.
    """

    cloud: PointCloud
    stamp_ns: int
    frame_id: str
    fields: tuple[PointFieldSpec, ...]
    total_points: int
    nonfinite_dropped: int


def pointcloud2_dtype(fields: Sequence[PointFieldSpec], point_step: int, is_bigendian: bool) -> np.dtype:
    """Structured dtype (itemsize ``point_step``) with every named field at its own offset.

    Packed colour (``rgb``/``rgba`` as FLOAT32 or UINT32) is read as uint32 so its bytes survive.
    A field with ``count`` > 1 becomes a sub-array; ``count`` 0 (seen from some drivers) means 1.
    Overlapping fields are allowed (numpy permits them for plain types).
    """
    if point_step <= 0:
        raise MessageDecodeError(f"point_step must be > 0, but got {point_step}")
    order = ">" if is_bigendian else "<"
    names: list[str] = []
    formats: list[Any] = []
    offsets: list[int] = []
    for f in fields:
        if not f.name:
            continue  # unnamed padding
        if f.datatype not in DATATYPES:
            known = ", ".join(f"{k}={v[0]}" for k, v in DATATYPES.items())
            raise MessageDecodeError(f"field {f.name!r} has unknown datatype {f.datatype} (known: {known})")
        if f.name in names:
            raise MessageDecodeError(f"field {f.name!r} appears twice in the PointCloud2 fields")
        code = DATATYPES[f.datatype][1]
        if f.name in _PACKED_COLOR and code in ("f4", "u4"):
            code = "u4"
        count = max(f.count, 1)
        size = np.dtype(code).itemsize * count
        if f.offset < 0 or f.offset + size > point_step:
            raise MessageDecodeError(
                f"field {f.name!r} (offset {f.offset}, {size} bytes) does not fit in point_step {point_step}"
            )
        names.append(f.name)
        formats.append(order + code if count == 1 else (order + code, (count,)))
        offsets.append(f.offset)
    return np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": point_step})


def decode_pointcloud2(msg: Any, frame: Frame | str = Frame.SENSOR) -> CloudMessage:
    """Decode a PointCloud2 message (rosbags object or any object with the same attributes).

    Points are float64 metres in the message's frame (``frame``, default ``sensor``: the
    header's frame_id before any extrinsics). Every non-xyz field becomes an attribute in
    native byte order: packed ``rgb`` → ``rgb`` N×3 uint8 (``rgba`` adds ``alpha``), separate
    r/g/b → ``rgb``, normal_x/y/z → ``normal`` N×3. NaN/inf in a float attribute become 0
    (PointCloud attributes are finite). Raises MessageDecodeError for an inconsistent layout.
    """
    height, width = int(msg.height), int(msg.width)
    point_step, row_step = int(msg.point_step), int(msg.row_step)
    fields = tuple(PointFieldSpec.from_msg(f) for f in msg.fields)
    names = [f.name for f in fields]
    missing = [a for a in "xyz" if a not in names]
    if missing:
        raise MessageDecodeError(f"PointCloud2 has no {'/'.join(missing)} field (fields: {names})")
    dtype = pointcloud2_dtype(fields, point_step, bool(msg.is_bigendian))
    data = byte_buffer(msg.data)
    if height < 0 or width < 0:
        raise MessageDecodeError(f"PointCloud2 size must be ≥ 0, but got height={height} width={width}")
    total = height * width
    if total == 0:
        return CloudMessage(
            PointCloud(np.zeros((0, 3)), {}, frame), stamp_ns(msg), frame_id(msg), fields, 0, 0
        )
    if height > 1 and row_step < width * point_step:
        raise MessageDecodeError(
            f"row_step {row_step} is smaller than width×point_step = {width}×{point_step}"
        )
    row_stride = row_step if height > 1 else width * point_step
    needed = (height - 1) * row_stride + width * point_step
    if data.size < needed:
        raise MessageDecodeError(
            f"PointCloud2 data has {data.size} bytes but height={height}, width={width}, "
            f"point_step={point_step}, row_step={row_step} need {needed}"
        )
    grid = np.ndarray((height, width), dtype=dtype, buffer=data, strides=(row_stride, point_step))
    points = grid.reshape(-1)  # copies when rows are padded
    xyz = np.stack([points[a].astype(np.float64) for a in "xyz"], axis=1)
    finite = np.isfinite(xyz).all(axis=1)
    xyz = xyz[finite]
    columns = {name: _native(points[name][finite]) for name in dtype.names if name not in "xyz"}
    cloud = PointCloud(xyz, _attributes(columns), frame)
    return CloudMessage(cloud, stamp_ns(msg), frame_id(msg), fields, total, int(total - finite.sum()))


def _native(values: np.ndarray) -> np.ndarray:
    out = values.astype(values.dtype.newbyteorder("="))
    if out.dtype.kind == "f":
        out = np.nan_to_num(out, nan=0.0, posinf=0.0, neginf=0.0)
    return out


def _attributes(columns: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Map raw field columns onto the PointCloud attribute conventions."""
    attrs = dict(columns)
    for name in _PACKED_COLOR:
        packed = attrs.get(name)
        if packed is not None and packed.dtype == np.uint32 and packed.ndim == 1:
            del attrs[name]
            shifts = np.array([16, 8, 0], dtype=np.uint32)
            attrs["rgb"] = ((packed[:, None] >> shifts) & 0xFF).astype(np.uint8)
            if name == "rgba":
                attrs["alpha"] = (packed >> 24).astype(np.uint8)
            break
    if "rgb" not in attrs and all(c in attrs and attrs[c].dtype == np.uint8 for c in "rgb"):
        attrs["rgb"] = np.stack([attrs.pop(c) for c in "rgb"], axis=1)
    normal_names = ("normal_x", "normal_y", "normal_z")
    if all(n in attrs and attrs[n].ndim == 1 for n in normal_names):
        attrs["normal"] = np.stack([attrs.pop(n).astype(np.float64) for n in normal_names], axis=1)
    return attrs
