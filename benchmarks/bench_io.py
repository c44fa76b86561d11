"""I/O throughput: PointCloud2 and Image decoding, `extract` on a synthetic Odin1-like bag, video.

Run: ``.venv/bin/python benchmarks/bench_io.py [--quick]``. Prints what it measured (median of
several repeats, wall clock) with the machine's CPU model; writes only to a temp folder.
"""

from __future__ import annotations

import argparse
import platform
import statistics
import subprocess
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from tadreamer.io.extract import extract
from tadreamer.io.ros_messages import PointFieldSpec, decode_image, decode_pointcloud2
from tadreamer.io.rosbag_writer import BagWriter
from tadreamer.io.video import probe_video, read_video, sample_frames, write_video
from tadreamer.types import Intrinsics

ODIN_FIELDS = [
    PointFieldSpec("x", 0, 7),
    PointFieldSpec("y", 4, 7),
    PointFieldSpec("z", 8, 7),
    PointFieldSpec("intensity", 12, 2),
    PointFieldSpec("confidence", 13, 4),
    PointFieldSpec("offset_time", 15, 7),
]


def timed(fn: Callable[[], object], repeats: int) -> float:
    """Median wall time (s) of ``repeats`` calls."""
    samples = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        samples.append(time.perf_counter() - t)
    return statistics.median(samples)


def report(name: str, what: str, value: str) -> None:
    print(f"{name:<20} {what:<58} {value}")


def cpu_model() -> str:
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True, check=False).stdout
        for line in out.splitlines():
            if line.startswith("Model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def odin_cloud_msg(n: int, rng: np.random.Generator, padded: bool) -> SimpleNamespace:
    """A PointCloud2-shaped object: packed 19-byte points, or 32-byte points in 16 rows with padding."""
    step = 32 if padded else 19
    height = 16 if padded else 1
    width = n // height
    row_step = width * step + (64 if padded else 0)
    dtype = np.dtype(
        {
            "names": [f.name for f in ODIN_FIELDS],
            "formats": ["<f4", "<f4", "<f4", "u1", "<u2", "<f4"],
            "offsets": [f.offset for f in ODIN_FIELDS],
            "itemsize": step,
        }
    )
    buf = np.zeros(height * row_step, np.uint8)
    grid = np.ndarray((height, width), dtype=dtype, buffer=buf, strides=(row_step, step))
    for a in "xyz":
        grid[a] = rng.normal(size=(height, width))
    grid["confidence"] = rng.integers(0, 100, (height, width))
    header = SimpleNamespace(stamp=SimpleNamespace(sec=1, nanosec=0), frame_id="lidar")
    fields = [
        SimpleNamespace(name=f.name, offset=f.offset, datatype=f.datatype, count=1) for f in ODIN_FIELDS
    ]
    return SimpleNamespace(
        header=header, height=height, width=width, fields=fields, is_bigendian=False,
        point_step=step, row_step=row_step, data=buf, is_dense=True,
    )  # fmt: skip


#: A real 640×480 photo (7-Scenes) makes PNG encoding times realistic; random pixels are the fallback.
SAMPLE_PHOTO = Path(__file__).resolve().parents[2] / "shared" / "data" / "sevenscenes_redkitchen_tsdf30"


def bench_image(rng: np.random.Generator) -> tuple[np.ndarray, str]:
    photos = sorted(SAMPLE_PHOTO.rglob("*color*")) if SAMPLE_PHOTO.is_dir() else []
    if photos:
        from PIL import Image

        return np.asarray(Image.open(photos[0]).convert("RGB")), "7-Scenes photo"
    return rng.integers(0, 256, (480, 640, 3)).astype(np.uint8), "random pixels"


def write_bench_bag(
    path: Path, frames: int, points: int, image: np.ndarray, rng: np.random.Generator
) -> None:
    """10 Hz clouds and images (raw bgr8, like an undistorted camera stream), odometry, camera info."""
    h, w = image.shape[:2]
    with BagWriter(path) as bag:
        f = bag.factory
        t0 = 1_700_000_000 * 10**9
        bag.write("/odin1/camera_info", "sensor_msgs/msg/CameraInfo", t0,
                  f.camera_info(Intrinsics(w, w, w / 2, h / 2, w, h), t0, "cam"))  # fmt: skip
        for k in range(frames):
            t = t0 + k * 100_000_000
            cols = {a: rng.normal(size=points).astype(np.float32) for a in "xyz"}
            cols["intensity"] = rng.integers(0, 256, points).astype(np.uint8)
            cols["confidence"] = rng.integers(0, 100, points).astype(np.uint16)
            cols["offset_time"] = rng.random(points).astype(np.float32)
            bag.write("/odin1/cloud_raw", "sensor_msgs/msg/PointCloud2", t,
                      f.pointcloud2(cols, t, "lidar", fields=ODIN_FIELDS, point_step=19))  # fmt: skip
            bag.write("/odin1/image_undistort", "sensor_msgs/msg/Image", t, f.image(image, "bgr8", t, "cam"))
            bag.write("/odin1/odometry", "nav_msgs/msg/Odometry", t, f.odometry(t, "odom", "base", (k, 0, 0)))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--quick", action="store_true", help="smaller inputs, fewer repeats")
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    repeats = 3 if args.quick else 7
    n_points = 100_000 if args.quick else 1_000_000
    print(f"# tadreamer I/O benchmark — {time.strftime('%Y-%m-%d')} — CPU: {cpu_model()}")

    for padded in (False, True):
        msg = odin_cloud_msg(n_points, rng, padded)
        seconds = timed(lambda m=msg: decode_pointcloud2(m), repeats)
        layout = "32-byte points with gaps, 16 padded rows" if padded else "packed 19-byte points"
        report("decode_pointcloud2", f"{n_points:,d} pts, {layout}",
               f"{seconds * 1e3:7.1f} ms ({n_points / seconds / 1e6:.1f} M pts/s)")  # fmt: skip

    h, w = 720, 1280
    step = w * 3 + 64
    rows = np.zeros((h, step), np.uint8)
    rows[:, : w * 3] = rng.integers(0, 256, (h, w * 3))
    image = SimpleNamespace(
        header=SimpleNamespace(stamp=SimpleNamespace(sec=1, nanosec=0), frame_id="cam"),
        height=h, width=w, encoding="bgr8", is_bigendian=0, step=step, data=rows.reshape(-1),
    )  # fmt: skip
    seconds = timed(lambda: decode_image(image), repeats)
    report("decode_image", f"{w}×{h} bgr8, rows padded by 64 bytes", f"{seconds * 1e3:7.1f} ms")

    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        frames = 30 if args.quick else 100
        bag_points = 20_000 if args.quick else 100_000
        photo, photo_kind = bench_image(rng)
        size = photo.shape[:2]
        t = time.perf_counter()
        write_bench_bag(root / "bench.bag", frames, bag_points, photo, rng)
        write_s = time.perf_counter() - t
        mb = (root / "bench.bag").stat().st_size / 1e6
        what = f"{frames} × ({size[1]}×{size[0]} bgr8 + {bag_points:,d}-pt cloud), {mb:.0f} MB"
        report("BagWriter (ROS 1)", what, f"{write_s:7.2f} s")
        t = time.perf_counter()
        summary = extract(root / "bench.bag", root / "obs")
        extract_s = time.perf_counter() - t
        what = f"{summary.frame_count} PNG frames ({photo_kind}), {summary.cloud_points:,d} pts kept"
        report("extract", what, f"{extract_s:7.2f} s ({summary.frame_count / extract_s:.1f} frames/s)")

        video = np.empty((81, 480, 832, 3), np.uint8)
        video[:] = np.linspace(0, 255, 832, dtype=np.uint8)[None, None, :, None]
        t = time.perf_counter()
        path = write_video(root / "clip.mp4", video, fps=16)
        report(
            "write_video", "81 frames 832×480 (Wan's clip size) H.264", f"{time.perf_counter() - t:7.2f} s"
        )
        info = probe_video(path)
        seconds = timed(lambda: read_video(path), repeats)
        report("read_video", f"{info.frame_count} frames {info.width}×{info.height} @ {info.fps:g} fps",
               f"{seconds:7.2f} s")  # fmt: skip
        n_sampled = len(sample_frames(path))
        seconds = timed(lambda: sample_frames(path, 0.5), repeats)
        report("sample_frames", f"every 0.5 s: {n_sampled} of {info.frame_count} frames", f"{seconds:7.2f} s")


if __name__ == "__main__":
    main()
