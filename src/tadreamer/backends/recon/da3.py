"""Depth Anything 3 behind the reconstruct stage's Protocol (paper Sec. III-C: DA3 on the sampled frames).

The ``depth-anything-3`` wheel is installed with ``--no-deps`` (its declared dependencies pin
numpy<2, xformers and moviepy, and its ``api`` module imports exporters we do not need; see
``make install-da3``). We use only its network code: the net is built from the wheel's bundled
YAML configs, exactly as its own ``DepthAnything3(model_name)`` does, and fed by our own
preprocessing (PIL instead of OpenCV/torchvision):

1. Resize every frame so its longest side is ``process_res`` (504: the paper's 504-px-wide
   frames), each side then rounded to the nearest multiple of the ViT patch (14 px); ImageNet
   normalisation; all K frames in one batch of views ``(1, K, 3, H, W)`` (DA3 is multi-view: the
   frames attend to each other, which is what makes their poses consistent).
2. Forward pass with the first frame as the reference view (``ref_view_strategy="first"``),
   under autocast in half precision on a GPU (bfloat16 where supported), float32 on the CPU.
3. The outputs: ``depth`` and ``depth_conf`` (1, K, H, W), ``extrinsics`` (1, K, 3, 4)
   world-to-camera OpenCV, ``intrinsics`` (1, K, 3, 3) in pixels at (W, H); converted once by
   :meth:`~tadreamer.reconstruct.prediction.DepthPrediction.to_reconstruction` (``E_0·E_i⁻¹``).

Weights: a local ``model.safetensors`` (or the folder holding it and ``config.json``, as the
Hugging Face release ships them: ``PyTorchModelHubMixin.save_pretrained`` wrote the wrapper's
state dict, so keys carry a ``model.`` prefix, and ``safetensors.torch.save_model`` dropped tied
tensors), else the Hugging Face cache (never downloaded here: run ``huggingface-cli download``
on a machine with internet). Loading goes through ``safetensors.torch.load_model`` on a wrapper
with the same ``model`` attribute, as the release's own loader does.
"""

from __future__ import annotations

import json
import os
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tadreamer._deps import is_available, require
from tadreamer.errors import ConfigError, InputFileError, MissingDependencyError, ValidationError
from tadreamer.io.video import SampledFrames
from tadreamer.reconstruct.prediction import DepthPrediction
from tadreamer.types import Reconstruction

__all__ = [
    "DA3_MODELS",
    "DEPRECATED_REPOS",
    "DA3Options",
    "DA3Reconstructor",
    "build_network",
    "canonical_model",
    "load_weights",
    "preprocess",
    "resolve_weights",
    "save_checkpoint",
    "select_device",
]

#: Model names (the wheel's config names) → their Hugging Face repositories. Large, giant and
#: nested map to the ``-1.1`` releases: the DA3 README says they were retrained after a training
#: bug fix and calls the originals (:data:`DEPRECATED_REPOS`) deprecated.
DA3_MODELS: dict[str, str] = {
    "da3-small": "depth-anything/DA3-SMALL",
    "da3-base": "depth-anything/DA3-BASE",
    "da3-large": "depth-anything/DA3-LARGE-1.1",
    "da3-giant": "depth-anything/DA3-GIANT-1.1",
    "da3metric-large": "depth-anything/DA3METRIC-LARGE",
    "da3mono-large": "depth-anything/DA3MONO-LARGE",
    "da3nested-giant-large": "depth-anything/DA3NESTED-GIANT-LARGE-1.1",
}
#: The checkpoints the ``-1.1`` releases replace (same networks; still loadable with --weights).
DEPRECATED_REPOS: dict[str, str] = {
    "da3-large": "depth-anything/DA3-LARGE",
    "da3-giant": "depth-anything/DA3-GIANT",
    "da3nested-giant-large": "depth-anything/DA3NESTED-GIANT-LARGE",
}
_ALIASES = {
    "metric-large": "da3metric-large",
    "mono-large": "da3mono-large",
    "nested": "da3nested-giant-large",
}
#: Models without a camera decoder predict depth only: no poses, so no multi-frame reconstruction.
_DEPTH_ONLY = {"da3metric-large", "da3mono-large"}
PATCH = 14
_MEAN = np.array([0.485, 0.456, 0.406], dtype=np.float32)
_STD = np.array([0.229, 0.224, 0.225], dtype=np.float32)
WEIGHTS_FILE = "model.safetensors"
CONFIG_FILE = "config.json"
INSTALL_HINT = (
    "install it with `make install-da3` (pip install 'tadreamer[da3]', then "
    "pip install --no-deps depth-anything-3==0.1.1)"
)


def canonical_model(name: str) -> str:
    """The wheel's config name for ``name`` (aliases: metric-large, mono-large, nested)."""
    key = _ALIASES.get(name, name)
    if key not in DA3_MODELS:
        names = ", ".join([*DA3_MODELS, *_ALIASES])
        raise ConfigError(f"unknown Depth Anything 3 model {name!r}; choose one of: {names}")
    return key


def _posed_model(model: str) -> str:
    """The canonical name of a model that predicts camera poses (ConfigError for depth-only ones)."""
    name = canonical_model(model)
    if name in _DEPTH_ONLY:
        raise ConfigError(
            f"{name} predicts depth only (no camera poses), so it cannot reconstruct a video; "
            "use da3-small, da3-base, da3-large, da3-giant or nested"
        )
    return name


def _torch() -> Any:
    return require("torch", extra="da3", purpose="the Depth Anything 3 backend")


def _da3_modules() -> tuple[Any, Any]:
    """The wheel's config loader and registry (quietly: its logger prints INFO lines to stdout)."""
    if not is_available("depth_anything_3"):
        raise MissingDependencyError(
            f"the Depth Anything 3 backend needs the 'depth-anything-3' wheel; {INSTALL_HINT}"
        )
    for module in ("einops", "omegaconf", "addict", "safetensors"):
        require(module, extra="da3", purpose="the Depth Anything 3 network")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # omegaconf's deprecation notice for register_new_resolver
        from depth_anything_3 import cfg, registry
        from depth_anything_3.utils import logger as da3_logger

    if "DA3_LOG_LEVEL" not in os.environ:
        da3_logger.logger.level = da3_logger.LOG_LEVELS["WARN"]
    return cfg, registry


#: The 3D-Gaussian branch (da3-giant and the nested model's any-view half): never run here (its
#: adapter imports ``evo``, a trajectory toolkit), so it is not built and its tensors are skipped.
_GS_BRANCHES = ("gs_head", "gs_adapter")


def _drop_gs_branches(config: Any, prefix: str = "") -> list[str]:
    """Remove the 3DGS sub-configs in place; returns the state-dict prefixes they would have had."""
    dropped = []
    for key in list(config.keys()):
        if key in _GS_BRANCHES:
            del config[key]
            dropped.append(f"{prefix}{key}.")
        elif key in ("anyview", "metric"):  # the nested model's two networks: attributes da3, da3_metric
            attribute = "da3" if key == "anyview" else "da3_metric"
            dropped += _drop_gs_branches(config[key], f"{prefix}{attribute}.")
    return dropped


def build_network(model: str) -> Any:
    """The DA3 network for ``model`` from the wheel's bundled config (without its 3DGS branch),
    random weights, eval mode. ``net.skipped_prefixes`` lists the state-dict prefixes left out."""
    _torch()
    cfg, registry = _da3_modules()
    name = canonical_model(model)
    config = cfg.load_config(registry.MODEL_REGISTRY[name])
    skipped = _drop_gs_branches(config)
    net = cfg.create_object(config)
    net.skipped_prefixes = tuple(skipped)
    return net.eval()


def _release_wrapper(net: Any) -> Any:
    """A module whose ``model`` attribute is ``net``: the layout of the released checkpoints."""
    torch = _torch()
    wrapper = torch.nn.Module()
    wrapper.model = net
    return wrapper


def save_checkpoint(net: Any, model: str, directory: str | Path) -> Path:
    """Save ``net`` the way the Hugging Face release was saved: ``config.json`` with the model name
    and ``model.safetensors`` (``safetensors.torch.save_model``: ``model.`` prefix, tied tensors dropped)."""
    from safetensors.torch import save_model

    folder = Path(directory)
    folder.mkdir(parents=True, exist_ok=True)
    (folder / CONFIG_FILE).write_text(json.dumps({"model_name": canonical_model(model)}) + "\n")
    save_model(_release_wrapper(net), str(folder / WEIGHTS_FILE))
    return folder


def resolve_weights(model: str, weights: str | Path | None, *, cache_dir: str | Path | None = None) -> Path:
    """The ``model.safetensors`` to load: ``weights`` (a file, or a folder holding one), else the
    Hugging Face cache entry of the model's repository (``cache_dir``: the hub's default, which
    ``HF_HUB_CACHE`` / ``HF_HOME`` set). Nothing is downloaded."""
    name = canonical_model(model)
    repo = DA3_MODELS[name]
    if weights is None:
        require("huggingface_hub", extra="da3", purpose="finding Depth Anything 3 weights in the HF cache")
        from huggingface_hub import try_to_load_from_cache

        found = try_to_load_from_cache(repo, WEIGHTS_FILE, cache_dir=cache_dir)
        if not isinstance(found, str):
            raise ConfigError(
                f"no weights for {name}: download {repo} ({CONFIG_FILE} + {WEIGHTS_FILE}) on a machine with "
                f"internet (`huggingface-cli download {repo}`, then copy the Hugging Face cache here) or put "
                "the two files in a folder and pass it with --weights DIR"
                + (
                    f" (the older {DEPRECATED_REPOS[name]}, which the DA3 README deprecates, loads the same "
                    "way with --weights DIR)"
                    if name in DEPRECATED_REPOS
                    else ""
                )
            )
        file = Path(found)
    else:
        path = Path(weights)
        if not path.exists():
            raise InputFileError(path, f"weights not found (expected {WEIGHTS_FILE} or a folder holding it)")
        file = path / WEIGHTS_FILE if path.is_dir() else path
        if not file.is_file():
            raise InputFileError(path, f"no {WEIGHTS_FILE} in this folder (download {repo} into it)")
        if file.suffix != ".safetensors":
            raise InputFileError(file, "expected a .safetensors weights file")
    config = file.parent / CONFIG_FILE
    if config.is_file():
        try:
            named = json.loads(config.read_text(encoding="utf-8")).get("model_name")
        except (json.JSONDecodeError, UnicodeDecodeError, AttributeError):
            raise InputFileError(config, "not a JSON object") from None
        if named is not None and named != name:
            raise ConfigError(
                f"{config} names the model {named!r}, but --model is {name!r}; pass --model {named}"
            )
    return file


def load_weights(net: Any, file: str | Path) -> Any:
    """Load a released (or :func:`save_checkpoint`-written) ``model.safetensors`` into ``net``.

    Every parameter must be covered and no key may be left over (except those of the 3DGS branch
    :func:`build_network` leaves out): a checkpoint of another model is an error naming the file,
    never a half-loaded network.
    """
    from safetensors import SafetensorError
    from safetensors.torch import load_model

    path = Path(file)
    try:
        missing, unexpected = load_model(_release_wrapper(net), str(path), strict=False)
    except SafetensorError as exc:
        raise InputFileError(path, f"not a readable safetensors file ({exc})") from None
    except RuntimeError as exc:  # shape mismatches
        first = str(exc).strip().splitlines()
        raise InputFileError(
            path, f"weights do not fit this network: {first[-1] if first else exc}"
        ) from None
    skipped = tuple(f"model.{p}" for p in getattr(net, "skipped_prefixes", ()))
    unexpected = [k for k in unexpected if not k.startswith(skipped)] if skipped else unexpected
    if missing or unexpected:
        parts = []
        if missing:
            parts.append(f"{len(missing)} missing (e.g. {', '.join(sorted(missing)[:3])})")
        if unexpected:
            parts.append(f"{len(unexpected)} unexpected (e.g. {', '.join(sorted(unexpected)[:3])})")
        raise InputFileError(path, f"weights are for another model: {'; '.join(parts)} tensors")
    return net.eval()


def select_device(device: str = "auto") -> Any:
    """``auto``: CUDA, else Apple MPS, else CPU; an explicit device must exist."""
    torch = _torch()
    if device == "auto":
        if torch.cuda.is_available():
            return torch.device("cuda")
        mps = getattr(torch.backends, "mps", None)
        if mps is not None and mps.is_available():
            return torch.device("mps")
        return torch.device("cpu")
    try:
        dev = torch.device(device)
    except (RuntimeError, ValueError):
        raise ConfigError(f"unknown device {device!r}; use auto, cpu, cuda, cuda:N or mps") from None
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise ConfigError(f"--device {device}: no CUDA device is available here (use --device cpu or auto)")
    if dev.type == "mps" and not (getattr(torch.backends, "mps", None) and torch.backends.mps.is_available()):
        raise ConfigError(f"--device {device}: MPS is not available here (use --device cpu or auto)")
    return dev


def _nearest_multiple(x: float, p: int) -> int:
    down = int(x // p) * p
    return max(p, down + p if (down + p - x) <= (x - down) else down)


def processed_size(width: int, height: int, process_res: int) -> tuple[int, int]:
    """(W, H) the model sees: longest side ``process_res``, each side the nearest multiple of 14."""
    scale = process_res / float(max(width, height))
    w, h = max(1, round(width * scale)), max(1, round(height * scale))
    return _nearest_multiple(w, PATCH), _nearest_multiple(h, PATCH)


def preprocess(images: NDArray[np.uint8], process_res: int) -> tuple[NDArray[np.float32], NDArray[np.uint8]]:
    """Frames (K, H, W, 3) uint8 → normalised (1, K, 3, H', W') float32 and the resized uint8 frames."""
    from PIL import Image

    frames = np.asarray(images)
    if frames.ndim != 4 or frames.shape[-1] != 3 or frames.dtype != np.uint8 or len(frames) == 0:
        raise ValidationError(
            f"frames must be uint8 with shape (K, H, W, 3), K ≥ 1, got {frames.dtype} {frames.shape}"
        )
    if process_res < PATCH:
        raise ValidationError(f"process_res must be >= {PATCH} px, got {process_res}")
    _, h, w, _ = frames.shape
    size = processed_size(w, h, process_res)
    upscale = size[0] > w or size[1] > h
    method = Image.Resampling.BICUBIC if upscale else Image.Resampling.BOX  # BOX ≈ OpenCV INTER_AREA
    resized = np.stack([np.asarray(Image.fromarray(f).resize(size, method)) for f in frames])
    x = (resized.astype(np.float32) / 255.0 - _MEAN) / _STD
    return np.ascontiguousarray(x.transpose(0, 3, 1, 2)[None]), resized


@dataclass(frozen=True)
class DA3Options:
    """Which network, which weights, where and how large."""

    model: str = "da3-large"  # config name or alias (metric-large, nested, …)
    weights: Path | None = None  # model.safetensors or its folder; None: the Hugging Face cache
    process_res: int = 504  # longest side of the frames the model sees (px)
    device: str = "auto"  # auto (cuda, mps, cpu), cpu, cuda, cuda:N, mps
    half: bool | None = None  # autocast to half precision; None: on GPUs only


class DA3Reconstructor:
    """``Reconstructor`` running a Depth Anything 3 network on all sampled frames at once."""

    name = "da3"

    def __init__(self, network: Any, *, model: str, device: Any, process_res: int = 504, half: bool = False):
        name = _posed_model(model)
        self.model = name
        self.network = network.to(device).eval()
        self.device = device
        self.process_res = int(process_res)
        self.half = bool(half)

    @classmethod
    def load(cls, options: DA3Options | None = None) -> DA3Reconstructor:
        """Build the network from the bundled config and load its weights (see the module doc)."""
        opts = options or DA3Options()
        name = _posed_model(opts.model)
        file = resolve_weights(name, opts.weights)
        device = select_device(opts.device)
        net = load_weights(build_network(name), file)
        half = device.type != "cpu" if opts.half is None else opts.half
        return cls(net, model=name, device=device, process_res=opts.process_res, half=half)

    def predict(self, images: NDArray[np.uint8]) -> DepthPrediction:
        """The network's output for frames (K, H, W, 3) uint8, frame 0 the reference view."""
        torch = _torch()
        x_np, resized = preprocess(images, self.process_res)
        x = torch.from_numpy(x_np).to(self.device)
        dtype = (
            torch.bfloat16 if self.device.type == "cuda" and torch.cuda.is_bf16_supported() else torch.float16
        )
        with (
            torch.inference_mode(),
            torch.autocast(device_type=self.device.type, dtype=dtype, enabled=self.half),
        ):
            out = self.network(x, None, None, [], False, False, "first")
        if out.get("extrinsics") is None or out.get("intrinsics") is None:
            raise ValidationError(f"{self.model} returned no camera poses")

        def numpy(t: Any) -> np.ndarray:
            return t.detach().float().cpu().numpy()[0]

        conf = out.get("depth_conf")
        return DepthPrediction(
            depth=numpy(out["depth"]),
            extrinsics=numpy(out["extrinsics"]).astype(np.float64),
            intrinsics=numpy(out["intrinsics"]).astype(np.float64),
            confidence=None if conf is None else numpy(conf),
            images=resized,
        )

    def reconstruct(self, frames: SampledFrames) -> Reconstruction:
        return self.predict(frames.frames).to_reconstruction(frames.times, self.name)
