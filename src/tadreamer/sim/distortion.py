"""The imagination error model: how a generated video + monocular reconstruction departs from metric truth.

The paper (Sec. IV-D) names the causes: generated videos have unaligned, time-varying camera
intrinsics and non-linear geometric distortion, so the directly recovered geometry misses the
metric scale by tens of percent. A :class:`Distortion` is one realisation of those errors,
applied in this order by :mod:`tadreamer.sim.imagination`:

1. **Scene edits**: hallucinated objects are added, vanished ones removed.
2. **Linear map** of the world, in ``start`` axes: ``p̂ = diag(scale) · Rᵀ · p`` (per-axis
   anisotropic scale and a small rotation ``R``). Drawn as a global depth scale times per-axis
   factors: forward 1 (depth sets it), lateral within ``planar_anisotropy`` (anisotropy in the
   horizontal plane beyond what the FoV error of step 3 causes, which stage 1's κ models),
   vertical within ``vertical_anisotropy`` (aspect-ratio resizing, squashed heights). The map
   is the exact inverse of the calibration model, so an ideal calibration is
   ``q = R · diag(1/scale) · p̂``. Camera centres move with the
   world (``ĉ = A c``, and step 5); camera orientations do not, so the rotation tilts the imagined world.
3. **Intrinsics**: frames are rendered with a focal length that drifts over the clip
   (``f_r(t) = f · (1 + focal_drift · t/T)``, zoom creep); the reconstruction *reports*
   ``f_e(t) = f · focal_error · (1 + focal_tracking · focal_drift · t/T) · (1 + jitter_t)``.
   ``focal_error ≠ 1`` makes the first frame's hfov wrong (stage 1's κ ≠ 1); the untracked
   part of the drift makes frames disagree about lateral scale (a non-linear merge).
4. **Depth warp** per view: ``d̃ = d_ref · (d̂ / d_ref)^γ`` (γ < 1 compresses the far field),
   times a smooth multiplicative field ``1 + depth_field_noise · F(u, v)`` and white noise
   ``1 + depth_noise · ε`` per pixel.
5. **The route** (the reported camera centres) is tied to the depth by default (``route =
   "tied"``): a reconstruction's depth and poses come from one network, so the route gets the
   same global and per-axis linear error as the depth, ``ĉ = D · A · c`` with ``D = diag(1,
   1/focal_error, 1/focal_error)`` (start axes: the focal error's lateral and vertical factor,
   :meth:`Distortion.route_factor`). The depth warp is neutral at ``d_ref``, so its linear part
   there is the identity; beyond that it is the depth's non-linear residual, like the smooth
   depth field. A calibration that recovers the depth's linear part therefore recovers the
   route's, up to the residuals. ``route = "independent"`` (the ``independent`` preset, the
   model before issue 21) moves the camera centres with ``A`` alone, so the FoV error is an
   error of the depth that the route does not share.
6. **Pose noise** on the reported camera-to-camera-0 transforms (frame 0 exact), independent of
   the depth: drift growing with the distance from camera 0, and rotation jitter.

:class:`DistortionConfig` holds the ranges a realisation is drawn from (seeded). The defaults
aim at what the paper describes, not at what flatters a method; :meth:`Distortion.noiseless`
keeps only the exactly invertible parts (tests recover them exactly).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike
from scipy.spatial.transform import Rotation

from tadreamer.errors import ValidationError
from tadreamer.frames import FloatArray, as_rotation, transform_points
from tadreamer.sim.scene import Box, Cylinder, Label, Primitive, Scene

__all__ = [
    "DISTORTION_PRESETS",
    "Distortion",
    "DistortionConfig",
    "decompose_linear",
    "distortion_preset",
    "fit_linear_map",
    "movable_groups",
]

#: How the reported route relates to the depth's linear error (see the module docstring, step 5).
ROUTE_MODELS = ("tied", "independent")


@dataclass(frozen=True)
class DistortionConfig:
    """Ranges a :class:`Distortion` is drawn from. Ranges ``(lo, hi)`` of positive factors are
    sampled log-uniformly; symmetric magnitudes ``m`` uniformly in ``[−m, m]``."""

    depth_scale: tuple[float, float] = (0.6, 1.6)  # global metric scale of the reconstruction
    planar_anisotropy: float = 0.05  # lateral/forward factor beyond the FoV error, in [1/(1+a), 1+a]
    vertical_anisotropy: float = 0.15  # vertical/forward factor (aspect ratio, squashed height)
    focal_error: tuple[float, float] = (0.8, 1.25)  # reported / true focal length of frame 0
    focal_drift: float = 0.1  # zoom creep over the clip, relative
    focal_tracking: float = 0.5  # share of the zoom creep the reconstruction follows
    focal_jitter: float = 0.01  # σ of per-frame relative focal estimation error
    rotation_deg: float = 3.0  # largest tilt of the imagined world (random axis)
    depth_gamma: tuple[float, float] = (0.88, 1.06)  # exponent of the per-view depth warp
    depth_reference: float = 2.0  # d_ref (imagined metres) where the warp is neutral
    depth_noise: float = 0.01  # σ of per-pixel multiplicative depth noise
    depth_field_noise: float = 0.03  # σ of the smooth per-frame multiplicative depth field
    pose_translation_noise: float = 0.02  # σ per metre of distance from camera 0
    pose_rotation_noise_deg: float = 0.5  # σ of reported camera rotation error
    hallucination_probability: float = 0.5  # chance of one object that is not there
    vanish_probability: float = 0.3  # chance that one real object is missing
    route: str = "tied"  # "tied": the route shares the depth's linear error; "independent": only A

    def __post_init__(self) -> None:
        if self.route not in ROUTE_MODELS:
            raise ValidationError(
                f"distortion route must be one of {', '.join(ROUTE_MODELS)}, got {self.route!r}"
            )
        for name in ("depth_scale", "focal_error", "depth_gamma"):
            lo, hi = getattr(self, name)
            if not 0 < lo <= hi:
                raise ValidationError(f"distortion {name} must be a range 0 < lo <= hi, got ({lo}, {hi})")
        for name in (
            "planar_anisotropy",
            "vertical_anisotropy",
            "focal_drift",
            "focal_jitter",
            "rotation_deg",
            "depth_noise",
            "depth_field_noise",
            "pose_translation_noise",
            "pose_rotation_noise_deg",
        ):
            if getattr(self, name) < 0:
                raise ValidationError(f"distortion {name} must be >= 0, got {getattr(self, name)}")
        for name in ("focal_tracking", "hallucination_probability", "vanish_probability"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValidationError(f"distortion {name} must be in [0, 1], got {getattr(self, name)}")
        if self.depth_reference <= 0:
            raise ValidationError("distortion depth_reference must be > 0")

    def to_dict(self) -> dict[str, Any]:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in self.__dict__.items()}


def _log_uniform(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))


def _spread(rng: np.random.Generator, a: float) -> float:
    """A factor log-uniform in [1/(1+a), 1+a] (1 when a = 0; one draw either way, so streams align)."""
    u = rng.uniform(-1.0, 1.0)
    return float(math.exp(u * math.log1p(a)))


@dataclass(frozen=True, eq=False)
class Distortion:
    """One realisation of the imagination errors (see the module docstring for the model).

    ``scale`` (3,) imagined/true per ``start`` axis; ``rotation`` (3, 3); ``hallucinated``
    primitives added to the imagined world; ``vanished`` primitive names removed; ``seed`` drives
    the per-frame noise draws.
    """

    scale: FloatArray = field(default_factory=lambda: np.ones(3))
    rotation: FloatArray = field(default_factory=lambda: np.eye(3))
    focal_error: float = 1.0
    focal_drift: float = 0.0
    focal_tracking: float = 1.0
    focal_jitter: float = 0.0
    depth_gamma: float = 1.0
    depth_reference: float = 2.0
    depth_noise: float = 0.0
    depth_field_noise: float = 0.0
    pose_translation_noise: float = 0.0
    pose_rotation_noise_deg: float = 0.0
    hallucinated: tuple[Primitive, ...] = ()
    vanished: tuple[str, ...] = ()
    seed: int = 0
    route: str = "tied"

    def __post_init__(self) -> None:
        if self.route not in ROUTE_MODELS:
            raise ValidationError(
                f"distortion route must be one of {', '.join(ROUTE_MODELS)}, got {self.route!r}"
            )
        s = np.asarray(self.scale, dtype=np.float64).reshape(-1)
        if s.shape != (3,) or not np.all(np.isfinite(s)) or np.any(s <= 0):
            raise ValidationError(f"distortion scale must be 3 positive values, got {s.tolist()}")
        object.__setattr__(self, "scale", s)
        object.__setattr__(self, "rotation", as_rotation(self.rotation, "distortion rotation"))
        if self.focal_error <= 0 or self.depth_gamma <= 0 or self.depth_reference <= 0:
            raise ValidationError("distortion focal_error, depth_gamma and depth_reference must be > 0")
        object.__setattr__(self, "hallucinated", tuple(self.hallucinated))
        object.__setattr__(self, "vanished", tuple(self.vanished))

    # ---- construction
    @classmethod
    def identity(cls) -> Distortion:
        """No error at all: the imagined world is the real one, intrinsics are exact."""
        return cls()

    @classmethod
    def sample(
        cls,
        config: DistortionConfig,
        scene: Scene,
        rng: np.random.Generator,
        T_world_start: ArrayLike | None = None,
    ) -> Distortion:
        """Draw a realisation from ``config`` for ``scene`` (objects to add or remove come from it;
        a hallucinated object is placed in the view of the first camera at ``T_world_start``)."""
        global_scale = _log_uniform(rng, *config.depth_scale)
        axes = np.array(
            [1.0, _spread(rng, config.planar_anisotropy), _spread(rng, config.vertical_anisotropy)]
        )
        axis = rng.normal(size=3)
        angle = math.radians(rng.uniform(0.0, config.rotation_deg))
        R = Rotation.from_rotvec(axis / np.linalg.norm(axis) * angle).as_matrix()
        hallucinated: tuple[Primitive, ...] = ()
        if rng.random() < config.hallucination_probability:
            hallucinated = (_hallucinated_object(scene, rng, T_world_start),)
        vanished: tuple[str, ...] = ()
        groups = movable_groups(scene)
        if groups and rng.random() < config.vanish_probability:
            vanished = groups[int(rng.integers(len(groups)))]
        return cls(
            scale=global_scale * axes,
            rotation=R,
            focal_error=_log_uniform(rng, *config.focal_error),
            focal_drift=float(rng.uniform(-config.focal_drift, config.focal_drift)),
            focal_tracking=config.focal_tracking,
            focal_jitter=config.focal_jitter,
            depth_gamma=float(rng.uniform(*config.depth_gamma)),
            depth_reference=config.depth_reference,
            depth_noise=config.depth_noise,
            depth_field_noise=config.depth_field_noise,
            pose_translation_noise=config.pose_translation_noise,
            pose_rotation_noise_deg=config.pose_rotation_noise_deg,
            hallucinated=hallucinated,
            vanished=vanished,
            seed=int(rng.integers(2**31 - 1)),
            route=config.route,
        )

    def noiseless(self) -> Distortion:
        """Same linear map, focal error, drift and depth warp; no random noise (exactly invertible)."""
        return replace(
            self,
            focal_jitter=0.0,
            depth_noise=0.0,
            depth_field_noise=0.0,
            pose_translation_noise=0.0,
            pose_rotation_noise_deg=0.0,
        )

    # ---- the maps
    @property
    def linear(self) -> FloatArray:
        """A = diag(scale) · Rᵀ: true ``start`` points to imagined ones."""
        return np.diag(self.scale) @ self.rotation.T

    @property
    def linear_inverse(self) -> FloatArray:
        """A⁻¹ = R · diag(1/scale): the ideal calibration (imagined → metric)."""
        return self.rotation @ np.diag(1.0 / self.scale)

    def route_factor(self) -> FloatArray:
        """D (3,) along ``start`` axes: the reported route is ``D · A · c`` (step 5 of the module
        docstring). Tied: ``(1, 1/focal_error, 1/focal_error)``, the lateral and vertical factor
        the focal error gives the depth (the warp is neutral at d_ref); ones when the route is
        independent."""
        if self.route == "independent":
            return np.ones(3)
        return np.array([1.0, 1.0 / self.focal_error, 1.0 / self.focal_error])

    def warp_depth(self, depth: ArrayLike) -> FloatArray:
        """d̃ = d_ref · (d / d_ref)^γ (zeros stay zero)."""
        d = np.asarray(depth, dtype=np.float64)
        return np.where(
            d > 0,
            self.depth_reference * (np.maximum(d, 1e-12) / self.depth_reference) ** self.depth_gamma,
            0.0,
        )

    def unwarp_depth(self, warped: ArrayLike) -> FloatArray:
        """Inverse of :meth:`warp_depth`."""
        d = np.asarray(warped, dtype=np.float64)
        return np.where(
            d > 0,
            self.depth_reference * (np.maximum(d, 1e-12) / self.depth_reference) ** (1.0 / self.depth_gamma),
            0.0,
        )

    def render_focal_factor(self, t: float, duration: float) -> float:
        """f_r(t) / f: the zoom creep the generated frames show."""
        return 1.0 + self.focal_drift * (t / duration)

    def reported_focal_factor(self, t: float, duration: float) -> float:
        """f_e(t) / f without the per-frame jitter: what the reconstruction believes."""
        return self.focal_error * (1.0 + self.focal_tracking * self.focal_drift * (t / duration))

    def edit_scene(self, scene: Scene) -> Scene:
        """The imagined copy of the world: vanished objects removed, hallucinated ones added."""
        out = scene.without(self.vanished) if self.vanished else scene
        return out.with_primitives(self.hallucinated) if self.hallucinated else out

    def to_dict(self) -> dict[str, Any]:
        return {
            "scale": self.scale.tolist(),
            "rotation": self.rotation.tolist(),
            "rotation_deg": math.degrees(Rotation.from_matrix(self.rotation).magnitude()),
            "focal_error": self.focal_error,
            "focal_drift": self.focal_drift,
            "focal_tracking": self.focal_tracking,
            "focal_jitter": self.focal_jitter,
            "depth_gamma": self.depth_gamma,
            "depth_reference": self.depth_reference,
            "depth_noise": self.depth_noise,
            "depth_field_noise": self.depth_field_noise,
            "pose_translation_noise": self.pose_translation_noise,
            "pose_rotation_noise_deg": self.pose_rotation_noise_deg,
            "hallucinated": [p.name for p in self.hallucinated],
            "vanished": list(self.vanished),
            "seed": self.seed,
            "route": self.route,
        }


def _linear_only() -> DistortionConfig:
    return DistortionConfig(
        focal_drift=0.0, focal_jitter=0.0, depth_gamma=(1.0, 1.0), depth_noise=0.0, depth_field_noise=0.0,
        pose_translation_noise=0.0, pose_rotation_noise_deg=0.0, hallucination_probability=0.0,
        vanish_probability=0.0,
    )  # fmt: skip


def _no_error() -> DistortionConfig:
    return replace(
        _linear_only(), depth_scale=(1.0, 1.0), planar_anisotropy=0.0, vertical_anisotropy=0.0,
        focal_error=(1.0, 1.0), rotation_deg=0.0,
    )  # fmt: skip


def _paper_magnitude() -> DistortionConfig:
    """The default's error model with the depth scale of the paper's raw Depth Anything 3.

    The paper's Table II has raw DA3 at a mean MADE of 2.45 m and MARDE of 165 %: the recovered
    depth is several times too large, not within 0.6–1.6 as in the default. A log-uniform global
    scale in [1.2, 5] gives a mean |ŝ − 1| of about 1.66 (``(5 − 1.2) / ln(5 / 1.2) − 1``), so
    raw's MARDE lands near the paper's; everything else (anisotropy, tilt, FoV error, warp,
    noise, edits) is the default's.
    """
    return replace(DistortionConfig(), depth_scale=(1.2, 5.0))


def _independent_route() -> DistortionConfig:
    """The default's error model with the route untied from the depth (the model before issue 21):
    the camera centres move with ``A`` only, so the FoV error is an error of
    the depth the route does not share. A stress case for the waypoints."""
    return replace(DistortionConfig(), route="independent")


#: Named distortion settings: the realistic default (route tied to the depth), the same with an
#: independent route, the default at the paper's raw-DA3 depth scale (several times too large),
#: its invertible part only (scale, rotation, focal error: what a perfect linear calibration can
#: remove entirely), and no error at all.
DISTORTION_PRESETS: dict[str, Callable[[], DistortionConfig]] = {
    "default": DistortionConfig,
    "independent": _independent_route,
    "paper": _paper_magnitude,
    "linear": _linear_only,
    "none": _no_error,
}


def distortion_preset(name: str) -> DistortionConfig:
    """The :data:`DISTORTION_PRESETS` entry ``name``; unknown names list the valid ones."""
    try:
        return DISTORTION_PRESETS[name]()
    except KeyError:
        raise ValidationError(
            f"unknown distortion preset {name!r}; expected one of: {', '.join(DISTORTION_PRESETS)}"
        ) from None


def movable_groups(scene: Scene) -> list[tuple[str, ...]]:
    """Objects a video could lose or move: non-ground, non-target boxes/cylinders under 12 m³,
    grouped by name prefix (``tree0/trunk`` and ``tree0/crown`` go together). Walls, stairs and
    barriers are structural and excluded by size or name."""
    structural = ("wall", "facade", "stairs", "barrier", "terrace", "building", "ceiling")
    groups: dict[str, list[str]] = {}
    for p in scene.primitives:
        if p.label in (Label.GROUND, Label.TARGET) or not isinstance(p, Box | Cylinder):
            continue
        root = p.name.split("/")[0]
        if any(word in root for word in structural):
            continue
        groups.setdefault(root, []).append(p.name)
    out = []
    for names in groups.values():
        volume = sum(_volume(scene.primitive(n)) for n in names)
        if volume < 12.0 and not any(scene.primitive(n).label is Label.TARGET for n in names):
            out.append(tuple(names))
    return out


def _volume(p: Primitive) -> float:
    if isinstance(p, Box):
        return float(np.prod(p.size))
    if isinstance(p, Cylinder):
        return math.pi * p.radius**2 * (p.z1 - p.z0)
    return math.inf


def _hallucinated_object(
    scene: Scene, rng: np.random.Generator, T_world_start: ArrayLike | None
) -> Primitive:
    """A box that is not in the world, 2.5–8 m ahead of the start pose inside the camera's view."""
    T = np.eye(4) if T_world_start is None else np.asarray(T_world_start, dtype=np.float64)
    forward = rng.uniform(2.5, 8.0)
    lateral = rng.uniform(-0.45, 0.45) * forward
    x, y, _ = transform_points(T, np.array([[forward, lateral, 0.0]]))[0]
    size = (rng.uniform(0.3, 0.9), rng.uniform(0.3, 1.2), rng.uniform(0.3, 1.0))
    ground = float(scene.ground_height(np.array([x]), np.array([y]))[0])
    ground = 0.0 if not math.isfinite(ground) else ground
    colour = tuple(float(c) for c in rng.uniform(0.2, 0.85, 3))
    return Box(
        name="hallucinated-object",
        center=(float(x), float(y), ground + size[2] / 2),
        size=size,
        yaw=float(rng.uniform(-math.pi, math.pi)),
        color=colour,  # type: ignore[arg-type]
        texture="noise",
    )


def fit_linear_map(true_points: ArrayLike, imagined_points: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """Least-squares affine map ``p̂ ≈ B · p + b`` from corresponding points (N ≥ 4, not coplanar)."""
    p = np.asarray(true_points, dtype=np.float64).reshape(-1, 3)
    q = np.asarray(imagined_points, dtype=np.float64).reshape(-1, 3)
    if len(p) != len(q) or len(p) < 4:
        raise ValidationError(f"need >= 4 corresponding points, got {len(p)} and {len(q)}")
    X = np.hstack([p, np.ones((len(p), 1))])
    sol, *_ = np.linalg.lstsq(X, q, rcond=None)
    return sol[:3].T, sol[3]


def decompose_linear(B: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """Split ``B ≈ diag(scale) · Rᵀ`` into (scale (3,), R (3, 3)): rows of B are scaled rows of Rᵀ.

    Exact when B has that form; otherwise R is the nearest rotation (SVD) to ``(diag(1/scale) B)ᵀ``.
    """
    B = np.asarray(B, dtype=np.float64)
    scale = np.linalg.norm(B, axis=1)
    Rt = B / scale[:, None]
    U, _, Vt = np.linalg.svd(Rt)
    Rt = U @ np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))]) @ Vt
    return scale, Rt.T


def apply_linear(distortion: Distortion, points: ArrayLike) -> FloatArray:
    """p̂ = A · p for (N, 3) true ``start`` points."""
    T = np.eye(4)
    T[:3, :3] = distortion.linear
    return transform_points(T, points)
