"""Procedural textures: value noise is the trilinear blend of lattice hashes, bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from tadreamer.sim.texture import lattice_hash, value_noise


def _value_noise_by_corners(points, cell, salt):
    """The definition: hash each of the 8 lattice corners, weight by (wx·wy)·wz, sum in order."""
    g = points / cell
    base = np.floor(g)
    f = g - base
    f = f * f * (3.0 - 2.0 * f)
    i = base.astype(np.int64)
    out = np.zeros(len(points))
    for dx in (0, 1):
        wx = f[:, 0] if dx else 1.0 - f[:, 0]
        for dy in (0, 1):
            wy = f[:, 1] if dy else 1.0 - f[:, 1]
            for dz in (0, 1):
                wz = f[:, 2] if dz else 1.0 - f[:, 2]
                out += wx * wy * wz * lattice_hash(i[:, 0] + dx, i[:, 1] + dy, i[:, 2] + dz, salt)
    return out


@pytest.mark.parametrize(("cell", "salt"), [(0.04, 11), (0.6, 0), (1.5, 3)])
def test_value_noise_is_the_corner_blend_bit_for_bit(rng, cell, salt):
    points = np.concatenate([rng.uniform(-60, 60, (3000, 3)), np.round(rng.uniform(-3, 3, (500, 3)), 1)])
    assert np.array_equal(value_noise(points, cell, salt), _value_noise_by_corners(points, cell, salt))


def test_value_noise_lies_in_the_unit_interval_and_depends_on_the_salt(rng):
    points = rng.uniform(-5, 5, (2000, 3))
    a, b = value_noise(points, 0.3), value_noise(points, 0.3, salt=7)
    assert a.min() >= 0.0 and a.max() < 1.0
    assert not np.allclose(a, b)
