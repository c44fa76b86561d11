"""sensor_msgs/Image and sensor_msgs/CompressedImage → numpy arrays.

Raw images honour ``step`` (row padding) and ``is_bigendian``. Compressed images are decoded
with Pillow (JPEG, PNG) and image_transport's ``compressedDepth`` (PNG after a 12-byte header;
16UC1 holds millimetres, 32FC1 holds quantised inverse depth).
"""

from __future__ import annotations

import io
import struct
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from tadreamer.io.ros_messages.common import MessageDecodeError, byte_buffer, frame_id, stamp_ns

__all__ = [
    "RAW_ENCODINGS",
    "ImageKind",
    "ImageMessage",
    "decode_compressed_image",
    "decode_image",
    "decode_image_message",
]

ImageKind = Literal["color", "mono", "depth"]


@dataclass(frozen=True)
class _RawEncoding:
    code: str  # numpy type code of one channel
    channels: int
    kind: ImageKind
    order: tuple[int, ...] | None = None  # channel indices giving R, G, B (None: keep)
    depth_scale: float | None = None  # raw value / depth_scale = metres


#: Raw encodings this decoder understands (sensor_msgs/image_encodings names).
RAW_ENCODINGS: dict[str, _RawEncoding] = {
    "rgb8": _RawEncoding("u1", 3, "color"),
    "bgr8": _RawEncoding("u1", 3, "color", (2, 1, 0)),
    "rgba8": _RawEncoding("u1", 4, "color", (0, 1, 2)),
    "bgra8": _RawEncoding("u1", 4, "color", (2, 1, 0)),
    "mono8": _RawEncoding("u1", 1, "mono"),
    "8UC1": _RawEncoding("u1", 1, "mono"),
    "mono16": _RawEncoding("u2", 1, "mono"),
    "16UC1": _RawEncoding("u2", 1, "depth", depth_scale=1000.0),
    "32FC1": _RawEncoding("f4", 1, "depth", depth_scale=1.0),
}
_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_COMPRESSED_DEPTH_HEADER = struct.Struct("<iff")  # format, depthQuantA, depthQuantB


@dataclass(frozen=True, eq=False)
class ImageMessage:
    """A decoded image and its header.

    ``array``: (H, W, 3) uint8 RGB for ``color``; (H, W) uint8 or uint16 for ``mono``;
    (H, W) uint16 millimetres (``depth_scale`` 1000) or float32 metres (``depth_scale`` 1) for
    ``depth``, 0 or NaN where there is no measurement. ``encoding`` is the source's name for it.
    """

    array: np.ndarray
    kind: ImageKind
    encoding: str
    stamp_ns: int
    frame_id: str
    depth_scale: float | None = None

    @property
    def height(self) -> int:
        return int(self.array.shape[0])

    @property
    def width(self) -> int:
        return int(self.array.shape[1])

    def depth_m(self) -> np.ndarray:
        """(H, W) float32 depth in metres, 0 where invalid; only for ``depth`` images."""
        if self.kind != "depth" or self.depth_scale is None:
            raise MessageDecodeError(f"a {self.kind} image ({self.encoding}) has no depth")
        depth = self.array.astype(np.float32) / np.float32(self.depth_scale)
        depth[~np.isfinite(depth) | (depth < 0)] = 0.0
        return depth


def decode_image_message(msg: Any, msgtype: str) -> ImageMessage:
    """Decode either image type, chosen by its ROS type name."""
    if msgtype.endswith("CompressedImage"):
        return decode_compressed_image(msg)
    return decode_image(msg)


def decode_image(msg: Any) -> ImageMessage:
    """Decode a raw sensor_msgs/Image; unsupported encodings raise MessageDecodeError naming it."""
    encoding = str(msg.encoding)
    spec = RAW_ENCODINGS.get(encoding) or RAW_ENCODINGS.get(encoding.lower())
    if spec is None:
        raise MessageDecodeError(
            f"unsupported image encoding {encoding!r} (supported: {', '.join(RAW_ENCODINGS)})"
        )
    height, width, step = int(msg.height), int(msg.width), int(msg.step)
    if height <= 0 or width <= 0:
        raise MessageDecodeError(f"image size must be positive, but got {width}×{height}")
    item = np.dtype(spec.code).itemsize
    pixel = item * spec.channels
    if step < width * pixel:
        raise MessageDecodeError(f"step {step} is smaller than width×bytes per pixel = {width}×{pixel}")
    data = byte_buffer(msg.data)
    needed = (height - 1) * step + width * pixel
    if data.size < needed:
        raise MessageDecodeError(
            f"image data has {data.size} bytes but {width}×{height} {encoding} "
            f"with step {step} needs {needed}"
        )
    order = ">" if msg.is_bigendian else "<"
    view = np.ndarray(
        (height, width, spec.channels), dtype=order + spec.code, buffer=data, strides=(step, pixel, item)
    )
    array = view.astype(np.dtype(spec.code))  # native byte order, compact copy
    if spec.channels == 1:
        array = array[:, :, 0]
    elif spec.order is not None:
        array = np.ascontiguousarray(array[:, :, list(spec.order)])
    return ImageMessage(array, spec.kind, encoding, stamp_ns(msg), frame_id(msg), spec.depth_scale)


def decode_compressed_image(msg: Any) -> ImageMessage:
    """Decode a CompressedImage (JPEG/PNG via Pillow, or image_transport compressedDepth)."""
    fmt = str(msg.format)
    lower = fmt.lower()
    data = byte_buffer(msg.data).tobytes()
    if not data:
        raise MessageDecodeError(f"compressed image ({fmt!r}) has no data")
    source_encoding = lower.split(";")[0].strip() if ";" in lower else ""
    if "compresseddepth" in lower:
        return _decode_compressed_depth(msg, fmt, data, source_encoding)
    if not any(name in lower for name in ("jpeg", "jpg", "png")):
        raise MessageDecodeError(f"unsupported compressed image format {fmt!r} (supported: jpeg, png)")
    array = _pillow_decode(data, fmt)
    if array.ndim == 3:
        return ImageMessage(array, "color", fmt, stamp_ns(msg), frame_id(msg))
    if source_encoding == "16uc1" and array.dtype == np.uint16:
        return ImageMessage(array, "depth", fmt, stamp_ns(msg), frame_id(msg), 1000.0)
    return ImageMessage(array, "mono", fmt, stamp_ns(msg), frame_id(msg))


def _decode_compressed_depth(msg: Any, fmt: str, data: bytes, source_encoding: str) -> ImageMessage:
    if "png" not in fmt.lower():
        raise MessageDecodeError(f"unsupported compressedDepth codec in {fmt!r} (supported: png)")
    start = data.find(_PNG_SIGNATURE, 0, _COMPRESSED_DEPTH_HEADER.size + len(_PNG_SIGNATURE))
    if start < 0:
        raise MessageDecodeError(f"compressedDepth image ({fmt!r}) holds no PNG data")
    values = _pillow_decode(data[start:], fmt)
    if values.ndim != 2:
        raise MessageDecodeError(f"compressedDepth image ({fmt!r}) is not single-channel")
    if source_encoding == "32fc1":
        if start < _COMPRESSED_DEPTH_HEADER.size:
            raise MessageDecodeError(f"compressedDepth 32FC1 image ({fmt!r}) lacks its quantisation header")
        _, quant_a, quant_b = _COMPRESSED_DEPTH_HEADER.unpack_from(data, 0)
        raw = values.astype(np.float32)
        with np.errstate(divide="ignore", invalid="ignore"):
            depth = np.where(raw > 0, np.float32(quant_a) / (raw - np.float32(quant_b)), np.float32(0))
        return ImageMessage(depth.astype(np.float32), "depth", fmt, stamp_ns(msg), frame_id(msg), 1.0)
    return ImageMessage(values.astype(np.uint16), "depth", fmt, stamp_ns(msg), frame_id(msg), 1000.0)


def _pillow_decode(data: bytes, fmt: str) -> np.ndarray:
    """(H, W, 3) uint8 for colour, (H, W) uint8/uint16 for grey."""
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(io.BytesIO(data)) as image:
            image.load()
            mode = image.mode
            if mode in ("I;16", "I;16B", "I;16L"):
                return np.asarray(image, dtype=np.uint16).copy()
            if mode == "I":
                return np.asarray(image).astype(np.uint16)
            if mode == "L":
                return np.asarray(image, dtype=np.uint8).copy()
            return np.asarray(image.convert("RGB"), dtype=np.uint8).copy()
    except (UnidentifiedImageError, OSError, ValueError) as exc:
        raise MessageDecodeError(f"compressed image ({fmt!r}) cannot be decoded: {exc}") from None
