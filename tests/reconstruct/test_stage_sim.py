"""The sim round trip through the stage: sim video → sim reconstruction backend → fusion → files.

The pinned figures were computed with the simulator's own fusion before it moved into the stage
(``tadreamer.sim.imagination.fuse_reconstruction`` at 3dc7f3a^^): the stage must reproduce them.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from tadreamer.backends.recon.sim import SimReconstructor
from tadreamer.cli.app import app
from tadreamer.errors import InputFileError, ValidationError
from tadreamer.io.clouds import read_cloud
from tadreamer.io.frames_npz import read_frames_npz
from tadreamer.io.video import sample_frames
from tadreamer.io.waypoints import read_waypoints
from tadreamer.reconstruct import (
    OUTPUT_FILES,
    FusionOptions,
    fuse_reconstruction,
    reconstruct_video,
    write_reconstruct_outputs,
)
from tadreamer.sim.camera import CameraConfig
from tadreamer.sim.distortion import distortion_preset
from tadreamer.sim.imagination import ImaginationConfig, simulate_candidate
from tadreamer.sim.scenarios import get_scenario
from tadreamer.sim.sidecar import CandidateSpec, render_candidate

CONFIG = ImaginationConfig(camera=CameraConfig(width=64, height=48, hfov_deg=80.0), fps=4.0)
#: The route untied from the depth (the model the figures were pinned under, before issue 21 tied them).
SPEC = CandidateSpec("kfc", seed=1, failures=("moving-object",), distortion="independent", config=CONFIG)
#: (stride, points, coordinate sums, rgb sum, confidence sum, frame index sum) before the move.
PINNED = [
    (
        1,
        29982,
        (252299.93542185903, -4162.864347326889, 61726.3602900522),
        13468838,
        29001.0522467196,
        155416,
    ),
    (2, 7414, (62631.38032227617, -564.0362447789229, 15444.588869515173), 3326132, 7169.932169824839, 38546),
]
PINNED_CENTRES = [
    [1.086453787015, 0.020942630926, -0.001380460766], [2.253609772393, 0.013373748524, 0.058033023033],
    [2.580882813284, -0.110303171087, 0.704139804769], [2.983748256272, -0.182931056099, 1.314588258634],
    [4.019594597408, -0.191381282955, 1.79284516291], [5.05754161271, -0.174029214181, 2.217223537218],
    [6.014947471298, -0.417011015111, 2.699022486181], [6.80216283085, -0.265348655321, 2.769932505952],
    [8.017166011225, -0.282220105889, 3.480024792695], [9.030213335236, -0.222410721924, 3.33303119683],
]  # fmt: skip


@pytest.fixture(scope="module")
def sim_video(tmp_path_factory):
    folder = tmp_path_factory.mktemp("sim-video")
    video = folder / "candidate-0.mp4"
    rendered = render_candidate(SPEC, video)
    modes = folder / "modes.json"
    modes.write_text(json.dumps({"segments": [{"takeoff_s": 1.25, "land_s": None}]}))
    return video, modes, rendered


@pytest.mark.parametrize("pinned", PINNED, ids=["stride-1", "stride-2"])
def test_sim_round_trip_equals_the_simulator_before_the_move(sim_video, pinned):
    video, _, rendered = sim_video
    stride, n, sums, rgb, conf, frames = pinned
    result = reconstruct_video(
        video, SimReconstructor(), timeline=rendered.timeline, fusion=FusionOptions.raw(stride)
    )
    cloud = result.cloud
    # bit-identical to fusing the simulator's own reconstruction in this process …
    direct = fuse_reconstruction(
        simulate_candidate(
            get_scenario("kfc"),
            seed=1,
            failures=["moving-object"],
            config=CONFIG,
            distortion=distortion_preset("independent"),
        ).reconstruction,
        stride=stride,
    )
    np.testing.assert_array_equal(cloud.points, direct.points)
    for name in ("rgb", "confidence", "frame"):
        np.testing.assert_array_equal(cloud.attributes[name], direct.attributes[name])
    # … and to the figures the pre-move code produced (rounding may differ across CPUs, counts not)
    assert len(cloud) == n and result.source == "sim"
    np.testing.assert_allclose(cloud.points.sum(axis=0), sums, rtol=1e-9)
    assert int(cloud.attributes["rgb"].astype(np.int64).sum()) == rgb
    assert float(cloud.attributes["confidence"].astype(np.float64).sum()) == pytest.approx(conf, rel=1e-7)
    assert int(cloud.attributes["frame"].sum()) == frames
    np.testing.assert_allclose(result.waypoints.positions[1:], PINNED_CENTRES, atol=1e-9)
    assert [m.value for m in result.waypoints.modes] == ["ground"] * 3 + ["air"] * 8


def test_outputs_are_written_and_read_back(sim_video, tmp_path):
    video, _, rendered = sim_video
    result = reconstruct_video(video, SimReconstructor(), timeline=rendered.timeline)
    paths = write_reconstruct_outputs(tmp_path / "reconstruct", result)
    assert [p.name for p in paths] == list(OUTPUT_FILES)
    back = read_frames_npz(paths[2])
    np.testing.assert_array_equal(back.depth, rendered.reconstruction.depth)
    np.testing.assert_array_equal(back.T_cam0_cam, rendered.reconstruction.T_cam0_cam)
    assert back.intrinsics == rendered.reconstruction.intrinsics and back.source == "sim"
    cloud = read_cloud(paths[0])
    np.testing.assert_allclose(cloud.points, result.cloud.points)
    wps = read_waypoints(paths[1])
    np.testing.assert_allclose(wps.positions, result.waypoints.positions)
    assert json.loads(paths[1].read_text())["source"] == "sim"
    hfov = json.loads(paths[3].read_text())
    assert hfov == {"source": "sim", "hfov_deg": pytest.approx(result.hfov_deg), "frame": 0}


def test_sim_backend_honours_another_interval_and_refuses_a_real_video(sim_video, tmp_path):
    video, _, _ = sim_video
    recon = SimReconstructor().reconstruct(sample_frames(video, 1.0))
    np.testing.assert_allclose(recon.times, np.arange(6.0))
    real = tmp_path / "real.mp4"
    real.write_bytes(video.read_bytes())
    with pytest.raises(InputFileError, match=r"real\.mp4: no simulation sidecar"):
        reconstruct_video(real, SimReconstructor())


def test_a_backend_returning_other_frames_is_an_error(sim_video):
    video, _, rendered = sim_video

    class Short:
        name = "short"

        def reconstruct(self, frames):
            return rendered.reconstruction

    frames = sample_frames(video, 1.0)
    from tadreamer.reconstruct import reconstruct_frames

    with pytest.raises(ValidationError, match="returned 11 frames for 6 sampled"):
        reconstruct_frames(frames, Short())


@pytest.mark.slow
def test_cli_reconstructs_a_sim_video(sim_video, tmp_path):
    video, modes, rendered = sim_video
    out = tmp_path / "out"
    args = [
        "reconstruct",
        "--video",
        str(video),
        "--modes",
        str(modes),
        "--backend",
        "sim",
        "--out",
        str(out),
    ]
    runner = CliRunner()
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    assert "(simulated)" in result.output and "G G G A A A A A A A A" in result.output
    assert sorted(p.name for p in out.iterdir()) == sorted(OUTPUT_FILES)
    np.testing.assert_array_equal(read_frames_npz(out / "frames.npz").depth, rendered.reconstruction.depth)
    # a second run refuses the non-empty folder, --force replaces it
    again = runner.invoke(app, args)
    assert again.exit_code == 1 and "not empty; pass --force" in again.output
    forced = runner.invoke(app, [*args, "--force"])
    assert forced.exit_code == 0, forced.output


@pytest.mark.parametrize(
    ("modes_text", "args", "message"),
    [
        ('{"segments": [{"takeoff_s": 4.0, "land_s": 2.0}]}', [], "land_s=2.0 must be in"),
        ('{"route": "x"}', [], 'expected {"segments"'),
        ("{not json", [], "invalid JSON"),
        ('{"segments": []}', ["--interval", "0"], "--interval must be > 0"),
        ('{"segments": []}', ["--model", "da3-large"], "sim backend takes no --model"),
        ('{"segments": []}', ["--backend", "colmap"], "unknown recon backend 'colmap'"),
        ('{"segments": []}', ["--backend", "da3", "--model", "da3-tiny"], "unknown Depth Anything 3 model"),
        ('{"segments": []}', ["--backend", "da3", "--model", "metric-large"], "predicts depth only"),
    ],
)
def test_cli_errors_are_one_line(sim_video, tmp_path, modes_text, args, message):
    video, _, _ = sim_video
    modes = tmp_path / "modes.json"
    modes.write_text(modes_text)
    base = [
        "reconstruct",
        "--video",
        str(video),
        "--modes",
        str(modes),
        "--backend",
        "sim",
        "--out",
        str(tmp_path / "o"),
    ]
    result = CliRunner().invoke(app, base + args)
    assert result.exit_code == 1, result.output
    assert message in result.output and "Traceback" not in result.output
    assert not (tmp_path / "o").exists()


@pytest.mark.slow
def test_sim_render_writes_reconstruct_through_the_stage_as_before(tmp_path):
    """`tadreamer sim render --imagine`'s writer: imagine/ with the sidecar, reconstruct/ as raw(2)."""
    from tadreamer.cli.sim import _reconstruct_writer
    from tadreamer.sim.observation import ObservationConfig, write_observation
    from tadreamer.sim.sidecar import read_sidecar, simulate_from_spec
    from tadreamer.sim.tof import ToFConfig

    candidate = simulate_from_spec(SPEC, render_video=True)
    small = ObservationConfig(camera=CONFIG.camera, tof=ToFConfig(width=32, height=24), frames=1)
    out = tmp_path / "obs"
    write_observation(get_scenario("kfc"), out, seed=1, config=small, imagination=candidate,
                      candidate_spec=SPEC, extra_writer=_reconstruct_writer(candidate))  # fmt: skip
    assert read_sidecar(out / "imagine" / "candidate.mp4") == SPEC
    cloud = read_cloud(out / "reconstruct" / "imagined.ply")
    _, n, sums, *_ = PINNED[1]
    assert len(cloud) == n
    np.testing.assert_allclose(cloud.points.sum(axis=0), sums, rtol=1e-9)
    meta = json.loads((out / "imagine" / "candidate.json").read_text())
    assert meta["source"] == "sim" and meta["sidecar"] == "candidate.sim.json"
    # the written MP4 goes back through the stage to the same per-frame arrays
    again = reconstruct_video(out / "imagine" / "candidate.mp4", SimReconstructor())
    np.testing.assert_array_equal(
        read_frames_npz(out / "reconstruct" / "frames.npz").depth, again.reconstruction.depth
    )
