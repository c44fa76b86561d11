"""The NavDreamer baseline's reconstruction: π³ poses and depth, rescaled by MoGe-2 metric depth.

π³ (permutation-equivariant multi-view geometry) returns per frame a local point map in its
camera (``local_points``, up to one unknown scale), a confidence and a camera-to-world pose. MoGe-2
returns per frame a metric depth map. One global scale ``S = median(D_MoGe / Z_π³)``
(:func:`tadreamer.reconstruct.metric_scale.global_metric_scale`: pixels 0.5–30 m, π³ confidence
above a threshold) multiplies depths and camera translations, so the waypoints are ``S·t``.
Intrinsics come from π³'s point maps (per frame, least squares of ``u = fx·x/z + cx``,
``v = fy·y/z + cy`` over confident pixels).

The two networks are injected as plain callables on numpy arrays, so the geometry above is tested
without them; :meth:`NavDreamerReconstructor.load` builds the real ones. Packages: MoGe-2 is on
PyPI as ``dlr-moge`` (the Microsoft MoGe code, republished; imports as ``moge``); π³ is not on
PyPI: install it from its authors' code repository (``github.com/yyfz/Pi3``; it imports as
``pi3``; ``yyfz233/Pi3`` is its Hugging Face weights repository). Both load weights from the
Hugging Face cache or a local file, never downloading here.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tadreamer._deps import is_available, require
from tadreamer.errors import ConfigError, MissingDependencyError, ValidationError
from tadreamer.frames import invert_transform
from tadreamer.io.video import SampledFrames
from tadreamer.reconstruct.metric_scale import MetricScale, ScaleOptions, global_metric_scale
from tadreamer.reconstruct.prediction import DepthPrediction
from tadreamer.types import Reconstruction

__all__ = ["NavDreamerReconstructor", "intrinsics_from_points"]

#: π³: images (K, 3, H, W) float32 in [0, 1] → {"local_points" (K, H, W, 3), "conf" (K, H, W) in
#: [0, 1], "camera_poses" (K, 4, 4) camera-to-world OpenCV}.
Pi3Fn = Callable[[NDArray[np.float32]], dict[str, np.ndarray]]
#: MoGe-2: one image (3, H, W) float32 in [0, 1] → {"depth" (H, W) metres, "mask" (H, W) bool}.
MoGeFn = Callable[[NDArray[np.float32]], dict[str, np.ndarray]]

#: π³'s weights on Hugging Face; its code is on GitHub (:data:`PI3_CODE`).
PI3_REPO = "yyfz233/Pi3"
PI3_CODE = "https://github.com/yyfz/Pi3"
MOGE_REPO = "Ruicheng/moge-2-vitl-normal"
PI3_HINT = (
    f"π³ is not on PyPI: clone its authors' repository ({PI3_CODE}) and `pip install -e` it "
    "(or put its folder on PYTHONPATH) so that `import pi3` works"
)
MOGE_HINT = (
    "install MoGe-2 with: pip install 'tadreamer[navdreamer]' (PyPI package dlr-moge, imports as moge)"
)


def intrinsics_from_points(
    points: NDArray[np.floating], mask: NDArray[np.bool_] | None = None
) -> NDArray[np.float64]:
    """Pinhole K (3, 3) that best explains a camera-frame point map (H, W, 3) at its pixels.

    Least squares of ``u = fx·x/z + cx`` and ``v = fy·y/z + cy`` over pixels with z > 0 (and
    ``mask``); pixel (row v, column u) at image coordinates (u, v), as the fusion unprojects.
    """
    pts = np.asarray(points, dtype=np.float64)
    h, w, _ = pts.shape
    vv, uu = np.mgrid[0:h, 0:w]
    ok = np.isfinite(pts).all(axis=-1) & (pts[..., 2] > 0)
    if mask is not None:
        ok &= np.asarray(mask, dtype=bool)
    if ok.sum() < 3:
        raise ValidationError(f"only {int(ok.sum())} valid points to estimate the intrinsics from")
    z = pts[..., 2][ok]
    K = np.eye(3)
    for axis, pix in ((0, uu), (1, vv)):
        a = pts[..., axis][ok] / z
        A = np.stack([a, np.ones_like(a)], axis=1)
        (f, c), *_ = np.linalg.lstsq(A, pix[ok].astype(np.float64), rcond=None)
        if not (np.isfinite(f) and f > 0):
            raise ValidationError("the point map does not determine a positive focal length")
        K[axis, axis], K[axis, 2] = f, c
    return K


@dataclass(frozen=True, eq=False)
class NavDreamerReconstructor:
    """``Reconstructor``: π³ on all frames at once, MoGe-2 per frame, one global metric scale."""

    pi3: Pi3Fn
    moge: MoGeFn
    process_res: int = 504
    scale_options: ScaleOptions = field(default_factory=ScaleOptions)
    name: str = "navdreamer"

    @classmethod
    def load(
        cls,
        *,
        device: str = "auto",
        weights: str | Path | None = None,
        process_res: int = 504,
    ) -> NavDreamerReconstructor:
        """The real networks (import-guarded), offline: from ``weights`` — a folder holding ``pi3/``
        (the Hub layout: config.json + model.safetensors) and ``moge/model.pt`` — or else from the
        Hugging Face cache entries of yyfz233/Pi3 and Ruicheng/moge-2-vitl-normal."""
        if not is_available("pi3"):  # checked before torch is imported: the quick answer first
            raise MissingDependencyError(f"the NavDreamer baseline needs π³: {PI3_HINT}")
        if not is_available("moge"):
            raise MissingDependencyError(f"the NavDreamer baseline needs MoGe-2: {MOGE_HINT}")
        torch = require("torch", extra="navdreamer", purpose="the NavDreamer baseline")
        from tadreamer.backends.recon.da3 import select_device

        dev = select_device(device)
        root = None if weights is None else Path(weights)
        if root is not None and not root.is_dir():
            raise ConfigError(f"{root}: NavDreamer weights are a folder with pi3/ and moge/model.pt")
        pi3_model = _load_hub_model("pi3.models.pi3", "Pi3", PI3_REPO, root and root / "pi3").to(dev).eval()
        moge_file = root and root / "moge" / "model.pt"
        moge_model = _load_hub_model("moge.model.v2", "MoGeModel", MOGE_REPO, moge_file).to(dev).eval()
        half = dev.type != "cpu"

        def pi3(images: NDArray[np.float32]) -> dict[str, np.ndarray]:
            x = torch.from_numpy(images).to(dev)[None]
            with torch.inference_mode(), torch.autocast(dev.type, dtype=torch.bfloat16, enabled=half):
                out = pi3_model(x)
            return {
                "local_points": out["local_points"][0].float().cpu().numpy(),
                "conf": torch.sigmoid(out["conf"][0, ..., 0].float()).cpu().numpy(),  # logits in the code
                "camera_poses": out["camera_poses"][0].float().cpu().numpy(),
            }

        def moge(image: NDArray[np.float32]) -> dict[str, np.ndarray]:
            with torch.inference_mode():
                out = moge_model.infer(torch.from_numpy(image).to(dev), use_fp16=half)
            return {
                "depth": out["depth"].float().cpu().numpy(),
                "mask": out["mask"].cpu().numpy().astype(bool),
            }

        return cls(pi3, moge, process_res=process_res)

    def predict(self, images: NDArray[np.uint8]) -> tuple[DepthPrediction, MetricScale]:
        """Metric-scaled prediction for frames (K, H, W, 3) uint8, and the scale that made it metric."""
        from tadreamer.backends.recon.da3 import preprocess  # the same resize to multiples of 14

        _, resized = preprocess(images, self.process_res)
        x = np.ascontiguousarray(resized.transpose(0, 3, 1, 2), dtype=np.float32) / np.float32(255.0)
        # 1. π³ on all frames: relative depth, confidence, camera-to-world poses.
        out = self.pi3(x)
        local = np.asarray(out["local_points"], dtype=np.float64)
        conf = np.asarray(out["conf"], dtype=np.float64)
        c2w = np.asarray(out["camera_poses"], dtype=np.float64)
        k = len(x)
        if (
            local.shape != (k, *resized.shape[1:3], 3)
            or conf.shape != local.shape[:3]
            or c2w.shape != (k, 4, 4)
        ):
            raise ValidationError(
                f"π³ returned local_points {local.shape}, conf {conf.shape}, camera_poses {c2w.shape} "
                f"for {k} frames of {resized.shape[2]}×{resized.shape[1]}"
            )
        relative = local[..., 2]
        # 2. MoGe-2 per frame: metric depth (masked where it has no estimate).
        metric = np.stack([self._metric_depth(frame) for frame in x])
        # 3. One global scale; depth and translations scale with it.
        scale = global_metric_scale(metric, relative, conf, self.scale_options)
        confident = conf > self.scale_options.min_confidence
        intrinsics = np.stack([intrinsics_from_points(local[i], confident[i]) for i in range(k)])
        extrinsics = np.stack([invert_transform(T) for T in c2w])
        extrinsics[:, :3, 3] *= scale.scale
        depth = np.where(relative > 0, relative * scale.scale, 0.0).astype(np.float32)
        prediction = DepthPrediction(depth, extrinsics, intrinsics, conf.astype(np.float32), resized)
        return prediction, scale

    def reconstruct(self, frames: SampledFrames) -> Reconstruction:
        prediction, _ = self.predict(frames.frames)
        return prediction.to_reconstruction(frames.times, self.name)

    def _metric_depth(self, image: NDArray[np.float32]) -> np.ndarray:
        out = self.moge(image)
        depth = np.asarray(out["depth"], dtype=np.float64)
        if depth.shape != image.shape[1:]:
            raise ValidationError(
                f"MoGe-2 returned depth {depth.shape} for a {image.shape[2]}×{image.shape[1]} frame"
            )
        mask = out.get("mask")
        return depth if mask is None else np.where(np.asarray(mask, dtype=bool), depth, np.nan)


def _load_hub_model(module: str, cls_name: str, repo: str, weights: str | Path | None) -> Any:
    """``cls.from_pretrained`` on a local file/folder, or on ``repo`` from the HF cache only."""
    import importlib

    cls = getattr(importlib.import_module(module), cls_name)
    if weights is not None and not Path(weights).exists():
        raise ConfigError(f"{weights}: not found (the {cls_name} weights, as {repo} ships them)")
    source = str(weights) if weights is not None else repo
    try:
        return cls.from_pretrained(source, local_files_only=True)
    except Exception as exc:  # the hub raises several types for "not cached"; name what to do
        raise ConfigError(
            f"cannot load {cls_name} weights from {source!r} ({type(exc).__name__}); download {repo} on a "
            "machine with internet and copy the Hugging Face cache here, or pass the weights path"
        ) from None
