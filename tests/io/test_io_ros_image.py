"""Image and CompressedImage decoding: every encoding, row padding, byte order, compression."""

import io
import struct
from types import SimpleNamespace

import numpy as np
import pytest
from PIL import Image

from tadreamer.io.ros_messages import MessageDecodeError, decode_compressed_image, decode_image
from tadreamer.io.rosbag_writer import MessageFactory

H, W = 5, 7


def _header():
    return SimpleNamespace(stamp=SimpleNamespace(sec=3, nanosec=7), frame_id="cam")


def _raw(encoding, rows: bytes, *, step, big=False, height=H, width=W):
    return SimpleNamespace(
        header=_header(), height=height, width=width, encoding=encoding, is_bigendian=int(big),
        step=step, data=np.frombuffer(rows, np.uint8),
    )  # fmt: skip


def _padded(pixels: np.ndarray, pad: int) -> tuple[bytes, int]:
    """Row bytes of ``pixels`` (H, W, C) in their own dtype/byte order, each row + ``pad`` bytes."""
    rows = [pixels[r].tobytes() + b"\x7f" * pad for r in range(pixels.shape[0])]
    return b"".join(rows), len(rows[0])


@pytest.fixture
def rgb(rng):
    return rng.integers(0, 256, (H, W, 3)).astype(np.uint8)


@pytest.mark.parametrize("pad", [0, 3])
def test_rgb8_and_bgr8(rgb, pad):
    data, step = _padded(rgb, pad)
    out = decode_image(_raw("rgb8", data, step=step))
    assert out.kind == "color" and np.array_equal(out.array, rgb)
    assert (out.stamp_ns, out.frame_id, out.width, out.height) == (3_000_000_007, "cam", W, H)
    data, step = _padded(rgb[:, :, ::-1].copy(), pad)
    assert np.array_equal(decode_image(_raw("bgr8", data, step=step)).array, rgb)


def test_rgba8_and_bgra8_drop_alpha(rgb):
    alpha = np.full((H, W, 1), 9, np.uint8)
    data, step = _padded(np.concatenate([rgb, alpha], axis=2), 1)
    assert np.array_equal(decode_image(_raw("rgba8", data, step=step)).array, rgb)
    data, step = _padded(np.concatenate([rgb[:, :, ::-1], alpha], axis=2), 0)
    assert np.array_equal(decode_image(_raw("bgra8", data, step=step)).array, rgb)


def test_mono8(rng):
    grey = rng.integers(0, 256, (H, W, 1)).astype(np.uint8)
    data, step = _padded(grey, 5)
    out = decode_image(_raw("mono8", data, step=step))
    assert out.kind == "mono" and np.array_equal(out.array, grey[:, :, 0])


@pytest.mark.parametrize("big", [False, True])
def test_16uc1_depth_in_millimetres(rng, big):
    pad = 2
    mm = rng.integers(0, 10_000, (H, W, 1)).astype(">u2" if big else "<u2")
    data, step = _padded(mm, pad)
    out = decode_image(_raw("16UC1", data, step=step, big=big))
    assert out.kind == "depth" and out.array.dtype == np.uint16
    assert np.array_equal(out.array, mm[:, :, 0].astype(np.uint16))
    assert np.allclose(out.depth_m(), mm[:, :, 0] / 1000.0)


@pytest.mark.parametrize("big", [False, True])
def test_32fc1_depth_in_metres(rng, big):
    m = rng.uniform(0.2, 8.0, (H, W, 1)).astype(">f4" if big else "<f4")
    m[0, 0, 0] = np.nan
    data, step = _padded(m, 4)
    out = decode_image(_raw("32FC1", data, step=step, big=big))
    assert out.kind == "depth"
    assert np.array_equal(out.array[1:], m[1:, :, 0].astype(np.float32))
    depth = out.depth_m()
    assert depth[0, 0] == 0.0 and np.allclose(depth[1:], m[1:, :, 0])


def test_mono16_is_grey_not_depth(rng):
    grey = rng.integers(0, 65536, (H, W, 1)).astype("<u2")
    data, step = _padded(grey, 0)
    out = decode_image(_raw("mono16", data, step=step))
    assert out.kind == "mono" and np.array_equal(out.array, grey[:, :, 0])
    with pytest.raises(MessageDecodeError, match="no depth"):
        out.depth_m()


@pytest.mark.parametrize(
    ("encoding", "step", "size", "message"),
    [
        ("yuv422", 2 * W, 2 * W * H, "unsupported image encoding 'yuv422'"),
        ("bayer_rggb8", W, W * H, "unsupported image encoding"),
        ("rgb8", 3 * W - 1, 3 * W * H, "step 20 is smaller"),
        ("rgb8", 3 * W, 3 * W * H - 1, "needs 105"),
    ],
)
def test_raw_errors(encoding, step, size, message):
    with pytest.raises(MessageDecodeError, match=message):
        decode_image(_raw(encoding, b"\0" * size, step=step))


def _compressed(fmt: str, data: bytes):
    return SimpleNamespace(header=_header(), format=fmt, data=np.frombuffer(data, np.uint8))


def _encode(array: np.ndarray, kind: str, **kwargs) -> bytes:
    out = io.BytesIO()
    Image.fromarray(array).save(out, format=kind, **kwargs)
    return out.getvalue()


def test_compressed_png_is_lossless(rgb):
    out = decode_compressed_image(_compressed("png", _encode(rgb, "PNG")))
    assert out.kind == "color" and np.array_equal(out.array, rgb)
    out = decode_compressed_image(_compressed("bgr8; png compressed bgr8", _encode(rgb, "PNG")))
    assert np.array_equal(out.array, rgb)


def test_compressed_jpeg(rng):
    smooth = np.dstack([np.tile(np.linspace(0, 250, 32, dtype=np.uint8), (24, 1))] * 3)
    out = decode_compressed_image(
        _compressed("rgb8; jpeg compressed bgr8", _encode(smooth, "JPEG", quality=95))
    )
    assert out.kind == "color" and out.array.shape == (24, 32, 3)
    assert np.abs(out.array.astype(int) - smooth).mean() < 3


def test_compressed_grey_and_16_bit_png_depth(rng):
    grey = rng.integers(0, 256, (H, W)).astype(np.uint8)
    out = decode_compressed_image(_compressed("mono8; png compressed mono8", _encode(grey, "PNG")))
    assert out.kind == "mono" and np.array_equal(out.array, grey)
    mm = rng.integers(0, 60000, (H, W)).astype(np.uint16)
    out = decode_compressed_image(_compressed("16UC1; png compressed 16UC1", _encode(mm, "PNG")))
    assert out.kind == "depth" and np.array_equal(out.array, mm)


def test_compressed_depth_16uc1_and_32fc1(rng):
    mm = rng.integers(1, 60000, (H, W)).astype(np.uint16)
    data = struct.pack("<iff", 0, 0.0, 0.0) + _encode(mm, "PNG")
    out = decode_compressed_image(_compressed("16UC1; compressedDepth png", data))
    assert out.kind == "depth" and np.array_equal(out.array, mm) and out.depth_scale == 1000.0
    # image_transport's 32FC1 codec stores quantised inverse depth: v = A / d + B.
    depth = rng.uniform(0.5, 9.0, (H, W)).astype(np.float32)
    quant_a, depth_max = 100.0 * 101.0, 10.0
    quant_b = 1.0 - quant_a / depth_max
    values = np.round(quant_a / depth + quant_b).astype(np.uint16)
    values[0, 0] = 0  # no measurement
    data = struct.pack("<iff", 0, quant_a, quant_b) + _encode(values, "PNG")
    out = decode_compressed_image(_compressed("32FC1; compressedDepth png", data))
    metres = out.depth_m()
    assert metres[0, 0] == 0.0
    assert np.allclose(metres.ravel()[1:], depth.ravel()[1:], rtol=2e-3)


@pytest.mark.parametrize(
    ("fmt", "data", "message"),
    [
        ("theora", b"abc", "unsupported compressed image format 'theora'"),
        ("jpeg", b"not a jpeg at all", "cannot be decoded"),
        ("png", b"", "has no data"),
        ("16UC1; compressedDepth rvl", b"\0" * 20, "unsupported compressedDepth codec"),
        ("16UC1; compressedDepth png", b"\0" * 40, "holds no PNG"),
    ],
)
def test_compressed_errors(fmt, data, message):
    with pytest.raises(MessageDecodeError, match=message):
        decode_compressed_image(_compressed(fmt, data))


@pytest.mark.parametrize("encoding", ["rgb8", "bgr8", "rgba8", "bgra8", "mono8", "mono16", "16UC1", "32FC1"])
def test_factory_round_trip(rng, encoding):
    from rosbags.typesys import Stores, get_typestore

    factory = MessageFactory(get_typestore(Stores.ROS2_HUMBLE))
    if encoding in ("mono8",):
        array = rng.integers(0, 256, (H, W)).astype(np.uint8)
    elif encoding in ("mono16", "16UC1"):
        array = rng.integers(0, 65536, (H, W)).astype(np.uint16)
    elif encoding == "32FC1":
        array = rng.random((H, W)).astype(np.float32)
    else:
        array = rng.integers(0, 256, (H, W, 3)).astype(np.uint8)
    msg = factory.image(array, encoding, 1, "cam", row_padding=3, big_endian=True)
    assert msg.step == W * {"rgb8": 3, "bgr8": 3, "rgba8": 4, "bgra8": 4}.get(encoding, array.itemsize) + 3
    assert np.array_equal(decode_image(msg).array, array)
