"""PointCloud2 decoding from the message's own layout (buffers built by hand with struct)."""

import struct
from types import SimpleNamespace

import numpy as np
import pytest

from tadreamer.frames import Frame
from tadreamer.io.ros_messages import MessageDecodeError, PointFieldSpec, decode_pointcloud2
from tadreamer.io.rosbag_writer import MessageFactory

F32, F64, U8, U16, U32, I32 = 7, 8, 2, 4, 6, 5


def _field(name, offset, datatype, count=1):
    return SimpleNamespace(name=name, offset=offset, datatype=datatype, count=count)


def _msg(fields, data, *, width, height=1, point_step, row_step=None, big=False, stamp=(12, 500)):
    header = SimpleNamespace(stamp=SimpleNamespace(sec=stamp[0], nanosec=stamp[1]), frame_id="lidar")
    return SimpleNamespace(
        header=header,
        height=height,
        width=width,
        fields=fields,
        is_bigendian=big,
        point_step=point_step,
        row_step=width * point_step if row_step is None else row_step,
        data=np.frombuffer(bytes(data), np.uint8),
        is_dense=False,
    )


ODIN_FIELDS = [
    _field("x", 0, F32),
    _field("y", 4, F32),
    _field("z", 8, F32),
    _field("intensity", 12, U8),
    _field("confidence", 13, U16),
    _field("offset_time", 15, F32),
]


def _odin_points(rng, n):
    xyz = rng.normal(size=(n, 3)).astype(np.float32)
    intensity = rng.integers(0, 256, n).astype(np.uint8)
    confidence = rng.integers(0, 65536, n).astype(np.uint16)
    offset_time = rng.random(n).astype(np.float32)
    return xyz, intensity, confidence, offset_time


def test_packed_19_byte_odin_layout(rng):
    n = 37
    xyz, intensity, confidence, offset_time = _odin_points(rng, n)
    data = b"".join(
        struct.pack("<fffBHf", *xyz[i], intensity[i], confidence[i], offset_time[i]) for i in range(n)
    )
    assert len(data) == 19 * n
    out = decode_pointcloud2(_msg(ODIN_FIELDS, data, width=n, point_step=19))
    cloud = out.cloud
    assert cloud.frame is Frame.SENSOR
    assert np.array_equal(cloud.points, xyz.astype(np.float64))
    assert np.array_equal(cloud.attributes["intensity"], intensity)
    assert cloud.attributes["confidence"].dtype == np.uint16
    assert np.array_equal(cloud.attributes["confidence"], confidence)
    assert np.array_equal(cloud.attributes["offset_time"], offset_time)
    assert (out.stamp_ns, out.frame_id, out.total_points, out.nonfinite_dropped) == (
        12_000_000_500,
        "lidar",
        n,
        0,
    )


def test_big_endian_packed_layout(rng):
    n = 11
    xyz, intensity, confidence, offset_time = _odin_points(rng, n)
    data = b"".join(
        struct.pack(">fffBHf", *xyz[i], intensity[i], confidence[i], offset_time[i]) for i in range(n)
    )
    cloud = decode_pointcloud2(_msg(ODIN_FIELDS, data, width=n, point_step=19, big=True)).cloud
    assert np.array_equal(cloud.points, xyz.astype(np.float64))
    assert np.array_equal(cloud.attributes["confidence"], confidence)
    assert cloud.attributes["confidence"].dtype.byteorder in ("=", "|", "<")


def test_padded_organised_cloud_with_row_padding(rng):
    """point_step 32 with gaps, fields out of order, two rows each followed by 24 spare bytes."""
    height, width, step, pad = 2, 5, 32, 24
    fields = [_field("intensity", 16, F32), _field("x", 0, F32), _field("y", 4, F32), _field("z", 8, F32),
              _field("ring", 20, U16)]  # fmt: skip
    xyz = rng.normal(size=(height * width, 3)).astype(np.float32)
    intensity = rng.random(height * width).astype(np.float32)
    ring = np.arange(height * width, dtype=np.uint16)
    data = bytearray()
    for r in range(height):
        for c in range(width):
            i = r * width + c
            point = bytearray(b"\xaa" * step)  # junk in the gaps must be ignored
            struct.pack_into("<fff", point, 0, *xyz[i])
            struct.pack_into("<f", point, 16, intensity[i])
            struct.pack_into("<H", point, 20, ring[i])
            data += point
        data += b"\xff" * pad
    msg = _msg(fields, data, width=width, height=height, point_step=step, row_step=width * step + pad)
    cloud = decode_pointcloud2(msg).cloud
    assert np.array_equal(cloud.points, xyz.astype(np.float64))
    assert np.array_equal(cloud.attributes["intensity"], intensity)
    assert np.array_equal(cloud.attributes["ring"], ring)


def test_nonfinite_points_dropped_with_their_attributes():
    xyz = np.array([[1, 2, 3], [np.nan, np.nan, np.nan], [4, 5, np.inf], [7, 8, 9]], np.float32)
    inten = np.array([1, 2, 3, 4], np.float32)
    data = b"".join(struct.pack("<ffff", *xyz[i], inten[i]) for i in range(4))
    fields = [_field("x", 0, F32), _field("y", 4, F32), _field("z", 8, F32), _field("intensity", 12, F32)]
    out = decode_pointcloud2(_msg(fields, data, width=2, height=2, point_step=16))
    assert out.cloud.points.tolist() == [[1, 2, 3], [7, 8, 9]]
    assert out.cloud.attributes["intensity"].tolist() == [1, 4]
    assert (out.total_points, out.nonfinite_dropped) == (4, 2)


def test_packed_rgb_float_and_rgba():
    colors = [(255, 0, 10), (1, 2, 3)]
    data = b""
    for i, (r, g, b) in enumerate(colors):
        packed = struct.unpack("<f", struct.pack("<I", (200 << 24) | (r << 16) | (g << 8) | b))[0]
        data += struct.pack("<fff", i, 0, 0) + struct.pack("<f", packed)
    fields = [_field("x", 0, F32), _field("y", 4, F32), _field("z", 8, F32), _field("rgb", 12, F32)]
    cloud = decode_pointcloud2(_msg(fields, data, width=2, point_step=16)).cloud
    assert cloud.attributes["rgb"].dtype == np.uint8
    assert cloud.attributes["rgb"].tolist() == [list(c) for c in colors]
    fields[3] = _field("rgba", 12, U32)
    cloud = decode_pointcloud2(_msg(fields, data, width=2, point_step=16)).cloud
    assert cloud.attributes["rgb"].tolist() == [list(c) for c in colors]
    assert cloud.attributes["alpha"].tolist() == [200, 200]


def test_separate_channels_normals_and_multi_count_fields():
    data = struct.pack("<fff", 1, 2, 3) + bytes([9, 8, 7, 0]) + struct.pack("<fff", 0, 0, 1)
    data += struct.pack("<ii", -5, 6)
    fields = [
        _field("x", 0, F32), _field("y", 4, F32), _field("z", 8, F32),
        _field("r", 12, U8), _field("g", 13, U8), _field("b", 14, U8),
        _field("normal_x", 16, F32), _field("normal_y", 20, F32), _field("normal_z", 24, F32),
        _field("pair", 28, I32, count=2),
    ]  # fmt: skip
    cloud = decode_pointcloud2(_msg(fields, data, width=1, point_step=36)).cloud
    assert cloud.attributes["rgb"].tolist() == [[9, 8, 7]]
    assert cloud.attributes["normal"].tolist() == [[0, 0, 1]]
    assert cloud.attributes["pair"].tolist() == [[-5, 6]]


def test_float64_points_and_nan_attribute_become_zero():
    data = struct.pack("<dddf", 1.5, -2.25, 1e6, float("nan"))
    fields = [_field("x", 0, F64), _field("y", 8, F64), _field("z", 16, F64), _field("t", 24, F32)]
    cloud = decode_pointcloud2(_msg(fields, data, width=1, point_step=28)).cloud
    assert cloud.points.tolist() == [[1.5, -2.25, 1e6]]
    assert cloud.attributes["t"].tolist() == [0.0]


def test_empty_cloud_decodes_to_no_points():
    out = decode_pointcloud2(_msg(ODIN_FIELDS, b"", width=0, point_step=19))
    assert len(out.cloud) == 0 and out.total_points == 0


@pytest.mark.parametrize(
    ("fields", "data_len", "kwargs", "message"),
    [
        ([_field("x", 0, F32), _field("y", 4, F32), _field("z", 8, 9)], 12, {}, "unknown datatype 9"),
        ([_field("x", 0, F32), _field("y", 4, F32), _field("z", 10, F32)], 12, {}, "does not fit"),
        ([_field("x", 0, F32), _field("y", 4, F32)], 12, {}, "no z field"),
        (
            [_field("x", 0, F32), _field("y", 4, F32), _field("z", 8, F32), _field("x", 0, F32)],
            12,
            {},
            "twice",
        ),
        (ODIN_FIELDS[:3], 11, {}, "need 12"),
        (ODIN_FIELDS[:3], 48, {"height": 2, "width": 2, "row_step": 20}, "row_step 20"),
        (ODIN_FIELDS[:3], 12, {"point_step": 0}, "point_step must be > 0"),
    ],
)
def test_inconsistent_layouts_are_clear_errors(fields, data_len, kwargs, message):
    args = {"width": 1, "point_step": 12, **kwargs}
    with pytest.raises(MessageDecodeError, match=message):
        decode_pointcloud2(_msg(fields, b"\0" * data_len, **args))


@pytest.mark.parametrize("store", ["ros1", "ros2"])
def test_factory_round_trip_through_serialisation(rng, store):
    """MessageFactory's layout options (gaps, rows, big-endian) survive rosbags' serialisers."""
    from rosbags.typesys import Stores, get_typestore

    typestore = get_typestore(Stores.ROS1_NOETIC if store == "ros1" else Stores.ROS2_HUMBLE)
    factory = MessageFactory(typestore)
    n = 12
    columns = {
        "x": rng.normal(size=n).astype(np.float32),
        "y": rng.normal(size=n).astype(np.float32),
        "z": rng.normal(size=n).astype(np.float32),
        "confidence": rng.integers(0, 1000, n).astype(np.uint16),
        "rgb": rng.integers(0, 256, (n, 3)).astype(np.uint8),
    }
    fields = [PointFieldSpec("x", 0, F32), PointFieldSpec("y", 4, F32), PointFieldSpec("z", 8, F32),
              PointFieldSpec("confidence", 14, U16), PointFieldSpec("rgb", 20, F32)]  # fmt: skip
    msg = factory.pointcloud2(
        columns, 5, "lidar", fields=fields, point_step=28, height=3, row_padding=8, big_endian=True
    )
    kind = "sensor_msgs/msg/PointCloud2"
    if store == "ros1":
        back = typestore.deserialize_ros1(typestore.serialize_ros1(msg, kind), kind)
    else:
        back = typestore.deserialize_cdr(typestore.serialize_cdr(msg, kind), kind)
    assert (back.point_step, back.row_step, back.height, back.width) == (28, 4 * 28 + 8, 3, 4)
    cloud = decode_pointcloud2(back).cloud
    assert np.array_equal(cloud.points[:, 1], columns["y"].astype(np.float64))
    assert np.array_equal(cloud.attributes["confidence"], columns["confidence"])
    assert np.array_equal(cloud.attributes["rgb"], columns["rgb"])
