"""Video files through PyAV: probe, read, sample at a fixed interval, write H.264 MP4.

Frame times are seconds from the first decoded frame (so a clip always starts at t = 0) and come
from the stream's own presentation timestamps, never from an assumed frame rate. The paper
samples the imagined clip every 0.5 s, first frame included (:func:`sample_frames`).
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Iterator
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tadreamer.errors import InputFileError, ValidationError
from tadreamer.io.atomic import atomic_path

__all__ = ["SampledFrames", "VideoInfo", "probe_video", "read_video", "sample_frames", "write_video"]

UInt8Array = NDArray[np.uint8]
FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class VideoInfo:
    """What the file itself says: frame rate (Hz), duration (s), frame count, size (px), codec name."""

    path: Path
    fps: float
    duration_s: float
    frame_count: int
    width: int
    height: int
    codec: str

    def to_dict(self) -> dict[str, Any]:
        return {
            "path": str(self.path),
            "fps": self.fps,
            "duration_s": self.duration_s,
            "frame_count": self.frame_count,
            "width": self.width,
            "height": self.height,
            "codec": self.codec,
        }


@dataclass(frozen=True, eq=False)
class SampledFrames:
    """Frames picked every ``interval_s``: ``frames`` (K, H, W, 3) uint8 RGB, ``times`` (K,) s from
    the first frame, ``indices`` (K,) their positions in decode (presentation) order."""

    frames: UInt8Array
    times: FloatArray
    indices: NDArray[np.int64]
    info: VideoInfo
    interval_s: float

    def __len__(self) -> int:
        return int(self.frames.shape[0])


# --------------------------------------------------------------------------- reading


def probe_video(path: str | Path) -> VideoInfo:
    """Read the video stream's real fps, duration, frame count, size and codec (no full decode).

    The frame count comes from the container header when it has one (MP4), otherwise from
    counting the stream's packets (WebM/Matroska). Duration: stream header, else container
    header, else the last packet's end time.
    """
    p = _existing_file(path)
    av = _av()
    with _open(p) as container:
        stream = _video_stream(p, container)
        frame_count = int(stream.frames or 0)
        last_end: float | None = None
        if frame_count <= 0 or not stream.duration:
            frame_count, last_end = _count_packets(p, container, stream)
        tb = float(stream.time_base) if stream.time_base else 0.0
        if stream.duration and tb:
            duration = float(stream.duration) * tb
        elif container.duration:
            duration = float(container.duration) / av.time_base
        else:
            duration = last_end or 0.0
        rate = stream.average_rate or stream.guessed_rate or stream.base_rate
        fps = float(rate) if rate else (frame_count / duration if duration > 0 else 0.0)
        width, height = int(stream.codec_context.width), int(stream.codec_context.height)
        codec = str(stream.codec_context.name)
    if frame_count <= 0:
        raise InputFileError(p, "the video stream contains no frames")
    if not (math.isfinite(fps) and fps > 0):
        raise InputFileError(p, "the video stream states no usable frame rate")
    return VideoInfo(p, fps, duration, frame_count, width, height, codec)


def read_video(path: str | Path) -> tuple[UInt8Array, FloatArray]:
    """Decode every frame: (T, H, W, 3) uint8 RGB and their times (T,) s from the first frame."""
    p = _existing_file(path)
    frames: list[UInt8Array] = []
    times: list[float] = []
    for t, frame in _decoded_frames(p):
        frames.append(frame.to_ndarray(format="rgb24"))
        times.append(t)
    if not frames:
        raise InputFileError(p, "no frame could be decoded from the video stream")
    return np.stack(frames), np.asarray(times, dtype=np.float64)


def sample_frames(path: str | Path, interval_s: float = 0.5) -> SampledFrames:
    """Frames at t = 0, interval, 2·interval, … (first frame included, as in the paper).

    A target time is served by the first frame at or after it less half a frame period (the
    nearest frame for a constant-rate stream); a frame serves every target it reaches, so a gap
    in a variable-rate stream does not repeat frames, and targets past the last frame are not
    padded. Streams through the file and converts only the chosen frames.
    """
    if not (math.isfinite(interval_s) and interval_s > 0):
        raise ValidationError(f"sampling interval must be > 0 s, but got {interval_s}")
    info = probe_video(path)
    tolerance = 0.5 / info.fps + 1e-9
    frames: list[UInt8Array] = []
    times: list[float] = []
    indices: list[int] = []
    k = 0
    for index, (t, frame) in enumerate(_decoded_frames(info.path)):
        if t < k * interval_s - tolerance:
            continue
        frames.append(frame.to_ndarray(format="rgb24"))
        times.append(t)
        indices.append(index)
        # Skip every target this frame already serves (a gap in the stream may cover several).
        k = max(k + 1, math.floor((t + tolerance) / interval_s) + 1)
    if not frames:
        raise InputFileError(info.path, "no frame could be decoded from the video stream")
    return SampledFrames(
        np.stack(frames),
        np.asarray(times, dtype=np.float64),
        np.asarray(indices, dtype=np.int64),
        info,
        float(interval_s),
    )


# --------------------------------------------------------------------------- writing


def write_video(path: str | Path, frames: Any, fps: float = 16.0) -> Path:
    """Write (T, H, W, 3) uint8 RGB frames as H.264 MP4 (yuv420p), atomically; the same frames
    give the same bytes on every run and any load (see the encoder options below).

    yuv420p needs even sizes, so an odd width/height is padded by repeating the last column/row.
    """
    p = Path(path)
    if p.suffix.lower() not in (".mp4", ".m4v", ".mov"):
        raise InputFileError(p, f"write_video writes MP4; use a .mp4 suffix, not {p.suffix!r}")
    video = np.asarray(frames)
    if video.ndim != 4 or video.shape[-1] != 3 or video.shape[0] == 0:
        raise ValidationError(f"video frames must have shape (T, H, W, 3) with T ≥ 1, but got {video.shape}")
    if video.dtype != np.uint8:
        raise ValidationError(f"video frames must be uint8 RGB, but got dtype {video.dtype}")
    if not (math.isfinite(fps) and fps > 0):
        raise ValidationError(f"fps must be > 0, but got {fps}")
    pad_h, pad_w = video.shape[1] % 2, video.shape[2] % 2
    if pad_h or pad_w:
        video = np.pad(video, ((0, 0), (0, pad_h), (0, pad_w), (0, 0)), mode="edge")
    av = _av()
    rate = Fraction(fps).limit_denominator(1001)
    with atomic_path(p) as tmp, av.open(str(tmp), mode="w", format="mp4") as container:
        stream = container.add_stream("libx264", rate=rate)
        stream.width, stream.height = int(video.shape[2]), int(video.shape[1])
        stream.pix_fmt = "yuv420p"
        # Same frames, same bytes (the pipeline hashes these files): libx264's macroblock-tree
        # rate control gave different bytes from run to run, more often under load, even on one
        # thread; without it (and on one thread) the output is reproducible. CRF 18 as before.
        stream.options = {"crf": "18", "preset": "medium", "threads": "1", "x264-params": "mbtree=0"}
        time_base = Fraction(1) / rate
        for i, image in enumerate(video):
            rgb = av.VideoFrame.from_ndarray(np.ascontiguousarray(image), format="rgb24")
            frame = rgb.reformat(format="yuv420p")
            frame.pts, frame.time_base = i, time_base
            container.mux(stream.encode(frame))
        container.mux(stream.encode(None))
    return p


# --------------------------------------------------------------------------- helpers


def _av() -> Any:
    import av

    return av


def _existing_file(path: str | Path) -> Path:
    p = Path(path)
    if not p.exists():
        raise InputFileError(p, "file not found")
    if p.is_dir():
        raise InputFileError(p, "is a directory, expected a video file")
    if p.stat().st_size == 0:
        raise InputFileError(p, "the video file is empty")
    return p


@contextlib.contextmanager
def _open(path: Path) -> Iterator[Any]:
    """``av.open`` for reading, whose failures become InputFileError naming the file."""
    av = _av()
    try:
        container = av.open(str(path), mode="r")
    except (av.error.FFmpegError, UnicodeDecodeError) as exc:
        raise InputFileError(path, f"not a readable video file ({_short(exc)})") from None
    try:
        yield container
    finally:
        container.close()


def _video_stream(path: Path, container: Any) -> Any:
    if not container.streams.video:
        raise InputFileError(path, "the file has no video stream")
    return container.streams.video[0]


def _count_packets(path: Path, container: Any, stream: Any) -> tuple[int, float | None]:
    """Frame count and end time (s, relative to the first packet) from demuxing, without decoding."""
    av = _av()
    count = 0
    first: float | None = None
    end: float | None = None
    tb = float(stream.time_base) if stream.time_base else 0.0
    try:
        for packet in container.demux(stream):
            if packet.size == 0:
                continue  # flush packet
            count += 1
            if packet.pts is not None and tb:
                start = packet.pts * tb
                first = start if first is None else min(first, start)
                stop = start + (packet.duration or 0) * tb
                end = stop if end is None else max(end, stop)
    except av.error.FFmpegError as exc:
        raise InputFileError(path, f"the video stream is corrupt ({_short(exc)})") from None
    container.seek(0)
    return count, (end - first) if end is not None and first is not None else None


def _decoded_frames(path: Path) -> Iterator[tuple[float, Any]]:
    """Yield (time s from the first frame, av.VideoFrame) in presentation order."""
    av = _av()
    with _open(path) as container:
        stream = _video_stream(path, container)
        stream.thread_type = "AUTO"
        t0: float | None = None
        previous = -math.inf
        try:
            for index, frame in enumerate(container.decode(stream)):
                t_abs = frame.time
                if t_abs is None:  # no timestamps at all: fall back on the stated rate
                    rate = stream.average_rate or stream.guessed_rate
                    if not rate:
                        raise InputFileError(path, "frames carry no timestamps and no frame rate")
                    t_abs = index / float(rate)
                t0 = t_abs if t0 is None else t0
                t = float(t_abs - t0)
                if t <= previous:  # keep times strictly increasing (duplicate pts happen)
                    t = math.nextafter(previous, math.inf)
                previous = t
                yield t, frame
        except av.error.FFmpegError as exc:
            raise InputFileError(path, f"the video stream is corrupt ({_short(exc)})") from None


def _short(exc: BaseException) -> str:
    """FFmpeg's reason without the errno and the repeated file name."""
    reason = getattr(exc, "strerror", None)
    if isinstance(reason, str) and reason:
        return reason
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__
