"""The NavDreamer baseline's geometry with stand-in networks of known output (no π³/MoGe-2 weights offline).

The stand-ins return what the real networks would for a known scene: π³ a point map and poses at
1/S of the metric scale, MoGe-2 the metric depth. The backend must recover metric depth, metric
camera translations (``S·t``) and the intrinsics.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from tadreamer.backends.recon.navdreamer import NavDreamerReconstructor, intrinsics_from_points
from tadreamer.errors import MissingDependencyError, ValidationError
from tadreamer.frames import invert_transform, make_transform

W, H = 42, 28  # the processed size of a 64×48 clip at process_res 42
K_TRUE = np.array([[30.0, 0.0, 20.5], [0.0, 31.0, 13.5], [0.0, 0.0, 1.0]])
S_TRUE = 3.0


def _scene(rng, k=3):
    """Metric depth maps and camera-to-world poses of k views."""
    depth = rng.uniform(2.0, 12.0, (k, H, W))
    poses = [np.eye(4)]
    for _ in range(k - 1):
        R = Rotation.from_rotvec(rng.normal(0, 0.05, 3)).as_matrix()
        poses.append(make_transform(R, rng.normal(0, 1.0, 3)))
    return depth, np.stack(poses)


def _stand_ins(depth, c2w):
    vv, uu = np.mgrid[0:H, 0:W]
    rays = np.stack(
        [(uu - K_TRUE[0, 2]) / K_TRUE[0, 0], (vv - K_TRUE[1, 2]) / K_TRUE[1, 1], np.ones_like(uu)], -1
    )
    local = depth[..., None] * rays / S_TRUE
    relative_c2w = c2w.copy()
    relative_c2w[:, :3, 3] /= S_TRUE

    def pi3(images):
        assert images.shape == (len(depth), 3, H, W) and images.dtype == np.float32 and images.max() <= 1.0
        conf = np.full(depth.shape, 0.9)
        conf[:, :2] = 0.01  # an unconfident strip
        return {"local_points": local, "conf": conf, "camera_poses": relative_c2w}

    calls = iter(range(len(depth)))

    def moge(image):
        assert image.shape == (3, H, W)
        i = next(calls)
        metric = depth[i].copy()
        metric[:, :3] = 50.0  # out of range: ignored
        return {"depth": metric, "mask": np.ones((H, W), bool)}

    return pi3, moge


def test_recovers_metric_depth_translations_and_intrinsics(rng):
    depth, c2w = _scene(rng)
    pi3, moge = _stand_ins(depth, c2w)
    backend = NavDreamerReconstructor(pi3, moge, process_res=42)
    frames = rng.integers(0, 255, (3, 48, 64, 3), dtype=np.uint8)
    prediction, scale = backend.predict(frames)
    assert scale.scale == pytest.approx(S_TRUE) and scale.log_mad == pytest.approx(0.0, abs=1e-9)
    np.testing.assert_allclose(prediction.depth, depth, rtol=1e-6)
    np.testing.assert_allclose(prediction.intrinsics, np.broadcast_to(K_TRUE, (3, 3, 3)), atol=1e-6)
    rec = prediction.to_reconstruction([0.0, 0.5, 1.0], backend.name)
    for i in range(3):
        np.testing.assert_allclose(rec.T_cam0_cam[i], invert_transform(c2w[0]) @ c2w[i], atol=1e-9)
    assert rec.source == "navdreamer" and rec.images.shape == (3, H, W, 3)


def test_intrinsics_from_points_need_enough_points():
    with pytest.raises(ValidationError, match="only 0 valid points"):
        intrinsics_from_points(np.zeros((4, 4, 3)))


def test_bad_network_output_is_an_error(rng):
    depth, c2w = _scene(rng)
    pi3, moge = _stand_ins(depth, c2w)
    backend = NavDreamerReconstructor(lambda x: {**pi3(x), "camera_poses": c2w[:2]}, moge, process_res=42)
    with pytest.raises(ValidationError, match="π³ returned"):
        backend.predict(rng.integers(0, 255, (3, 48, 64, 3), dtype=np.uint8))


def test_loading_without_the_packages_says_what_to_install():
    from tadreamer._deps import is_available

    if is_available("pi3") and is_available("moge"):
        pytest.skip("π³ and MoGe-2 are installed here")
    with pytest.raises(MissingDependencyError, match=r"π³ is not on PyPI|dlr-moge"):
        NavDreamerReconstructor.load(device="cpu")


def test_the_pi3_hint_names_its_code_repository_not_its_weights():
    # the authors' README: `git clone https://github.com/yyfz/Pi3.git`; yyfz233/Pi3 is the
    # Hugging Face id of the weights (`Pi3.from_pretrained("yyfz233/Pi3")`)
    from tadreamer.backends.recon import navdreamer

    assert "https://github.com/yyfz/Pi3" in navdreamer.PI3_HINT
    assert "yyfz233" not in navdreamer.PI3_HINT
    assert navdreamer.PI3_REPO == "yyfz233/Pi3"
