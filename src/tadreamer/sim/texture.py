"""Procedural surface textures: albedo as a function of the world hit point and normal.

Each texture is a small function ``(points (N, 3), normals (N, 3), base (3,)) -> albedo (N, 3)``
in linear RGB [0, 1], looked up by name in :data:`TEXTURES`. Patterns are fixed functions of
world position (a deterministic lattice hash), so a surface looks the same from every view and
the RGB frames carry enough texture for a reconstruction model or a VLM to work with.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from tadreamer.errors import ValidationError
from tadreamer.frames import FloatArray

TextureFn = Callable[[FloatArray, FloatArray, FloatArray], FloatArray]

_M1 = np.uint64(0x9E3779B97F4A7C15)
_M2 = np.uint64(0xBF58476D1CE4E5B9)
_M3 = np.uint64(0x94D049BB133111EB)


def lattice_hash(ix: np.ndarray, iy: np.ndarray, iz: np.ndarray, salt: int = 0) -> FloatArray:
    """Deterministic hash of integer lattice coordinates to [0, 1) (splitmix64 finaliser)."""
    with np.errstate(over="ignore"):
        return _finalise(
            ix.astype(np.int64).astype(np.uint64) * _M1,
            iy.astype(np.int64).astype(np.uint64) * _M2 + np.uint64(salt),
            iz.astype(np.int64).astype(np.uint64) * _M3,
        )


def _finalise(hx: np.ndarray, hy: np.ndarray, hz: np.ndarray) -> FloatArray:
    """The hash from its three premultiplied axis terms (uint64, wrapping)."""
    with np.errstate(over="ignore"):
        h = hx ^ hy
        h ^= hz
        h ^= h >> np.uint64(30)
        h *= _M2
        h ^= h >> np.uint64(27)
        h *= _M3
        h ^= h >> np.uint64(31)
    return (h >> np.uint64(11)).astype(np.float64) / float(1 << 53)


def value_noise(points: FloatArray, cell: float, salt: int = 0) -> FloatArray:
    """Smooth value noise in [0, 1): trilinear interpolation of lattice hashes (cell in metres).

    Each axis's hash term is computed once for both neighbours (integer arithmetic, exact) and
    the corner weights in the order ``(wx·wy)·wz``, so the values are those of hashing every
    corner with :func:`lattice_hash`, bit for bit.
    """
    g = points / cell
    base = np.floor(g)
    f = g - base
    f = f * f * (3.0 - 2.0 * f)  # smoothstep: no visible lattice creases
    i = base.astype(np.int64).astype(np.uint64)
    one = np.uint64(1)
    with np.errstate(over="ignore"):
        hx = [i[:, 0] * _M1, (i[:, 0] + one) * _M1]
        hy = [i[:, 1] * _M2 + np.uint64(salt), (i[:, 1] + one) * _M2 + np.uint64(salt)]
        hz = [i[:, 2] * _M3, (i[:, 2] + one) * _M3]
    wx = [1.0 - f[:, 0], f[:, 0]]
    wy = [1.0 - f[:, 1], f[:, 1]]
    wz = [1.0 - f[:, 2], f[:, 2]]
    out = np.zeros(len(points))
    for dx in (0, 1):
        for dy in (0, 1):
            wxy = wx[dx] * wy[dy]
            hxy = hx[dx] ^ hy[dy]
            for dz in (0, 1):
                out += wxy * wz[dz] * _finalise(hxy, np.uint64(0), hz[dz])
    return out


def _surface_uv(points: FloatArray, normals: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Two in-surface coordinates: drop the axis the normal points along (tri-planar mapping)."""
    axis = np.argmax(np.abs(normals), axis=1)
    u = np.where(axis == 0, points[:, 1], points[:, 0])
    v = np.where(axis == 2, points[:, 1], points[:, 2])
    return u, v


def plain(points: FloatArray, normals: FloatArray, base: FloatArray) -> FloatArray:
    return np.broadcast_to(base, (len(points), 3)).copy()


def noise(points: FloatArray, normals: FloatArray, base: FloatArray) -> FloatArray:
    n = 0.65 * value_noise(points, 0.6) + 0.35 * value_noise(points, 0.11, salt=7)
    return base * (0.7 + 0.6 * n)[:, None]


def grass(points: FloatArray, normals: FloatArray, base: FloatArray) -> FloatArray:
    coarse = value_noise(points, 1.5, salt=3)
    fine = value_noise(points, 0.04, salt=11)
    tint = np.stack([0.9 + 0.5 * coarse, 0.85 + 0.3 * fine, 0.8 + 0.2 * coarse], axis=1)
    return base * tint * (0.55 + 0.7 * fine)[:, None]


def checker(points: FloatArray, normals: FloatArray, base: FloatArray) -> FloatArray:
    u, v = _surface_uv(points, normals)
    tile = 0.5
    parity = (np.floor(u / tile) + np.floor(v / tile)) % 2.0
    fu, fv = np.mod(u, tile) / tile, np.mod(v, tile) / tile
    grout = (np.minimum(fu, 1 - fu) < 0.03) | (np.minimum(fv, 1 - fv) < 0.03)
    shade = np.where(grout, 0.45, np.where(parity > 0, 1.0, 0.78))
    jitter = 0.9 + 0.2 * value_noise(points, 0.2, salt=5)
    return base * (shade * jitter)[:, None]


def brick(points: FloatArray, normals: FloatArray, base: FloatArray) -> FloatArray:
    u, v = _surface_uv(points, normals)
    row_h, brick_w = 0.12, 0.3
    row = np.floor(v / row_h)
    uu = u + 0.5 * brick_w * (row % 2.0)
    col = np.floor(uu / brick_w)
    fu, fv = np.mod(uu, brick_w) / brick_w, np.mod(v, row_h) / row_h
    mortar = (np.minimum(fu, 1 - fu) < 0.04) | (np.minimum(fv, 1 - fv) < 0.06)
    per_brick = 0.8 + 0.35 * lattice_hash(
        col.astype(np.int64), row.astype(np.int64), np.zeros_like(row, np.int64)
    )
    shade = np.where(mortar, 0.55, per_brick)
    return base * shade[:, None]


def stripes(points: FloatArray, normals: FloatArray, base: FloatArray) -> FloatArray:
    """Horizontal bands of the base colour and off-white: signs and boards read as targets."""
    band = np.floor(points[:, 2] / 0.12) % 3.0
    white = np.array([0.92, 0.9, 0.85])
    out = np.where((band == 1)[:, None], white, base)
    return out * (0.92 + 0.16 * value_noise(points, 0.05, salt=13))[:, None]


def wood(points: FloatArray, normals: FloatArray, base: FloatArray) -> FloatArray:
    _, v = _surface_uv(points, normals)
    rings = 0.5 + 0.5 * np.sin(40.0 * v + 6.0 * value_noise(points, 0.3, salt=17))
    return base * (0.75 + 0.3 * rings)[:, None]


TEXTURES: dict[str, TextureFn] = {
    "plain": plain,
    "noise": noise,
    "grass": grass,
    "checker": checker,
    "brick": brick,
    "stripes": stripes,
    "wood": wood,
}


def get_texture(name: str) -> TextureFn:
    try:
        return TEXTURES[name]
    except KeyError:
        raise ValidationError(f"unknown texture {name!r}; expected one of: {', '.join(TEXTURES)}") from None
