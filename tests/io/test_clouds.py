import numpy as np
import pytest

from tadreamer.errors import InputFileError
from tadreamer.frames import Frame
from tadreamer.io.clouds import read_cloud, write_cloud
from tadreamer.types import PointCloud

FORMATS = [
    ("a.ply", {}),
    ("a.ply", {"binary": False}),
    ("a.pcd", {}),
    ("a.pcd", {"compressed": False}),
    ("a.pcd", {"binary": False}),
    ("a.npz", {}),
]


@pytest.fixture
def cloud(rng) -> PointCloud:
    n = 200
    return PointCloud(
        rng.normal(size=(n, 3)) * 5,
        {
            "rgb": rng.integers(0, 256, (n, 3)).astype(np.uint8),
            "intensity": rng.random(n).astype(np.float32),
            "confidence": rng.integers(0, 200, n).astype(np.uint16),
            "normal": rng.normal(size=(n, 3)),
        },
        "world",
    )


@pytest.mark.parametrize(("name", "kwargs"), FORMATS)
def test_round_trip_keeps_points_and_attributes(tmp_path, cloud, name, kwargs):
    path = write_cloud(tmp_path / name, cloud, **kwargs)
    back = read_cloud(path)
    atol = 1e-8 if kwargs.get("binary") is False else 0.0
    assert np.allclose(back.points, cloud.points, atol=atol, rtol=0)
    assert set(back.attributes) == set(cloud.attributes)
    for key, value in cloud.attributes.items():
        assert back.attributes[key].shape == value.shape
        assert np.allclose(back.attributes[key].astype(float), value.astype(float), atol=max(atol, 1e-6))
    assert back.attributes["rgb"].dtype == np.uint8
    assert back.attributes["confidence"].dtype == np.uint16


@pytest.mark.parametrize("name", ["a.ply", "a.npz"])
def test_frame_is_recorded(tmp_path, cloud, name):
    write_cloud(tmp_path / name, cloud)
    assert read_cloud(tmp_path / name).frame is Frame.WORLD
    assert read_cloud(tmp_path / name, frame="start").frame is Frame.START


def test_npy_coordinates(tmp_path, rng):
    pts = rng.normal(size=(10, 3))
    write_cloud(tmp_path / "a.npy", PointCloud(pts))
    assert np.array_equal(read_cloud(tmp_path / "a.npy").points, pts)
    np.save(tmp_path / "b.npy", np.hstack([pts, np.ones((10, 1))]))
    assert "column_3" in read_cloud(tmp_path / "b.npy").attributes


def test_write_is_atomic_and_leaves_no_temp(tmp_path, cloud):
    write_cloud(tmp_path / "a.ply", cloud)
    assert [p.name for p in tmp_path.iterdir()] == ["a.ply"]


@pytest.mark.parametrize("name", ["a.ply", "a.pcd"])
def test_truncated_file_is_a_clear_error(tmp_path, cloud, name):
    path = write_cloud(tmp_path / name, cloud, compressed=False)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) - 1000])
    with pytest.raises(InputFileError, match=name):
        read_cloud(path)


@pytest.mark.parametrize(
    ("name", "content", "message"),
    [
        ("bad.ply", b"not a ply file\n", "not a readable PLY"),
        ("bad.pcd", b"garbage\n", "not a readable PCD"),
        ("bad.xyz", b"1 2 3\n", "unsupported point-cloud format '.xyz'"),
        ("bad.npz", b"PK\x03\x04junk", "not a readable .npz"),
    ],
)
def test_malformed_files(tmp_path, name, content, message):
    (tmp_path / name).write_bytes(content)
    with pytest.raises(InputFileError, match=message):
        read_cloud(tmp_path / name)


def test_missing_and_empty(tmp_path):
    with pytest.raises(InputFileError, match="file not found"):
        read_cloud(tmp_path / "none.ply")
    write_cloud(tmp_path / "empty.ply", PointCloud(np.zeros((0, 3))))
    with pytest.raises(InputFileError, match="contains no points"):
        read_cloud(tmp_path / "empty.ply")


def test_nan_points_error_or_drop(tmp_path):
    pts = np.array([[0, 0, 1.0], [np.nan, np.nan, np.nan], [1, 2, 3]])
    np.savez(tmp_path / "nan.npz", points=pts)
    with pytest.raises(InputFileError, match="1 of 3 points have NaN/inf"):
        read_cloud(tmp_path / "nan.npz")
    assert len(read_cloud(tmp_path / "nan.npz", nonfinite="drop")) == 2


def test_reads_real_pcd_files(shared_data):
    room = read_cloud(shared_data / "pcl_room_scans" / "room_scan1.pcd")  # binary_compressed
    assert len(room) == 112586
    velo = read_cloud(shared_data / "fast_gicp_velodyne_pair" / "251370668.pcd")  # binary + intensity
    assert len(velo) == 69088 and "intensity" in velo.attributes
    terrain = read_cloud(shared_data / "uneven_planner_terrain" / "desert.pcd")
    assert terrain.attributes["normal"].shape == (100000, 3)
