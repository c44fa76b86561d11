from fractions import Fraction

import av
import numpy as np
import pytest

from tadreamer.errors import InputFileError, ValidationError
from tadreamer.io.video import probe_video, read_video, sample_frames, write_video


def _ramp(T: int, H: int = 48, W: int = 64) -> np.ndarray:
    """Frames whose red channel encodes the frame index (robust to lossy coding)."""
    frames = np.zeros((T, H, W, 3), np.uint8)
    frames[..., 0] = (np.arange(T) * (250 // max(T - 1, 1)))[:, None, None]
    frames[..., 1] = np.linspace(0, 255, W, dtype=np.uint8)[None, None, :]
    return frames


def _write_webm(path, times_s, size=(48, 64)) -> None:
    """VP8 WebM with explicit presentation times (ms), so the rate is not implied by frame count."""
    with av.open(str(path), "w") as container:
        stream = container.add_stream("libvpx", rate=10)
        stream.height, stream.width = size
        stream.pix_fmt = "yuv420p"
        stream.codec_context.time_base = Fraction(1, 1000)
        for i, t in enumerate(times_s):
            frame = av.VideoFrame.from_ndarray(np.full((*size, 3), 10 * i, np.uint8), format="rgb24")
            frame.pts = round(t * 1000)
            frame.time_base = Fraction(1, 1000)
            container.mux(stream.encode(frame))
        container.mux(stream.encode(None))


def test_mp4_round_trip_reports_real_values(tmp_path):
    frames = _ramp(81)
    path = write_video(tmp_path / "clip.mp4", frames, fps=16)
    info = probe_video(path)
    assert info.fps == pytest.approx(16.0)
    assert info.frame_count == 81
    assert info.duration_s == pytest.approx(81 / 16)
    assert (info.width, info.height, info.codec) == (64, 48, "h264")
    video, times = read_video(path)
    assert video.shape == frames.shape and video.dtype == np.uint8
    assert np.allclose(times, np.arange(81) / 16)
    assert np.abs(video.astype(int) - frames).mean() < 3.0
    assert np.all(np.abs(video[:, 24, 32, 0].astype(int) - frames[:, 24, 32, 0]) < 8)


def test_non_integer_rate_is_read_from_the_stream(tmp_path):
    path = write_video(tmp_path / "ntsc.mp4", _ramp(30), fps=30000 / 1001)
    info = probe_video(path)
    assert info.fps == pytest.approx(29.97, abs=1e-3)
    assert info.duration_s == pytest.approx(30 * 1001 / 30000, abs=1e-3)


def test_sample_every_half_second_includes_first_frame(tmp_path):
    frames = _ramp(81)
    path = write_video(tmp_path / "clip.mp4", frames, fps=16)
    sampled = sample_frames(path)
    assert sampled.indices.tolist() == list(range(0, 81, 8))
    assert np.allclose(sampled.times, np.arange(11) * 0.5)
    assert sampled.frames.shape == (11, 48, 64, 3)
    assert np.all(np.abs(sampled.frames[:, 24, 32, 0].astype(int) - frames[::8, 24, 32, 0]) < 8)
    assert sample_frames(path, interval_s=1.0).indices.tolist() == [0, 16, 32, 48, 64, 80]


def test_webm_with_irregular_timestamps(tmp_path):
    times = [0.0, 0.1, 0.2, 0.45, 0.62, 1.3, 1.4]
    path = tmp_path / "clip.webm"
    _write_webm(path, times)
    info = probe_video(path)
    assert info.codec == "vp8" and info.frame_count == len(times)
    _, decoded_times = read_video(path)
    assert np.allclose(decoded_times, times, atol=1e-3)
    sampled = sample_frames(path, interval_s=0.5)
    # 0.5 s is served by 0.45 (within half a period), 1.0 s by the next frame, 1.3 s; the last
    # frame (1.4 s) is short of 1.5 s less half a period, so it is not taken.
    assert np.allclose(sampled.times, [0.0, 0.45, 1.3], atol=1e-3)
    assert sampled.indices.tolist() == [0, 3, 5]


def test_odd_sizes_are_padded_for_yuv420(tmp_path):
    frames = _ramp(5, H=31, W=47)
    path = write_video(tmp_path / "odd.mp4", frames, fps=8)
    info = probe_video(path)
    assert (info.width, info.height) == (48, 32)
    video, _ = read_video(path)
    assert np.abs(video[:, :31, :47].astype(int) - frames).mean() < 3.0


@pytest.mark.parametrize(
    ("frames", "fps", "message"),
    [
        (np.zeros((0, 8, 8, 3), np.uint8), 16, "T ≥ 1"),
        (np.zeros((2, 8, 8), np.uint8), 16, "shape"),
        (np.zeros((2, 8, 8, 3), np.float32), 16, "uint8"),
        (np.zeros((2, 8, 8, 3), np.uint8), 0.0, "fps"),
        (np.zeros((2, 8, 8, 3), np.uint8), float("nan"), "fps"),
    ],
)
def test_write_rejects_bad_frames(tmp_path, frames, fps, message):
    with pytest.raises(ValidationError, match=message):
        write_video(tmp_path / "x.mp4", frames, fps=fps)
    assert list(tmp_path.iterdir()) == []


def test_write_refuses_non_mp4_suffix(tmp_path):
    with pytest.raises(InputFileError, match="MP4"):
        write_video(tmp_path / "x.avi", _ramp(2))


def test_write_replaces_atomically(tmp_path):
    path = write_video(tmp_path / "x.mp4", _ramp(4), fps=4)
    write_video(path, _ramp(6), fps=4)
    assert probe_video(path).frame_count == 6
    assert [p.name for p in tmp_path.iterdir()] == ["x.mp4"]


def test_bad_files_name_the_file(tmp_path):
    with pytest.raises(InputFileError, match="file not found"):
        probe_video(tmp_path / "missing.mp4")
    (tmp_path / "empty.mp4").write_bytes(b"")
    with pytest.raises(InputFileError, match="empty"):
        read_video(tmp_path / "empty.mp4")
    (tmp_path / "junk.mp4").write_bytes(b"this is not a video" * 100)
    with pytest.raises(InputFileError, match=r"junk\.mp4: not a readable video"):
        probe_video(tmp_path / "junk.mp4")
    with pytest.raises(InputFileError, match="directory"):
        sample_frames(tmp_path)


def test_truncated_mp4_is_an_error(tmp_path):
    data = write_video(tmp_path / "full.mp4", _ramp(40), fps=16).read_bytes()
    cut = tmp_path / "cut.mp4"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(InputFileError, match=r"cut\.mp4"):
        read_video(cut)


def test_sample_interval_must_be_positive(tmp_path):
    path = write_video(tmp_path / "x.mp4", _ramp(4), fps=4)
    with pytest.raises(ValidationError, match="interval"):
        sample_frames(path, interval_s=0)


def test_the_same_frames_always_encode_to_the_same_bytes(tmp_path):
    # the pipeline decides what to re-run by the files' hashes; libx264's defaults (macroblock
    # tree, threads) gave a different file on most runs, more often under load
    from concurrent.futures import ThreadPoolExecutor

    from tadreamer.sim.camera import CameraConfig
    from tadreamer.sim.imagination import ImaginationConfig
    from tadreamer.sim.sidecar import CandidateSpec, simulate_from_spec

    clip = ImaginationConfig(camera=CameraConfig(48, 36, 80.0), fps=4.0)
    frames = simulate_from_spec(CandidateSpec("notice", seed=11, config=clip), render_video=True).frames

    def encode(k: int) -> bytes:
        return write_video(tmp_path / f"v{k}.mp4", frames, fps=4.0).read_bytes()

    first = encode(0)
    with ThreadPoolExecutor(2) as pool:
        others = list(pool.map(encode, range(1, 7)))
    assert all(o == first for o in others)
    assert probe_video(tmp_path / "v1.mp4").frame_count == len(frames)
