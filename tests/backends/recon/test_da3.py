"""Depth Anything 3 through the real build and loading path, with random weights at a tiny size on CPU.

No pretrained weights are reachable offline, so these tests check what random weights can show:
the network the bundled config builds, shapes and conventions of its outputs, the first frame as
the reference view, and a checkpoint saved the way the Hugging Face release was saved, loaded back
through the path real weights take.
"""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

from tadreamer._deps import is_available
from tadreamer.errors import ConfigError, InputFileError, ValidationError

_MISSING = not (is_available("torch") and is_available("depth_anything_3"))
if _MISSING and os.environ.get(
    "CI"
):  # CI installs them (make install): a silent skip would hide a broken install
    pytest.fail("CI lacks torch or the depth-anything-3 wheel: run `make install-da3`", pytrace=False)

pytestmark = [
    pytest.mark.slow,  # ~10 s of CPU: torch import, building da3-small, a few forward passes
    pytest.mark.skipif(
        _MISSING,
        reason="needs the [da3] extra and the depth-anything-3 wheel (make install-da3)",
    ),
]

RES = 42  # a 64×48 clip becomes 42×28: the smallest that keeps two patch rows


@pytest.fixture(scope="module")
def da3():
    import torch

    from tadreamer.backends.recon import da3

    torch.manual_seed(0)
    torch.set_num_threads(2)
    net = da3.build_network("da3-small")
    return (
        da3,
        net,
        da3.DA3Reconstructor(net, model="da3-small", device=da3.select_device("cpu"), process_res=RES),
    )


@pytest.fixture(scope="module")
def frames():
    rng = np.random.default_rng(3)
    base = rng.integers(0, 255, (48, 64, 3), dtype=np.uint8)
    return np.stack([np.roll(base, 3 * i, axis=1) for i in range(3)])  # a panning camera


@pytest.fixture(scope="module")
def prediction(da3, frames):
    _, _, reconstructor = da3
    return reconstructor.predict(frames)


def test_processing_sizes_follow_the_longest_side_and_the_patch():
    from tadreamer.backends.recon.da3 import processed_size

    assert processed_size(1280, 720, 504) == (504, 280)
    assert processed_size(640, 480, 504) == (504, 378)
    assert processed_size(480, 640, 504) == (378, 504)
    assert processed_size(64, 48, RES) == (42, 28)


def test_outputs_have_the_contract_shapes_and_conventions(prediction, frames):
    k = len(frames)
    assert prediction.depth.shape == (k, 28, 42) and prediction.confidence.shape == (k, 28, 42)
    assert prediction.extrinsics.shape == (k, 3, 4) and prediction.intrinsics.shape == (k, 3, 3)
    assert prediction.images.shape == (k, 28, 42, 3) and prediction.images.dtype == np.uint8
    assert np.all(prediction.depth > 0) and np.all(np.isfinite(prediction.depth))
    R = prediction.extrinsics[:, :, :3]
    np.testing.assert_allclose(R @ R.transpose(0, 2, 1), np.broadcast_to(np.eye(3), R.shape), atol=1e-5)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-5)
    np.testing.assert_allclose(prediction.intrinsics[:, 0, 2], 21.0)  # principal point at the centre
    np.testing.assert_allclose(prediction.intrinsics[:, 1, 2], 14.0)


def test_fusion_into_frame_0(prediction):
    from tadreamer.reconstruct import FusionOptions, fuse

    rec = prediction.to_reconstruction([0.0, 0.5, 1.0], "da3")
    np.testing.assert_allclose(rec.T_cam0_cam[0], np.eye(4), atol=1e-5)
    R = rec.T_cam0_cam[:, :3, :3]
    np.testing.assert_allclose(R @ R.transpose(0, 2, 1), np.broadcast_to(np.eye(3), R.shape), atol=1e-5)
    cloud = fuse(rec, FusionOptions.raw())
    assert len(cloud) == 3 * 28 * 42 and cloud.rgb is not None
    first = cloud.points[cloud.attributes["frame"] == 0]
    np.testing.assert_allclose(first[:, 0], rec.depth[0].ravel(), rtol=1e-4)  # frame 0: forward = depth


def test_frame_order_is_kept_and_the_first_frame_is_the_reference(da3, frames, prediction):
    _, _, reconstructor = da3
    swapped = reconstructor.predict(frames[[0, 2, 1]])
    np.testing.assert_allclose(swapped.depth[[0, 2, 1]], prediction.depth, rtol=1e-3, atol=1e-4)
    T = prediction.to_reconstruction([0, 1, 2], "da3").T_cam0_cam
    T_swapped = swapped.to_reconstruction([0, 1, 2], "da3").T_cam0_cam
    np.testing.assert_allclose(T_swapped[[0, 2, 1]], T, atol=1e-3)


def test_a_checkpoint_saved_like_the_release_loads_back(da3, frames, prediction, tmp_path):
    module, net, _ = da3
    folder = module.save_checkpoint(net, "da3-small", tmp_path / "DA3-SMALL")
    from safetensors import safe_open

    with safe_open(str(folder / "model.safetensors"), "pt") as f:
        keys = list(f.keys())
    assert all(k.startswith("model.") for k in keys)
    assert len(keys) < len(net.state_dict())  # tied tensors were dropped, as save_model does
    assert json.loads((folder / "config.json").read_text()) == {"model_name": "da3-small"}
    for weights in (folder, folder / "model.safetensors"):
        file = module.resolve_weights("da3-small", weights)
        loaded = module.load_weights(module.build_network("da3-small"), file)
        again = module.DA3Reconstructor(
            loaded, model="da3-small", device=module.select_device("cpu"), process_res=RES
        )
        np.testing.assert_array_equal(again.predict(frames).depth, prediction.depth)
    # the Hugging Face cache layout is found offline
    snapshot = tmp_path / "hub" / "models--depth-anything--DA3-SMALL" / "snapshots" / "abc123"
    snapshot.mkdir(parents=True)
    (snapshot / "model.safetensors").symlink_to(folder / "model.safetensors")
    (tmp_path / "hub" / "models--depth-anything--DA3-SMALL" / "refs").mkdir()
    (tmp_path / "hub" / "models--depth-anything--DA3-SMALL" / "refs" / "main").write_text("abc123")
    assert (
        module.resolve_weights("da3-small", None, cache_dir=tmp_path / "hub")
        == snapshot / "model.safetensors"
    )


def test_wrong_or_missing_weights_say_what_to_do(da3, tmp_path):
    module, net, _ = da3
    missing = (
        r"no weights for da3-large: download depth-anything/DA3-LARGE-1\.1 "
        r".*the older depth-anything/DA3-LARGE,"
    )
    with pytest.raises(ConfigError, match=missing):
        module.resolve_weights("da3-large", None, cache_dir=tmp_path / "empty-hub")
    with pytest.raises(InputFileError, match="weights not found"):
        module.resolve_weights("da3-small", tmp_path / "nowhere")
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputFileError, match=r"no model\.safetensors in this folder"):
        module.resolve_weights("da3-small", tmp_path / "empty")
    folder = module.save_checkpoint(net, "da3-small", tmp_path / "ckpt")
    with pytest.raises(ConfigError, match="names the model 'da3-small', but --model is 'da3-base'"):
        module.resolve_weights("da3-base", folder)
    (folder / "config.json").unlink()
    with pytest.raises(InputFileError, match=r"weights (do not fit this network|are for another model)"):
        module.load_weights(module.build_network("da3-base"), folder / "model.safetensors")
    broken = tmp_path / "broken.safetensors"
    broken.write_bytes(b"\x00" * 16)
    with pytest.raises(InputFileError, match="not a readable safetensors file"):
        module.load_weights(net, broken)


def test_devices_and_models_are_checked(da3):
    import torch

    module, _, _ = da3
    assert module.select_device("auto").type == ("cuda" if torch.cuda.is_available() else "cpu")
    if not torch.cuda.is_available():
        with pytest.raises(ConfigError, match="no CUDA device"):
            module.select_device("cuda")
    with pytest.raises(ConfigError, match="unknown device 'gpu7'"):
        module.select_device("gpu7")
    assert module.canonical_model("nested") == "da3nested-giant-large"
    with pytest.raises(ConfigError, match="predicts depth only"):
        module.DA3Reconstructor.load(module.DA3Options(model="metric-large"))
    with pytest.raises(ValidationError, match="uint8"):
        module.preprocess(np.zeros((2, 8, 8, 3), np.float32), 42)


def test_the_3dgs_branch_is_left_out_and_its_tensors_skipped(da3, tmp_path):
    import torch
    from safetensors.torch import load_file, save_file

    module, net, _ = da3
    cfg, registry = module._da3_modules()
    giant = cfg.load_config(registry.MODEL_REGISTRY["da3-giant"])
    assert module._drop_gs_branches(giant) == ["gs_head.", "gs_adapter."] and "gs_head" not in giant
    nested = cfg.load_config(registry.MODEL_REGISTRY["da3nested-giant-large"])
    assert module._drop_gs_branches(nested) == ["da3.gs_head.", "da3.gs_adapter."]
    # a release checkpoint carries the branch's tensors: they are skipped, anything else is refused
    folder = module.save_checkpoint(net, "da3-small", tmp_path / "ckpt")
    tensors = load_file(str(folder / "model.safetensors"))
    fresh = module.build_network("da3-small")
    fresh.skipped_prefixes = ("gs_head.",)
    save_file({**tensors, "model.gs_head.w": torch.zeros(2)}, str(tmp_path / "with_gs.safetensors"))
    module.load_weights(fresh, tmp_path / "with_gs.safetensors")
    save_file({**tensors, "model.extra.w": torch.zeros(2)}, str(tmp_path / "extra.safetensors"))
    with pytest.raises(InputFileError, match=r"1 unexpected \(e\.g\. model\.extra\.w\)"):
        module.load_weights(fresh, tmp_path / "extra.safetensors")


def test_large_giant_and_nested_resolve_to_the_retrained_1_1_checkpoints():
    # DA3 README (Model Cards): the -1.1 models were retrained after a training bug fix; the
    # original DA3-LARGE, DA3-GIANT and DA3NESTED-GIANT-LARGE are deprecated
    from tadreamer.backends.recon.da3 import DA3_MODELS, DEPRECATED_REPOS

    assert DA3_MODELS["da3-large"] == "depth-anything/DA3-LARGE-1.1"
    assert DA3_MODELS["da3-giant"] == "depth-anything/DA3-GIANT-1.1"
    assert DA3_MODELS["da3nested-giant-large"] == "depth-anything/DA3NESTED-GIANT-LARGE-1.1"
    assert set(DEPRECATED_REPOS) == {"da3-large", "da3-giant", "da3nested-giant-large"}
    assert not any(repo.endswith("-1.1") for repo in DEPRECATED_REPOS.values())
    # the small, base, metric and mono models have no 1.1 release
    assert DA3_MODELS["da3-small"] == "depth-anything/DA3-SMALL"
    assert DA3_MODELS["da3metric-large"] == "depth-anything/DA3METRIC-LARGE"
