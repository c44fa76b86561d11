"""The calibrate stage as one function over records: a reconstruction's imagined cloud and
waypoints against the measured cloud in, one :class:`~tadreamer.io.calibrate_result.CalibrateResult`
out. No files, no run folder: ``tadreamer run`` stores the result (``calibrate/``), a loop keeps
it in memory. The measured cloud may come prepared (:func:`prepare_measured`, once per
observation) so that candidate after candidate reuses its KD-tree and window.
"""

from __future__ import annotations

import math

import numpy as np

from tadreamer.calibration.api import calibrate
from tadreamer.calibration.correspondences import MeasuredCloud
from tadreamer.calibration.depth_metrics import depth_errors, render_depth
from tadreamer.calibration.options import CalibrationOptions
from tadreamer.calibration_record import Calibration
from tadreamer.frames import FloatArray, invert_transform, transform_points
from tadreamer.io.calibrate_result import CalibrateResult, DepthImages
from tadreamer.io.tof import TOF_DEPTH_FILE, TofImage
from tadreamer.types import PointCloud, Waypoints

__all__ = ["calibrate_candidate"]


def calibrate_candidate(
    imagined: PointCloud,
    waypoints: Waypoints,
    image_hfov: float,
    measured: PointCloud | MeasuredCloud,
    *,
    method: str = "ours",
    camera_hfov: float | None = None,
    options: CalibrationOptions | None = None,
    tof: TofImage | None = None,
) -> CalibrateResult:
    """Calibrate one reconstruction (``start`` frame; ``image_hfov`` and ``camera_hfov`` in rad)
    and its waypoints; with a ToF image, the depth errors of the imagined first frame before and
    after calibration. The result carries no verdict (``grounding`` None): judging it is the
    caller's (the pipeline's geometric feedback)."""
    calibration = calibrate(
        imagined, measured, image_hfov, method=method, camera_hfov=camera_hfov, options=options
    )
    # Depth errors from the first frame's points: that view is the ToF's, so a z-buffer of them
    # has no surface showing through gaps of a nearer one (the fused cloud, thinned, would).
    frame = imagined.attributes.get("frame")
    first = imagined.points if frame is None else imagined.points[np.asarray(frame) == 0]
    images = None if tof is None else _depth_images(first, calibration, tof)
    depth = None
    if images is not None:
        e0, e1 = depth_errors(images.before, images.reference), depth_errors(images.after, images.reference)
        depth = {"before": e0.to_dict(), "after": e1.to_dict(), "reference": TOF_DEPTH_FILE}
    return CalibrateResult(
        calibration=calibration,
        waypoints=calibration.apply_waypoints(waypoints),
        image_hfov_deg=math.degrees(image_hfov),
        camera_hfov_deg=None if camera_hfov is None else math.degrees(camera_hfov),
        imagined_points=len(imagined),
        measured_points=len(measured),
        depth=depth,
        depth_images=images,
    )


def _depth_images(imagined: FloatArray, calibration: Calibration, tof: TofImage) -> DepthImages:
    """The imagined points rendered into the ToF camera before and after calibration."""
    reference = tof.depth.astype(np.float64)
    T_tof_start = invert_transform(tof.T_start_tof)
    before = render_depth(transform_points(T_tof_start, imagined), tof.intrinsics)
    after = render_depth(transform_points(T_tof_start, calibration.apply_points(imagined)), tof.intrinsics)
    return DepthImages(reference, before, after)
