"""Seeded synthetic calibration cases with a known answer (for tests and the benchmark).

A scene of planes and boxes (ground, side walls, a far wall, boxes standing on the ground) is
sampled as points twice: once for the imagined cloud, once for the measured one. The measured
sensor sits at the ``start`` origin with a camera-shaped field of view and a limited range and
sees only front surfaces (z-buffer along rays); the imagined cloud covers a wider wedge out to
the far wall, without occlusion (the imagined camera moves through the scene), thinned where the
sensor could never see so that the drawn overlap (the share of the imagined cloud the sensor
sees) is reachable; the sensor range is then set to hit it. Both get
multiplicative depth noise and uniform outliers. The imagined cloud is then distorted by the
inverse of a known calibration ``q = R·diag(s)·p + t``, and the first imagined image's hfov is
set so that κ = s_y/s_x holds exactly (tan(Θ/2) = κ · tan(hfov_img/2)).

This is simulation, not a model's output; it exists to measure the calibration against truth.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from tadreamer.calibration.rays import RayGrid
from tadreamer.calibration.transform import ScaledTransform
from tadreamer.frames import FloatArray
from tadreamer.types import Mode, PointCloud, Waypoints

__all__ = ["SyntheticCase", "make_case", "sample_rectangles", "scene_rectangles"]

#: Rectangles as (origin (3,), edge u (3,), edge v (3,)).
Rectangles = tuple[FloatArray, FloatArray, FloatArray]


@dataclass(frozen=True, eq=False)
class SyntheticCase:
    """One calibration problem with its answer; all clouds in ``start``."""

    seed: int
    imagined: PointCloud
    measured: PointCloud
    truth: ScaledTransform  # maps imagined points onto the metric scene
    image_hfov: float  # rad, of the first imagined image
    camera_hfov: float  # rad, of the measured sensor
    overlap: float  # share of clean imagined points the sensor sees
    waypoints: Waypoints  # imagined waypoints (distorted like the imagined cloud)
    true_waypoints: Waypoints


def make_case(
    seed: int,
    *,
    n_imagined: int = 20000,
    n_measured: int = 10000,
    scale_range: tuple[float, float] = (0.6, 1.8),
    max_rotation_deg: float = 10.0,
    max_translation: float = 0.5,
    depth_noise: float = 0.01,
    outlier_fraction: float = 0.2,
    overlap_range: tuple[float, float] = (0.3, 0.9),
    truth: ScaledTransform | None = None,
    flat: bool = False,
) -> SyntheticCase:
    """Build case ``seed``; ``flat=True`` keeps only the ground plane (a degenerate scene)."""
    rng = np.random.default_rng(seed)
    height = rng.uniform(0.4, 1.2)
    far = rng.uniform(12.0, 16.0)
    half_width = rng.uniform(3.0, 6.0)
    rects = scene_rectangles(rng, height, far, half_width, flat=flat)
    theta = math.radians(rng.uniform(60.0, 90.0))
    vfov = 0.75 * theta

    dense = sample_rectangles(rects, 4 * n_imagined, rng)
    zbuffer_grid = RayGrid.from_degrees(0.3)
    zbuffer = zbuffer_grid.nearest_range_image(dense)

    def seen(points: FloatArray, reach: float) -> np.ndarray:
        nearest, rng_ = zbuffer_grid.lookup(zbuffer, points)
        return _in_frustum(points, theta, vfov) & (rng_ <= reach) & (rng_ <= nearest * 1.03 + 0.05)

    clean = sample_rectangles(rects, 3 * n_imagined, rng)
    clean = clean[_in_imagined_wedge(clean, theta)]
    target = rng.uniform(*overlap_range)
    # thin out what the sensor could never see (out of view, occluded) so the target is reachable
    hidden = ~seen(clean, math.inf)
    n_seen, n_hidden = int((~hidden).sum()), int(hidden.sum())
    keep_hidden = min(1.0, n_seen * (1.0 / min(target + 0.05, 1.0) - 1.0) / max(n_hidden, 1))
    clean = clean[~hidden | (rng.random(len(clean)) < keep_hidden)]
    reach = _reach_for_overlap(clean, seen, target)
    overlap = float(np.mean(seen(clean, reach)))

    imagined_clean = clean[rng.choice(len(clean), size=min(len(clean), n_imagined), replace=False)]
    measured_clean = sample_rectangles(rects, 6 * n_measured, rng)
    measured_clean = measured_clean[seen(measured_clean, reach)]
    n_meas_inliers = round(n_measured * (1 - outlier_fraction))
    n_img_inliers = round(n_imagined * (1 - outlier_fraction))
    measured_clean = measured_clean[
        rng.choice(len(measured_clean), size=min(len(measured_clean), n_meas_inliers), replace=False)
    ]
    imagined_clean = imagined_clean[: min(len(imagined_clean), n_img_inliers)]

    measured = _mix(
        _depth_noise(measured_clean, depth_noise, rng),
        _frustum_outliers(n_measured - len(measured_clean), theta, vfov, reach, rng),
        rng,
    )
    imagined_metric = _mix(
        _depth_noise(imagined_clean, depth_noise, rng),
        _box_outliers(imagined_clean, n_imagined - len(imagined_clean), rng),
        rng,
    )

    if truth is None:
        truth = _random_truth(rng, scale_range, max_rotation_deg, max_translation)
    imagined = _inverse_apply(truth, imagined_metric)
    kappa = truth.scale[1] / truth.scale[0]
    image_hfov = 2.0 * math.atan(math.tan(theta / 2.0) / kappa)

    true_waypoints = _route(far, height)
    waypoints = true_waypoints.with_positions(_inverse_apply(truth, true_waypoints.positions))
    return SyntheticCase(
        seed,
        PointCloud(imagined),
        PointCloud(measured),
        truth,
        image_hfov,
        theta,
        overlap,
        waypoints,
        true_waypoints,
    )


def scene_rectangles(
    rng: np.random.Generator, height: float, far: float, half_width: float, *, flat: bool = False
) -> Rectangles:
    """Ground, walls and 8–16 boxes (top and four sides; half within 6 m) as rectangles, metres, ``start``."""
    z0 = -height
    origins = [np.array([-1.0, -half_width - 1.0, z0])]
    us = [np.array([far + 2.0, 0.0, 0.0])]
    vs = [np.array([0.0, 2 * half_width + 2.0, 0.0])]
    if not flat:
        wall = 3.0
        for y in (-half_width, half_width):
            origins.append(np.array([0.0, y, z0]))
            us.append(np.array([far, 0.0, 0.0]))
            vs.append(np.array([0.0, 0.0, wall]))
        origins.append(np.array([far, -half_width, z0]))
        us.append(np.array([0.0, 2 * half_width, 0.0]))
        vs.append(np.array([0.0, 0.0, wall]))
        n_boxes = int(rng.integers(8, 17))
        for i in range(n_boxes):
            size = rng.uniform(0.3, 1.5, 3)
            x_max = 6.0 if i < n_boxes // 2 else far - 1.0  # half of them near the sensor
            centre = np.array([rng.uniform(1.0, x_max), rng.uniform(-half_width + 0.8, half_width - 0.8)])
            yaw = rng.uniform(0.0, math.pi)
            ex = np.array([math.cos(yaw), math.sin(yaw), 0.0]) * size[0]
            ey = np.array([-math.sin(yaw), math.cos(yaw), 0.0]) * size[1]
            ez = np.array([0.0, 0.0, size[2]])
            base = np.array([centre[0], centre[1], z0]) - 0.5 * ex - 0.5 * ey
            for o, u, v in (
                (base + ez, ex, ey),
                (base, ex, ez),
                (base + ey, ex, ez),
                (base, ey, ez),
                (base + ex, ey, ez),
            ):
                origins.append(o)
                us.append(u)
                vs.append(v)
    return np.array(origins), np.array(us), np.array(vs)


def sample_rectangles(rects: Rectangles, n: int, rng: np.random.Generator) -> FloatArray:
    """n points uniform by area over the rectangles."""
    origins, us, vs = rects
    areas = np.linalg.norm(np.cross(us, vs), axis=1)
    which = rng.choice(len(areas), size=n, p=areas / areas.sum())
    a, b = rng.random((2, n, 1))
    return origins[which] + a * us[which] + b * vs[which]


def _in_frustum(points: FloatArray, hfov: float, vfov: float) -> np.ndarray:
    x = points[:, 0]
    ahead = x > 1e-3
    safe = np.where(ahead, x, 1.0)
    return (
        ahead
        & (np.abs(points[:, 1] / safe) <= math.tan(hfov / 2))
        & (np.abs(points[:, 2] / safe) <= math.tan(vfov / 2))
    )


def _in_imagined_wedge(points: FloatArray, theta: float) -> np.ndarray:
    x = points[:, 0]
    return (x > 0.2) & (np.abs(points[:, 1]) <= x * math.tan(theta / 2 + math.radians(10.0)) + 1.0)


def _reach_for_overlap(clean: FloatArray, seen, target: float) -> float:
    lo, hi = 0.5, 25.0
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        if np.mean(seen(clean, mid)) < target:
            lo = mid
        else:
            hi = mid
    return hi


def _depth_noise(points: FloatArray, sigma: float, rng: np.random.Generator) -> FloatArray:
    return points * (1.0 + sigma * rng.standard_normal((len(points), 1)))


def _frustum_outliers(n: int, hfov: float, vfov: float, reach: float, rng: np.random.Generator) -> FloatArray:
    """Sensor outliers lie on the sensor's own rays (flying pixels, multipath): in its FoV, any range."""
    n = max(0, n)
    tan_h = rng.uniform(-1.0, 1.0, n) * math.tan(hfov / 2)
    tan_v = rng.uniform(-1.0, 1.0, n) * math.tan(vfov / 2)
    rays = np.stack([np.ones(n), tan_h, tan_v], axis=1)
    rays /= np.linalg.norm(rays, axis=1, keepdims=True)
    return rays * rng.uniform(0.3, reach, (n, 1))


def _box_outliers(points: FloatArray, n: int, rng: np.random.Generator) -> FloatArray:
    """Reconstruction floaters: uniform in the cloud's bounding box."""
    lo, hi = points.min(axis=0), points.max(axis=0)
    return rng.uniform(lo, hi, (max(0, n), 3))


def _mix(points: FloatArray, outliers: FloatArray, rng: np.random.Generator) -> FloatArray:
    mixed = np.concatenate([points, outliers])
    return mixed[rng.permutation(len(mixed))]


def _random_truth(
    rng: np.random.Generator,
    scale_range: tuple[float, float],
    max_rotation_deg: float,
    max_translation: float,
) -> ScaledTransform:
    scale = rng.uniform(*scale_range, 3)
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    angle = math.radians(rng.uniform(0.0, max_rotation_deg))
    direction = rng.normal(size=3)
    direction /= np.linalg.norm(direction)
    translation = direction * rng.uniform(0.0, max_translation)
    return ScaledTransform(scale, Rotation.from_rotvec(axis * angle).as_matrix(), translation)


def _inverse_apply(truth: ScaledTransform, points: FloatArray) -> FloatArray:
    return ((points - truth.translation) @ truth.rotation) / truth.scale


def _route(far: float, height: float) -> Waypoints:
    t = np.arange(0.0, 5.01, 0.5)
    x = np.linspace(0.0, 0.6 * far, len(t))
    y = 0.8 * np.sin(np.linspace(0.0, math.pi, len(t)))
    z = np.where(t > 3.0, 1.0, 0.0)
    modes = [Mode.AIR if ti > 3.0 else Mode.GROUND for ti in t]
    yaw = np.arctan2(np.gradient(y), np.gradient(x))
    return Waypoints.from_arrays("start", t, np.stack([x, y, z], axis=1), yaw, modes)
