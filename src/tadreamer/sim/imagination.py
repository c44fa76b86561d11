"""Imagination model: a simulated "generated video + reconstruction" of a scenario's route.

Stands in for image-to-video generation followed by Depth Anything 3: frames are rendered along
the ground-truth route through a *distorted copy* of the world (:mod:`tadreamer.sim.distortion`),
and the sampled frames are returned as a :class:`tadreamer.types.Reconstruction` (depth in the
model's own scale, per-frame intrinsics as the model reports them, camera-to-camera-0 poses,
confidence, images) labelled ``source="sim"`` — the same artifacts a real reconstruction
backend returns. The full clip can be written as an MP4 like a real video backend's output.
Fusing the frames into a cloud and taking waypoints is the reconstruct stage's job
(:mod:`tadreamer.reconstruct`), which treats this output like any backend's.

How a distorted world is rendered exactly: the linear part ``A`` of the distortion maps straight
rays to straight rays, so an imagined camera ray ``ĉ + t·d̂`` is cast in the true world as
``A⁻¹ĉ + t·A⁻¹d̂``; its parameter ``t`` is the imagined depth. Per-view depth warps and noise
are applied to those depths afterwards.

Candidate failures (the violations the paper's VLM judge looks for) can be injected, each with a
ground-truth :class:`FailureLabel`: a moving object, a new actor walking in, zoom-only apparent
motion, and a scene cut.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage
from scipy.spatial.transform import Rotation

from tadreamer.errors import ValidationError
from tadreamer.frames import (
    FloatArray,
    invert_transform,
    make_transform,
    rotation_from_yaw,
    transform_points,
)
from tadreamer.sim.camera import CameraConfig, body_pose, camera_pose
from tadreamer.sim.distortion import Distortion, DistortionConfig, movable_groups
from tadreamer.sim.render import shade, to_uint8
from tadreamer.sim.route import interpolate_route
from tadreamer.sim.scenarios import Scenario
from tadreamer.sim.scene import Cylinder, Label, Primitive, Scene
from tadreamer.types import Intrinsics, ModeTimeline, Reconstruction, Waypoints

__all__ = [
    "VIOLATIONS",
    "Failure",
    "FailureLabel",
    "Imagination",
    "ImaginationConfig",
    "parse_failure",
    "simulate_candidate",
]


class Failure(str, Enum):
    """Injectable candidate-video failures (the VLM judge's violation classes)."""

    MOVING_OBJECT = "moving-object"
    NEW_ACTOR = "new-actor"
    ZOOM_ONLY = "zoom-only"
    SCENE_CUT = "scene-cut"

    def __str__(self) -> str:
        return self.value


#: The violation text a judge should report for each failure (cf. the paper's Sec. III-B).
VIOLATIONS: dict[Failure, str] = {
    Failure.MOVING_OBJECT: "unexpected object motion",
    Failure.NEW_ACTOR: "newly introduced actor",
    Failure.ZOOM_ONLY: "zoom-only apparent motion",
    Failure.SCENE_CUT: "scene cut",
}
#: Default onset (s) of each failure on the 5 s timeline.
DEFAULT_ONSET: dict[Failure, float] = {
    Failure.MOVING_OBJECT: 1.0,
    Failure.NEW_ACTOR: 1.5,
    Failure.ZOOM_ONLY: 0.0,
    Failure.SCENE_CUT: 2.5,
}


def parse_failure(value: str | Failure) -> Failure:
    if isinstance(value, Failure):
        return value
    try:
        return Failure(value)
    except ValueError:
        names = ", ".join(f.value for f in Failure)
        raise ValidationError(f"unknown failure {value!r}; expected one of: {names}") from None


@dataclass(frozen=True)
class FailureLabel:
    """Ground truth for one injected failure: what, when (s), which objects, and the violation text."""

    kind: Failure
    start_s: float
    end_s: float
    objects: tuple[str, ...] = ()
    detail: str = ""

    @property
    def violation(self) -> str:
        return VIOLATIONS[self.kind]

    def to_dict(self) -> dict[str, Any]:
        return {
            "kind": self.kind.value,
            "violation": self.violation,
            "start_s": self.start_s,
            "end_s": self.end_s,
            "objects": list(self.objects),
            "detail": self.detail,
        }


@dataclass(frozen=True)
class ImaginationConfig:
    """Clip and sampling settings. The paper generates 5 s clips and samples every 0.5 s."""

    camera: CameraConfig = field(default_factory=CameraConfig)
    duration_s: float = 5.0
    fps: float = 16.0  # frame rate of the written MP4
    sample_interval_s: float = 0.5  # frames handed to the reconstruction
    far: float = 60.0  # imagined depth beyond which a pixel is sky/invalid

    def __post_init__(self) -> None:
        if self.duration_s <= 0 or self.fps <= 0 or self.sample_interval_s <= 0 or self.far <= 0:
            raise ValidationError("imagination duration_s, fps, sample_interval_s and far must be > 0")

    def to_dict(self) -> dict[str, Any]:
        cam = self.camera
        return {
            "camera": {"width": cam.width, "height": cam.height, "hfov_deg": cam.hfov_deg},
            "duration_s": self.duration_s,
            "fps": self.fps,
            "sample_interval_s": self.sample_interval_s,
            "far": self.far,
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> ImaginationConfig:
        """Inverse of :meth:`to_dict` (missing fields take their defaults; unknown ones are refused)."""
        unknown = set(data) - {"camera", "duration_s", "fps", "sample_interval_s", "far"}
        cam = dict(data.get("camera", {}))
        unknown |= {f"camera.{k}" for k in set(cam) - {"width", "height", "hfov_deg"}}
        if unknown:
            raise ValidationError(f"imagination config has unknown fields: {', '.join(sorted(unknown))}")
        defaults = cls()
        camera = CameraConfig(
            int(cam.get("width", defaults.camera.width)),
            int(cam.get("height", defaults.camera.height)),
            float(cam.get("hfov_deg", defaults.camera.hfov_deg)),
        )
        return cls(
            camera=camera,
            **{k: float(data[k]) for k in ("duration_s", "fps", "sample_interval_s", "far") if k in data},
        )

    @property
    def sample_times(self) -> FloatArray:
        return np.arange(0.0, self.duration_s + 1e-9, self.sample_interval_s)

    @property
    def video_times(self) -> FloatArray:
        return np.arange(0.0, self.duration_s + 1e-9, 1.0 / self.fps)


@dataclass(frozen=True, eq=False)
class Imagination:
    """A simulated candidate: its reconstruction, frames, ground truth and labels.

    ``reconstruction``: K sampled frames, as a reconstruction backend returns them.
    ``frames``/``video_times``: the full clip (T, H, W, 3) uint8 when rendered, else None.
    ``true_points`` (K, H, W, 3): the true ``start``-frame point behind each reconstructed pixel
    (NaN where none); ``labels`` (K, H, W) the :class:`~tadreamer.sim.scene.Label` of each pixel's
    surface in the imagined world. ``T_start_cam_true`` (K, 4, 4): true camera poses. ``failures``: injected
    failure labels (empty for a valid video). ``timeline``: the true mode timeline.
    ``route_linear`` (3, 3): the linear map from true camera centres to reported ones before the
    pose noise (``D · A``, :meth:`~tadreamer.sim.distortion.Distortion.route_factor`).
    """

    scenario: str
    seed: int
    reconstruction: Reconstruction
    distortion: Distortion
    failures: tuple[FailureLabel, ...]
    timeline: ModeTimeline
    true_points: FloatArray
    labels: NDArray[np.int32]
    T_start_cam_true: FloatArray
    render_intrinsics: tuple[Intrinsics, ...]
    frames: NDArray[np.uint8] | None = None
    video_times: FloatArray | None = None
    video_path: Path | None = None
    route_linear: FloatArray = field(default_factory=lambda: np.eye(3))

    @property
    def valid(self) -> bool:
        return not self.failures

    def to_dict(self) -> dict[str, Any]:
        """Candidate metadata (the JSON beside a candidate MP4)."""
        rec = self.reconstruction
        return {
            "source": "sim",
            "scenario": self.scenario,
            "seed": self.seed,
            "valid": self.valid,
            "violations": [f.violation for f in self.failures],
            "failures": [f.to_dict() for f in self.failures],
            "timeline": self.timeline.to_dict(),
            "sample_times": rec.times.tolist(),
            "first_frame_hfov_deg": math.degrees(rec.intrinsics[0].hfov),
            "distortion": self.distortion.to_dict(),
            "video": None if self.video_path is None else self.video_path.name,
        }


# --------------------------------------------------------------------------- failures


class _Effect:
    """How one injected failure changes the clip: the camera pose, the zoom, the world at time t."""

    label: FailureLabel

    def body(self, t: float, T_world_body: FloatArray) -> FloatArray:
        return T_world_body

    def zoom(self, t: float) -> float:
        return 1.0

    def scene(self, t: float, scene: Scene) -> Scene:
        return scene


@dataclass
class _ZoomOnly(_Effect):
    """The camera never moves; the focal length grows instead (2.2× by the end)."""

    T_world_start: FloatArray
    onset: float
    duration: float

    def __post_init__(self) -> None:
        self.label = FailureLabel(
            Failure.ZOOM_ONLY,
            self.onset,
            self.duration,
            (),
            "camera stays put while the focal length grows 2.2×",
        )

    def body(self, t: float, T_world_body: FloatArray) -> FloatArray:
        return self.T_world_start

    def zoom(self, t: float) -> float:
        return 1.0 + 1.2 * max(0.0, t - self.onset) / (self.duration - self.onset)


@dataclass
class _SceneCut(_Effect):
    """From the onset the view jumps 2.5 m to the left and turns 0.9 rad."""

    onset: float

    def __post_init__(self) -> None:
        self.label = FailureLabel(
            Failure.SCENE_CUT, self.onset, self.onset, (), "view jumps 2.5 m sideways, turns 52°"
        )

    def body(self, t: float, T_world_body: FloatArray) -> FloatArray:
        if t < self.onset:
            return T_world_body
        return T_world_body @ make_transform(rotation_from_yaw(0.9), [0.0, 2.5, 0.0])


@dataclass
class _MovingObject(_Effect):
    """An object slides sideways (along the start's lateral axis) from the onset on."""

    group: tuple[str, ...]
    direction: FloatArray
    onset: float
    duration: float
    speed: float = 0.7

    def __post_init__(self) -> None:
        self.label = FailureLabel(
            Failure.MOVING_OBJECT,
            self.onset,
            self.duration,
            self.group,
            f"slides sideways at {self.speed} m/s",
        )

    def scene(self, t: float, scene: Scene) -> Scene:
        shift = self.direction * self.speed * max(0.0, t - self.onset)
        for name in self.group:
            scene = scene.moved(name, shift)
        return scene


@dataclass
class _NewActor(_Effect):
    """A person walks across 4 m ahead of where the camera is at the onset, right to left."""

    anchor: FloatArray  # T_world_body at the onset
    onset: float
    duration: float
    speed: float = 1.3

    def __post_init__(self) -> None:
        self.label = FailureLabel(
            Failure.NEW_ACTOR, self.onset, self.duration, ("person",), "a person walks in from the right"
        )

    def scene(self, t: float, scene: Scene) -> Scene:
        if t < self.onset:
            return scene
        R, p = self.anchor[:3, :3], self.anchor[:3, 3]
        xy = p + 4.0 * R[:, 0] + R[:, 1] * (-3.0 + self.speed * (t - self.onset))
        return scene.with_primitives(_person(scene, float(xy[0]), float(xy[1])))


@dataclass(frozen=True)
class _Motion:
    """Camera body poses, focal multipliers and the world, as functions of clip time."""

    route: Waypoints
    effects: tuple[_Effect, ...]
    base_scene: Scene

    def body(self, t: float) -> FloatArray:
        pos, yaw = interpolate_route(self.route, np.array([t]))
        T = body_pose(pos[0], float(yaw[0]))
        for e in self.effects:
            T = e.body(t, T)
        return T

    def zoom(self, t: float) -> float:
        return float(np.prod([e.zoom(t) for e in self.effects])) if self.effects else 1.0

    def scene(self, t: float) -> Scene:
        s = self.base_scene
        for e in self.effects:
            s = e.scene(t, s)
        return s


def _plan_failures(
    scenario: Scenario, base_scene: Scene, failures: Sequence[tuple[Failure, float]], duration: float
) -> _Motion:
    kinds = [k for k, _ in failures]
    if len(set(kinds)) != len(kinds):
        raise ValidationError(f"each failure may be injected once, got {[k.value for k in kinds]}")
    plain = _Motion(scenario.route, (), base_scene)
    lateral = scenario.T_world_start[:3, 1].copy()  # the start's left axis in world
    effects: list[_Effect] = []
    for kind, onset in failures:
        if not 0.0 <= onset < duration:
            raise ValidationError(f"failure {kind.value} onset {onset} s is outside the clip [0, {duration})")
        if kind is Failure.ZOOM_ONLY:
            effects.append(_ZoomOnly(scenario.T_world_start, onset, duration))
        elif kind is Failure.SCENE_CUT:
            effects.append(_SceneCut(onset))
        elif kind is Failure.MOVING_OBJECT:
            effects.append(_MovingObject(_object_in_view(base_scene, scenario), lateral, onset, duration))
        else:
            effects.append(_NewActor(plain.body(onset), onset, duration))
    return _Motion(scenario.route, tuple(effects), base_scene)


def _object_in_view(scene: Scene, scenario: Scenario) -> tuple[str, ...]:
    """The real movable object (or else the target) nearest ahead of the start pose."""
    T_start_world = invert_transform(scenario.T_world_start)
    best, best_d = None, math.inf
    # real objects only (not a hallucinated one), and only those the imagined world still has
    real = [g for g in movable_groups(scenario.scene) if all(n in scene.names for n in g)]
    candidates = [*real, (scenario.target,)]
    for names in candidates:
        p = scene.primitive(names[0])
        centre = np.asarray(getattr(p, "center", (*getattr(p, "center_xy", (0.0, 0.0)), 0.0)), dtype=float)
        local = transform_points(T_start_world, centre[None])[0]
        if local[0] > 1.0 and abs(local[1]) < local[0] and local[0] < best_d:
            best, best_d = names, float(local[0])
    return best if best is not None else (scenario.target,)


def _person(scene: Scene, x: float, y: float) -> list[Primitive]:
    z = float(scene.support_height(np.array([x]), np.array([y]))[0])  # on stairs, boxes or ground
    z = 0.0 if not math.isfinite(z) else z
    return [
        Cylinder(
            name="person/body",
            center_xy=(x, y),
            radius=0.22,
            z0=z,
            z1=z + 1.4,
            label=Label.ACTOR,
            color=(0.2, 0.3, 0.75),
            texture="noise",
        ),
        Cylinder(
            name="person/head",
            center_xy=(x, y),
            radius=0.12,
            z0=z + 1.42,
            z1=z + 1.7,
            label=Label.ACTOR,
            color=(0.85, 0.65, 0.5),
            texture="plain",
        ),
    ]


# --------------------------------------------------------------------------- rendering


@dataclass(frozen=True, eq=False)
class _ImaginedView:
    rgb: NDArray[np.uint8]
    depth: FloatArray  # imagined camera-z, 0 = none
    true_points: FloatArray  # (H, W, 3) start frame, NaN = none
    label: NDArray[np.int32]  # (H, W) Label of the surface seen (in the imagined world)
    T_start_cam: FloatArray  # true pose


def _render_view(
    scene: Scene,
    T_world_start: FloatArray,
    T_world_body: FloatArray,
    K: Intrinsics,
    distortion: Distortion,
    far: float,
) -> _ImaginedView:
    T_start_cam = invert_transform(T_world_start) @ camera_pose(T_world_body)
    R_i, c_i = T_start_cam[:3, :3], T_start_cam[:3, 3]
    A_inv = distortion.linear_inverse
    uu, vv = np.meshgrid(np.arange(K.width, dtype=float), np.arange(K.height, dtype=float))
    d_cam = np.stack([(uu - K.cx) / K.fx, (vv - K.cy) / K.fy, np.ones_like(uu)], axis=-1).reshape(-1, 3)
    d_true_start = d_cam @ (A_inv @ R_i).T  # A⁻¹ · R_i · K⁻¹ ũ
    R_ws, t_ws = T_world_start[:3, :3], T_world_start[:3, 3]
    origins = np.broadcast_to(R_ws @ c_i + t_ws, d_cam.shape).copy()
    dirs = d_true_start @ R_ws.T
    hits = scene.cast(origins, dirs, t_max=far)
    colour, _ = shade(scene, hits, origins, dirs)
    depth = np.where(hits.hit, hits.t, 0.0)
    label = np.where(hits.hit, scene.labels[np.maximum(hits.index, 0)], int(Label.NONE)).astype(np.int32)
    true_points = c_i + np.where(hits.hit, hits.t, np.nan)[:, None] * d_true_start
    shape = (K.height, K.width)
    return _ImaginedView(
        rgb=to_uint8(colour).reshape(*shape, 3),
        depth=depth.reshape(shape),
        true_points=true_points.reshape(*shape, 3),
        label=label.reshape(shape),
        T_start_cam=T_start_cam,
    )


def _smooth_field(
    rng: np.random.Generator, shape: tuple[int, int], cells: tuple[int, int] = (4, 5)
) -> FloatArray:
    """Zero-mean, unit-σ-ish smooth random field (bilinear upsampling of a coarse Gaussian grid)."""
    coarse = rng.standard_normal(cells)
    h, w = shape
    yy, xx = np.mgrid[0:h, 0:w]
    coords = [yy * (cells[0] - 1) / max(h - 1, 1), xx * (cells[1] - 1) / max(w - 1, 1)]
    return ndimage.map_coordinates(coarse, coords, order=1)


def _scaled_intrinsics(K: Intrinsics, factor: float) -> Intrinsics:
    return Intrinsics(K.fx * factor, K.fy * factor, K.cx, K.cy, K.width, K.height)


# --------------------------------------------------------------------------- entry point


def simulate_candidate(
    scenario: Scenario,
    *,
    seed: int = 0,
    distortion: Distortion | DistortionConfig | None = None,
    failures: Sequence[Failure | str | tuple[Failure | str, float]] = (),
    config: ImaginationConfig | None = None,
    render_video: bool = False,
    video_path: str | Path | None = None,
) -> Imagination:
    """Simulate one candidate video of ``scenario`` and its reconstruction.

    ``distortion``: a fixed realisation, a config to draw one from (seeded by ``seed``), or None
    for the default config. ``failures``: kinds (or (kind, onset_s) pairs) to inject.
    ``render_video``/``video_path``: also render every clip frame at ``config.fps`` (and write an
    MP4 there). Deterministic for a given seed.
    """
    cfg = config or ImaginationConfig()
    # 1. Realise the distortion (the only draws from ``seed``) and build the imagined world.
    dist = _realise(distortion, scenario, np.random.default_rng(seed))
    base_scene = dist.edit_scene(scenario.scene)
    motion = _plan_failures(scenario, base_scene, _failure_specs(failures), cfg.duration_s)
    render_at = _Renderer(scenario, motion, dist, cfg)
    # 2. Render the sampled frames and turn them into what a reconstruction model reports.
    times = cfg.sample_times
    views = [render_at(float(t)) for t in times]
    route_linear = np.diag(dist.route_factor()) @ dist.linear
    recon = _reported_reconstruction(views, times, dist, cfg.camera.intrinsics, route_linear)
    # 3. Optionally the whole clip, reusing the sampled frames where the times coincide.
    frames = video_times = None
    path = Path(video_path) if video_path is not None else None
    if render_video or path is not None:
        video_times = cfg.video_times
        frames = _render_clip(render_at, views, times, video_times)
        if path is not None:
            from tadreamer.io.video import write_video

            write_video(path, frames, fps=cfg.fps)
    return Imagination(
        scenario=scenario.name,
        seed=seed,
        reconstruction=recon,
        distortion=dist,
        failures=tuple(e.label for e in motion.effects),
        timeline=scenario.timeline,
        true_points=np.stack([v.true_points for v, _ in views]),
        labels=np.stack([v.label for v, _ in views]),
        T_start_cam_true=np.stack([v.T_start_cam for v, _ in views]),
        render_intrinsics=tuple(K for _, K in views),
        frames=frames,
        video_times=video_times,
        video_path=path,
        route_linear=route_linear,
    )


def _realise(
    distortion: Distortion | DistortionConfig | None, scenario: Scenario, rng: np.random.Generator
) -> Distortion:
    """A fixed realisation as given, else one drawn from the config (default config when None)."""
    if distortion is None or isinstance(distortion, DistortionConfig):
        return Distortion.sample(
            distortion or DistortionConfig(), scenario.scene, rng, scenario.T_world_start
        )
    return distortion


def _failure_specs(
    failures: Sequence[Failure | str | tuple[Failure | str, float]],
) -> list[tuple[Failure, float]]:
    """(kind, onset_s) pairs; a bare kind gets its default onset."""
    specs = []
    for f in failures:
        kind, onset = f if isinstance(f, tuple) else (f, None)
        kind = parse_failure(kind)
        specs.append((kind, DEFAULT_ONSET[kind] if onset is None else float(onset)))
    return specs


@dataclass(frozen=True, eq=False)
class _Renderer:
    """Renders the imagined view at clip time t with the intrinsics the generated frame has."""

    scenario: Scenario
    motion: _Motion
    dist: Distortion
    cfg: ImaginationConfig

    def __call__(self, t: float) -> tuple[_ImaginedView, Intrinsics]:
        factor = self.dist.render_focal_factor(t, self.cfg.duration_s) * self.motion.zoom(t)
        K_r = _scaled_intrinsics(self.cfg.camera.intrinsics, factor)
        view = _render_view(
            self.motion.scene(t),
            self.scenario.T_world_start,
            self.motion.body(t),
            K_r,
            self.dist,
            self.cfg.far,
        )
        return view, K_r


def _reported_reconstruction(
    views: list[tuple[_ImaginedView, Intrinsics]],
    times: FloatArray,
    dist: Distortion,
    K_true: Intrinsics,
    route_linear: FloatArray,
) -> Reconstruction:
    """Depth warps and noise, reported intrinsics and noisy relative poses (frame 0 exact); the
    camera centres are ``route_linear · c`` before the pose noise.

    Draws from ``default_rng(dist.seed)`` in a fixed order: per frame the depth field, the pixel
    noise and (after frame 0) the focal jitter; then per frame ≥ 1 the pose noise.
    """
    noise_rng = np.random.default_rng(dist.seed)
    shape = (K_true.height, K_true.width)
    depth, conf, intr, T_hat = [], [], [], []
    for (view, K_r), t in zip(views, times, strict=True):
        valid = view.depth > 0
        warped = dist.warp_depth(view.depth)
        field_noise = 1.0 + dist.depth_field_noise * _smooth_field(noise_rng, shape)
        pixel_noise = 1.0 + dist.depth_noise * noise_rng.standard_normal(shape)
        d = np.where(valid, warped * np.clip(field_noise * pixel_noise, 0.2, None), 0.0)
        depth.append(d)
        conf.append(np.where(valid, 1.0 / (1.0 + (d / 25.0) ** 2), 0.0))
        tracked = 1.0 + dist.focal_tracking * (K_r.fx / K_true.fx - 1.0)  # share of zoom the model follows
        jitter = 1.0 + dist.focal_jitter * noise_rng.standard_normal() if t > 0 else 1.0
        intr.append(_scaled_intrinsics(K_true, dist.focal_error * tracked * jitter))
        T_hat.append(make_transform(view.T_start_cam[:3, :3], route_linear @ view.T_start_cam[:3, 3]))
    T_start_cam0_hat = T_hat[0]
    T_cam0_cam = np.stack([invert_transform(T_start_cam0_hat) @ T for T in T_hat])
    for i in range(1, len(T_cam0_cam)):
        dist_from_0 = float(np.linalg.norm(T_cam0_cam[i, :3, 3]))
        T_cam0_cam[i, :3, 3] += noise_rng.normal(0.0, dist.pose_translation_noise * dist_from_0, 3)
        rotvec = noise_rng.normal(0.0, math.radians(dist.pose_rotation_noise_deg), 3)
        T_cam0_cam[i, :3, :3] = Rotation.from_rotvec(rotvec).as_matrix() @ T_cam0_cam[i, :3, :3]
    return Reconstruction(
        depth=np.stack(depth).astype(np.float32),
        intrinsics=tuple(intr),
        T_cam0_cam=T_cam0_cam,
        times=times,
        source="sim",
        confidence=np.stack(conf).astype(np.float32),
        images=np.stack([v.rgb for v, _ in views]),
    )


def _render_clip(
    render_at: _Renderer,
    views: list[tuple[_ImaginedView, Intrinsics]],
    times: FloatArray,
    video_times: FloatArray,
) -> NDArray[np.uint8]:
    """Every clip frame (T, H, W, 3); frames at sampled times are the sampled renders."""
    sampled = {round(float(t), 6): v.rgb for (v, _), t in zip(views, times, strict=True)}
    return np.stack(
        [
            sampled[key] if (key := round(float(t), 6)) in sampled else render_at(float(t))[0].rgb
            for t in video_times
        ]
    )
