"""The ToF depth image of an observation: ``tof_depth.npy`` (float32 metres, 0 = no return),
``tof_confidence.npy``, ``tof_depth.png`` (uint16 millimetres, for viewers) and
``tof_camera.json`` (its intrinsics, ``T_start_tof`` 4×4 and where it came from).

The simulator writes it; the calibrate stage reads it to measure depth errors (MADE/MARDE)
before and after calibration. One writer and one reader, side by side.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tadreamer.errors import InputFileError, ValidationError
from tadreamer.frames import FloatArray
from tadreamer.io.atomic import atomic_path, read_json, write_json_atomic
from tadreamer.types import Intrinsics

__all__ = ["TOF_CAMERA_FILE", "TOF_DEPTH_FILE", "TofImage", "read_tof", "tof_files", "write_tof"]

TOF_DEPTH_FILE = "tof_depth.npy"
TOF_CONFIDENCE_FILE = "tof_confidence.npy"
TOF_PNG_FILE = "tof_depth.png"
TOF_CAMERA_FILE = "tof_camera.json"
_PNG_SCALE = 1000.0  # millimetres


@dataclass(frozen=True, eq=False)
class TofImage:
    """A ToF frame: ``depth`` (H, W) m (0 where no return), ``confidence`` (H, W) or None, its
    ``intrinsics``, ``T_start_tof`` (4×4, the ToF camera in ``start``), the ``source`` ("sim" for
    the simulator) and extra ``details`` (e.g. the sensor model) kept in the camera file."""

    depth: NDArray[np.float32]
    intrinsics: Intrinsics
    T_start_tof: FloatArray
    confidence: NDArray[np.float32] | None = None
    source: str = "sim"
    frame_id: str = "tof"
    details: Mapping[str, Any] = field(default_factory=dict)


def tof_files(folder: Path) -> dict[str, Path]:
    """The ToF files an observation folder has, by role (what a stage hashes as its inputs)."""
    roles = {"depth_reference": folder / TOF_DEPTH_FILE, "depth_camera": folder / TOF_CAMERA_FILE}
    return {role: path for role, path in roles.items() if path.is_file()}


def write_tof(folder: str | Path, tof: TofImage) -> None:
    """Write the four ToF files into ``folder`` (atomically, each)."""
    from PIL import Image

    root = Path(folder)
    with atomic_path(root / TOF_DEPTH_FILE) as p, p.open("wb") as fh:
        np.save(fh, tof.depth)
    if tof.confidence is not None:
        with atomic_path(root / TOF_CONFIDENCE_FILE) as p, p.open("wb") as fh:
            np.save(fh, tof.confidence)
    mm = np.clip(np.round(tof.depth.astype(np.float64) * _PNG_SCALE), 0, 65535).astype(np.uint16)
    with atomic_path(root / TOF_PNG_FILE) as p:
        Image.fromarray(mm).save(p, format="PNG")
    K = tof.intrinsics
    write_json_atomic(
        root / TOF_CAMERA_FILE,
        {**K.to_dict(), "K": K.K.tolist(), "source": tof.source, "frame_id": tof.frame_id,
         "T_start_tof": np.round(tof.T_start_tof, 12).tolist(), "depth_png_scale": _PNG_SCALE,
         **dict(tof.details)},
    )  # fmt: skip


def read_tof(folder: str | Path) -> TofImage | None:
    """The observation's ToF frame, or None when it has none (both files are needed); errors
    name the file and the problem."""
    root = Path(folder)
    depth_path, camera_path = root / TOF_DEPTH_FILE, root / TOF_CAMERA_FILE
    if not (depth_path.is_file() and camera_path.is_file()):
        return None
    try:
        depth = np.load(depth_path)
    except (OSError, ValueError) as exc:
        raise InputFileError(depth_path, f"not a depth image (.npy): {exc}") from None
    camera = read_json(camera_path)
    try:
        K = Intrinsics.from_dict(camera)
        T_start_tof = np.asarray(camera["T_start_tof"], dtype=np.float64).reshape(4, 4)
    except (KeyError, TypeError, ValueError, ValidationError) as exc:
        raise InputFileError(camera_path, f"needs the ToF intrinsics and T_start_tof ({exc})") from None
    if depth.shape != (K.height, K.width):
        raise InputFileError(
            depth_path, f"is {depth.shape}, but {camera_path.name} says {K.height}×{K.width}"
        )
    confidence_path = root / TOF_CONFIDENCE_FILE
    confidence = np.load(confidence_path) if confidence_path.is_file() else None
    return TofImage(
        depth,
        K,
        T_start_tof,
        confidence,
        str(camera.get("source", "sim")),
        str(camera.get("frame_id", "tof")),
    )
