"""Ground-truth worlds built from labelled, coloured primitives (``world`` frame, z up, metres).

Primitives: horizontal :class:`Plane` (floors, ceilings), :class:`Terrain` (heightfield: slopes,
steps, grass-like unevenness), :class:`Box` (boxes, walls, stair steps, boards; yaw about +z) and
:class:`Cylinder` (thin posts, trunks, people). Factories build the composite objects (stairs,
walls, signs). A :class:`Scene` casts rays against all of them and answers the geometric queries
the scenarios and tests need (ground height, distance to obstacles).

Semantic labels (:class:`Label`) travel with every ray hit into rendered label images and the
``label`` attribute of measured clouds: ``GROUND`` surfaces are what a ground robot drives on;
everything else is an obstacle (``TARGET`` marks the instruction's goal object, ``ACTOR`` people
or things that move).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field, replace
from enum import IntEnum

import numpy as np
from numpy.typing import ArrayLike

from tadreamer.errors import ValidationError
from tadreamer.frames import FloatArray
from tadreamer.sim.raycast import (
    HeightGrid,
    RayHits,
    closest,
    ray_box,
    ray_heightfield,
    ray_horizontal_plane,
    ray_vertical_cylinder,
)
from tadreamer.sim.texture import get_texture

__all__ = [
    "Box",
    "Cylinder",
    "Label",
    "Lighting",
    "Plane",
    "Primitive",
    "Scene",
    "Terrain",
    "box_on_ground",
    "post",
    "sign_board",
    "stairs",
    "wall",
]


class Label(IntEnum):
    """Semantic class of a surface (stored as int in label images and the cloud ``label`` attribute)."""

    NONE = 0  # no surface: sky, or beyond the sensor's range
    GROUND = 1  # drivable support: floors, terrain, slopes
    OBSTACLE = 2  # boxes, walls, stairs, posts, ceilings
    TARGET = 3  # the object an instruction refers to (a sign, a notice board)
    ACTOR = 4  # people and other things that move (only in failure cases)


RGB = tuple[float, float, float]


@dataclass(frozen=True, kw_only=True, eq=False)
class Primitive:
    """Base of all primitives: a unique ``name``, a semantic ``label``, a linear-RGB ``color`` in
    [0, 1] and a procedural ``texture`` name (see :mod:`tadreamer.sim.texture`)."""

    name: str
    label: Label = Label.OBSTACLE
    color: RGB = (0.6, 0.6, 0.6)
    texture: str = "noise"

    def __post_init__(self) -> None:
        get_texture(self.texture)
        if len(self.color) != 3 or not all(0.0 <= c <= 1.0 for c in self.color):
            raise ValidationError(
                f"primitive {self.name!r}: color must be 3 values in [0, 1], got {self.color}"
            )
        object.__setattr__(self, "label", Label(self.label))

    def intersect(self, o: FloatArray, d: FloatArray, t_max: float) -> tuple[FloatArray, FloatArray]:
        """Ray parameter (N,) of the first hit (inf = miss) and unit normal (N, 3)."""
        raise NotImplementedError

    def signed_distance(self, points: FloatArray) -> FloatArray:
        """Signed distance (N,) from points to the solid (negative inside); surfaces of the
        ground kind return the height above the surface instead."""
        raise NotImplementedError

    def top_height(self, x: FloatArray, y: FloatArray) -> FloatArray:
        """Height of the primitive's top surface over (x, y); −inf where it does not cover (x, y)."""
        raise NotImplementedError

    def translated(self, offset: ArrayLike) -> Primitive:
        """A copy moved by ``offset`` (3,) metres."""
        raise NotImplementedError


@dataclass(frozen=True, kw_only=True, eq=False)
class Plane(Primitive):
    """Horizontal plane ``z = height``; unbounded or limited to ``bounds = (xmin, xmax, ymin, ymax)``.

    ``facing_up=False`` for ceilings (their normal points down).
    """

    height: float = 0.0
    bounds: tuple[float, float, float, float] | None = None
    facing_up: bool = True
    label: Label = Label.GROUND
    texture: str = "checker"

    def intersect(self, o: FloatArray, d: FloatArray, t_max: float) -> tuple[FloatArray, FloatArray]:
        t, n = ray_horizontal_plane(o, d, self.height, self.bounds, self.facing_up)
        return np.where(t <= t_max, t, np.inf), n

    def _inside(self, x: FloatArray, y: FloatArray) -> np.ndarray:
        if self.bounds is None:
            return np.ones(np.shape(x), dtype=bool)
        b = self.bounds
        return (x >= b[0]) & (x <= b[1]) & (y >= b[2]) & (y <= b[3])

    def signed_distance(self, points: FloatArray) -> FloatArray:
        dz = points[:, 2] - self.height
        sd = dz if self.facing_up else -dz
        return np.where(self._inside(points[:, 0], points[:, 1]), sd, np.inf)

    def top_height(self, x: FloatArray, y: FloatArray) -> FloatArray:
        return np.where(self._inside(x, y), self.height, -np.inf)

    def translated(self, offset: ArrayLike) -> Plane:
        off = np.asarray(offset, dtype=float).reshape(3)
        b = self.bounds
        nb = None if b is None else (b[0] + off[0], b[1] + off[0], b[2] + off[1], b[3] + off[1])
        return replace(self, height=self.height + float(off[2]), bounds=nb)


@dataclass(frozen=True, kw_only=True, eq=False)
class Terrain(Primitive):
    """Heightfield ground ``z = h(x, y)`` on a regular grid (bilinear; clamped beyond its edges)."""

    grid: HeightGrid
    label: Label = Label.GROUND
    texture: str = "grass"

    @classmethod
    def from_function(
        cls,
        height_fn: Callable[[FloatArray, FloatArray], FloatArray],
        extent: tuple[float, float, float, float],
        cell: float = 0.05,
        **kwargs: object,
    ) -> Terrain:
        """Sample ``height_fn(x, y)`` over ``extent = (xmin, xmax, ymin, ymax)`` every ``cell`` m."""
        xmin, xmax, ymin, ymax = extent
        if not (xmax > xmin and ymax > ymin and cell > 0):
            raise ValidationError(f"terrain extent {extent} / cell {cell} must be non-empty and positive")
        xs = np.arange(xmin, xmax + 0.5 * cell, cell)
        ys = np.arange(ymin, ymax + 0.5 * cell, cell)
        X, Y = np.meshgrid(xs, ys)
        H = np.asarray(height_fn(X, Y), dtype=np.float64)
        if H.shape != X.shape or not np.all(np.isfinite(H)):
            raise ValidationError("terrain height function must return finite heights of the grid's shape")
        return cls(grid=HeightGrid(float(xmin), float(ymin), float(cell), H), **kwargs)  # type: ignore[arg-type]

    def intersect(
        self, o: FloatArray, d: FloatArray, t_max: float | FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        return ray_heightfield(o, d, self.grid, t_max)

    def signed_distance(self, points: FloatArray) -> FloatArray:
        return points[:, 2] - self.grid.height(points[:, 0], points[:, 1])

    def top_height(self, x: FloatArray, y: FloatArray) -> FloatArray:
        return self.grid.height(np.asarray(x, float), np.asarray(y, float))

    def slope(self, x: FloatArray, y: FloatArray) -> FloatArray:
        """Terrain inclination (rad) at (x, y)."""
        gx, gy = self.grid.gradient(np.asarray(x, float), np.asarray(y, float))
        return np.arctan(np.hypot(gx, gy))

    def translated(self, offset: ArrayLike) -> Terrain:
        off = np.asarray(offset, dtype=float).reshape(3)
        g = self.grid
        return replace(self, grid=HeightGrid(g.x0 + off[0], g.y0 + off[1], g.cell, g.heights + off[2]))


@dataclass(frozen=True, kw_only=True, eq=False)
class Box(Primitive):
    """Solid box: ``center`` (3,), full ``size`` (3,) along its own axes, ``yaw`` (rad) about +z."""

    center: tuple[float, float, float]
    size: tuple[float, float, float]
    yaw: float = 0.0

    def __post_init__(self) -> None:
        super().__post_init__()
        if len(self.size) != 3 or min(self.size) <= 0:
            raise ValidationError(f"box {self.name!r}: size must be 3 positive values, got {self.size}")

    @property
    def _half(self) -> FloatArray:
        return 0.5 * np.asarray(self.size, dtype=float)

    def _local(self, points: FloatArray) -> FloatArray:
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        return (points - np.asarray(self.center)) @ R

    def intersect(self, o: FloatArray, d: FloatArray, t_max: float) -> tuple[FloatArray, FloatArray]:
        t, n = ray_box(o, d, np.asarray(self.center, float), self._half, self.yaw)
        return np.where(t <= t_max, t, np.inf), n

    def signed_distance(self, points: FloatArray) -> FloatArray:
        q = np.abs(self._local(points)) - self._half
        outside = np.linalg.norm(np.maximum(q, 0.0), axis=1)
        return outside + np.minimum(q.max(axis=1), 0.0)

    def top_height(self, x: FloatArray, y: FloatArray) -> FloatArray:
        x = np.asarray(x, float)
        pts = np.stack([x, np.asarray(y, float), np.zeros_like(x)], axis=-1).reshape(-1, 3)
        q = np.abs(self._local(pts)[:, :2]) <= self._half[:2]
        inside = q.all(axis=1).reshape(x.shape)
        return np.where(inside, self.center[2] + self._half[2], -np.inf)

    def translated(self, offset: ArrayLike) -> Box:
        c = np.asarray(self.center, float) + np.asarray(offset, float).reshape(3)
        return replace(self, center=(float(c[0]), float(c[1]), float(c[2])))


@dataclass(frozen=True, kw_only=True, eq=False)
class Cylinder(Primitive):
    """Solid vertical cylinder of ``radius`` at ``center_xy`` between heights ``z0`` and ``z1``."""

    center_xy: tuple[float, float]
    radius: float
    z0: float
    z1: float

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.radius <= 0 or self.z1 <= self.z0:
            raise ValidationError(
                f"cylinder {self.name!r}: needs radius > 0 and z1 > z0, "
                f"got r={self.radius}, z=[{self.z0}, {self.z1}]"
            )

    def intersect(self, o: FloatArray, d: FloatArray, t_max: float) -> tuple[FloatArray, FloatArray]:
        t, n = ray_vertical_cylinder(o, d, np.asarray(self.center_xy, float), self.radius, self.z0, self.z1)
        return np.where(t <= t_max, t, np.inf), n

    def signed_distance(self, points: FloatArray) -> FloatArray:
        dr = np.hypot(points[:, 0] - self.center_xy[0], points[:, 1] - self.center_xy[1]) - self.radius
        dz = np.maximum(self.z0 - points[:, 2], points[:, 2] - self.z1)
        q = np.stack([dr, dz], axis=1)
        return np.linalg.norm(np.maximum(q, 0.0), axis=1) + np.minimum(q.max(axis=1), 0.0)

    def top_height(self, x: FloatArray, y: FloatArray) -> FloatArray:
        r = np.hypot(np.asarray(x, float) - self.center_xy[0], np.asarray(y, float) - self.center_xy[1])
        return np.where(r <= self.radius, self.z1, -np.inf)

    def translated(self, offset: ArrayLike) -> Cylinder:
        off = np.asarray(offset, float).reshape(3)
        cxy = (self.center_xy[0] + float(off[0]), self.center_xy[1] + float(off[1]))
        return replace(self, center_xy=cxy, z0=self.z0 + float(off[2]), z1=self.z1 + float(off[2]))


# --------------------------------------------------------------------------- composite factories


def box_on_ground(
    name: str,
    xy: tuple[float, float],
    size: tuple[float, float, float],
    ground_z: float = 0.0,
    yaw: float = 0.0,
    **style: object,
) -> Box:
    """A box resting on the ground at height ``ground_z``."""
    return Box(name=name, center=(xy[0], xy[1], ground_z + 0.5 * size[2]), size=size, yaw=yaw, **style)  # type: ignore[arg-type]


def wall(
    name: str,
    start_xy: tuple[float, float],
    end_xy: tuple[float, float],
    height: float,
    thickness: float = 0.15,
    z0: float = 0.0,
    **style: object,
) -> Box:
    """A vertical wall from ``start_xy`` to ``end_xy`` (its centre line), ``height`` m tall."""
    dx, dy = end_xy[0] - start_xy[0], end_xy[1] - start_xy[1]
    length = math.hypot(dx, dy)
    if length <= 0:
        raise ValidationError(f"wall {name!r} has zero length")
    style = {"texture": "brick", "color": (0.72, 0.7, 0.66), **style}
    return Box(
        name=name,
        center=(start_xy[0] + dx / 2, start_xy[1] + dy / 2, z0 + height / 2),
        size=(length, thickness, height),
        yaw=math.atan2(dy, dx),
        **style,  # type: ignore[arg-type]
    )


def stairs(
    name: str,
    start_xy: tuple[float, float],
    yaw: float,
    steps: int,
    rise: float,
    run: float,
    width: float,
    z0: float = 0.0,
    **style: object,
) -> list[Box]:
    """A flight of ``steps`` solid steps climbing along heading ``yaw`` from ``start_xy``.

    Step k is a block ``run`` deep whose top is ``(k+1)·rise`` above ``z0``; the blocks reach the
    ground so the flight is solid from every side.
    """
    if steps < 1 or rise <= 0 or run <= 0 or width <= 0:
        raise ValidationError(f"stairs {name!r}: steps, rise, run and width must be positive")
    c, s = math.cos(yaw), math.sin(yaw)
    style = {"texture": "noise", "color": (0.62, 0.6, 0.58), **style}
    out = []
    for k in range(steps):
        along = (k + 0.5) * run
        top = (k + 1) * rise
        out.append(
            Box(
                name=f"{name}/step{k}",
                center=(start_xy[0] + c * along, start_xy[1] + s * along, z0 + top / 2),
                size=(run, width, top),
                yaw=yaw,
                **style,  # type: ignore[arg-type]
            )
        )
    return out


def post(
    name: str, xy: tuple[float, float], height: float, radius: float = 0.04, z0: float = 0.0, **style: object
) -> Cylinder:
    """A thin vertical post standing on the ground."""
    style = {"texture": "plain", "color": (0.35, 0.35, 0.38), **style}
    return Cylinder(name=name, center_xy=xy, radius=radius, z0=z0, z1=z0 + height, **style)  # type: ignore[arg-type]


def sign_board(
    name: str,
    xy: tuple[float, float],
    yaw: float,
    width: float,
    height: float,
    bottom: float,
    thickness: float = 0.05,
    ground_z: float = 0.0,
    posts: bool = True,
    color: RGB = (0.8, 0.1, 0.08),
) -> list[Primitive]:
    """A board (label TARGET) facing along ``yaw``, its lower edge ``bottom`` m above the ground,
    carried by two thin posts unless ``posts=False`` (e.g. a board hung on a wall)."""
    board = Box(
        name=name,
        center=(xy[0], xy[1], ground_z + bottom + height / 2),
        size=(thickness, width, height),
        yaw=yaw,
        label=Label.TARGET,
        color=color,
        texture="stripes",
    )
    out: list[Primitive] = [board]
    if posts and bottom > 0:
        c, s = math.cos(yaw), math.sin(yaw)
        for k, side in enumerate((-0.4, 0.4)):
            px = xy[0] - s * side * width - c * (thickness / 2 + 0.05)
            py = xy[1] + c * side * width - s * (thickness / 2 + 0.05)
            out.append(post(f"{name}/post{k}", (px, py), bottom + height, z0=ground_z))
    return out


# --------------------------------------------------------------------------- scene


@dataclass(frozen=True)
class Lighting:
    """Simple shading model: a directional light plus hemispherical ambient, and a sky gradient."""

    sun_direction: tuple[float, float, float] = (0.4, 0.3, 0.85)  # towards the light, world frame
    sun: float = 0.7
    ambient: float = 0.4
    sky_horizon: RGB = (0.78, 0.85, 0.95)
    sky_zenith: RGB = (0.35, 0.55, 0.9)
    fog_distance: float = 0.0  # metres; 0 disables haze


@dataclass(frozen=True, eq=False)
class Scene:
    """A world: primitives (unique names) and lighting. Immutable; edits return new scenes."""

    name: str
    primitives: tuple[Primitive, ...]
    lighting: Lighting = field(default_factory=Lighting)
    indoor: bool = False

    def __post_init__(self) -> None:
        prims = tuple(self.primitives)
        names = [p.name for p in prims]
        dupes = sorted({n for n in names if names.count(n) > 1})
        if dupes:
            raise ValidationError(f"scene {self.name!r} has duplicate primitive names: {dupes}")
        if not prims:
            raise ValidationError(f"scene {self.name!r} has no primitives")
        object.__setattr__(self, "primitives", prims)

    # ---- lookup and edits
    @property
    def names(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.primitives)

    @property
    def labels(self) -> np.ndarray:
        """Label of each primitive (P,) int, index-aligned with ray-hit indices."""
        return np.array([int(p.label) for p in self.primitives], dtype=np.int32)

    def index(self, name: str) -> int:
        try:
            return self.names.index(name)
        except ValueError:
            raise ValidationError(f"scene {self.name!r} has no primitive named {name!r}") from None

    def primitive(self, name: str) -> Primitive:
        return self.primitives[self.index(name)]

    def with_primitives(self, added: Iterable[Primitive]) -> Scene:
        return replace(self, primitives=(*self.primitives, *added))

    def without(self, names: Iterable[str]) -> Scene:
        drop = set(names)
        for n in drop:
            self.index(n)
        return replace(self, primitives=tuple(p for p in self.primitives if p.name not in drop))

    def moved(self, name: str, offset: ArrayLike) -> Scene:
        i = self.index(name)
        prims = list(self.primitives)
        prims[i] = prims[i].translated(offset)
        return replace(self, primitives=tuple(prims))

    def of_label(self, *labels: Label) -> tuple[Primitive, ...]:
        return tuple(p for p in self.primitives if p.label in labels)

    # ---- ray casting
    def cast(self, origins: ArrayLike, dirs: ArrayLike, t_max: float = 100.0) -> RayHits:
        """Closest hit of each ray ``o + t·d`` (t in (0, t_max]) against every primitive."""
        o = np.asarray(origins, dtype=np.float64).reshape(-1, 3)
        d = np.asarray(dirs, dtype=np.float64).reshape(-1, 3)
        if o.shape != d.shape:
            raise ValidationError(f"{len(o)} ray origins but {len(d)} directions")
        # Analytic primitives first; heightfields then march only up to the nearest hit so far.
        results: list[tuple[FloatArray, FloatArray] | None] = [None] * len(self.primitives)
        nearest = np.full(len(o), float(t_max))
        order = sorted(range(len(self.primitives)), key=lambda k: isinstance(self.primitives[k], Terrain))
        for k in order:
            prim = self.primitives[k]
            limit: float | FloatArray = nearest if isinstance(prim, Terrain) else t_max
            t, n = prim.intersect(o, d, limit)  # type: ignore[arg-type]
            results[k] = (t, n)
            nearest = np.minimum(nearest, t)
        return closest([r for r in results if r is not None], len(o))

    # ---- geometric queries
    def ground_height(self, x: ArrayLike, y: ArrayLike) -> FloatArray:
        """Height of the highest GROUND surface over (x, y); −inf where there is none."""
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        out = np.full(np.shape(x), -np.inf)
        for p in self.of_label(Label.GROUND):
            out = np.maximum(out, p.top_height(x, y))
        return out

    def support_height(self, x: ArrayLike, y: ArrayLike, below: ArrayLike | None = None) -> FloatArray:
        """Highest top surface of any primitive over (x, y), optionally only those at or below ``below``."""
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        out = np.full(np.shape(x), -np.inf)
        for p in self.primitives:
            if isinstance(p, Plane) and not p.facing_up:
                continue
            h = p.top_height(x, y)
            if below is not None:
                h = np.where(h <= np.asarray(below, float) + 1e-9, h, -np.inf)
            out = np.maximum(out, h)
        return out

    def obstacle_distance(self, points: ArrayLike, exclude: Sequence[str] = ()) -> FloatArray:
        """Signed distance (N,) to the nearest non-GROUND primitive (inf when there is none)."""
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        out = np.full(len(pts), np.inf)
        for p in self.primitives:
            if p.label is Label.GROUND or p.name in exclude:
                continue
            out = np.minimum(out, p.signed_distance(pts))
        return out

    def height_above_ground(self, points: ArrayLike) -> FloatArray:
        """Vertical distance (N,) of points above the highest GROUND surface beneath them."""
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        return pts[:, 2] - self.ground_height(pts[:, 0], pts[:, 1])
