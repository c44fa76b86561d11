"""Bad input over every command (issue 15): each case must exit non-zero with one ``error:`` line
that names the file or the option, print no traceback, leave nothing behind (no output, no hidden
temp file or folder) and change no existing file.

Every case runs in one shared folder of tiny inputs (made once per module); a snapshot of that
folder (every path, hidden ones included, with each file's size and hash) must be the same after
the command as before it. The cases fail before any real work, so the matrix stays fast.

Read-only folders: a non-root user gets a real ``chmod 555`` folder; root can write anywhere, so
there the permission check itself is made to say "no" for that folder (the same code path, the
operating system's answer simulated).
"""

from __future__ import annotations

import hashlib
import json
import os
import shlex
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from tadreamer.calibration.result import Calibration, Stage1Result
from tadreamer.cli import app
from tadreamer.frames import Frame, rotation_from_yaw
from tadreamer.io import write_cloud, write_video, write_waypoints
from tadreamer.io.observation import ObservationWriter
from tadreamer.io.rosbag_writer import BagWriter
from tadreamer.io.trajectory import TrajectoryDocument, write_trajectory
from tadreamer.planning import RobotConfig
from tadreamer.types import Mode, PointCloud, Trajectory, Waypoints

runner = CliRunner()

#: The read-only folder of the matrix (see the module docstring).
RO = "ro"


def _files(root: Path) -> None:
    """The tiny inputs every case reads (relative names: the cases run inside ``root``)."""
    rng = np.random.default_rng(15)
    box = rng.uniform([0.5, -2, -1], [6, 2, 2], (400, 3))
    write_cloud(root / "imagined.ply", PointCloud(box, {}, Frame.START))
    write_cloud(root / "measured.ply", PointCloud(box * 1.1, {}, Frame.START))
    nan = box.copy()
    nan[:3] = np.nan
    np.savez(root / "measured_nan.npz", points=nan, frame=np.array("start"))
    np.save(root / "untagged.npy", box)
    ground = np.column_stack([rng.uniform(0, 8, (600, 2)), np.zeros(600)])
    write_cloud(root / "map.ply", PointCloud(ground, {}, Frame.WORLD))
    nan_map = ground.copy()
    nan_map[:5] = np.nan
    np.savez(root / "map_nan.npz", points=nan_map, frame=np.array("world"))
    (root / "notacloud.ply").write_text("hello\n")
    pos = [[1.0, 1.0, 0.2], [3.0, 2.0, 0.2], [5.0, 3.0, 1.5]]
    modes = ["ground", "ground", "air"]
    write_waypoints(root / "wps.json", Waypoints.from_arrays("world", [0, 2, 4], pos, modes=modes))
    write_waypoints(root / "wps_start.json", Waypoints.from_arrays("start", [0, 2, 4], pos, modes=modes))
    no_modes = {"frame": "world", "waypoints": [{"t": float(i), "position": p} for i, p in enumerate(pos)]}
    (root / "wps_nomode.json").write_text(json.dumps(no_modes))
    (root / "broken.json").write_text('{"frame": "world", "waypoints": [')
    (root / "list.json").write_text("[1, 2]\n")
    (root / "robot_neg.toml").write_text("radius = -1\n")
    (root / "robot_key.toml").write_text("wheels = 4\n")
    (root / "robot_syntax.toml").write_text("radius = = 1\n")
    (root / "robot_res.toml").write_text("[planner]\nresolution = 0.001\n")
    (root / "options_bad.toml").write_text("[search]\nno_such_setting = 1\n")
    (root / "config_bad.toml").write_text("[run]\nout = 3\n")
    (root / "mission_key.toml").write_text('[run]\nout = "m"\n[mission]\nhorizon = 2\n')
    (root / "mission_sim.toml").write_text('[run]\nout = "m"\n[mission]\n[mission.sim]\nscenario = "moon"\n')
    (root / "mission_noout.toml").write_text("[mission]\nhorizon_m = 2.0\n")
    calibration = Calibration(
        method="ours", scale=[1.1, 1.0, 1.0], rotation=rotation_from_yaw(0.0), translation=[0, 0, 0],
        stage1=Stage1Result.unused(), rmse=0.01, overlap=0.9, iterations=3, converged=True,
    )  # fmt: skip
    (root / "calibration.json").write_text(json.dumps(calibration.to_dict()))
    t = np.linspace(0.0, 1.0, 5)
    traj = Trajectory(
        t, np.column_stack([t, t, 0.2 + 0 * t]), np.tile([1.0, 1.0, 0.0], (5, 1)), np.zeros((5, 3)),
        np.zeros(5), (Mode.GROUND,) * 5, (None,) * 5,
    )  # fmt: skip
    write_trajectory(root / "traj.json", TrajectoryDocument(traj, robot=RobotConfig().to_dict()))
    write_video(root / "clip.mp4", np.zeros((4, 16, 16, 3), np.uint8), fps=4)
    (root / "modes.json").write_text('{"segments": [{"takeoff_s": 0.25, "land_s": null}]}\n')
    (root / "modes_bad.json").write_text('{"segments": [{"land_s": 1}]}\n')
    with ObservationWriter(root / "obs", source="bag") as obs:
        obs.add_frame(np.zeros((8, 8, 3), np.uint8), 10**9)
        obs.set_measured(PointCloud(box, {}, Frame.SENSOR), frame_id="lidar", stamp_ns=10**9)
    with BagWriter(root / "robot.bag") as bag:
        f = bag.factory
        for k in range(2):
            stamp = 10**9 + k * 10**8
            xyz = {a: rng.uniform(0, 1, 20).astype(np.float32) for a in "xyz"}
            cloud = f.pointcloud2(xyz, stamp, "lidar")
            bag.write("/odin1/cloud_raw", "sensor_msgs/msg/PointCloud2", stamp, cloud)
            image = f.image(np.zeros((6, 8, 3), np.uint8), "rgb8", stamp, "cam")
            bag.write("/odin1/image_undistort", "sensor_msgs/msg/Image", stamp, image)
    (root / "notabag.bag").write_text("not a bag\n")
    (root / "extrinsics_bad.toml").write_text("T_cam_sensor = [1, 2]\n")
    (root / "keep.json").write_text("keep\n")
    (root / "keep.md").write_text("keep\n")
    (root / "keep.png").write_bytes(b"keep")
    (root / "keep.csv").write_text("keep\n")
    (root / "keep.bag").write_text("keep\n")
    (root / "keep.ply").write_text("keep\n")
    (root / "batch.toml").write_text('[[runs]]\nname = "a"\nscenario = "notice"\n')
    (root / "batch_syntax.toml").write_text("runs = = 1\n")
    (root / "afile").write_text("a file, not a folder\n")
    (root / "folder").mkdir()
    (root / "full").mkdir()
    (root / "full" / "mine.txt").write_text("mine\n")
    (root / RO).mkdir()


@pytest.fixture(scope="module")
def data(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("bad_inputs")
    _files(root)
    (root / RO).chmod(0o555)
    yield root
    (root / RO).chmod(0o755)


@pytest.fixture
def inside(data: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """Run in the data folder; as root, the read-only folder is refused by the permission check."""
    monkeypatch.chdir(data)
    if os.geteuid() == 0:
        import tadreamer.io.atomic as atomic

        real_access = os.access
        readonly = (data / RO).resolve()

        def access(path: os.PathLike[str] | str, mode: int, **kwargs: object) -> bool:
            if Path(path).resolve() == readonly and mode & os.W_OK:
                return False
            return real_access(path, mode, **kwargs)  # type: ignore[arg-type]

        monkeypatch.setattr(atomic.os, "access", access)
    return data


def snapshot(root: Path) -> dict[str, object]:
    """Every path below ``root`` (hidden ones too): folders as 'dir', files as (size, sha1)."""
    state: dict[str, object] = {}
    for folder, dirs, files in os.walk(root):
        for name in dirs:
            state[os.path.relpath(os.path.join(folder, name), root)] = "dir"
        for name in files:
            p = Path(folder, name)
            state[os.path.relpath(p, root)] = (p.stat().st_size, hashlib.sha1(p.read_bytes()).hexdigest())
    return state


# Shared argument lists (relative to the data folder), split like a shell does.
CAL = "calibrate --imagined imagined.ply --measured measured.ply --hfov 70"
CAL_IN = "calibrate --imagined imagined.ply"
PLAN = "plan --map map.ply --waypoints wps.json"
PLOT_T = "plot trajectory traj.json"
PLOT_C = "plot calibration calibration.json --imagined imagined.ply --measured measured.ply"
FRAMES = "frames apply --in wps_start.json --to world --transform obs"
REC = "reconstruct --video clip.mp4 --modes modes.json --backend sim"
IMAG = "imagine --image obs/frames/000000.png --instruction go --video-backend sim --vlm-backend sim"
EXTRACT = "extract robot.bag"
SIM = "sim render kfc"
BENCH = "bench calibration --scenarios kfc --methods raw,ours"
BENCH_P = "bench pipeline --scenarios kfc --seeds 0"
RUN = "run --observation obs -q --video-backend sim --scenario kfc"

# --------------------------------------------------------------------------- the cases

#: (id, argv, substrings the error line must contain: the file and/or the option)
CASES: list[tuple[str, list[str], list[str]]] = []


def case(name: str, command: str, *expect: str) -> None:
    CASES.append((name, shlex.split(command), list(expect)))


# 1. An output that is a folder, below a file, or in a read-only folder.
FILE_OUTPUTS = {
    "calibrate --out": (CAL, "--out", "c.json"),
    "plan --out": (PLAN, "--out", "t.json"),
    "plan --csv": (f"{PLAN} --out t.json", "--csv", "t.csv"),
    "plan --px4-csv": (f"{PLAN} --out t.json", "--px4-csv", "p.csv"),
    "plan --mavlink": (f"{PLAN} --out t.json", "--mavlink", "m.tlog"),
    "plot trajectory --out": (PLOT_T, "--out", "f.png"),
    "plot calibration --out": (PLOT_C, "--out", "f.pdf"),
    "frames apply --out": (FRAMES, "--out", "w.json"),
    "bench calibration --out-json": (BENCH, "--out-json", "b.json"),
    "bench calibration --out-md": (BENCH, "--out-md", "b.md"),
    "bench pipeline --out-json": (BENCH_P, "--out-json", "b.json"),
    "bench pipeline --out-md": (BENCH_P, "--out-md", "b.md"),
}
for label, (base, flag, name) in FILE_OUTPUTS.items():
    case(f"{label} is a folder", f"{base} {flag} folder", flag, "folder", "is a folder")
    case(f"{label} below a file", f"{base} {flag} afile/{name}", flag, "afile", "is a file, not a folder")
    case(f"{label} in a read-only folder", f"{base} {flag} {RO}/{name}", flag, RO, "permission denied")
    existing = "keep" + Path(name).suffix  # the data folder has keep.json, .md, .png and .csv
    if Path(name).suffix in (".json", ".md", ".png", ".csv"):
        case(f"{label} exists", f"{base} {flag} {existing}", flag, existing, "exists; pass --force")

PATH_BAG = f"{PLAN} --out t.json --path-bag"
case("plan --path-bag below a file", f"{PATH_BAG} afile/p.bag", "--path-bag", "afile")
case("plan --path-bag in a read-only folder", f"{PATH_BAG} {RO}/p.bag", "--path-bag", "permission")
case("plan --path-bag exists", f"{PATH_BAG} keep.bag", "--path-bag", "keep.bag", "pass --force")
case("plan --path-bag: a rosbag2 folder not empty", f"{PATH_BAG} full", "--path-bag", "not empty")

FOLDER_OUTPUTS = {
    "extract --out": EXTRACT,
    "reconstruct --out": REC,
    "imagine --out": f"{IMAG} --scenario kfc",
    "sim render --out": SIM,
    "bench pipeline --keep": f"{BENCH_P} --out-json b.json",
    "ros --out": "ros --config mission_noout.toml",
}
for label, base in FOLDER_OUTPUTS.items():
    flag = label.split()[-1]
    case(f"{label} below a file", f"{base} {flag} afile/out", flag, "afile", "is a file, not a folder")
    case(f"{label} in a read-only folder", f"{base} {flag} {RO}/out", flag, RO, "permission denied")
    case(f"{label} is a file", f"{base} {flag} afile", flag, "afile", "not a folder")
    case(f"{label} is not empty", f"{base} {flag} full", flag, "full", "not empty; pass --force")
for base in (RUN, "demo -q"):
    command = base.split()[0]
    case(f"{command} --out below a file", f"{base} --out afile/run", "--out", "afile", "is a file")
    case(f"{command} --out is a file", f"{base} --out afile", "afile", "not a folder")
    case(f"{command} --out holds other files", f"{base} --out full", "full", "not empty")

# 2. An output that is an input (or inside an input folder), two outputs on one path.
for name, command, *expect in [
    (
        "calibrate --out is --imagined",
        f"{CAL} --out imagined.ply --force",
        "--out",
        "also an input (--imagined)",
    ),
    (
        "calibrate --out is --waypoints",
        f"{CAL} --waypoints wps_start.json --out wps_start.json --force",
        "--out",
        "also an input (--waypoints)",
    ),
    ("plan --out is --map", f"{PLAN} --out map.ply --force", "--out", "also an input (--map)"),
    ("plan --csv is --waypoints", f"{PLAN} --out t.json --csv wps.json --force", "--csv", "also an input"),
    ("plan --out and --csv on one path", f"{PLAN} --out t.json --csv t.json", "--csv", "also given as --out"),
    ("plot --out is the trajectory", f"{PLOT_T} --out traj.json --force", "--out", "also an input"),
    ("frames --out is --in", f"{FRAMES} --out wps_start.json --force", "--out", "also an input (--in)"),
    (
        "frames --out inside the --transform folder",
        f"{FRAMES} --out obs/observation.json --force",
        "--out",
        "inside the input",
    ),
    ("extract --out is the bag's folder", "extract . --out .", "--out", "the input BAG"),
    ("reconstruct --out holds the video", f"{REC} --out . --force", "--out", "replace the input --video"),
    (
        "imagine --out holds the image",
        f"{IMAG} --scenario kfc --out obs --force",
        "--out",
        "the input --image",
    ),
    (
        "bench --out-json and --out-md on one path",
        f"{BENCH} --out-json b.json --out-md b.json",
        "--out-md",
        "also given as --out-json",
    ),
]:
    case(name, command, *expect)

# 3. Bad numbers.
for name, command, flag in [
    ("sim render --seed -1", f"{SIM} --out o --seed -1", "--seed"),
    ("sim render --frame-count 0", f"{SIM} --out o --frame-count 0", "--frame-count"),
    ("sim render --frame-count 100000", f"{SIM} --out o --frame-count 100000", "--frame-count"),
    ("bench calibration --seed -1", f"{BENCH} --seed -1", "--seed"),
    ("bench calibration --stride 0", f"{BENCH} --stride 0", "--stride"),
    ("bench calibration --width 5", f"{BENCH} --width 5", "--width"),
    ("bench calibration --height 100000", f"{BENCH} --height 100000", "--height"),
    ("bench pipeline --seeds -1", "bench pipeline --seeds -1", "--seeds"),
    ("bench pipeline --seeds x", "bench pipeline --seeds x", "--seeds"),
    ("bench pipeline --candidates 0", f"{BENCH_P} --candidates 0", "--candidates"),
    ("calibrate --seed -1", f"{CAL} --out c.json --seed -1", "--seed"),
    ("calibrate --hfov 0", f"{CAL} --hfov 0 --out c.json", "--hfov"),
    ("calibrate --hfov 200", f"{CAL} --hfov 200 --out c.json", "--hfov"),
    ("calibrate --hfov nan", f"{CAL} --hfov nan --out c.json", "--hfov"),
    ("calibrate --hfov abc", f"{CAL} --hfov abc --out c.json", "--hfov"),
    ("calibrate --camera-hfov -5", f"{CAL} --camera-hfov -5 --out c.json", "--camera-hfov"),
    ("imagine --seed -1", f"{IMAG} --scenario kfc --out o --seed -1", "--seed"),
    ("imagine --candidates 0", f"{IMAG} --scenario kfc --out o --candidates 0", "--candidates"),
    ("imagine --max-rounds 0", f"{IMAG} --scenario kfc --out o --max-rounds 0", "--max-rounds"),
    ("reconstruct --interval 0", f"{REC} --out o --interval 0", "--interval"),
    ("reconstruct --interval inf", f"{REC} --out o --interval inf", "--interval"),
    ("run --seed -1", f"{RUN} --out o --seed -1", "--seed"),
    ("run --candidates 0", f"{RUN} --out o --candidates 0", "--candidates"),
    ("demo --seed -1", "demo --seed -1", "--seed"),
    ("extract --start -1", f"{EXTRACT} --out o --start -1", "--start"),
    ("extract --duration 0", f"{EXTRACT} --out o --duration 0", "--duration"),
    ("extract --min-confidence nan", f"{EXTRACT} --out o --min-confidence nan", "--min-confidence"),
    ("extract --t-cam-sensor two numbers", f"{EXTRACT} --out o --t-cam-sensor '1 2'", "--t-cam-sensor"),
    ("plan --viewpoint 1,2", f"{PLAN} --out t.json --viewpoint 1,2", "--viewpoint"),
    ("plan resolution 0.001", f"{PLAN} --out t.json --robot robot_res.toml", "planner.resolution"),
]:
    case(name, command, flag)

# 4. Missing inputs.
for name, command, *expect in [
    (
        "calibrate --imagined",
        "calibrate --imagined no.ply --measured measured.ply --hfov 70 --out c.json",
        "no.ply",
    ),
    ("calibrate --measured", f"{CAL_IN} --measured no.pcd --hfov 70 --out c.json", "no.pcd"),
    ("calibrate --waypoints", f"{CAL} --waypoints no.json --out c.json", "no.json"),
    ("calibrate --options", f"{CAL} --options no.toml --out c.json", "no.toml"),
    ("plan --map", "plan --map no.ply --waypoints wps.json --out t.json", "no.ply"),
    ("plan --waypoints", "plan --map map.ply --waypoints no.json --out t.json", "no.json"),
    ("plan --robot", f"{PLAN} --robot no.toml --out t.json", "no.toml"),
    ("plan --imagined", f"{PLAN} --imagined no.ply --out t.json", "no.ply"),
    ("plot trajectory", "plot trajectory no.json --out f.png", "no.json"),
    ("plot trajectory --map", f"{PLOT_T} --map no.ply --out f.png", "no.ply"),
    (
        "plot calibration",
        "plot calibration no.json --imagined imagined.ply --measured measured.ply --out f.png",
        "no.json",
    ),
    ("frames --in", "frames apply --in no.json --to world --transform obs --out w.json", "no.json"),
    (
        "frames --transform",
        "frames apply --in wps_start.json --to world --transform nothere --out w.json",
        "nothere",
    ),
    (
        "frames --calibration",
        "frames apply --in wps_start.json --calibration no.json --out w.json",
        "no.json",
    ),
    ("extract bag", "extract no.bag --out o", "no.bag"),
    ("extract --extrinsics", f"{EXTRACT} --out o --extrinsics no.toml", "no.toml"),
    ("reconstruct --video", "reconstruct --video no.mp4 --modes modes.json --out o", "no.mp4"),
    ("reconstruct --modes", "reconstruct --video clip.mp4 --modes no.json --out o", "no.json"),
    (
        "imagine --image",
        "imagine --image no.png --instruction go --video-backend sim --scenario kfc --out o",
        "no.png",
    ),
    ("imagine --frames", f"{IMAG} --scenario kfc --frames noframes --out o", "noframes"),
    ("imagine --config", f"{IMAG} --scenario kfc --config no.toml --out o", "no.toml"),
    ("run --observation", "run -q --observation noobs --out o", "noobs", "--observation"),
    ("run --bag", "run -q --bag no.bag --out o", "no.bag", "--bag"),
    (
        "run --frames --measured",
        "run -q --frames obs/frames --measured no.ply --out o",
        "no.ply",
        "--measured",
    ),
    ("run --robot", f"{RUN} --robot no.toml --out o", "no.toml", "--robot"),
    ("run --config", "run --config no.toml", "no.toml"),
]:
    case(f"missing {name}", command, *expect)

# 5. Inputs that exist but cannot be used.
for name, command, *expect in [
    ("calibrate: not a cloud", f"{CAL_IN} --measured notacloud.ply --hfov 70 --out c.json", "notacloud.ply"),
    (
        "calibrate: NaN points",
        f"{CAL_IN} --measured measured_nan.npz --hfov 70 --out c.json",
        "measured_nan.npz",
        "3 of 400",
        "--drop-nonfinite",
    ),
    ("calibrate: a world cloud", f"{CAL_IN} --measured map.ply --hfov 70 --out c.json", "map.ply", "'start'"),
    ("calibrate: world waypoints", f"{CAL} --waypoints wps.json --out c.json", "wps.json", "'start'"),
    ("calibrate: bad options", f"{CAL} --options options_bad.toml --out c.json", "options_bad.toml"),
    ("calibrate: unknown --method", f"{CAL} --method magic --out c.json", "--method", "magic"),
    (
        "plan: NaN map points",
        "plan --map map_nan.npz --waypoints wps.json --out t.json",
        "map_nan.npz",
        "5 of 600",
        "--drop-nonfinite",
    ),
    (
        "plan: untagged map",
        "plan --map untagged.npy --waypoints wps.json --out t.json",
        "untagged.npy",
        "--map-frame",
    ),
    (
        "plan: start-frame map",
        "plan --map measured.ply --waypoints wps.json --out t.json",
        "measured.ply",
        "frames apply",
    ),
    ("plan: --map-frame mars", f"{PLAN} --map-frame mars --out t.json", "--map-frame", "mars"),
    (
        "plan: start-frame waypoints",
        "plan --map map.ply --waypoints wps_start.json --out t.json",
        "wps_start.json",
        "'world'",
    ),
    (
        "plan: waypoints without modes",
        "plan --map map.ply --waypoints wps_nomode.json --out t.json",
        "wps_nomode.json",
        "mode",
    ),
    (
        "plan: broken waypoints JSON",
        "plan --map map.ply --waypoints broken.json --out t.json",
        "broken.json",
        "invalid JSON",
    ),
    ("plan: waypoints not an object", "plan --map map.ply --waypoints list.json --out t.json", "list.json"),
    ("plan: robot radius -1", f"{PLAN} --robot robot_neg.toml --out t.json", "robot_neg.toml", "radius"),
    ("plan: robot unknown key", f"{PLAN} --robot robot_key.toml --out t.json", "robot_key.toml", "wheels"),
    ("plan: robot TOML syntax", f"{PLAN} --robot robot_syntax.toml --out t.json", "robot_syntax.toml"),
    ("plan: --mode-policy bogus", f"{PLAN} --mode-policy bogus --out t.json", "--mode-policy", "bogus"),
    ("plot trajectory: broken JSON", "plot trajectory broken.json --out f.png", "broken.json"),
    (
        "plot trajectory: NaN map",
        f"{PLOT_T} --map map_nan.npz --out f.png",
        "map_nan.npz",
        "--drop-nonfinite",
    ),
    (
        "plot trajectory: start waypoints",
        f"{PLOT_T} --waypoints wps_start.json --out f.png",
        "wps_start.json",
        "frame",
    ),
    ("plot: unknown figure suffix", f"{PLOT_T} --out f.txt", "--out", "f.txt"),
    (
        "plot calibration: not a calibration",
        "plot calibration wps.json --imagined imagined.ply --measured measured.ply --out f.png",
        "wps.json",
    ),
    (
        "plot calibration: NaN cloud",
        "plot calibration calibration.json --imagined imagined.ply --measured measured_nan.npz --out f.png",
        "measured_nan.npz",
        "--drop-nonfinite",
    ),
    (
        "frames: NaN cloud",
        "frames apply --in measured_nan.npz --to world --transform obs --out w.ply",
        "measured_nan.npz",
        "--drop-nonfinite",
    ),
    (
        "frames: --to mars",
        "frames apply --in wps_start.json --to mars --transform obs --out w.json",
        "--to",
        "mars",
    ),
    (
        "frames: cloud to a .json",
        "frames apply --in measured.ply --to world --transform obs --out w.json",
        "--out",
        "w.json",
    ),
    (
        "frames: broken calibration",
        "frames apply --in wps_start.json --calibration broken.json --out w.json",
        "broken.json",
    ),
    ("frames: nothing to apply", "frames apply --in wps_start.json --out w.json", "--calibration"),
    ("extract: not a bag", "extract notabag.bag --out o", "notabag.bag"),
    ("extract: unknown topic", f"{EXTRACT} --out o --cloud-topic /nope", "robot.bag", "/nope"),
    ("extract: bad extrinsics", f"{EXTRACT} --out o --extrinsics extrinsics_bad.toml", "extrinsics_bad.toml"),
    ("extract: empty instruction", f"{EXTRACT} --out o --instruction ' '", "--instruction"),
    ("reconstruct: not a video", "reconstruct --video modes.json --modes modes.json --out o", "modes.json"),
    (
        "reconstruct: bad modes",
        "reconstruct --video clip.mp4 --modes modes_bad.json --out o",
        "modes_bad.json",
    ),
    (
        "reconstruct: unknown --backend",
        "reconstruct --video clip.mp4 --modes modes.json --backend magic --out o",
        "--backend",
        "magic",
    ),
    ("imagine: unknown --video-backend", f"{IMAG} --video-backend magic --out o", "--video-backend", "magic"),
    ("imagine: sim without --scenario", f"{IMAG} --out o", "--scenario"),
    ("imagine: unknown scenario", f"{IMAG} --scenario atlantis --out o", "atlantis"),
    ("sim render: unknown scenario", "sim render atlantis --out o", "atlantis"),
    ("sim render: --failure without --imagine", f"{SIM} --out o --failure new-actor", "--failure"),
    ("sim render: unknown failure", f"{SIM} --out o --imagine --failure gremlins", "gremlins"),
    ("bench: unknown method", "bench calibration --methods raw,magic", "magic"),
    ("bench: unknown scenario", "bench calibration --scenarios atlantis", "atlantis"),
    ("bench: unknown distortion", f"{BENCH} --distortion wobbly", "wobbly"),
    ("bench pipeline: unknown scenario", "bench pipeline --scenarios atlantis", "atlantis"),
    ("run: bad config", "run --config config_bad.toml", "config_bad.toml"),
    (
        "run: two observation sources",
        "run -q --observation obs --bag robot.bag --out o",
        "--observation",
        "--bag",
    ),
    ("run: no output folder", "run -q --observation obs", "--out"),
    ("demo: unknown scenario", "demo --scenario atlantis", "atlantis"),
]:
    case(name, command, *expect)

# 5b. Batches: the spec and the batch folder are checked before any run starts.
for name, command, *expect in [
    ("batch: missing spec", "batch no.toml --out o", "no.toml", "not found"),
    ("batch: TOML syntax", "batch batch_syntax.toml --out o", "batch_syntax.toml", "invalid TOML"),
    ("batch: --out below a file", "batch batch.toml --out afile/o", "--out", "afile", "is a file"),
    ("batch: --out is a file", "batch batch.toml --out afile", "--out", "afile"),
    ("batch: --out holds other files", "batch batch.toml --out full", "full", "not a batch folder"),
    ("batch: no --out", "batch batch.toml", "--out"),
    ("batch: --workers 0", "batch batch.toml --out o --workers 0", "--workers"),
    ("batch: --budget-videos 0", "batch batch.toml --out o --budget-videos 0", "--budget-videos"),
    ("batch: an HTTP --ray-address", "batch batch.toml --out o --ray-address http://x", "--ray-address"),
]:
    case(name, command, *expect)

# 5c. Missions: the [mission] table and the output are checked before anything is simulated.
for name, command, *expect in [
    ("mission: missing config", "mission --config no.toml", "no.toml", "not found"),
    ("mission: unknown [mission] key", "mission --config mission_key.toml", "mission.horizon", "unknown key"),
    ("mission: unknown scenario", "mission --config mission_sim.toml", "moon"),
    ("mission: no output folder", "mission --config mission_noout.toml", "--out"),
    ("mission: --loop half", "mission --config mission_noout.toml --out m --loop half", "--loop"),
    ("mission: not a mission config", "mission --config config_bad.toml", "config_bad.toml"),
]:
    case(name, command, *expect)

# 5d. The ROS node: the run config and the arguments are checked before ROS is touched.
for name, command, *expect in [
    ("ros: missing config", "ros --config no.toml", "no.toml", "not found"),
    ("ros: unknown [mission] key", "ros --config mission_key.toml", "mission.horizon", "unknown key"),
    ("ros: unknown scenario", "ros --config mission_sim.toml", "moon"),
    ("ros: a stray argument", "ros --config mission_noout.toml --bogus", "--bogus", "name:=value"),
]:
    case(name, command, *expect)

# 6. Usage errors are one line too.
for name, command, expect in [
    ("calibrate without --out", CAL, "--out"),
    ("plan without --waypoints", "plan --map map.ply --out t.json", "--waypoints"),
    ("extract with an unknown option", f"{EXTRACT} --out o --bogus", "--bogus"),
    ("an unknown command", "teleport", "teleport"),
    ("frames apply without --in", "frames apply --out w.json", "--in"),
]:
    case(f"usage: {name}", command, expect)


def test_the_matrix_is_large_and_covers_every_command():
    from tadreamer.cli.app import COMMANDS

    assert len(CASES) >= 100, len(CASES)
    assert len({name for name, _, _ in CASES}) == len(CASES), "case names must be unique"
    covered = {argv[0] for _, argv, _ in CASES}
    assert covered >= set(COMMANDS), set(COMMANDS) - covered


@pytest.mark.parametrize(("argv", "expect"), [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_bad_input(inside: Path, argv: list[str], expect: list[str]) -> None:
    before = snapshot(inside)
    result = runner.invoke(app, argv)
    output = result.output
    assert result.exit_code not in (0, None), output
    assert isinstance(result.exception, SystemExit | None), repr(result.exception)
    assert "Traceback" not in output, output
    errors = [line for line in result.stderr.splitlines() if line.startswith("error:")]
    assert len(errors) == 1, result.stderr
    for text in expect:
        assert text in errors[0], f"{text!r} not in {errors[0]!r}"
    assert snapshot(inside) == before, "the command left something behind or changed a file"
