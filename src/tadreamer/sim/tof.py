"""Time-of-flight depth sensor model: the measured metric cloud and depth image.

Per pixel the sensor casts one ray (same pixel convention as the camera, see
:mod:`tadreamer.sim.camera`) and models its return:

- signal ``s = ρ · |cos θ| · (r_ref / r)²`` (ρ: surface reflectance, the luminance of the
  primitive's colour; θ: incidence angle; r: range), confidence ``c = 100 · s / (1 + s)``
  (50 for a white surface facing the sensor at ``r_ref``);
- no return when there is no surface, the range is outside ``[min_range, max_range]``, the
  confidence is below ``min_confidence`` (dark, grazing or far surfaces), or at random with
  probability ``dropout``;
- range noise: ``r̃ = r · (1 + noise_rel · ε₁) + noise_abs · ε₂`` with ε ~ N(0, 1) independent
  per pixel (depth scales with range along a ray, so the same factors apply to the depth).

Every draw comes from the generator passed in, so a measurement is reproducible from its seed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tadreamer.errors import ValidationError
from tadreamer.frames import FloatArray, Frame, invert_transform
from tadreamer.sim.camera import pixel_rays
from tadreamer.sim.scene import Label, Scene
from tadreamer.types import Intrinsics, PointCloud

__all__ = ["ToFConfig", "ToFMeasurement", "measure"]


@dataclass(frozen=True)
class ToFConfig:
    """ToF sensor parameters (defaults: a small indoor/outdoor ToF like a robot's depth module)."""

    width: int = 160
    height: int = 120
    hfov_deg: float = 70.0
    vfov_deg: float = 55.0
    min_range: float = 0.15  # m
    max_range: float = 10.0  # m
    noise_rel: float = 0.01  # σ of the range error as a fraction of the range (1 %)
    noise_abs: float = 0.0  # m, σ of an additional range-independent error
    dropout: float = 0.02  # probability that a valid return is lost at random
    min_confidence: float = 8.0  # returns below this confidence (0–100) are dropped
    reference_range: float = 4.0  # m, r_ref of the signal model

    def __post_init__(self) -> None:
        if self.width < 2 or self.height < 2:
            raise ValidationError(f"ToF resolution must be at least 2×2, got {self.width}×{self.height}")
        for name in ("hfov_deg", "vfov_deg"):
            v = getattr(self, name)
            if not 1.0 <= v <= 170.0:
                raise ValidationError(f"ToF {name} must be in [1, 170] degrees, got {v}")
        if not 0.0 <= self.min_range < self.max_range:
            raise ValidationError(
                f"ToF ranges need 0 <= min_range < max_range, got {self.min_range}, {self.max_range}"
            )
        if self.noise_rel < 0 or self.noise_abs < 0:
            raise ValidationError("ToF noise levels must be >= 0")
        if not 0.0 <= self.dropout < 1.0:
            raise ValidationError(f"ToF dropout must be in [0, 1), got {self.dropout}")
        if not 0.0 <= self.min_confidence < 100.0:
            raise ValidationError(f"ToF min_confidence must be in [0, 100), got {self.min_confidence}")
        if self.reference_range <= 0:
            raise ValidationError("ToF reference_range must be > 0")

    @property
    def intrinsics(self) -> Intrinsics:
        return Intrinsics.from_fov(
            math.radians(self.hfov_deg), self.width, self.height, math.radians(self.vfov_deg)
        )


@dataclass(frozen=True, eq=False)
class ToFMeasurement:
    """One ToF frame (H×W) and the cloud it measured.

    ``depth`` float32 camera-z metres, 0 = no return; ``confidence`` float32 0–100 (0 = no
    return); ``true_depth`` float64 noiseless depth of the surface (0 = none within range);
    ``label`` int32 :class:`Label` per pixel of the surface hit (also where the return dropped);
    ``T_world_sensor`` the sensor pose (OpenCV axes); ``cloud`` the returns in ``world`` with
    attributes ``label`` (int32), ``instance`` (int32 primitive index), ``confidence`` (float32).
    """

    depth: NDArray[np.float32]
    confidence: NDArray[np.float32]
    true_depth: FloatArray
    label: NDArray[np.int32]
    intrinsics: Intrinsics
    T_world_sensor: FloatArray
    cloud: PointCloud

    @property
    def valid(self) -> NDArray[np.bool_]:
        return self.depth > 0

    def cloud_in(self, T_frame_world: ArrayLike, frame: Frame | str) -> PointCloud:
        """The measured cloud mapped into another frame (e.g. ``start`` with T_start_world)."""
        return self.cloud.transformed(T_frame_world, frame)

    def cloud_in_start(self, T_world_start: ArrayLike) -> PointCloud:
        return self.cloud_in(invert_transform(T_world_start), Frame.START)


def _reflectance(scene: Scene) -> FloatArray:
    colours = np.array([p.color for p in scene.primitives], dtype=np.float64)
    return colours @ np.array([0.2126, 0.7152, 0.0722])


def measure(
    scene: Scene,
    T_world_sensor: ArrayLike,
    config: ToFConfig | None = None,
    rng: np.random.Generator | None = None,
) -> ToFMeasurement:
    """Simulate one ToF frame from the sensor pose ``T_world_sensor`` (OpenCV axes)."""
    cfg = config or ToFConfig()
    gen = rng if rng is not None else np.random.default_rng(0)
    K = cfg.intrinsics
    T = np.asarray(T_world_sensor, dtype=np.float64)
    origins, dirs = pixel_rays(K, T)
    hits = scene.cast(origins, dirs, t_max=cfg.max_range * 2.0)
    n = len(dirs)
    ray_len = np.linalg.norm(dirs, axis=1)
    true_range = np.where(hits.hit, hits.t * ray_len, np.inf)
    in_range = hits.hit & (true_range >= cfg.min_range) & (true_range <= cfg.max_range)

    cos_incidence = np.abs(np.einsum("ij,ij->i", hits.normal, dirs)) / ray_len
    rho = _reflectance(scene)[np.maximum(hits.index, 0)]
    with np.errstate(divide="ignore"):
        signal = rho * cos_incidence * (cfg.reference_range / true_range) ** 2
    confidence = np.where(in_range, 100.0 * signal / (1.0 + signal), 0.0)

    eps_rel = gen.standard_normal(n)
    eps_abs = gen.standard_normal(n)
    lost = gen.random(n) < cfg.dropout
    valid = in_range & (confidence >= cfg.min_confidence) & ~lost
    noisy_t = hits.t * (1.0 + cfg.noise_rel * eps_rel) + cfg.noise_abs * eps_abs / ray_len
    valid &= noisy_t > 0
    depth = np.where(valid, noisy_t, 0.0)

    labels = np.where(hits.hit, scene.labels[np.maximum(hits.index, 0)], int(Label.NONE)).astype(np.int32)
    points = origins[valid] + depth[valid, None] * dirs[valid]
    cloud = PointCloud(
        points,
        {
            "label": labels[valid],
            "instance": hits.index[valid].astype(np.int32),
            "confidence": confidence[valid].astype(np.float32),
        },
        Frame.WORLD,
    )
    shape = (K.height, K.width)
    return ToFMeasurement(
        depth=depth.astype(np.float32).reshape(shape),
        confidence=np.where(valid, confidence, 0.0).astype(np.float32).reshape(shape),
        true_depth=np.where(in_range, hits.t, 0.0).reshape(shape),
        label=labels.reshape(shape),
        intrinsics=K,
        T_world_sensor=T,
        cloud=cloud,
    )
