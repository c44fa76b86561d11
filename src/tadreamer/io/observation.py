"""The observation folder: what the robot saw and measured at the start, as one typed record.

One writer (:class:`ObservationWriter`, used by ``tadreamer extract`` and meant for the
simulator and the pipeline) and one reader (:func:`read_observation`) for this layout::

    frames/NNNNNN.png    the clip: RGB, grey, or 16-bit depth in mm
    frames.json          kind, encoding, frame_id (the camera's), width, height, time_origin_ns,
                         frames [{index, file, stamp_ns, t}] (+ whatever the source adds)
    camera.json          intrinsics (optional: a bag without CameraInfo has none)
    measured.ply         the measured cloud in its sensor frame, as recorded (PLY tag ``sensor``)
    measured.json        its frame_id, stamp_ns, t, points, attributes (+ source details)
    measured_start.ply   the same cloud in ``start`` (derived: what ``tadreamer calibrate`` reads)
    observation.json     T_start_sensor, T_world_start and where each came from, notes
    instruction.txt      the language instruction (optional)

Frames (see :mod:`tadreamer.frames`): ``start`` is FLU at the first camera centre, its axes the
first camera's (``start = M_START_CAM · cam``); ``world`` is the odometry frame. In
``observation.json``:

- ``T_start_sensor`` maps ``measured.ply`` into ``start``: ``T_start_cam · T_cam0_cam(t_cloud) ·
  T_cam_sensor``, the fixed axis change, the camera's motion between the first image and the
  cloud's stamp (from odometry; identity without it), and the sensor extrinsics (``extrinsics``:
  from ``/tf_static``, a file, or identity, said so).
- ``T_world_start`` maps ``start`` into ``world`` (``world``: from odometry at the first image,
  or identity, said so).

Both are top-level keys named by their frames, so ``observation.json`` is also a transform file
for ``tadreamer frames apply`` (:mod:`tadreamer.io.transforms`). ``measured_start.ply`` is written
once from ``measured.ply`` and ``T_start_sensor``; the reader recomputes it from those two and
ignores the file, so the sensor-frame cloud stays the one source of truth.

Folders written before ``observation.json`` existed (the simulator's before it used this writer,
and older extracts) are read too: a ``measured.ply`` tagged ``start`` then needs no extrinsics, a tagged
``sensor`` one gets identity with a note, and ``T_world_start`` comes from ``odometry.json`` at
the first frame (its child frame taken to be the camera's ``start`` frame), each said in
:attr:`Observation.notes`.
"""

from __future__ import annotations

import contextlib
import math
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tadreamer.errors import InputFileError, ValidationError
from tadreamer.frames import (
    M_CAM_START,
    M_START_CAM,
    FloatArray,
    Frame,
    as_transform,
    make_transform,
    rotation_from_quaternion,
)
from tadreamer.io.atomic import (
    prepare_output_dir,
    read_json,
    staged_directory,
    write_json_atomic,
    write_text_atomic,
)
from tadreamer.io.clouds import read_cloud, write_cloud
from tadreamer.io.transforms import interpolate_pose
from tadreamer.types import Intrinsics, PointCloud

__all__ = [
    "EXTRINSICS_SOURCES",
    "FORMAT",
    "T_CAM_START",
    "T_START_CAM",
    "VERSION",
    "WORLD_SOURCES",
    "FrameRecord",
    "Observation",
    "ObservationWriter",
    "read_observation",
]

FORMAT = "tadreamer.observation"
VERSION = 1
#: start ← cam: the fixed axis change (FLU ← OpenCV), no translation (start's origin is the camera's).
T_START_CAM: FloatArray = make_transform(M_START_CAM)
T_CAM_START: FloatArray = make_transform(M_CAM_START)
#: Where T_cam_sensor came from.
EXTRINSICS_SOURCES = ("tf_static", "file", "same-frame", "given", "identity-assumed", "none-needed")
#: Where T_world_start came from.
WORLD_SOURCES = ("odometry", "given", "identity-assumed")
#: Above this angle between start's z axis and world's, the world frame may not be gravity-aligned.
TILT_NOTE_DEG = 30.0
IMAGE_KINDS = ("color", "mono", "depth")
_NS = 1_000_000_000


@dataclass(frozen=True)
class FrameRecord:
    """One image of the clip: ``path`` (absolute), header ``stamp_ns``, ``t`` s from the first image."""

    index: int
    path: Path
    stamp_ns: int
    t: float


@dataclass(frozen=True, eq=False)
class Observation:
    """An observation folder, read (:func:`read_observation`) or just written.

    ``measured`` is the cloud as recorded (frame ``sensor``; ``start`` for folders whose cloud was
    written in ``start``, then ``T_start_sensor`` is the identity). ``T_start_sensor`` and
    ``T_world_start`` are 4×4 (see the module docstring); ``extrinsics_source`` is one of
    :data:`EXTRINSICS_SOURCES`, ``world_source`` one of :data:`WORLD_SOURCES`. ``source`` is
    "bag", "sim" or "unknown"; ``notes`` say every assumption made.
    """

    folder: Path
    frames: tuple[FrameRecord, ...]
    image_kind: str
    camera_frame_id: str
    intrinsics: Intrinsics | None
    measured: PointCloud
    measured_frame_id: str
    T_start_sensor: FloatArray
    T_world_start: FloatArray
    extrinsics_source: str
    world_source: str
    world_frame_id: str | None = None
    instruction: str | None = None
    source: str = "unknown"
    depth_scale: float | None = None
    notes: tuple[str, ...] = field(default_factory=tuple)

    def __post_init__(self) -> None:
        for name in ("T_start_sensor", "T_world_start"):
            T = as_transform(getattr(self, name), name)
            T.setflags(write=False)
            object.__setattr__(self, name, T)
        if not self.frames:
            raise ValidationError("an observation needs at least one frame")
        if self.measured.frame not in (Frame.SENSOR, Frame.START):
            raise ValidationError(
                f"the measured cloud must be in its sensor frame, but is in '{self.measured.frame}'"
            )
        object.__setattr__(self, "frames", tuple(self.frames))
        object.__setattr__(self, "notes", tuple(self.notes))

    def __len__(self) -> int:
        return len(self.frames)

    @property
    def times(self) -> FloatArray:
        """(N,) s from the first image."""
        return np.array([f.t for f in self.frames], dtype=np.float64)

    @property
    def T_world_sensor(self) -> FloatArray:
        return self.T_world_start @ self.T_start_sensor

    def measured_in_start(self) -> PointCloud:
        """The measured cloud in ``start`` (metric, FLU at the first camera centre)."""
        return self.measured.transformed(self.T_start_sensor, Frame.START)

    def measured_in_world(self) -> PointCloud:
        """The measured cloud in ``world`` (the planner's frame)."""
        return self.measured.transformed(self.T_world_sensor, Frame.WORLD)

    def read_frame(self, index: int) -> NDArray[Any]:
        """Image ``index`` as stored: (H, W, 3) uint8, (H, W) uint8, or (H, W) uint16 mm for depth."""
        from PIL import Image, UnidentifiedImageError

        path = self.frames[index].path
        try:
            with Image.open(path) as image:
                return np.asarray(image).copy()
        except FileNotFoundError:
            raise InputFileError(path, "frame image not found") from None
        except (UnidentifiedImageError, OSError) as exc:
            raise InputFileError(path, f"cannot read the frame image: {exc}") from None


# --------------------------------------------------------------------------- writer


class ObservationWriter:
    """Build an observation folder piece by piece; it appears at ``out`` only when complete.

    ::

        with ObservationWriter(out, source="bag", force=False) as obs:
            obs.describe_frames(kind="color", frame_id="cam", encoding="rgb8")
            for image, stamp in clip:
                obs.add_frame(image, stamp)
            obs.set_measured(cloud, frame_id="lidar", stamp_ns=stamp)   # cloud in frame 'sensor'
            obs.set_extrinsics(T_cam_sensor, "tf_static", "cam → base → lidar")
            obs.set_world(T_world_start, "odometry", frame_id="odom")
            obs.set_instruction("go to the red box")
            write_json_atomic(obs.folder / "extra.json", {...})         # a source's own files
        observation = obs.observation

    Extrinsics and world pose that were never set become identity, with a loud note in
    ``observation.json``. A missing frame or cloud is an error at the end and nothing is written.
    ``out`` is checked first: an existing non-empty folder needs ``force``; ``inputs`` name paths
    the folder may not contain or replace.
    """

    def __init__(
        self,
        out: str | Path,
        *,
        source: str,
        force: bool = False,
        inputs: list[tuple[str, str | Path]] | tuple[tuple[str, str | Path], ...] = (),
    ) -> None:
        self.out = prepare_output_dir(out, force=force, inputs=inputs)
        blocker = next((p for p in self.out.parents if p.exists()), None)
        if blocker is not None and not blocker.is_dir():
            raise InputFileError(self.out, f"{blocker} is a file, not a folder")
        self.source = source
        self._stack: contextlib.ExitStack | None = None
        self._tmp: Path | None = None
        self._frames: list[dict[str, Any]] = []
        self._frames_info: dict[str, Any] | None = None
        self._size: tuple[int, int] | None = None
        self._camera: dict[str, Any] | None = None
        self._measured: tuple[PointCloud, dict[str, Any]] | None = None
        self._extrinsics: dict[str, Any] | None = None
        self._motion: dict[str, Any] | None = None
        self._world: dict[str, Any] | None = None
        self._instruction: str | None = None
        self._notes: list[str] = []
        self._observation: Observation | None = None

    # ------------------------------------------------------------------ life cycle

    def __enter__(self) -> ObservationWriter:
        self._stack = contextlib.ExitStack()
        try:
            self._tmp = self._stack.enter_context(staged_directory(self.out))
            (self._tmp / "frames").mkdir()
        except OSError as exc:
            self._stack.close()
            raise InputFileError(self.out, f"cannot create the output folder: {_reason(exc)}") from None
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        assert self._stack is not None
        if exc is None:
            try:
                self._finish()
            except BaseException as error:
                self._stack.__exit__(type(error), error, error.__traceback__)
                if isinstance(error, OSError):
                    raise InputFileError(self.out, f"cannot write: {_reason(error)}") from None
                raise
        elif isinstance(exc, OSError):
            self._stack.__exit__(exc_type, exc, tb)
            raise InputFileError(self.out, f"cannot write: {_reason(exc)}") from None
        try:
            self._stack.__exit__(exc_type, exc, tb)
        except OSError as error:  # the final rename
            raise InputFileError(self.out, f"cannot write: {_reason(error)}") from None
        if exc is None:
            self._observation = read_observation(self.out)

    @property
    def folder(self) -> Path:
        """The staging folder (becomes ``out``): a source writes its own extra files here."""
        if self._tmp is None:
            raise RuntimeError("ObservationWriter is not open; use it as a context manager")
        return self._tmp

    @property
    def observation(self) -> Observation:
        """The folder as read back after a successful exit."""
        if self._observation is None:
            raise RuntimeError("the observation is complete only after the writer's block exits")
        return self._observation

    @property
    def frame_count(self) -> int:
        return len(self._frames)

    @property
    def first_stamp_ns(self) -> int:
        if not self._frames:
            raise RuntimeError("no frame was added yet")
        return int(self._frames[0]["stamp_ns"])

    # ------------------------------------------------------------------ pieces

    def describe_frames(self, *, kind: str, frame_id: str, encoding: str = "", **extra: Any) -> None:
        """How the clip was recorded: ``kind`` color/mono/depth, the camera's ``frame_id`` (its
        optical frame, OpenCV axes), the source ``encoding``; ``extra`` keys go to frames.json."""
        if kind not in IMAGE_KINDS:
            raise ValidationError(f"image kind must be one of {', '.join(IMAGE_KINDS)}, but got {kind!r}")
        self._frames_info = {"kind": kind, "encoding": encoding, "frame_id": frame_id, **extra}

    def add_frame(self, image: ArrayLike, stamp_ns: int, **extra: Any) -> str:
        """Write the next image (PNG) and return its file name (``frames/NNNNNN.png``)."""
        from PIL import Image

        array = np.asarray(image)
        if array.ndim not in (2, 3) or (array.ndim == 3 and array.shape[2] != 3):
            raise ValidationError(f"a frame must be (H, W) or (H, W, 3), but got shape {array.shape}")
        if array.dtype not in (np.uint8, np.uint16):
            raise ValidationError(f"a frame must be uint8 or uint16, but got {array.dtype}")
        size = (int(array.shape[1]), int(array.shape[0]))
        if self._size is None:
            self._size = size
        elif size != self._size:
            raise ValidationError(
                f"frame {len(self._frames)} is {size[0]}×{size[1]}, "
                f"but the clip is {self._size[0]}×{self._size[1]}"
            )
        index = len(self._frames)
        name = f"frames/{index:06d}.png"
        Image.fromarray(array).save(self.folder / name, compress_level=1)
        self._frames.append({"index": index, "file": name, "stamp_ns": int(stamp_ns), **extra})
        return name

    def set_camera(self, intrinsics: Intrinsics, **extra: Any) -> None:
        """The camera's intrinsics (camera.json); ``extra`` keys (topic, frame_id, …) are kept."""
        self._camera = {**intrinsics.to_dict(), "K": intrinsics.K.tolist(), **extra}

    def set_measured(self, cloud: PointCloud, *, frame_id: str, stamp_ns: int, **extra: Any) -> None:
        """The measured cloud as the sensor gave it (frame ``sensor``) and its stamp (ns)."""
        if cloud.frame is not Frame.SENSOR:
            raise ValidationError(f"the measured cloud must be in frame 'sensor', but is in '{cloud.frame}'")
        if len(cloud) == 0:
            raise ValidationError("the measured cloud has no points")
        self._measured = (cloud, {"frame_id": frame_id, "stamp_ns": int(stamp_ns), **extra})

    def set_extrinsics(self, T_cam_sensor: ArrayLike, source: str, detail: str = "") -> None:
        """``T_cam_sensor``: maps the cloud's sensor-frame points into the camera's optical frame."""
        if source not in EXTRINSICS_SOURCES:
            raise ValidationError(
                f"extrinsics source must be one of {EXTRINSICS_SOURCES}, but got {source!r}"
            )
        self._extrinsics = {
            "T_cam_sensor": as_transform(T_cam_sensor, "T_cam_sensor"),
            "source": source,
            "detail": detail,
        }

    def set_motion(self, T_start_cloud: ArrayLike, source: str, detail: str = "") -> None:
        """The camera's motion between the first image and the cloud's stamp: ``T_start_cloud`` maps
        the ``start``-like frame at the cloud's stamp (FLU at the camera then) into ``start``."""
        self._motion = {"T_start_cloud": as_transform(T_start_cloud, "T_start_cloud"), "source": source,
                        "detail": detail}  # fmt: skip

    def set_world(
        self, T_world_start: ArrayLike, source: str, *, frame_id: str | None = None, detail: str = ""
    ) -> None:
        """``T_world_start`` and where it came from; ``frame_id`` names the world frame (e.g. odom)."""
        if source not in WORLD_SOURCES:
            raise ValidationError(f"world source must be one of {WORLD_SOURCES}, but got {source!r}")
        self._world = {
            "T_world_start": as_transform(T_world_start, "T_world_start"),
            "source": source,
            "frame_id": frame_id,
            "detail": detail,
        }

    def set_instruction(self, text: str) -> None:
        text = text.strip()
        if not text:
            raise ValidationError("the instruction is empty")
        self._instruction = text

    def note(self, text: str) -> None:
        """Record an assumption or finding in observation.json's notes."""
        self._notes.append(text)

    # ------------------------------------------------------------------ the end

    def notes(self) -> list[str]:
        """Every note ``observation.json`` will hold: those given, then what the writer adds
        (identity extrinsics or world pose, a tilted world frame)."""
        return self._resolve()[-1]

    def _resolve(self) -> tuple[dict[str, Any], dict[str, Any], FloatArray, float, list[str]]:
        """(extrinsics, world, T_start_sensor, tilt_deg, notes) with the defaults filled in."""
        notes = list(self._notes)
        camera_frame = str((self._frames_info or {}).get("frame_id", ""))
        sensor_frame = "" if self._measured is None else str(self._measured[1]["frame_id"])
        extrinsics = self._extrinsics
        if extrinsics is None:
            extrinsics = {"T_cam_sensor": np.eye(4), "source": "identity-assumed", "detail": "nothing given"}
            notes.append(
                f"WARNING: no sensor extrinsics between the camera ({camera_frame!r}) and the cloud "
                f"({sensor_frame!r}): T_cam_sensor is assumed to be the identity, which is only right if "
                "the cloud's frame is the camera's optical frame"
            )
        T_start_cloud = np.eye(4) if self._motion is None else self._motion["T_start_cloud"]
        T_start_sensor = T_start_cloud @ T_START_CAM @ extrinsics["T_cam_sensor"]
        world = self._world
        if world is None:
            world = {"T_world_start": np.eye(4), "source": "identity-assumed", "frame_id": None,
                     "detail": "nothing given"}  # fmt: skip
            notes.append("no odometry: T_world_start is the identity (world = start)")
        tilt = _tilt_deg(world["T_world_start"])
        if world["source"] == "odometry" and tilt > TILT_NOTE_DEG:
            notes.append(
                f"start's z axis is {tilt:.0f}° from the z axis of the world frame "
                f"{world['frame_id']!r}: the camera is tilted that much, or that odometry frame is not "
                "gravity-aligned (the planner needs world z up)"
            )
        return extrinsics, world, T_start_sensor, tilt, notes

    def _finish(self) -> None:
        tmp = self.folder
        if not self._frames:
            raise ValidationError("the observation has no frames")
        if self._measured is None:
            raise ValidationError("the observation has no measured cloud")
        info = self._frames_info or {"kind": "color", "encoding": "", "frame_id": ""}
        origin = self.first_stamp_ns
        for record in self._frames:
            record["t"] = (record["stamp_ns"] - origin) / _NS
        assert self._size is not None
        frames = {**info, "width": self._size[0], "height": self._size[1], "time_origin_ns": origin,
                  "frames": self._frames}  # fmt: skip
        write_json_atomic(tmp / "frames.json", {"source": self.source, **frames})
        if self._camera is not None:
            write_json_atomic(tmp / "camera.json", {"source": self.source, **self._camera})
        extrinsics, world, T_start_sensor, tilt, notes = self._resolve()
        cloud, meta = self._measured
        write_cloud(tmp / "measured.ply", cloud)
        write_cloud(tmp / "measured_start.ply", cloud.transformed(T_start_sensor, Frame.START))
        measured = {
            "source": self.source,
            "file": "measured.ply",
            "frame": Frame.SENSOR.value,
            **meta,
            "t": (int(meta["stamp_ns"]) - origin) / _NS,
            "points": len(cloud),
            "attributes": sorted(cloud.attributes),
            "start_file": "measured_start.ply",
        }
        write_json_atomic(tmp / "measured.json", measured)
        if self._instruction is not None:
            write_text_atomic(tmp / "instruction.txt", self._instruction + "\n")
        motion = self._motion
        document = {
            "format": FORMAT,
            "version": VERSION,
            "source": self.source,
            "convention": "T_a_b maps points in frame b into frame a (p_a = T_a_b · p_b); start: FLU at "
            "the first camera centre with the camera's axes (start = M_START_CAM · cam); world: the "
            "odometry frame",
            "time_origin_ns": origin,
            "T_start_sensor": _matrix(T_start_sensor),
            "T_world_start": _matrix(world["T_world_start"]),
            "extrinsics": {
                "source": extrinsics["source"],
                "detail": extrinsics["detail"],
                "camera_frame_id": str(info.get("frame_id", "")),
                "sensor_frame_id": str(meta["frame_id"]),
                "T_cam_sensor": _matrix(extrinsics["T_cam_sensor"]),
            },
            "motion": None
            if motion is None
            else {
                "source": motion["source"],
                "detail": motion["detail"],
                "T_start_cloud": _matrix(motion["T_start_cloud"]),
            },
            "world": {
                "source": world["source"],
                "frame_id": world["frame_id"],
                "detail": world["detail"],
                "tilt_deg": tilt,
            },
            "files": {
                "frames": "frames.json",
                "camera": "camera.json" if self._camera is not None else None,
                "measured": "measured.ply",
                "measured_start": "measured_start.ply",
                "instruction": "instruction.txt" if self._instruction is not None else None,
            },
            "frame_count": len(self._frames),
            "notes": notes,
        }
        write_json_atomic(tmp / "observation.json", document)


def _reason(exc: OSError) -> str:
    """``Permission denied (/path)``: the OS's words and the path they are about."""
    words = exc.strerror or str(exc)
    return f"{words} ({exc.filename})" if exc.filename else words


def _matrix(T: FloatArray) -> list[list[float]]:
    return [[float(v) for v in row] for row in np.asarray(T)]


def _tilt_deg(T_world_start: FloatArray) -> float:
    """Angle between start's z axis and world's z axis, degrees."""
    return float(np.degrees(np.arccos(np.clip(np.asarray(T_world_start)[2, 2], -1.0, 1.0))))


# --------------------------------------------------------------------------- reader


def read_observation(folder: str | Path) -> Observation:
    """Read an observation folder (see the module docstring); errors name the file and the problem."""
    root = Path(folder)
    if not root.exists():
        raise InputFileError(root, "observation folder not found")
    if not root.is_dir():
        raise InputFileError(root, "is not a folder; expected an observation folder (frames.json, …)")
    notes: list[str] = []
    frames_path = root / "frames.json"
    frames_doc = _object(frames_path, required=True)
    records, kind, frame_id, depth_scale = _frames(frames_path, frames_doc, root)
    intrinsics = _intrinsics(root / "camera.json")
    measured = read_cloud(root / "measured.ply")
    measured_doc = _object(root / "measured.json", required=False) or {}
    measured_frame_id = str(measured_doc.get("frame_id", ""))
    instruction = _instruction(root / "instruction.txt")
    doc = _object(root / "observation.json", required=False)
    source = str(frames_doc.get("source", "unknown"))
    if doc is not None:
        obs_path = root / "observation.json"
        if doc.get("format") != FORMAT:
            raise InputFileError(obs_path, f"is not an observation file (format {doc.get('format')!r})")
        try:
            T_start_sensor = as_transform(_key(obs_path, doc, "T_start_sensor"), "T_start_sensor")
            T_world_start = as_transform(_key(obs_path, doc, "T_world_start"), "T_world_start")
        except ValidationError as exc:
            raise InputFileError(obs_path, str(exc)) from None
        extrinsics_source = str(_key(obs_path, doc, "extrinsics").get("source", "unknown"))
        world = _key(obs_path, doc, "world")
        world_source, world_frame = str(world.get("source", "unknown")), world.get("frame_id")
        source = str(doc.get("source", source))
        notes.extend(str(n) for n in doc.get("notes", []))
        if measured.frame is not Frame.SENSOR:
            raise InputFileError(
                root / "measured.ply",
                f"is tagged '{measured.frame}', but observation.json says it is in the sensor frame",
            )
    else:
        T_start_sensor, extrinsics_source = _legacy_extrinsics(root, measured, notes)
        T_world_start, world_source, world_frame = _legacy_world(root, records, notes)
    try:
        return Observation(
            folder=root,
            frames=tuple(records),
            image_kind=kind,
            camera_frame_id=frame_id,
            intrinsics=intrinsics,
            measured=measured,
            measured_frame_id=measured_frame_id,
            T_start_sensor=T_start_sensor,
            T_world_start=T_world_start,
            extrinsics_source=extrinsics_source,
            world_source=world_source,
            world_frame_id=None if world_frame is None else str(world_frame),
            instruction=instruction,
            source=source,
            depth_scale=depth_scale,
            notes=tuple(notes),
        )
    except ValidationError as exc:
        raise InputFileError(root, str(exc)) from None


def _object(path: Path, *, required: bool) -> dict[str, Any] | None:
    if not path.exists():
        if required:
            raise InputFileError(path, "file not found (not an observation folder?)")
        return None
    data = read_json(path)
    if not isinstance(data, dict):
        raise InputFileError(path, "expected a JSON object")
    return data


def _key(path: Path, data: dict[str, Any], key: str) -> Any:
    if key not in data:
        raise InputFileError(path, f"lacks the key {key!r}")
    return data[key]


def _frames(path: Path, doc: dict[str, Any], root: Path) -> tuple[list[FrameRecord], str, str, float | None]:
    entries = _key(path, doc, "frames")
    if not isinstance(entries, list) or not entries:
        raise InputFileError(path, "'frames' must be a non-empty list")
    kind = str(doc.get("kind", "color"))
    kind = "color" if kind == "rgb" else kind  # the simulator's name for it
    if kind not in IMAGE_KINDS:
        raise InputFileError(path, f"unknown image kind {kind!r}; expected one of {', '.join(IMAGE_KINDS)}")
    records = []
    for i, entry in enumerate(entries):
        try:
            name = str(entry["file"])
            stamp = int(entry["stamp_ns"])
            t = float(entry["t"]) if "t" in entry else math.nan
        except (KeyError, TypeError, ValueError) as exc:
            raise InputFileError(path, f"frame {i} lacks or has a bad {exc}") from None
        file = root / name
        if not file.is_file():
            raise InputFileError(file, f"frame {i} listed in frames.json is missing")
        records.append(FrameRecord(i, file, stamp, t))
    origin = records[0].stamp_ns
    records = [
        r if math.isfinite(r.t) else FrameRecord(r.index, r.path, r.stamp_ns, (r.stamp_ns - origin) / _NS)
        for r in records
    ]
    scale = doc.get("depth_scale")
    return records, kind, str(doc.get("frame_id", "")), None if scale is None else float(scale)


def _intrinsics(path: Path) -> Intrinsics | None:
    data = _object(path, required=False)
    if data is None:
        return None
    try:
        return Intrinsics.from_dict(data)
    except (ValidationError, TypeError, ValueError) as exc:
        raise InputFileError(path, str(exc)) from None


def _instruction(path: Path) -> str | None:
    if not path.exists():
        return None
    try:
        text = path.read_text(encoding="utf-8").strip()
    except UnicodeDecodeError:
        raise InputFileError(path, "not a UTF-8 text file") from None
    return text or None


def _legacy_extrinsics(root: Path, measured: PointCloud, notes: list[str]) -> tuple[FloatArray, str]:
    if measured.frame is Frame.START:
        notes.append("no observation.json: measured.ply is tagged 'start', so T_start_sensor is the identity")
        return np.eye(4), "none-needed"
    if measured.frame is Frame.SENSOR:
        notes.append(
            "WARNING: no observation.json: the sensor extrinsics are unknown and T_start_sensor is the "
            "identity (re-run `tadreamer extract` to record them)"
        )
        return np.eye(4), "identity-assumed"
    raise InputFileError(
        root / "measured.ply",
        f"is tagged '{measured.frame}'; an observation's cloud is in its sensor frame or in 'start'",
    )


def _legacy_world(
    root: Path, records: list[FrameRecord], notes: list[str]
) -> tuple[FloatArray, str, str | None]:
    path = root / "odometry.json"
    doc = _object(path, required=False)
    if doc is None:
        notes.append("no observation.json and no odometry.json: T_world_start is the identity")
        return np.eye(4), "identity-assumed", None
    try:
        samples = doc["samples"]
        stamps = np.array([int(s["stamp_ns"]) for s in samples], dtype=np.int64)
        poses = np.stack(
            [make_transform(rotation_from_quaternion(s["orientation_xyzw"]), s["position"]) for s in samples]
        )
        order = np.argsort(stamps, kind="stable")
        T, gap = interpolate_pose(stamps[order], poses[order], records[0].stamp_ns)
    except (KeyError, TypeError, ValueError, IndexError) as exc:
        raise InputFileError(path, f"malformed odometry samples ({exc})") from None
    frame = doc.get("frame_id")
    notes.append(
        f"no observation.json: T_world_start is the odometry pose at the first frame (world = "
        f"{frame!r}, its child frame {doc.get('child_frame_id')!r} taken to be the camera's start frame)"
        + (f"; the odometry is {gap:.3f} s from the first frame" if gap > 0 else "")
    )
    return T, "odometry", None if frame is None else str(frame)
