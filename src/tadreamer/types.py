"""Artifacts shared by all stages. Immutable records; construction validates shapes and finiteness.

Every spatial artifact says which frame it is expressed in (see :mod:`tadreamer.frames`).
Arrays are float64 metres unless a field says otherwise.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from enum import Enum
from types import MappingProxyType
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tadreamer.errors import ValidationError
from tadreamer.frames import (
    FloatArray,
    Frame,
    as_points,
    as_rotation,
    as_transform,
    invert_transform,
    make_transform,
    parse_frame,
    transform_points,
)

__all__ = [
    "Event",
    "Intrinsics",
    "Mode",
    "ModeTimeline",
    "PointCloud",
    "Pose",
    "Reconstruction",
    "Trajectory",
    "TrajectorySample",
    "Waypoint",
    "Waypoints",
]


# --------------------------------------------------------------------------- point clouds


@dataclass(frozen=True, eq=False)
class PointCloud:
    """N points (N×3 float64, metres) with optional per-point attributes, in one frame.

    Conventional attribute names: ``rgb`` (N×3 uint8), ``intensity`` (N,), ``confidence`` (N,),
    ``normal`` (N×3), ``label`` (N,) int. Any other name is kept and round-tripped by the I/O layer.
    Every attribute's first dimension is N.
    """

    points: FloatArray
    attributes: Mapping[str, np.ndarray] = field(default_factory=dict)
    frame: Frame = Frame.START

    def __post_init__(self) -> None:
        pts = np.asarray(self.points, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 3:
            raise ValidationError(f"point cloud points must have shape (N, 3), but got {pts.shape}")
        pts = as_points(pts, "point cloud points") if len(pts) else pts.reshape(0, 3)
        attrs: dict[str, np.ndarray] = {}
        for name, value in dict(self.attributes).items():
            arr = np.asarray(value)
            if arr.ndim == 0 or arr.shape[0] != len(pts):
                raise ValidationError(
                    f"point cloud attribute {name!r} must have {len(pts)} rows, but got shape {arr.shape}"
                )
            if arr.dtype.kind == "f" and not np.all(np.isfinite(arr)):
                raise ValidationError(f"point cloud attribute {name!r} contains non-finite values")
            arr.setflags(write=False)
            attrs[name] = arr
        pts.setflags(write=False)
        object.__setattr__(self, "points", pts)
        object.__setattr__(self, "attributes", MappingProxyType(attrs))
        object.__setattr__(self, "frame", parse_frame(self.frame))

    def __len__(self) -> int:
        return int(self.points.shape[0])

    def __repr__(self) -> str:
        names = ", ".join(sorted(self.attributes)) or "none"
        return f"PointCloud({len(self)} points, frame={self.frame.value}, attributes: {names})"

    @property
    def rgb(self) -> NDArray[np.uint8] | None:
        return self.attributes.get("rgb")

    def attribute(self, name: str) -> np.ndarray | None:
        return self.attributes.get(name)

    def select(self, index: ArrayLike) -> PointCloud:
        """Subset by boolean mask or integer index; attributes follow the points."""
        idx = np.asarray(index)
        return PointCloud(self.points[idx], {k: v[idx] for k, v in self.attributes.items()}, self.frame)

    def transformed(self, T_new_old: ArrayLike, frame: Frame | str | None = None) -> PointCloud:
        """Points mapped by a rigid 4×4 transform; ``normal`` rotates with them."""
        T = np.asarray(T_new_old, dtype=np.float64)
        attrs = dict(self.attributes)
        if "normal" in attrs:
            attrs["normal"] = np.asarray(attrs["normal"], dtype=np.float64) @ T[:3, :3].T
        return PointCloud(transform_points(T, self.points), attrs, self.frame if frame is None else frame)

    def with_points(self, points: ArrayLike, frame: Frame | str | None = None) -> PointCloud:
        """Same attributes, new coordinates (e.g. after a non-rigid calibration)."""
        return PointCloud(points, dict(self.attributes), self.frame if frame is None else frame)

    @staticmethod
    def concatenate(clouds: Sequence[PointCloud]) -> PointCloud:
        """Stack clouds of one frame; keeps the attributes that all of them have."""
        if not clouds:
            raise ValidationError("cannot concatenate an empty list of point clouds")
        frames = {c.frame for c in clouds}
        if len(frames) != 1:
            raise ValidationError(
                f"cannot concatenate clouds in different frames: {sorted(map(str, frames))}"
            )
        common = set(clouds[0].attributes)
        for c in clouds[1:]:
            common &= set(c.attributes)
        return PointCloud(
            np.concatenate([c.points for c in clouds]),
            {k: np.concatenate([c.attributes[k] for c in clouds]) for k in sorted(common)},
            clouds[0].frame,
        )


# --------------------------------------------------------------------------- cameras and poses


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics in pixels for a ``width``×``height`` image (OpenCV convention).

    ``distortion`` holds the coefficients of ``distortion_model`` (e.g. "plumb_bob":
    k1 k2 p1 p2 k3) when the source provided them; the pinhole model ignores them.
    """

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int
    distortion_model: str = ""
    distortion: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        for name in ("fx", "fy", "cx", "cy"):
            v = float(getattr(self, name))
            if not math.isfinite(v):
                raise ValidationError(f"intrinsics {name} must be finite, but got {v}")
            object.__setattr__(self, name, v)
        if self.fx <= 0 or self.fy <= 0:
            raise ValidationError(f"focal lengths must be > 0, but got fx={self.fx}, fy={self.fy}")
        w, h = int(self.width), int(self.height)
        if w <= 0 or h <= 0 or w != self.width or h != self.height:
            raise ValidationError(f"image size must be positive integers, but got {self.width}×{self.height}")
        object.__setattr__(self, "width", w)
        object.__setattr__(self, "height", h)
        object.__setattr__(self, "distortion", tuple(float(d) for d in self.distortion))

    @classmethod
    def from_fov(cls, hfov: float, width: int, height: int, vfov: float | None = None) -> Intrinsics:
        """Centred pinhole with horizontal FoV ``hfov`` (rad); square pixels unless ``vfov`` given."""
        if not 0 < hfov < math.pi:
            raise ValidationError(f"hfov must be in (0, π) rad, but got {hfov}")
        fx = width / (2.0 * math.tan(hfov / 2.0))
        fy = fx if vfov is None else height / (2.0 * math.tan(vfov / 2.0))
        return cls(fx, fy, width / 2.0, height / 2.0, width, height)

    @property
    def K(self) -> FloatArray:
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def hfov(self) -> float:
        """Horizontal field of view (rad) of the full image width."""
        return 2.0 * math.atan(self.width / (2.0 * self.fx))

    @property
    def vfov(self) -> float:
        """Vertical field of view (rad) of the full image height."""
        return 2.0 * math.atan(self.height / (2.0 * self.fy))

    def scaled(self, width: int, height: int) -> Intrinsics:
        """The same camera for an image resized to ``width``×``height``."""
        sx, sy = width / self.width, height / self.height
        return Intrinsics(
            self.fx * sx,
            self.fy * sy,
            self.cx * sx,
            self.cy * sy,
            width,
            height,
            self.distortion_model,
            self.distortion,
        )

    def to_dict(self) -> dict[str, Any]:
        return {
            "fx": self.fx,
            "fy": self.fy,
            "cx": self.cx,
            "cy": self.cy,
            "width": self.width,
            "height": self.height,
            "hfov_deg": math.degrees(self.hfov),
            "vfov_deg": math.degrees(self.vfov),
            "distortion_model": self.distortion_model,
            "distortion": list(self.distortion),
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Intrinsics:
        try:
            return cls(
                float(data["fx"]),
                float(data["fy"]),
                float(data["cx"]),
                float(data["cy"]),
                int(data["width"]),
                int(data["height"]),
                str(data.get("distortion_model", "")),
                tuple(data.get("distortion", ())),
            )
        except KeyError as exc:
            raise ValidationError(f"intrinsics are missing the key {exc.args[0]!r}") from None


@dataclass(frozen=True, eq=False)
class Pose:
    """A rigid transform ``T_parent_child``: maps child-frame points into the parent frame."""

    rotation: FloatArray
    translation: FloatArray

    def __post_init__(self) -> None:
        R = as_rotation(self.rotation, "pose rotation")
        t = np.asarray(self.translation, dtype=np.float64).reshape(-1)
        if t.shape != (3,) or not np.all(np.isfinite(t)):
            raise ValidationError(f"pose translation must be 3 finite values, but got {t.tolist()}")
        R.setflags(write=False)
        t.setflags(write=False)
        object.__setattr__(self, "rotation", R)
        object.__setattr__(self, "translation", t)

    @classmethod
    def identity(cls) -> Pose:
        return cls(np.eye(3), np.zeros(3))

    @classmethod
    def from_matrix(cls, T: ArrayLike) -> Pose:
        T = np.asarray(T, dtype=np.float64)
        if T.shape != (4, 4):
            raise ValidationError(f"pose matrix must have shape (4, 4), but got {T.shape}")
        return cls(T[:3, :3], T[:3, 3])

    @property
    def matrix(self) -> FloatArray:
        return make_transform(self.rotation, self.translation)

    def inverse(self) -> Pose:
        return Pose.from_matrix(invert_transform(self.matrix))

    def __matmul__(self, other: Pose) -> Pose:
        """Composition: ``T_a_b @ T_b_c = T_a_c``."""
        return Pose(self.rotation @ other.rotation, self.rotation @ other.translation + self.translation)

    def apply(self, points: ArrayLike) -> FloatArray:
        """Map (N, 3) child-frame points into the parent frame."""
        return np.asarray(points, dtype=np.float64) @ self.rotation.T + self.translation

    def __repr__(self) -> str:
        return f"Pose(t={np.round(self.translation, 4).tolist()}, R={np.round(self.rotation, 4).tolist()})"


# --------------------------------------------------------------------------- modes and waypoints


class Mode(str, Enum):
    """Locomotion mode of a bimodal robot."""

    GROUND = "ground"
    AIR = "air"

    def __str__(self) -> str:
        return self.value


class Event(str, Enum):
    """Discrete mode-change events on a trajectory."""

    TAKEOFF = "takeoff"
    LAND = "land"

    def __str__(self) -> str:
        return self.value


def parse_mode(value: str | Mode) -> Mode:
    if isinstance(value, Mode):
        return value
    try:
        return Mode(value)
    except ValueError:
        raise ValidationError(f"unknown mode {value!r}; expected 'ground' or 'air'") from None


@dataclass(frozen=True, eq=False)
class Waypoint:
    """A reference waypoint: time ``t`` (s on the video timeline), position (m), yaw (rad or None).

    ``uncertainty_m``: a calibrated waypoint's stated bound, the radius (m) of a ball around
    ``position`` that holds the true position with 95 % probability (None: no bound stated)."""

    t: float
    position: FloatArray
    yaw: float | None = None
    mode: Mode = Mode.GROUND
    uncertainty_m: float | None = None

    def __post_init__(self) -> None:
        t = float(self.t)
        if not math.isfinite(t):
            raise ValidationError(f"waypoint time must be finite, but got {self.t}")
        pos = np.asarray(self.position, dtype=np.float64).reshape(-1)
        if pos.shape != (3,) or not np.all(np.isfinite(pos)):
            raise ValidationError(f"waypoint position must be 3 finite values, but got {pos.tolist()}")
        pos.setflags(write=False)
        yaw = None if self.yaw is None else float(self.yaw)
        if yaw is not None and not math.isfinite(yaw):
            raise ValidationError(f"waypoint yaw must be finite or null, but got {self.yaw}")
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "position", pos)
        object.__setattr__(self, "yaw", yaw)
        object.__setattr__(self, "mode", parse_mode(self.mode))
        if self.uncertainty_m is not None:
            u = self.uncertainty_m
            if isinstance(u, bool) or not isinstance(u, int | float) or not math.isfinite(u) or u < 0:
                raise ValidationError(f"waypoint uncertainty_m must be a finite number >= 0, but got {u!r}")
            object.__setattr__(self, "uncertainty_m", float(u))

    def __repr__(self) -> str:
        yaw = "None" if self.yaw is None else f"{self.yaw:.3f}"
        pos = np.round(self.position, 3).tolist()
        bound = "" if self.uncertainty_m is None else f", uncertainty_m={self.uncertainty_m:.3f}"
        return f"Waypoint(t={self.t:.3f}, position={pos}, yaw={yaw}, mode={self.mode.value}{bound})"


@dataclass(frozen=True, eq=False)
class Waypoints:
    """An ordered waypoint sequence in one frame (times non-decreasing)."""

    frame: Frame
    items: tuple[Waypoint, ...]

    def __post_init__(self) -> None:
        object.__setattr__(self, "frame", parse_frame(self.frame))
        items = tuple(self.items)
        for i, w in enumerate(items):
            if not isinstance(w, Waypoint):
                raise ValidationError(f"waypoint {i} is a {type(w).__name__}, not a Waypoint")
        times = np.array([w.t for w in items])
        if len(times) > 1 and np.any(np.diff(times) < 0):
            i = int(np.argmax(np.diff(times) < 0))
            raise ValidationError(
                f"waypoint times must be non-decreasing, but waypoint {i + 1} (t={times[i + 1]}) "
                f"comes after t={times[i]}"
            )
        object.__setattr__(self, "items", items)

    @classmethod
    def from_arrays(
        cls,
        frame: Frame | str,
        times: ArrayLike,
        positions: ArrayLike,
        yaws: ArrayLike | None = None,
        modes: Sequence[Mode | str] | None = None,
        uncertainties: ArrayLike | None = None,
    ) -> Waypoints:
        """Build from arrays; NaN yaw means "no yaw reference", NaN uncertainty "no bound stated"."""
        t = np.asarray(times, dtype=np.float64).reshape(-1)
        p = as_points(positions, "waypoint positions") if len(t) else np.zeros((0, 3))
        if len(p) != len(t):
            raise ValidationError(f"{len(t)} waypoint times but {len(p)} positions")
        y = np.full(len(t), np.nan) if yaws is None else np.asarray(yaws, dtype=np.float64).reshape(-1)
        m = [Mode.GROUND] * len(t) if modes is None else list(modes)
        u = (
            np.full(len(t), np.nan)
            if uncertainties is None
            else np.asarray(uncertainties, dtype=np.float64).reshape(-1)
        )
        if len(y) != len(t) or len(m) != len(t) or len(u) != len(t):
            raise ValidationError(
                f"{len(t)} waypoint times but {len(y)} yaws, {len(m)} modes and {len(u)} uncertainties"
            )
        items = tuple(
            Waypoint(
                float(ti),
                pi,
                None if np.isnan(yi) else float(yi),
                parse_mode(mi),
                None if np.isnan(ui) else float(ui),
            )
            for ti, pi, yi, mi, ui in zip(t, p, y, m, u, strict=True)
        )
        return cls(parse_frame(frame), items)

    def __len__(self) -> int:
        return len(self.items)

    def __iter__(self) -> Iterator[Waypoint]:
        return iter(self.items)

    def __getitem__(self, i: int) -> Waypoint:
        return self.items[i]

    @property
    def times(self) -> FloatArray:
        return np.array([w.t for w in self.items], dtype=np.float64)

    @property
    def positions(self) -> FloatArray:
        if not self.items:
            return np.zeros((0, 3))
        return np.stack([w.position for w in self.items])

    @property
    def yaws(self) -> FloatArray:
        """Yaw per waypoint, NaN where the waypoint has none."""
        return np.array([np.nan if w.yaw is None else w.yaw for w in self.items], dtype=np.float64)

    @property
    def modes(self) -> tuple[Mode, ...]:
        return tuple(w.mode for w in self.items)

    @property
    def uncertainties(self) -> FloatArray:
        """Each waypoint's ``uncertainty_m`` (95 % radius, m), NaN where none is stated."""
        return np.array(
            [np.nan if w.uncertainty_m is None else w.uncertainty_m for w in self.items], dtype=np.float64
        )

    def with_positions(
        self,
        positions: ArrayLike,
        frame: Frame | str | None = None,
        yaws: ArrayLike | None = None,
        uncertainties: ArrayLike | None = None,
    ) -> Waypoints:
        """Same times and modes, new positions (and optionally yaws, bounds and frame); the bounds
        are kept unless given (a rigid move keeps a radius)."""
        return Waypoints.from_arrays(
            self.frame if frame is None else frame,
            self.times,
            positions,
            self.yaws if yaws is None else yaws,
            self.modes,
            self.uncertainties if uncertainties is None else uncertainties,
        )

    def transformed(self, T_new_old: ArrayLike, frame: Frame | str | None = None) -> Waypoints:
        """Waypoints moved by a rigid 4×4 transform (``p_new = T_new_old · p_old``), as
        :meth:`PointCloud.transformed` moves a cloud; times and modes are kept.

        A yaw follows its heading: the new yaw is the direction of ``R · [cos ψ, sin ψ, 0]``
        projected on the new x-y plane. It becomes None (no reference) when that heading is
        vertical in the new frame; waypoints without a yaw keep none.
        """
        T = as_transform(T_new_old, "waypoint transform")
        yaws = self.yaws
        heading = np.stack([np.cos(yaws), np.sin(yaws), np.zeros_like(yaws)], axis=1)
        mapped = np.nan_to_num(heading) @ T[:3, :3].T
        level = np.hypot(mapped[:, 0], mapped[:, 1]) > 1e-9
        new_yaws = np.where(np.isnan(yaws) | ~level, np.nan, np.arctan2(mapped[:, 1], mapped[:, 0]))
        return self.with_positions(transform_points(T, self.positions), frame, new_yaws)


@dataclass(frozen=True)
class ModeTimeline:
    """Airborne intervals on a video timeline: ``[(takeoff_s, land_s | None), …]``.

    ``land_s = None`` means the robot is still airborne at the end of the video. A time ``t`` is
    ``air`` when ``takeoff_s <= t < land_s`` (landing *completed* at ``land_s``), else ``ground``.
    """

    duration_s: float
    segments: tuple[tuple[float, float | None], ...] = ()

    def __post_init__(self) -> None:
        d = float(self.duration_s)
        if not math.isfinite(d) or d <= 0:
            raise ValidationError(f"timeline duration must be > 0 s, but got {self.duration_s}")
        segs: list[tuple[float, float | None]] = []
        prev_end = -math.inf
        for k, seg in enumerate(self.segments):
            take, land = float(seg[0]), (None if seg[1] is None else float(seg[1]))
            if not (0.0 <= take <= d):
                raise ValidationError(f"segment {k}: takeoff_s={take} is outside [0, {d}]")
            if land is not None and not (take < land <= d + 1e-9):
                raise ValidationError(f"segment {k}: land_s={land} must be in (takeoff_s={take}, {d}]")
            if take < prev_end:
                raise ValidationError(f"segment {k} starts at {take} s, before the previous one ends")
            if land is None and k != len(self.segments) - 1:
                raise ValidationError(f"segment {k} never lands but is not the last segment")
            prev_end = math.inf if land is None else land
            segs.append((take, land))
        object.__setattr__(self, "duration_s", d)
        object.__setattr__(self, "segments", tuple(segs))

    def mode_at(self, t: float) -> Mode:
        for take, land in self.segments:
            if take <= t and (land is None or t < land):
                return Mode.AIR
        return Mode.GROUND

    def modes_at(self, times: ArrayLike) -> tuple[Mode, ...]:
        return tuple(self.mode_at(float(t)) for t in np.asarray(times, dtype=np.float64).reshape(-1))

    @property
    def takeoffs(self) -> int:
        return len(self.segments)

    def to_dict(self) -> dict[str, Any]:
        """The VLM ``modes`` reply shape: ``{"segments": [{"takeoff_s", "land_s"}]}`` plus duration."""
        return {
            "duration_s": self.duration_s,
            "segments": [{"takeoff_s": a, "land_s": b} for a, b in self.segments],
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], duration_s: float | None = None) -> ModeTimeline:
        d = data.get("duration_s", duration_s)
        if d is None:
            raise ValidationError("mode timeline needs a duration_s")
        segs = tuple((s["takeoff_s"], s.get("land_s")) for s in data.get("segments", []))
        return cls(float(d), segs)


# --------------------------------------------------------------------------- trajectories


@dataclass(frozen=True)
class TrajectorySample:
    """One time sample of a planned trajectory (``world`` frame)."""

    t: float
    position: tuple[float, float, float]
    velocity: tuple[float, float, float]
    acceleration: tuple[float, float, float]
    yaw: float
    mode: Mode
    event: Event | None = None

    def to_dict(self) -> dict[str, Any]:
        return {
            "t": self.t,
            "position": list(self.position),
            "velocity": list(self.velocity),
            "acceleration": list(self.acceleration),
            "yaw": self.yaw,
            "mode": self.mode.value,
            "event": None if self.event is None else self.event.value,
        }


@dataclass(frozen=True, eq=False)
class Trajectory:
    """A sampled, mode-tagged trajectory as arrays (struct of arrays; N samples, ``world`` frame).

    ``t`` (N,) strictly increasing s; ``position``/``velocity``/``acceleration`` (N, 3);
    ``yaw`` (N,) rad; ``modes`` N modes; ``events`` N entries, None except at take-off/landing.
    """

    t: FloatArray
    position: FloatArray
    velocity: FloatArray
    acceleration: FloatArray
    yaw: FloatArray
    modes: tuple[Mode, ...]
    events: tuple[Event | None, ...]
    frame: Frame = Frame.WORLD

    def __post_init__(self) -> None:
        t = np.asarray(self.t, dtype=np.float64).reshape(-1)
        n = len(t)
        if n == 0:
            raise ValidationError("a trajectory needs at least one sample")
        if not np.all(np.isfinite(t)) or (n > 1 and np.any(np.diff(t) <= 0)):
            raise ValidationError("trajectory times must be finite and strictly increasing")
        arrays = {}
        for name in ("position", "velocity", "acceleration"):
            arr = np.asarray(getattr(self, name), dtype=np.float64)
            if arr.shape != (n, 3) or not np.all(np.isfinite(arr)):
                raise ValidationError(
                    f"trajectory {name} must be finite with shape ({n}, 3), but got {arr.shape}"
                )
            arrays[name] = arr
        yaw = np.asarray(self.yaw, dtype=np.float64).reshape(-1)
        if yaw.shape != (n,) or not np.all(np.isfinite(yaw)):
            raise ValidationError(f"trajectory yaw must be {n} finite values")
        modes = tuple(parse_mode(m) for m in self.modes)
        events = tuple(None if e is None else Event(e) for e in self.events)
        if len(modes) != n or len(events) != n:
            raise ValidationError(
                f"trajectory has {n} samples but {len(modes)} modes and {len(events)} events"
            )
        for name, arr in (("t", t), ("yaw", yaw), *arrays.items()):
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        object.__setattr__(self, "modes", modes)
        object.__setattr__(self, "events", events)
        object.__setattr__(self, "frame", parse_frame(self.frame))

    def __len__(self) -> int:
        return int(self.t.shape[0])

    @property
    def duration(self) -> float:
        return float(self.t[-1] - self.t[0])

    def samples(self) -> Iterator[TrajectorySample]:
        for i in range(len(self)):
            yield TrajectorySample(
                float(self.t[i]),
                tuple(float(v) for v in self.position[i]),  # type: ignore[arg-type]
                tuple(float(v) for v in self.velocity[i]),  # type: ignore[arg-type]
                tuple(float(v) for v in self.acceleration[i]),  # type: ignore[arg-type]
                float(self.yaw[i]),
                self.modes[i],
                self.events[i],
            )


# --------------------------------------------------------------------------- reconstruction


@dataclass(frozen=True, eq=False)
class Reconstruction:
    """What a reconstruction backend returns for K sampled frames of one video.

    ``depth`` (K, H, W) float32, metres in the model's own scale, 0 where invalid;
    ``confidence`` (K, H, W) float32 or None; ``intrinsics`` one per frame (they may vary with
    time in generated video); ``T_cam0_cam`` (K, 4, 4) camera-i to camera-0 (OpenCV axes);
    ``times`` (K,) s on the video timeline; ``images`` (K, H, W, 3) uint8 or None.
    ``source`` names the backend ("da3", "sim", …) so simulated output is never mistaken for a model's.
    """

    depth: NDArray[np.float32]
    intrinsics: tuple[Intrinsics, ...]
    T_cam0_cam: FloatArray
    times: FloatArray
    source: str
    confidence: NDArray[np.float32] | None = None
    images: NDArray[np.uint8] | None = None

    def __post_init__(self) -> None:
        depth = np.asarray(self.depth, dtype=np.float32)
        if depth.ndim != 3:
            raise ValidationError(f"reconstruction depth must have shape (K, H, W), but got {depth.shape}")
        k, h, w = depth.shape
        if not np.all(np.isfinite(depth)):
            raise ValidationError("reconstruction depth contains non-finite values (use 0 for invalid)")
        intr = tuple(self.intrinsics)
        if len(intr) != k:
            raise ValidationError(f"{k} depth frames but {len(intr)} intrinsics")
        for i, K in enumerate(intr):
            if (K.width, K.height) != (w, h):
                raise ValidationError(f"intrinsics {i} are for {K.width}×{K.height}, depth is {w}×{h}")
        T = np.asarray(self.T_cam0_cam, dtype=np.float64)
        if T.shape != (k, 4, 4) or not np.all(np.isfinite(T)):
            raise ValidationError(f"T_cam0_cam must be finite with shape ({k}, 4, 4), but got {T.shape}")
        times = np.asarray(self.times, dtype=np.float64).reshape(-1)
        if times.shape != (k,):
            raise ValidationError(f"{k} depth frames but {times.shape[0]} times")
        object.__setattr__(self, "depth", depth)
        object.__setattr__(self, "intrinsics", intr)
        object.__setattr__(self, "T_cam0_cam", T)
        object.__setattr__(self, "times", times)
        if self.confidence is not None:
            conf = np.asarray(self.confidence, dtype=np.float32)
            if conf.shape != depth.shape:
                raise ValidationError(f"confidence shape {conf.shape} differs from depth shape {depth.shape}")
            object.__setattr__(self, "confidence", conf)
        if self.images is not None:
            img = np.asarray(self.images)
            if img.shape != (k, h, w, 3) or img.dtype != np.uint8:
                raise ValidationError(
                    f"images must be uint8 with shape ({k}, {h}, {w}, 3), but got {img.dtype} {img.shape}"
                )

    def __len__(self) -> int:
        return int(self.depth.shape[0])
