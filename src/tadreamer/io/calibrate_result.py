"""The calibrate stage's result and its folder form (``calibrate/`` of a run): one writer, one reader.

- ``calibration.json``: the :class:`~tadreamer.calibration_record.Calibration` with the
  calibrated waypoints (:mod:`tadreamer.io.calibration`; every calibration figure lives here);
- ``waypoints.json``: the calibrated waypoints (``start``);
- ``metrics.json``: what the calibration file does not hold: the warnings as typed records
  (``code``, ``message``, ``axis``), the feedback's ``grounding`` verdict, the fields of view
  used, the point counts, and the depth errors against the ToF image (``depth``: MADE/MARDE
  before and after, when the observation has one);
- ``depth_errors.npz``: the depth images behind those errors (``reference``, ``before``, ``after``).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tadreamer.calibration_record import Calibration, CalibrationWarning
from tadreamer.errors import InputFileError, ValidationError
from tadreamer.frames import Frame
from tadreamer.io.atomic import atomic_path, read_json, write_json_atomic
from tadreamer.io.calibration import read_calibration, write_calibration
from tadreamer.io.feedback import Grounding
from tadreamer.io.waypoints import waypoints_to_dict
from tadreamer.types import Waypoints

__all__ = ["CalibrateResult", "DepthImages", "read_calibrate_result", "write_calibrate_result"]

METRICS_FILE = "metrics.json"
DEPTH_FILE = "depth_errors.npz"


@dataclass(frozen=True, eq=False)
class DepthImages:
    """The ToF depth image and the imagined first frame's depth rendered into the ToF camera
    before and after calibration, (H, W) m (0: no depth); the file keeps them as float32."""

    reference: NDArray[np.floating[Any]]
    before: NDArray[np.floating[Any]]
    after: NDArray[np.floating[Any]]


@dataclass(frozen=True, eq=False)
class CalibrateResult:
    """One calibrated candidate: the ``calibration``, the calibrated ``waypoints`` (``start``),
    the fields of view it used (deg; ``camera_hfov_deg`` None when the real camera's was not
    used), the point counts, the depth errors (``depth``: ``before``/``after`` MADE/MARDE and the
    ``reference`` file, with their ``depth_images``; None without a ToF image) and the feedback's
    verdict (``grounding``; None when nothing judged it, as in memory)."""

    calibration: Calibration
    waypoints: Waypoints
    image_hfov_deg: float
    camera_hfov_deg: float | None
    imagined_points: int
    measured_points: int
    depth: Mapping[str, Any] | None = None
    depth_images: DepthImages | None = None
    grounding: Grounding | None = None
    folder: Path | None = field(default=None, compare=False)

    def __post_init__(self) -> None:
        if self.waypoints.frame is not Frame.START:
            raise ValidationError(f"calibrated waypoints must be in 'start', not {self.waypoints.frame}")
        if self.depth is not None:
            object.__setattr__(self, "depth", MappingProxyType(dict(self.depth)))

    @property
    def usable(self) -> bool:
        """The verdict (True when nothing judged the result)."""
        return self.grounding is None or self.grounding.usable

    def metrics(self) -> dict[str, Any]:
        """``metrics.json``'s object."""
        return {
            "frame": Frame.START.value,
            "warnings": [w.to_dict() for w in self.calibration.warnings],
            "grounding": None if self.grounding is None else self.grounding.to_dict(),
            "camera_hfov_deg": self.camera_hfov_deg,
            "image_hfov_deg": self.image_hfov_deg,
            "imagined_points": self.imagined_points,
            "measured_points": self.measured_points,
            **({} if self.depth is None else {"depth": _plain(self.depth)}),
        }


def write_calibrate_result(folder: str | Path, result: CalibrateResult) -> Path:
    """Write the stage's files into ``folder`` (each atomically); returns the folder."""
    root = Path(folder)
    write_calibration(root / "calibration.json", result.calibration, result.waypoints)
    write_json_atomic(root / "waypoints.json", waypoints_to_dict(result.waypoints))
    write_json_atomic(root / METRICS_FILE, result.metrics())
    if result.depth_images is not None:
        d = result.depth_images
        with atomic_path(root / DEPTH_FILE) as npz, npz.open("wb") as fh:
            f32 = np.float32
            np.savez_compressed(
                fh, reference=d.reference.astype(f32), before=d.before.astype(f32), after=d.after.astype(f32)
            )
    return root


def read_calibrate_result(folder: str | Path) -> CalibrateResult:
    """Read back :func:`write_calibrate_result`; errors name the file and the key."""
    root = Path(folder)
    file = read_calibration(root / "calibration.json")
    if file.waypoints is None:
        raise InputFileError(root / "calibration.json", "has no calibrated waypoints")
    path = root / METRICS_FILE
    data = read_json(path)
    try:
        warnings = tuple(CalibrationWarning.from_dict(w) for w in data["warnings"])
        grounding = None if data.get("grounding") is None else Grounding.from_dict(data["grounding"])
        camera = data.get("camera_hfov_deg")
        result = CalibrateResult(
            calibration=file.calibration,
            waypoints=file.waypoints,
            image_hfov_deg=float(data["image_hfov_deg"]),
            camera_hfov_deg=None if camera is None else float(camera),
            imagined_points=int(data["imagined_points"]),
            measured_points=int(data["measured_points"]),
            depth=data.get("depth"),
            depth_images=_read_depth(root / DEPTH_FILE),
            grounding=grounding,
            folder=root,
        )
    except KeyError as exc:
        raise InputFileError(path, f"lacks the key {exc.args[0]!r}") from None
    except (TypeError, ValueError, AttributeError) as exc:
        raise InputFileError(path, f"is malformed: {exc}") from None
    if [str(w) for w in warnings] != [str(w) for w in result.calibration.warnings]:
        raise InputFileError(path, "lists other warnings than calibration.json")
    # the typed warnings (with their axes) replace the calibration file's "code: message" strings
    calibration = _with_warnings(result.calibration, warnings)
    return CalibrateResult(
        calibration,
        result.waypoints,
        result.image_hfov_deg,
        result.camera_hfov_deg,
        result.imagined_points,
        result.measured_points,
        result.depth,
        result.depth_images,
        result.grounding,
        root,
    )


def _with_warnings(calibration: Calibration, warnings: tuple[CalibrationWarning, ...]) -> Calibration:
    import dataclasses

    return dataclasses.replace(calibration, warnings=warnings)


def _read_depth(path: Path) -> DepthImages | None:
    if not path.is_file():
        return None
    try:
        with np.load(path) as data:
            return DepthImages(data["reference"], data["before"], data["after"])
    except (OSError, ValueError, KeyError) as exc:
        raise InputFileError(path, f"is not the depth-error images (.npz): {exc}") from None


def _plain(value: Any) -> Any:
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    return value
