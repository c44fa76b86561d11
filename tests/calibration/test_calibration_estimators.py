"""Closed-form estimators: exact recovery with known correspondences, never a worse objective."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from tadreamer.calibration.estimators import (
    AnisotropicSimilarityEstimator,
    CoupledScaleEstimator,
    GaussNewtonEstimator,
    IsotropicSimilarityEstimator,
    PosePrior,
    weighted_kabsch,
    weighted_objective,
)
from tadreamer.errors import ValidationError
from tadreamer.scaled_transform import ScaledTransform, rotation_angle

LOW, HIGH = np.full(3, 0.01), np.full(3, 100.0)


def _points(rng, n=400):
    return rng.uniform(-5, 5, (n, 3)) + np.array([6.0, 0.0, 0.0])


def _uniform(n):
    return np.full(n, 1.0 / n)


def test_coupled_scale_exact(rng):
    p = _points(rng)
    truth = np.array([1.3, 1.3 * 0.7, 0.8])
    est = CoupledScaleEstimator(0.7, LOW, HIGH).estimate(
        p, p * truth, _uniform(len(p)), ScaledTransform.identity()
    )
    assert np.allclose(est.scale, truth, rtol=1e-10)
    assert np.allclose(est.rotation, np.eye(3)) and np.allclose(est.translation, 0)


def test_coupled_scale_clips_to_bounds(rng):
    p = _points(rng)
    est = CoupledScaleEstimator(1.0, np.full(3, 0.5), np.full(3, 2.0)).estimate(
        p, p * 5.0, _uniform(len(p)), ScaledTransform.identity()
    )
    assert np.allclose(est.scale, 2.0)


def test_anisotropic_exact_recovery(rng):
    p = _points(rng)
    R = Rotation.from_rotvec([0.05, -0.1, 0.12]).as_matrix()
    truth = ScaledTransform([1.4, 0.7, 1.1], R, [0.3, -0.2, 0.1])
    est = AnisotropicSimilarityEstimator(LOW, HIGH, inner_iterations=500, inner_tolerance=0.0).estimate(
        p, truth.apply(p), _uniform(len(p)), ScaledTransform.identity()
    )
    assert np.allclose(est.scale, truth.scale, rtol=1e-6)
    assert rotation_angle(est.rotation @ R.T) < 1e-6
    assert np.allclose(est.translation, truth.translation, atol=1e-6)


def test_isotropic_exact_recovery(rng):
    p = _points(rng)
    R = Rotation.from_rotvec([0.2, 0.1, -0.3]).as_matrix()
    truth = ScaledTransform([1.7] * 3, R, [1.0, 2.0, -0.5])
    est = IsotropicSimilarityEstimator(0.01, 100.0).estimate(p, truth.apply(p), _uniform(len(p)), truth)
    assert np.allclose(est.scale, 1.7) and rotation_angle(est.rotation @ R.T) < 1e-9
    assert np.allclose(est.translation, truth.translation)


def test_isotropic_keeps_shape(rng):
    p = _points(rng)
    shape = np.array([1.0, 0.5, 2.0])
    truth = ScaledTransform(1.3 * shape, np.eye(3), [0.1, 0.0, 0.0])
    est = IsotropicSimilarityEstimator(LOW, HIGH, shape=shape).estimate(
        p, truth.apply(p), _uniform(len(p)), ScaledTransform.from_scale(shape)
    )
    assert np.allclose(est.scale, truth.scale) and np.allclose(est.translation, truth.translation)


def test_weighted_kabsch_ignores_zero_weight_outliers(rng):
    p = _points(rng)
    R = Rotation.from_rotvec([0.0, 0.0, 0.4]).as_matrix()
    q = p @ R.T + 1.0
    q[:50] += rng.normal(0, 10, (50, 3))
    w = np.ones(len(p))
    w[:50] = 0
    R_est, t_est = weighted_kabsch(p, q, w)
    assert rotation_angle(R_est @ R.T) < 1e-9 and np.allclose(t_est, 1.0)


transforms = st.builds(
    lambda s, rv, t, seed: (np.array(s), np.array(rv), np.array(t), seed),
    st.lists(st.floats(0.3, 3.0), min_size=3, max_size=3),
    st.lists(st.floats(-0.5, 0.5), min_size=3, max_size=3),
    st.lists(st.floats(-2.0, 2.0), min_size=3, max_size=3),
    st.integers(0, 2**16),
)


@settings(max_examples=40, deadline=None)
@given(transforms, st.floats(0.0, 2.0))
def test_estimators_never_increase_the_objective(sample, noise):
    """For any fixed noisy weighted pairs and any start, a step does not raise Σ w‖T(p) − q‖²."""
    s, rv, t, seed = sample
    rng = np.random.default_rng(seed)
    p = _points(rng, 200)
    truth = ScaledTransform(s, Rotation.from_rotvec(rv).as_matrix(), t)
    q = truth.apply(p) + rng.normal(0, noise, p.shape)
    w = rng.random(len(p))
    w /= w.sum()
    start = ScaledTransform(
        rng.uniform(0.5, 2.0, 3), Rotation.random(random_state=seed).as_matrix(), rng.normal(size=3)
    )
    f0 = weighted_objective(start, p, q, w)
    aniso = AnisotropicSimilarityEstimator(LOW, HIGH).estimate(p, q, w, start)
    assert weighted_objective(aniso, p, q, w) <= f0 * (1 + 1e-12)
    iso = IsotropicSimilarityEstimator(0.01, 100.0).estimate(p, q, w, start)
    assert weighted_objective(iso, p, q, w) <= f0 * (1 + 1e-12)
    coupled_start = ScaledTransform.from_scale([1.0, 0.8, 1.2])
    coupled = CoupledScaleEstimator(0.8, LOW, HIGH).estimate(p, q, w, coupled_start)
    assert weighted_objective(coupled, p, q, w) <= weighted_objective(coupled_start, p, q, w) * (1 + 1e-12)
    assert np.isclose(coupled.scale[1], 0.8 * coupled.scale[0])


@settings(max_examples=25, deadline=None)
@given(transforms)
def test_coupled_closed_form_is_the_minimum(sample):
    """Perturbing the closed-form (s_h, s_v) in any direction never lowers the objective."""
    s, _, _, seed = sample
    rng = np.random.default_rng(seed)
    p = _points(rng, 150)
    q = p * s + rng.normal(0, 0.3, p.shape)
    w = _uniform(len(p))
    best = CoupledScaleEstimator(1.3, LOW, HIGH).estimate(p, q, w, ScaledTransform.identity())
    f = weighted_objective(best, p, q, w)
    for dh, dv in ((1e-3, 0), (-1e-3, 0), (0, 1e-3), (0, -1e-3)):
        h, v = best.scale[0] * (1 + dh), best.scale[2] * (1 + dv)
        other = ScaledTransform.from_scale([h, 1.3 * h, v])
        assert weighted_objective(other, p, q, w) >= f


def test_locked_axis_keeps_its_scale(rng):
    p = _points(rng)
    truth = ScaledTransform([1.2, 0.9, 1.5], np.eye(3), [0.0, 0.0, 0.3])
    locked = np.array([False, False, True])
    start = ScaledTransform.from_scale([1.0, 1.0, 1.1])
    est = AnisotropicSimilarityEstimator(LOW, HIGH, locked=locked).estimate(
        p, truth.apply(p), _uniform(len(p)), start
    )
    assert est.scale[2] == pytest.approx(1.1)


priors = st.builds(PosePrior, st.floats(0.0, 5.0), st.floats(0.0, 50.0))


@settings(max_examples=40, deadline=None)
@given(transforms, priors)
def test_estimators_with_a_pose_prior_never_increase_the_penalised_objective(sample, prior):
    """With the identity-centred prior the closed forms minimise Σ w‖T(p) − q‖² + prior exactly."""
    s, rv, t, seed = sample
    rng = np.random.default_rng(seed)
    p = _points(rng, 200)
    truth = ScaledTransform(s, Rotation.from_rotvec(rv).as_matrix(), t)
    q = truth.apply(p) + rng.normal(0, 0.2, p.shape)
    w = _uniform(len(p))
    start = ScaledTransform(rng.uniform(0.5, 2.0, 3), Rotation.random(random_state=seed).as_matrix(), t)

    def total(T):
        return weighted_objective(T, p, q, w) + prior.penalty(T)

    for estimator in (
        AnisotropicSimilarityEstimator(LOW, HIGH, prior=prior),
        IsotropicSimilarityEstimator(0.01, 100.0, prior=prior),
    ):
        est = estimator.estimate(p, q, w, start)
        assert total(est) <= total(start) * (1 + 1e-12)
        assert estimator.penalty(est) == pytest.approx(prior.penalty(est))


@settings(max_examples=25, deadline=None)
@given(transforms, priors)
def test_kabsch_with_a_prior_is_the_minimum(sample, prior):
    """Perturbing the prior-aware Kabsch solution (R, t) never lowers the penalised objective."""
    s, rv, t, seed = sample
    rng = np.random.default_rng(seed)
    p = _points(rng, 150) * s
    q = p @ Rotation.from_rotvec(rv).as_matrix().T + t + rng.normal(0, 0.3, p.shape)
    w = _uniform(len(p))
    R, t_est = weighted_kabsch(p, q, w, prior)
    best = ScaledTransform(np.ones(3), R, t_est)
    f = weighted_objective(best, p, q, w) + prior.penalty(best)
    for k in range(6):
        step = np.zeros(6)
        step[k] = 1e-4
        for sign in (1.0, -1.0):
            R2 = Rotation.from_rotvec(sign * step[:3]).as_matrix() @ R
            other = ScaledTransform(np.ones(3), R2, t_est + sign * step[3:])
            assert weighted_objective(other, p, q, w) + prior.penalty(other) >= f - 1e-12


def test_a_strong_translation_prior_keeps_the_camera(rng):
    """λ_t → ∞ pins t at 0; the scales then come from the uncentred line fits q' ≈ s·p."""
    p = _points(rng)
    truth = ScaledTransform([1.2, 0.9, 1.4], np.eye(3), [0.3, -0.2, 0.1])
    est = AnisotropicSimilarityEstimator(LOW, HIGH, prior=PosePrior(1e9)).estimate(
        p, truth.apply(p), _uniform(len(p)), ScaledTransform.identity()
    )
    assert np.linalg.norm(est.translation) < 1e-6
    free = AnisotropicSimilarityEstimator(LOW, HIGH).estimate(
        p, truth.apply(p), _uniform(len(p)), ScaledTransform.identity()
    )
    assert np.allclose(free.translation, truth.translation, atol=1e-6)
    with pytest.raises(ValidationError, match="pose prior weights"):
        PosePrior(-1.0)


def test_pose_prior_penalty_is_the_chord_of_the_turn():
    turn = ScaledTransform(np.ones(3), Rotation.from_rotvec([0.0, 0.0, 0.1]).as_matrix(), [0.3, 0.0, 0.4])
    prior = PosePrior.at_range(0.5, 2.0)  # λ on the shift, λ·ℓ² on 3 − tr R
    chord = 2.0 * 2.0 * np.sin(0.05)  # a point 2 m from the axis moves by this
    assert prior.penalty(turn) == pytest.approx(0.5 * 0.25 + 0.5 * chord**2)


# ---- Gauss–Newton refinement (point-to-point + the range term)


def test_gauss_newton_exact_recovery(rng):
    p = _points(rng)
    R = Rotation.from_rotvec([0.05, -0.1, 0.12]).as_matrix()
    truth = ScaledTransform([1.4, 0.7, 1.1], R, [0.3, -0.2, 0.1])
    est = GaussNewtonEstimator(LOW, HIGH, iterations=50).estimate(
        p, truth.apply(p), _uniform(len(p)), ScaledTransform.identity()
    )
    assert np.allclose(est.scale, truth.scale, rtol=1e-8)
    assert rotation_angle(est.rotation @ R.T) < 1e-8
    assert np.allclose(est.translation, truth.translation, atol=1e-8)


@settings(max_examples=25, deadline=None)
@given(transforms, st.floats(0.05, 1.0))
def test_gauss_newton_finds_the_block_minimum(sample, noise):
    """Two ways to the same point-to-point minimum: LM on (log s, ω, t) and alternating exact blocks."""
    s, rv, t, seed = sample
    rng = np.random.default_rng(seed)
    p = _points(rng, 200)
    truth = ScaledTransform(s, Rotation.from_rotvec(rv).as_matrix(), t)
    q = truth.apply(p) + rng.normal(0, noise, p.shape)
    w = _uniform(len(p))
    block = AnisotropicSimilarityEstimator(LOW, HIGH, inner_iterations=5000, inner_tolerance=0.0).estimate(
        p, q, w, truth
    )
    lm = GaussNewtonEstimator(LOW, HIGH, iterations=100).estimate(p, q, w, truth)
    assert weighted_objective(lm, p, q, w) <= weighted_objective(block, p, q, w) * (1 + 1e-9)
    # (at σ 0.75 m the minimum is flat along a scale: the block method stopped 1.04e-5 short of LM
    # in relative scale on one drawn case, its objective still no lower; 1e-4 is that, with room)
    assert np.allclose(lm.scale, block.scale, rtol=1e-4)


@settings(max_examples=25, deadline=None)
@given(transforms, st.floats(0.0, 1.0), st.floats(0.0, 50.0))
def test_gauss_newton_never_increases_its_objective(sample, noise, plane_weight):
    """With or without the range term and a pose prior, a step never raises the objective."""
    s, rv, t, seed = sample
    rng = np.random.default_rng(seed)
    p = _points(rng, 200)
    q = ScaledTransform(s, Rotation.from_rotvec(rv).as_matrix(), t).apply(p) + rng.normal(0, noise, p.shape)
    w = _uniform(len(p))
    normals = rng.normal(size=p.shape)
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    planes = (normals, plane_weight * w)
    start = ScaledTransform(rng.uniform(0.5, 2.0, 3), Rotation.random(random_state=seed).as_matrix(), t)
    estimator = GaussNewtonEstimator(LOW, HIGH, prior=PosePrior(0.1, 1.0))
    est = estimator.estimate(p, q, w, start, planes)
    assert estimator.objective(est, p, q, w, planes) <= estimator.objective(start, p, q, w, planes)


def test_the_range_term_fixes_the_height_of_a_grazing_ground(rng):
    """A ground 0.25 m below the camera seen at 3–15° from 1–5 m: the imagined ground is 2 cm too
    high. The range term (point-to-plane over cos incidence) weighs that height error as the
    depth error it causes (×4–19); the point-to-point term alone weighs it once."""
    x, y = rng.uniform(1.0, 5.0, 400), rng.uniform(-1.0, 1.0, 400)
    q = np.stack([x, y, np.full(400, -0.25)], axis=1)
    p = q + np.array([0.0, 0.0, 0.02])
    normals = np.tile([0.0, 0.0, 1.0], (400, 1))
    incidence = 0.25 / np.linalg.norm(q, axis=1)  # cos between the normal and the ray
    w = _uniform(400)
    start = ScaledTransform.identity()
    locked = np.array([True, True, True])  # only R and t move
    estimator = GaussNewtonEstimator(LOW, HIGH, locked=locked)
    planes = (normals, w * 10.0 / np.maximum(incidence, 0.2) ** 2)
    f0 = estimator.objective(start, p, q, w, None)
    with_range = estimator.objective(start, p, q, w, planes)
    assert with_range > 50 * f0  # the height error, seen along the rays
    est = estimator.estimate(p, q, w, start, planes)
    assert np.allclose(est.apply(p)[:, 2], -0.25, atol=1e-6)
