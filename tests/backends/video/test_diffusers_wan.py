"""Local Wan through diffusers: argument plumbing with an injected pipeline, and (when the
``[local-video]`` extra is installed) a tiny random-weight WanImageToVideoPipeline saved to disk and
loaded back by the backend."""

from __future__ import annotations

import asyncio
from types import SimpleNamespace

import numpy as np
import pytest
from PIL import Image

from tadreamer._deps import is_available
from tadreamer.backends import backend_class
from tadreamer.backends.video.diffusers_wan import DiffusersWan, component_dtypes, frame_count, frame_size
from tadreamer.errors import ConfigError, InputFileError, MissingDependencyError, ValidationError
from tadreamer.imagine.protocols import VideoGenerator, VideoRequest
from tadreamer.io.video import probe_video, read_video

LOCAL_VIDEO = all(is_available(m) for m in ("torch", "diffusers", "transformers", "ftfy"))


class FakePipeline:
    """Stands in for WanImageToVideoPipeline: records each call, returns frames in [0, 1]."""

    vae_scale_factor_spatial = 8
    vae_scale_factor_temporal = 4
    transformer = SimpleNamespace(config=SimpleNamespace(patch_size=(1, 2, 2)))

    def __init__(self) -> None:
        self.calls: list[dict] = []

    def __call__(self, **kwargs):
        self.calls.append(kwargs)
        shape = (kwargs["num_frames"], kwargs["height"], kwargs["width"], 3)
        level = np.random.default_rng(kwargs["generator"][1]).random(dtype=np.float32)
        return SimpleNamespace(frames=[np.full(shape, level, np.float32)])  # flat frames encode fast


@pytest.fixture
def frame(tmp_path):
    path = tmp_path / "first.png"
    Image.fromarray(np.zeros((360, 640, 3), np.uint8)).save(path)
    return path


def make(pipe, **kwargs) -> DiffusersWan:
    return DiffusersWan(
        "/models/wan-i2v", pipeline=pipe, make_generator=lambda seed: ("generator", seed), **kwargs
    )


def test_sizes_follow_the_image_aspect_and_the_vae_multiples():
    assert frame_size(480, 832, 480 * 832, 16) == (480, 832)
    assert frame_size(360, 640, 720 * 1280, 16) == (720, 1280)
    h, w = frame_size(1080, 1440, 480 * 832, 16)
    assert h % 16 == 0 and w % 16 == 0 and abs(h / w - 0.75) < 0.03
    assert frame_count(5.0, 16.0) == 81 and frame_count(2.0, 24.0) == 49 and frame_count(0.1, 16.0) == 5


def test_the_call_carries_prompt_seed_size_frames_and_guidance(frame, tmp_path):
    pipe = FakePipeline()
    gen = make(pipe, num_inference_steps=30, guidance_scale=4.0, fps=16.0)
    assert isinstance(gen, VideoGenerator)
    request = VideoRequest(frame, "fly over the wall", seed=11, duration_s=2.0, resolution="480P")
    result = asyncio.run(gen.generate(request, tmp_path / "c.mp4", tmp_path / "s.json"))
    (call,) = pipe.calls
    assert call["prompt"] == "fly over the wall" and call["negative_prompt"] is None
    assert (call["height"], call["width"]) == (464, 832)  # 16:9 within 480x832 pixels, multiples of 16
    assert call["image"].size == (832, 464)
    assert call["num_frames"] == 33 and call["num_inference_steps"] == 30 and call["guidance_scale"] == 4.0
    assert call["generator"] == ("generator", 11) and call["output_type"] == "np"
    assert (
        result.ok
        and result.seed == 11
        and result.backend == "diffusers"
        and result.model == "/models/wan-i2v"
    )
    assert result.usage.video_seconds == 2.0 and result.usage.requests == 0
    info = probe_video(result.path)
    assert (info.frame_count, info.width, info.height, info.fps) == (33, 832, 464, 16.0)


def test_the_same_seed_gives_the_same_video(frame, tmp_path):
    gen = make(FakePipeline(), fps=8.0, pixel_area=64 * 112)
    request = VideoRequest(first_frame=frame, prompt="go", seed=4, duration_s=1.0)
    a = asyncio.run(gen.generate(request, tmp_path / "a.mp4", tmp_path / "s"))
    b = asyncio.run(gen.generate(request, tmp_path / "b.mp4", tmp_path / "s"))
    assert np.array_equal(read_video(a.path)[0], read_video(b.path)[0])


def test_concurrent_candidates_run_one_at_a_time(frame, tmp_path):
    active = []

    class Exclusive(FakePipeline):
        def __call__(self, **kwargs):
            active.append(1)
            assert len(active) == 1, "two generations at once"
            try:
                return super().__call__(**kwargs)
            finally:
                active.pop()

    gen = make(Exclusive(), fps=8.0, pixel_area=64 * 112)

    async def round_():
        requests = [VideoRequest(first_frame=frame, prompt="go", seed=s, duration_s=1.0) for s in range(3)]
        return await asyncio.gather(
            *(gen.generate(r, tmp_path / f"c{r.seed}.mp4", tmp_path / f"s{r.seed}") for r in requests)
        )

    assert all(r.ok for r in asyncio.run(round_()))


def test_bad_settings_are_refused(frame, tmp_path):
    with pytest.raises(ConfigError, match="offload must be"):
        make(FakePipeline(), offload="disk")
    with pytest.raises(ConfigError, match="device is the CPU"):
        make(FakePipeline(), offload="model", device="cpu")
    with pytest.raises(ValidationError, match="resolution must be one of"):
        asyncio.run(
            make(FakePipeline()).generate(
                VideoRequest(frame, "go", 1, resolution="4K"), tmp_path / "o.mp4", tmp_path
            )
        )


def test_the_table_names_the_backend():
    assert backend_class("video", "diffusers") is DiffusersWan


@pytest.mark.skipif(LOCAL_VIDEO, reason="the [local-video] extra is installed here")
def test_without_the_extra_the_error_says_what_to_install(tmp_path):
    with pytest.raises(MissingDependencyError, match=r"pip install 'tadreamer\[local-video\]'"):
        DiffusersWan(tmp_path)


@pytest.mark.skipif(not LOCAL_VIDEO, reason="the [local-video] extra is not installed")
def test_a_folder_without_a_pipeline_is_refused(tmp_path):
    with pytest.raises(InputFileError, match=r"no model_index\.json"):
        DiffusersWan(tmp_path)


# --------------------------------------------------------------------------- a real (tiny) pipeline


def _tiny_pipeline(folder):
    """A random-weight WanImageToVideoPipeline small enough for a CPU, saved in diffusers' layout."""
    import torch
    from diffusers import (
        AutoencoderKLWan,
        FlowMatchEulerDiscreteScheduler,
        WanImageToVideoPipeline,
        WanTransformer3DModel,
    )
    from tokenizers import Tokenizer, models, pre_tokenizers
    from transformers import (
        CLIPImageProcessor,
        CLIPVisionConfig,
        CLIPVisionModel,
        PreTrainedTokenizerFast,
        UMT5Config,
        UMT5EncoderModel,
    )

    torch.manual_seed(0)
    vocab = {"<pad>": 0, "</s>": 1, "<unk>": 2}
    for word in ["fly", "over", "the", "wall", "go", "to", "red", "box"]:
        vocab.setdefault(word, len(vocab))
    words = Tokenizer(models.WordLevel(vocab=vocab, unk_token="<unk>"))
    words.pre_tokenizer = pre_tokenizers.Whitespace()
    special = {"pad_token": "<pad>", "eos_token": "</s>", "unk_token": "<unk>"}
    pipe = WanImageToVideoPipeline(
        tokenizer=PreTrainedTokenizerFast(tokenizer_object=words, **special),
        text_encoder=UMT5EncoderModel(
            UMT5Config(vocab_size=16, d_model=32, d_kv=8, d_ff=32, num_layers=1, num_heads=2,
                       relative_attention_num_buckets=8, relative_attention_max_distance=16)
        ),
        vae=AutoencoderKLWan(base_dim=3, z_dim=16, dim_mult=[1, 1, 1, 1], num_res_blocks=1,
                             temperal_downsample=[False, True, True]),
        scheduler=FlowMatchEulerDiscreteScheduler(shift=7.0),
        image_processor=CLIPImageProcessor(crop_size=32, size=32),
        image_encoder=CLIPVisionModel(
            CLIPVisionConfig(hidden_size=4, projection_dim=4, num_hidden_layers=2, num_attention_heads=2,
                             image_size=32, intermediate_size=16, patch_size=1)
        ),
        transformer=WanTransformer3DModel(
            patch_size=(1, 2, 2), num_attention_heads=2, attention_head_dim=12, in_channels=36,
            out_channels=16, text_dim=32, freq_dim=256, ffn_dim=32, num_layers=2, cross_attn_norm=True,
            qk_norm="rms_norm_across_heads", rope_max_seq_len=32, image_dim=4,
        ),
    )  # fmt: skip
    pipe.save_pretrained(folder)
    return folder


@pytest.mark.slow
@pytest.mark.skipif(not LOCAL_VIDEO, reason="the [local-video] extra is not installed")
def test_a_tiny_random_pipeline_loads_from_disk_and_generates(tmp_path):
    folder = _tiny_pipeline(tmp_path / "tiny-wan")
    frame = tmp_path / "first.png"
    Image.fromarray(np.random.default_rng(0).integers(0, 255, (48, 64, 3), dtype=np.uint8)).save(frame)
    gen = DiffusersWan(folder, device="cpu", num_inference_steps=2, fps=4.0, pixel_area=32 * 48)
    request = VideoRequest(
        first_frame=frame, prompt="fly over the wall", seed=3, duration_s=2.0, resolution="480P"
    )
    a = asyncio.run(gen.generate(request, tmp_path / "a.mp4", tmp_path / "s"))
    b = asyncio.run(gen.generate(request, tmp_path / "b.mp4", tmp_path / "s"))
    c = asyncio.run(
        gen.generate(
            VideoRequest(frame, "fly over the wall", 4, duration_s=2.0), tmp_path / "c.mp4", tmp_path
        )
    )
    info = probe_video(a.path)
    assert a.ok and info.frame_count == 9 and (info.height, info.width) == (32, 32)
    assert np.array_equal(read_video(a.path)[0], read_video(b.path)[0])  # the seed decides the video
    assert not np.array_equal(read_video(a.path)[0], read_video(c.path)[0])


def test_the_vae_and_image_encoder_stay_float32_as_in_diffusers_wan_example(tmp_path):
    # diffusers' Wan I2V example: CLIPVisionModel and AutoencoderKLWan in torch.float32, the
    # pipeline (transformer, text encoder) in torch.bfloat16
    for name in ("transformer", "text_encoder", "image_encoder", "vae", "tokenizer", "scheduler"):
        (tmp_path / name).mkdir()
    assert component_dtypes(tmp_path, "bfloat16") == {
        "transformer": "bfloat16",
        "text_encoder": "bfloat16",
        "image_encoder": "float32",
        "vae": "float32",
    }
    (tmp_path / "image_encoder").rmdir()  # Wan 2.2: no image encoder
    assert "image_encoder" not in component_dtypes(tmp_path, "bfloat16")


@pytest.mark.slow
@pytest.mark.skipif(not LOCAL_VIDEO, reason="the [local-video] extra is not installed")
def test_a_bfloat16_pipeline_keeps_its_vae_and_image_encoder_in_float32(tmp_path):
    import torch

    folder = _tiny_pipeline(tmp_path / "tiny-wan")
    pipe = DiffusersWan(folder, device="cpu", dtype="bfloat16")._loaded()
    assert pipe.vae.dtype == torch.float32 and pipe.image_encoder.dtype == torch.float32
    assert pipe.transformer.dtype == torch.bfloat16 and pipe.text_encoder.dtype == torch.bfloat16
