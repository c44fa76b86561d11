"""Local Wan image-to-video through diffusers' ``WanImageToVideoPipeline`` (extra ``[local-video]``).

The pipeline is loaded from a local folder in diffusers' layout (``from_pretrained(path,
local_files_only=True)``: nothing is downloaded), once, on the first generation. Each video is
drawn from ``torch.Generator(generator_device).manual_seed(seed)``; the default generator device is
the CPU, so the initial noise, and hence the video for a seed, is the same whichever GPU runs the
model. Frames come back as floats in [0, 1] and are written as H.264 MP4 with
:func:`tadreamer.io.video.write_video`.

Size follows the first frame's aspect ratio within the pixel area of the requested resolution
(480P: 480×832, 720P: 720×1280, 1080P: 1080×1920), each side a multiple of the VAE's spatial
factor times the transformer's patch (16 for Wan 2.1/2.2); the frame count is ``duration·fps``
rounded to ``4k+1`` (the VAE's temporal factor). Memory: ``offload="model"`` moves whole
components to the GPU only while they run (``enable_model_cpu_offload``), ``"sequential"`` moves
layers one by one (``enable_sequential_cpu_offload``: slowest, least memory), ``"none"`` keeps the
pipeline on ``device``.

Precision: as in diffusers' Wan image-to-video example, the VAE and the CLIP image encoder stay in
float32 and the rest (transformer, text encoder) runs in ``dtype`` (bfloat16 on CUDA by default):
the VAE decodes in full precision (:func:`component_dtypes`).

Generation blocks, so it runs in a worker thread, one video at a time (one accelerator); the loop's
other candidates wait their turn. Nothing here is resumable: ``state`` is not used.
"""

from __future__ import annotations

import asyncio
import logging
import math
import threading
import time
import weakref
from collections.abc import Callable
from pathlib import Path
from typing import Any, Literal

import numpy as np

from tadreamer._deps import require
from tadreamer.backends.errors import BackendError
from tadreamer.errors import ConfigError, InputFileError, ValidationError
from tadreamer.imagine.protocols import Usage, VideoRequest, VideoResult
from tadreamer.io.video import write_video

__all__ = ["RESOLUTION_AREAS", "DiffusersWan", "component_dtypes", "frame_count", "frame_size"]

log = logging.getLogger(__name__)

EXTRA = "local-video"
#: Pixel area per resolution tier (height × width of Wan's landscape sizes).
RESOLUTION_AREAS = {"480P": 480 * 832, "720P": 720 * 1280, "1080P": 1080 * 1920}

Offload = Literal["none", "model", "sequential"]


def frame_size(image_height: int, image_width: int, area: int, multiple: int) -> tuple[int, int]:
    """(height, width): the image's aspect ratio, about ``area`` pixels, sides multiples of ``multiple``."""
    aspect = image_height / image_width
    height = max(multiple, round(math.sqrt(area * aspect)) // multiple * multiple)
    width = max(multiple, round(math.sqrt(area / aspect)) // multiple * multiple)
    return int(height), int(width)


def frame_count(duration_s: float, fps: float, temporal: int = 4) -> int:
    """Frames for ``duration_s`` at ``fps``: the nearest ``temporal·k + 1`` to ``duration·fps + 1``."""
    k = max(1, round(duration_s * fps / temporal))
    return temporal * k + 1


#: The pipeline's networks (Wan 2.2 A14B has a second transformer and no image encoder).
NETWORKS = ("transformer", "transformer_2", "text_encoder", "image_encoder", "vae")
#: Networks diffusers' Wan image-to-video example loads in float32 whatever the pipeline's dtype.
FLOAT32_COMPONENTS = ("vae", "image_encoder")


def component_dtypes(model_path: str | Path, dtype: str) -> dict[str, str]:
    """The torch dtype name of each network the pipeline folder holds: ``vae`` and
    ``image_encoder`` float32, the others ``dtype``."""
    folder = Path(model_path)
    present = [n for n in NETWORKS if (folder / n).is_dir()]
    return {n: ("float32" if n in FLOAT32_COMPONENTS else dtype) for n in present}


class DiffusersWan:
    """A :class:`tadreamer.imagine.protocols.VideoGenerator` running Wan image-to-video locally.

    ``model_path`` is a folder holding the pipeline in diffusers' format (e.g. a local copy of
    ``Wan-AI/Wan2.1-I2V-14B-480P-Diffusers``). ``pipeline`` injects a ready pipeline object instead
    (anything callable like ``WanImageToVideoPipeline``), and ``make_generator`` a seed → generator
    function; both exist so the argument plumbing is testable without torch.
    """

    name = "diffusers"

    def __init__(
        self,
        model_path: str | Path,
        *,
        device: str | None = None,
        dtype: str = "auto",
        offload: Offload = "none",
        num_inference_steps: int = 40,
        guidance_scale: float = 5.0,
        fps: float = 16.0,
        generator_device: str = "cpu",
        pixel_area: int | None = None,
        pipeline: Any = None,
        make_generator: Callable[[int], Any] | None = None,
    ) -> None:
        if offload not in ("none", "model", "sequential"):
            raise ConfigError(f"offload must be none, model or sequential, not {offload!r}")
        if num_inference_steps < 1 or not (math.isfinite(fps) and fps > 0) or guidance_scale < 0:
            raise ValidationError(
                f"need num_inference_steps >= 1, fps > 0 and guidance_scale >= 0, but got "
                f"{num_inference_steps}, {fps} and {guidance_scale}"
            )
        self.model_path = Path(model_path).expanduser()
        self.model = str(self.model_path)
        self.offload = offload
        self.num_inference_steps = int(num_inference_steps)
        self.guidance_scale = float(guidance_scale)
        self.fps = float(fps)
        self.generator_device = generator_device
        self.pixel_area = pixel_area
        self._pipeline = pipeline
        self._make_generator = make_generator
        if pipeline is None:
            torch = require("torch", extra=EXTRA, purpose="the local Wan video backend")
            require("diffusers", extra=EXTRA, purpose="the local Wan video backend")
            require("transformers", extra=EXTRA, purpose="the local Wan video backend")
            if not (self.model_path / "model_index.json").is_file():
                raise InputFileError(
                    self.model_path,
                    "is not a diffusers pipeline folder (no model_index.json); weights are never "
                    "downloaded, so point the video model at a local copy",
                )
            self.device = device or ("cuda" if torch.cuda.is_available() else "cpu")
        else:
            self.device = device or "cpu"
        if dtype == "auto":
            dtype = "bfloat16" if self.device.startswith("cuda") else "float32"
        self.dtype = dtype
        if offload != "none" and self.device == "cpu":
            raise ConfigError(f"offload={offload!r} moves weights to an accelerator; the device is the CPU")
        self._load_lock = threading.Lock()
        self._run_lock: tuple[weakref.ref[asyncio.AbstractEventLoop], asyncio.Lock] | None = None

    def __repr__(self) -> str:
        return f"DiffusersWan(model_path={self.model!r}, device={self.device!r}, offload={self.offload!r})"

    def cache_identity(self) -> dict[str, Any]:
        """What besides the request determines the video (for the cache key)."""
        return {
            "backend": self.name,
            "model": self.model,
            "dtype": self.dtype,
            "num_inference_steps": self.num_inference_steps,
            "guidance_scale": self.guidance_scale,
            "fps": self.fps,
            "generator_device": self.generator_device,
        }

    async def generate(self, request: VideoRequest, out: Path, state: Path) -> VideoResult:
        """Generate one video in a worker thread (one at a time) and write it to ``out``."""
        if request.resolution not in RESOLUTION_AREAS:
            raise ValidationError(
                f"resolution must be one of {', '.join(RESOLUTION_AREAS)}, not {request.resolution!r}"
            )
        if not (math.isfinite(request.duration_s) and request.duration_s > 0):
            raise ValidationError(f"duration must be > 0 s, but got {request.duration_s}")
        if not Path(request.first_frame).is_file():
            raise InputFileError(request.first_frame, "file not found")
        async with self._lock():
            frames, seconds = await asyncio.to_thread(self._generate, request)
        write_video(out, frames, fps=self.fps)
        return VideoResult(
            path=Path(out),
            seed=request.seed,
            backend=self.name,
            model=self.model,
            usage=Usage(video_seconds=seconds),
        )

    def _lock(self) -> asyncio.Lock:
        """One generation at a time, per event loop (an asyncio.Lock belongs to one loop)."""
        loop = asyncio.get_running_loop()
        if self._run_lock is None or self._run_lock[0]() is not loop:
            self._run_lock = (weakref.ref(loop), asyncio.Lock())
        return self._run_lock[1]

    # ----------------------------------------------------------------------- worker thread

    def _generate(self, request: VideoRequest) -> tuple[np.ndarray, float]:
        from PIL import Image

        pipe = self._loaded()
        try:
            image = Image.open(request.first_frame).convert("RGB")
        except (OSError, ValueError) as exc:
            raise InputFileError(request.first_frame, f"not a readable image ({exc})") from None
        area = self.pixel_area or RESOLUTION_AREAS[request.resolution]
        height, width = frame_size(image.height, image.width, area, _multiple(pipe))
        num_frames = frame_count(request.duration_s, self.fps, _temporal(pipe))
        steps, seed = self.num_inference_steps, request.seed
        log.info("diffusers Wan: %dx%d, %d frames, %d steps, seed %d", width, height, num_frames, steps, seed)
        started = time.perf_counter()
        try:
            output = pipe(
                image=image.resize((width, height)),
                prompt=request.prompt,
                negative_prompt=request.negative_prompt or None,
                height=height,
                width=width,
                num_frames=num_frames,
                num_inference_steps=self.num_inference_steps,
                guidance_scale=self.guidance_scale,
                generator=self._generator(request.seed),
                output_type="np",
            )
        except Exception as exc:
            if "out of memory" in str(exc).lower():
                raise BackendError(
                    f"diffusers Wan ran out of memory at {width}x{height}, {num_frames} frames; "
                    "try offload='model' or 'sequential', or a lower resolution"
                ) from None
            raise
        video = np.asarray(output.frames[0])
        log.info("diffusers Wan: %d frames in %.1f s", len(video), time.perf_counter() - started)
        if video.dtype != np.uint8:
            video = np.clip(np.round(video.astype(np.float64) * 255.0), 0, 255).astype(np.uint8)
        return video, (len(video) - 1) / self.fps

    def _loaded(self) -> Any:
        """The pipeline, loaded and placed on first use (under a lock: one load per process)."""
        with self._load_lock:
            if self._pipeline is None:
                self._pipeline = self._load()
            return self._pipeline

    def _load(self) -> Any:
        torch = require("torch", extra=EXTRA, purpose="the local Wan video backend")
        diffusers = require("diffusers", extra=EXTRA, purpose="the local Wan video backend")
        dtype = getattr(torch, self.dtype, None)
        if not isinstance(dtype, torch.dtype):
            raise ConfigError(f"unknown torch dtype {self.dtype!r} (use float32, float16 or bfloat16)")
        log.info("diffusers Wan: loading %s (%s) …", self.model_path, self.dtype)
        kept = {}  # components kept in float32, loaded first and handed to the pipeline
        for name, precision in component_dtypes(self.model_path, self.dtype).items():
            if precision == self.dtype:
                continue
            if name == "vae":
                cls: Any = diffusers.AutoencoderKLWan
            else:
                cls = require(
                    "transformers", extra=EXTRA, purpose="the local Wan video backend"
                ).CLIPVisionModel
            kept[name] = cls.from_pretrained(
                str(self.model_path),
                subfolder=name,
                torch_dtype=getattr(torch, precision),
                local_files_only=True,
            )
        pipe = diffusers.WanImageToVideoPipeline.from_pretrained(
            str(self.model_path), torch_dtype=dtype, local_files_only=True, **kept
        )
        if self.offload == "model":
            pipe.enable_model_cpu_offload(device=self.device)
        elif self.offload == "sequential":
            pipe.enable_sequential_cpu_offload(device=self.device)
        else:
            pipe.to(self.device)
        return pipe

    def _generator(self, seed: int) -> Any:
        if self._make_generator is not None:
            return self._make_generator(seed)
        torch = require("torch", extra=EXTRA, purpose="the local Wan video backend")
        return torch.Generator(device=self.generator_device).manual_seed(int(seed))


def _multiple(pipe: Any) -> int:
    """VAE spatial factor × transformer patch size: what height and width must be multiples of."""
    spatial = int(getattr(pipe, "vae_scale_factor_spatial", 8))
    transformer = getattr(pipe, "transformer", None) or getattr(pipe, "transformer_2", None)
    patch = getattr(getattr(transformer, "config", None), "patch_size", (1, 2, 2))
    return spatial * int(patch[1])


def _temporal(pipe: Any) -> int:
    return int(getattr(pipe, "vae_scale_factor_temporal", 4))
