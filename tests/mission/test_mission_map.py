"""The measured map: one point per voxel (the latest), bounded memory, viewpoints kept in step."""

from __future__ import annotations

import numpy as np
import pytest

from tadreamer.errors import ValidationError
from tadreamer.frames import Frame
from tadreamer.mission import MeasuredMap


def test_one_point_per_voxel_the_latest_return_wins():
    m0 = MeasuredMap.empty(voxel=0.1)
    m1, u1 = m0.add(np.array([[0.01, 0.01, 0.01], [0.02, 0.02, 0.02], [0.55, 0.0, 0.0]]), np.zeros(3))
    assert len(m1) == 2 and u1.new_voxels == 2 and u1.returns == 3
    m2, u2 = m1.add(np.array([[0.05, 0.05, 0.05], [1.05, 0.0, 0.0]]), np.array([1.0, 0.0, 0.0]))
    assert len(m2) == 3 and u2.new_voxels == 1 and u2.dropped == 0
    near = m2.points[np.linalg.norm(m2.points, axis=1) < 0.2]
    assert np.allclose(near, [[0.05, 0.05, 0.05]])  # the second frame's return replaced the first's
    assert len(m2.viewpoints) == 2 and m2.updates == 2
    cloud = m2.cloud()
    assert cloud.frame is Frame.WORLD and np.array_equal(cloud.attributes["viewpoint"], m2.viewpoint)
    # each point's viewpoint is the sensor origin that measured it last
    origin_of = m2.viewpoints[m2.viewpoint]
    assert np.allclose(origin_of[np.linalg.norm(m2.points - [0.55, 0, 0], axis=1) < 1e-9], [[0, 0, 0]])
    assert np.allclose(origin_of[np.linalg.norm(m2.points - [1.05, 0, 0], axis=1) < 1e-9], [[1, 0, 0]])


def test_memory_is_bounded_and_the_oldest_voxels_go_first():
    rng = np.random.default_rng(0)
    m = MeasuredMap.empty(voxel=0.05, max_points=500)
    for k in range(5):
        frame = rng.uniform(0, 1, (400, 3)) + np.array([2.0 * k, 0, 0])  # each frame somewhere new
        m, update = m.add(frame, np.array([2.0 * k, 0, 0]))
        assert len(m) <= 500
    assert update.dropped > 0
    assert m.points[:, 0].min() > 5.0  # only the latest frames' voxels are left
    assert set(np.unique(m.viewpoint)) == set(range(len(m.viewpoints)))  # no viewpoint left unused
    assert len(m.viewpoints) < 5


def test_non_finite_returns_are_skipped_and_bad_settings_refused():
    m, update = MeasuredMap.empty().add(np.array([[np.nan, 0, 0], [0, 0, 1.0]]), np.zeros(3))
    assert len(m) == 1 and update.returns == 1
    with pytest.raises(ValidationError, match="voxel"):
        MeasuredMap.empty(voxel=0.0)
    with pytest.raises(ValidationError, match="max_points"):
        MeasuredMap.empty(max_points=0)


def test_the_recent_map_keeps_what_the_last_frames_saw():
    m = MeasuredMap.empty(voxel=0.1)
    for k in range(4):
        m, _ = m.add(np.array([[float(k), 0.0, 0.0]]), np.array([float(k), 0.0, 1.0]))
    recent = m.recent(2)
    assert np.allclose(recent.points[:, 0], [2.0, 3.0])
    assert np.allclose(recent.viewpoints[recent.viewpoint, 0], [2.0, 3.0])  # re-indexed with them
    assert len(m.recent(10)) == 4


def _grown_by_sorting(m: MeasuredMap, new: np.ndarray, origin: np.ndarray) -> tuple[np.ndarray, ...]:
    """The map ``m.add`` must give, by the plain formulation: sort the old points and the new
    frame together, keep the last return per voxel, drop the voxels seen longest ago (a stable
    sort by recency), renumber the viewpoints."""
    new = new[np.isfinite(new).all(axis=1)]
    vps = np.vstack([m.viewpoints, origin[None]])
    allp = np.vstack([m.points, new])
    vidx = np.concatenate([m.viewpoint, np.full(len(new), len(vps) - 1)])
    seen = np.concatenate([m.seen, np.full(len(new), m.updates + 1)])
    keys = [tuple(k) for k in np.floor(allp / m.voxel).astype(np.int64)]
    last = {k: i for i, k in enumerate(keys)}  # a dict keeps the last index per key
    keep = np.array(sorted(last.values()), dtype=np.int64)
    if len(keep) > m.max_points:
        order = np.argsort(-seen[keep], kind="stable")
        keep = np.sort(keep[order[: m.max_points]])
    used, vidx = np.unique(vidx[keep], return_inverse=True)
    return allp[keep], vidx, seen[keep], vps[used]


def test_the_merged_update_is_the_sorted_one_to_the_bit():
    """add merges the frame into the map's sorted keys instead of sorting the whole map: the same
    points, in the same order, with the same viewpoints and stamps, through the bound."""
    rng = np.random.default_rng(3)
    m = MeasuredMap.empty(voxel=0.05, max_points=900)
    for k in range(12):
        frame = rng.uniform(0, 1.2, (int(rng.integers(0, 400)), 3)) + np.array([0.3 * k, 0, 0])
        frame[rng.random(len(frame)) < 0.02] = np.nan
        origin = np.array([0.3 * k, 0.0, 1.0])
        want = _grown_by_sorting(m, frame, origin)
        m, update = m.add(frame, origin)
        got = (m.points, m.viewpoint, m.seen, m.viewpoints)
        for a, b in zip(got, want, strict=True):
            assert a.shape == b.shape and np.array_equal(a, b)
        assert update.points == len(m) <= 900
        assert m.keys_sorted is not None and m.key_order is not None
        assert np.all(np.diff(m.keys_sorted) > 0)  # the kept keys: ascending, one per point
        assert np.array_equal(np.sort(m.key_order), np.arange(len(m)))
        assert np.array_equal(m._keys(m.points)[m.key_order], m.keys_sorted)
    assert update.dropped > 0 or len(m) == 900
    recent = m.recent(3)  # a map without kept keys grows the same way
    want = _grown_by_sorting(recent, frame, origin)
    grown, _ = recent.add(frame, origin)
    for a, b in zip((grown.points, grown.viewpoint, grown.seen, grown.viewpoints), want, strict=True):
        assert np.array_equal(a, b)
