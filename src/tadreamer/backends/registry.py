"""The one backend registry: name → constructor, options schema, simulated or not, resources.

Every entry point (``imagine``, ``reconstruct``, ``run``, ``batch``) chooses and builds its
backends here, and only here is a backend's name compared with anything: what is simulated, what
needs a GPU, what is a paid remote call (cached and rate-limited) is a field of its
:class:`BackendSpec`. A backend's TOML options (``[imagine.vlm.options]``,
``[imagine.video.options]``, ``[reconstruct.options]``; the sim video's camera in
``[imagine.sim]``) are a frozen record per backend, parsed by :mod:`tadreamer.schema`, so an
unknown option or a value out of range is one line naming its dotted key before anything runs.
Classes are imported only when built (no SDK, torch or diffusers at ``import tadreamer``).
"""

from __future__ import annotations

import dataclasses
import importlib
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

from tadreamer.errors import ConfigError
from tadreamer.schema import SettingError, parse_record, setting

if TYPE_CHECKING:
    from tadreamer.backends.video.limits import VideoSlots
    from tadreamer.imagine.protocols import VideoGenerator, VisionLanguageModel
    from tadreamer.reconstruct.protocols import Reconstructor

__all__ = [
    "DEFAULT_KEY_ENV",
    "DEFAULT_VLM_MODEL",
    "REGISTRY",
    "BackendChoice",
    "BackendSpec",
    "backend_spec",
    "build_recon",
    "build_video",
    "build_vlm",
    "choose",
    "is_simulated",
    "names",
]

DEFAULT_VLM_MODEL = "gpt-4o"
DEFAULT_KEY_ENV = "OPENAI_API_KEY"


# --------------------------------------------------------------------------- options records


@dataclass(frozen=True)
class NoOptions:
    """A backend without settings of its own."""


@dataclass(frozen=True)
class OpenAIOptions:
    """The OpenAI-compatible VLM client's settings (the SDK retries; docs/backends.md)."""

    temperature: float | None = setting(None, "sampling temperature; unset: the server's", minimum=0.0)
    max_tokens: int | None = setting(None, "reply tokens at most; unset: the server's", minimum=1)
    timeout_s: float = setting(120.0, "seconds per request", minimum=0.0, strict=True)
    max_retries: int = setting(2, "the SDK's retries of a failed request", minimum=0)
    structured_output: Literal["auto", "json_schema", "json_object"] = setting(
        "auto", "how the reply's JSON schema is asked for"
    )
    strict: bool = setting(True, "strict JSON-schema mode where the server supports it")


@dataclass(frozen=True)
class DashScopeOptions:
    """The DashScope Wan client's settings."""

    protocol: Literal["auto", "media", "legacy"] = setting("auto", "request layout of the model family")
    image_transport: Literal["auto", "upload", "data-uri"] = setting("auto", "how the first frame is sent")
    prompt_extend: bool = setting(False, "let DashScope rewrite the prompt")
    watermark: bool = setting(False, "DashScope's watermark on the video")
    timeout_s: float = setting(60.0, "seconds per HTTP request", minimum=0.0, strict=True)
    poll_interval_s: float = setting(5.0, "seconds before the first poll of a task", minimum=0.0, strict=True)
    poll_max_interval_s: float = setting(30.0, "longest wait between polls (s)", minimum=0.0, strict=True)
    poll_deadline_s: float = setting(1800.0, "seconds of polling before a rerun must resume", minimum=0.0,
                                     strict=True)  # fmt: skip
    retry_attempts: int = setting(5, "tries of a request that failed with 429, 5xx or a dropped connection",
                                  minimum=1)  # fmt: skip
    retry_base_delay_s: float = setting(1.0, "first backoff (s), doubled per retry", minimum=0.0)


@dataclass(frozen=True)
class DiffusersOptions:
    """Local Wan image-to-video through diffusers."""

    device: str | None = setting(None, "torch device; unset: cuda when there is one")
    dtype: str = setting("auto", "weights' dtype (auto, bfloat16, float16, float32)")
    offload: Literal["none", "model", "sequential"] = setting("none", "CPU offload of the pipeline")
    num_inference_steps: int = setting(40, "denoising steps", minimum=1)
    guidance_scale: float = setting(5.0, "classifier-free guidance", minimum=0.0)
    fps: float = setting(16.0, "frames per second of the written video", minimum=0.0, strict=True)
    pixel_area: int | None = setting(None, "frame area in pixels; unset: from the resolution", minimum=1)


@dataclass(frozen=True)
class SimVideoOptions:
    """The simulated video's camera (``[imagine.sim]``); unset: the simulator's default."""

    width: int | None = setting(None, "pixels", minimum=1)
    height: int | None = setting(None, "pixels", minimum=1)
    hfov_deg: float | None = setting(None, "degrees", minimum=0.0, strict=True, maximum=179.0)
    fps: float | None = setting(None, "frames per second", minimum=0.0, strict=True)


@dataclass(frozen=True)
class DA3Options:
    """Depth Anything 3's settings."""

    process_res: int = setting(504, "longest side of the frames the model sees (px)", minimum=14)
    half: bool | None = setting(None, "half precision; unset: on GPUs only")


@dataclass(frozen=True)
class NavDreamerOptions:
    """π³ + MoGe-2's settings."""

    process_res: int = setting(504, "longest side of the frames the models see (px)", minimum=14)


# --------------------------------------------------------------------------- the table


@dataclass(frozen=True)
class BackendSpec:
    """One backend: ``target`` (``module:Class``), its ``options`` record, whether it is a
    ``simulated`` one (labelled so everywhere, needs a scenario), whether its calls are ``cached``
    by content (every model; a simulation costs nothing and keeps its sidecar), whether it is a
    ``remote`` paid service (rate-limited in a batch), whether it wants a ``gpu``, the common keys
    it ``takes`` (``model``, ``base_url``, ``key_env``, ``weights``) and those it ``needs``."""

    kind: Literal["vlm", "video", "recon"]
    name: str
    target: str
    summary: str
    options: type[Any] = NoOptions
    simulated: bool = False
    cached: bool = False
    remote: bool = False
    gpu: bool = False
    takes: tuple[str, ...] = ()
    needs: tuple[str, ...] = ()

    def load(self) -> Any:
        """The class, imported now."""
        module, _, attr = self.target.partition(":")
        return getattr(importlib.import_module(module), attr)


REGISTRY: dict[str, dict[str, BackendSpec]] = {
    kind: {s.name: s for s in specs}
    for kind, specs in {
        "vlm": (
            BackendSpec("vlm", "openai", "tadreamer.backends.vlm.openai:OpenAIVLM",
                        "any OpenAI-compatible endpoint", OpenAIOptions, cached=True, remote=True,
                        takes=("model", "base_url", "key_env")),
            BackendSpec("vlm", "sim", "tadreamer.backends.vlm.sim:SimVLM",
                        "a scripted judge reading the sim video's ground truth", simulated=True),
        ),
        "video": (
            BackendSpec("video", "dashscope", "tadreamer.backends.video.dashscope:DashScopeWan",
                        "DashScope Wan (REST)", DashScopeOptions, cached=True, remote=True,
                        takes=("model", "base_url")),
            BackendSpec("video", "diffusers", "tadreamer.backends.video.diffusers_wan:DiffusersWan",
                        "local Wan through diffusers", DiffusersOptions, cached=True, gpu=True,
                        takes=("model",), needs=("model",)),
            BackendSpec("video", "sim", "tadreamer.backends.video.sim:SimVideoGenerator",
                        "the simulator's candidates, with injected failures", SimVideoOptions,
                        simulated=True),
        ),
        "recon": (
            BackendSpec("recon", "da3", "tadreamer.backends.recon.da3:DA3Reconstructor",
                        "Depth Anything 3", DA3Options, gpu=True, takes=("model", "weights")),
            BackendSpec("recon", "navdreamer", "tadreamer.backends.recon.navdreamer:NavDreamerReconstructor",
                        "π³ + MoGe-2 (the NavDreamer baseline)", NavDreamerOptions, gpu=True,
                        takes=("weights",)),
            BackendSpec("recon", "sim", "tadreamer.backends.recon.sim:SimReconstructor",
                        "re-creates simulated candidates (sim videos only)", simulated=True),
        ),
    }.items()
}  # fmt: skip


def names(kind: str) -> list[str]:
    """The names registered for ``kind``, in table order."""
    return list(REGISTRY.get(kind, {}))


def backend_spec(kind: str, name: str, key: str = "") -> BackendSpec:
    """The spec of ``name``; an unknown one is a SettingError naming ``key`` and the choices."""
    table = REGISTRY.get(kind)
    if table is None:
        raise ConfigError(f"unknown backend kind {kind!r}; known: {', '.join(REGISTRY)}")
    spec = table.get(str(name))
    if spec is None:
        raise SettingError(key, f"unknown {kind} backend {name!r}; choose one of: {', '.join(table)}")
    return spec


def is_simulated(kind: str, name: str) -> bool:
    """Whether the backend called ``name`` is a simulation (False for a name not registered)."""
    spec = REGISTRY.get(kind, {}).get(name)
    return spec is not None and spec.simulated


def parse_options(spec: BackendSpec, table: Any, key: str) -> Any:
    """``spec``'s options record from its TOML table (at dotted ``key``)."""
    if spec.options is NoOptions and table:
        raise SettingError(key, f"the {spec.name} {spec.kind} backend takes no options")
    return parse_record(spec.options, table or {}, key)


def _changed(options: Any) -> dict[str, Any]:
    """The options that differ from their defaults (what the identity records)."""
    default = type(options)()
    return {f.name: getattr(options, f.name) for f in dataclasses.fields(options)
            if getattr(options, f.name) != getattr(default, f.name)}  # fmt: skip


# --------------------------------------------------------------------------- choosing


@dataclass(frozen=True)
class BackendChoice:
    """Which backends a run uses and how they are set up (names only: never a key)."""

    vlm: str
    vlm_model: str
    vlm_base_url: str | None
    key_env: str
    video: str
    video_model: str | None
    video_base_url: str | None
    recon: str
    scenario: str | None
    sim: Mapping[str, Any] = field(default_factory=dict)
    implied_sim_vlm: bool = False
    vlm_options: Any = field(default_factory=OpenAIOptions)
    video_options: Any = field(default_factory=DashScopeOptions)
    recon_options: Any = field(default_factory=DA3Options)

    @property
    def specs(self) -> dict[str, BackendSpec]:
        return {"vlm": REGISTRY["vlm"][self.vlm], "video": REGISTRY["video"][self.video],
                "recon": REGISTRY["recon"][self.recon]}  # fmt: skip

    @property
    def simulated(self) -> bool:
        return any(s.simulated for s in self.specs.values())

    @property
    def implied_sim(self) -> bool:  # the imagine command's older name
        return self.implied_sim_vlm

    def identity(self) -> dict[str, Any]:
        """What shapes the results (hashed into the stage inputs; printed and saved). Options are
        listed only where they differ from the defaults, so a default run hashes as before."""
        specs = self.specs
        vlm_sim = specs["vlm"].simulated
        out: dict[str, Any] = {
            "vlm": {
                "backend": self.vlm,
                "model": "sim-judge" if vlm_sim else self.vlm_model,
                "base_url": self.vlm_base_url,
                "key_env": None if vlm_sim else self.key_env,
            },
            "video": {"backend": self.video, "model": self.video_model, "base_url": self.video_base_url},
            "sim": {"scenario": self.scenario, **dict(self.sim)} if self.simulated else None,
        }
        for kind, options in (("vlm", self.vlm_options), ("video", self.video_options)):
            if changed := _changed(options):
                out[kind]["options"] = changed
        if changed := _changed(self.recon_options):
            out["reconstruct"] = {"options": changed}
        return out


def choose(
    vlm_table: Mapping[str, Any],
    video_table: Mapping[str, Any],
    sim_table: Mapping[str, Any],
    recon: str = "da3",
    recon_options: Mapping[str, Any] | None = None,
    *,
    prefix: str = "imagine",
    recon_key: str = "reconstruct",
    uses_recon: bool = True,
    env: Mapping[str, str] | None = None,
) -> BackendChoice:
    """The backends from the ``[imagine.vlm]``, ``[imagine.video]``, ``[imagine.sim]`` tables and
    the reconstruction's name and options, checked whole: names, options, and coherence (a
    simulated VLM or reconstruction needs the simulated video; a simulation needs a scenario).

    With a simulated video, no VLM backend named, no VLM endpoint and the key variable unset, the
    simulated VLM is implied (``implied_sim_vlm``: the caller says so). ``uses_recon`` False: the
    caller reconstructs nothing (``tadreamer imagine``), so the reconstruction is not checked.
    """
    env = os.environ if env is None else env
    video = backend_spec("video", video_table.get("backend", "dashscope"), f"{prefix}.video.backend")
    key_env = str(vlm_table.get("key_env", DEFAULT_KEY_ENV))
    base_url = vlm_table.get("base_url")
    named = vlm_table.get("backend")
    implied = named is None and video.simulated and base_url is None and not env.get(key_env)
    vlm_name = next(iter(s.name for s in REGISTRY["vlm"].values() if s.simulated)) if implied else named
    vlm = backend_spec("vlm", vlm_name or "openai", f"{prefix}.vlm.backend")
    rec = backend_spec("recon", recon, f"{recon_key}.backend")
    if vlm.simulated and not video.simulated:
        raise SettingError(
            f"{prefix}.vlm.backend",
            "the sim VLM judges from the ground truth of simulated candidates; it needs the sim video",
        )
    if uses_recon and rec.simulated and not video.simulated:
        raise SettingError(
            f"{recon_key}.backend",
            "the sim reconstruction re-creates simulated candidates; it needs the sim video backend",
        )
    scenario = sim_table.get("scenario")
    simulated = vlm.simulated or video.simulated or (uses_recon and rec.simulated)
    if simulated and not scenario:
        raise SettingError(
            f"{prefix}.sim.scenario",
            "the sim backends need a scenario (--scenario NAME; `tadreamer sim list`)",
        )
    if simulated:
        from tadreamer.sim.scenarios import list_scenarios

        if scenario not in list_scenarios():
            problem = f"unknown scenario {scenario!r}; expected one of: {', '.join(list_scenarios())}"
            raise SettingError(f"{prefix}.sim.scenario", problem)
    if sim_table and not video.simulated:
        where = "scenario" if scenario else next(iter(sim_table))
        problem = "applies only to the sim backends (the video backend is not sim)"
        raise SettingError(f"{prefix}.sim.{where}", problem)
    video_model = video_table.get("model")
    if "model" in video.needs and not video_model:
        problem = f"the {video.name} video backend needs a local pipeline folder (--video-model FOLDER)"
        raise SettingError(f"{prefix}.video.model", problem)
    video_base_url = video_table.get("base_url")
    if video_base_url and "base_url" not in video.takes:
        raise SettingError(f"{prefix}.video.base_url", f"applies to a remote video backend, not {video.name}")
    sim = {k: v for k, v in sim_table.items() if k != "scenario"}
    if video.simulated:
        if video_table.get("options"):
            raise SettingError(f"{prefix}.video.options", f"the sim camera is set in [{prefix}.sim]")
        video_options = parse_options(video, sim, f"{prefix}.sim")
    else:
        video_options = parse_options(video, video_table.get("options"), f"{prefix}.video.options")
    return BackendChoice(
        vlm=vlm.name,
        vlm_model=str(vlm_table.get("model", DEFAULT_VLM_MODEL)),
        vlm_base_url=base_url,
        key_env=key_env,
        video=video.name,
        video_model=video_model,
        video_base_url=video_base_url,
        recon=rec.name,
        scenario=scenario,
        sim=sim,
        implied_sim_vlm=implied,
        vlm_options=parse_options(vlm, vlm_table.get("options"), f"{prefix}.vlm.options"),
        video_options=video_options,
        recon_options=parse_options(rec, recon_options, f"{recon_key}.options"),
    )


# --------------------------------------------------------------------------- building


def build_vlm(choice: BackendChoice, *, cache: bool) -> VisionLanguageModel:
    """The chosen VLM; a remote one inside the content-addressed model cache when ``cache``."""
    spec = REGISTRY["vlm"][choice.vlm]
    cls = spec.load()
    if spec.simulated:
        return cls(choice.scenario)  # type: ignore[no-any-return]
    o = choice.vlm_options
    vlm = cls(choice.vlm_model, choice.vlm_base_url, api_key_env=choice.key_env, **dataclasses.asdict(o))
    if cache and spec.cached:
        from tadreamer.backends.cache import CachedVLM, ModelCache

        vlm = CachedVLM(vlm, ModelCache())
    return vlm  # type: ignore[no-any-return]


def build_video(
    choice: BackendChoice, duration_s: float, *, cache: bool, slots: VideoSlots | None = None
) -> VideoGenerator:
    """The chosen video generator (``duration_s``: the clips' length, for the simulator); a
    remote one waits on ``slots`` (a batch's rate limit) and sits inside the model cache."""
    spec = REGISTRY["video"][choice.video]
    cls = spec.load()
    o = choice.video_options
    if spec.simulated:
        return cls(choice.scenario, config=_sim_clip(o, duration_s))  # type: ignore[no-any-return]
    if "base_url" in spec.takes:  # a remote service: model and endpoint have the client's defaults
        kwargs: dict[str, Any] = {"model": choice.video_model} if choice.video_model else {}
        if choice.video_base_url:
            kwargs["base_url"] = choice.video_base_url
        video = cls(**kwargs, **dataclasses.asdict(o))
    else:
        video = cls(choice.video_model, **dataclasses.asdict(o))
    if spec.remote and slots is not None:  # inside the cache: a cached video waits for nothing
        from tadreamer.backends.video.limits import LimitedVideoGenerator

        video = LimitedVideoGenerator(video, slots)
    if cache and spec.cached:
        from tadreamer.backends.cache import CachedVideoGenerator, ModelCache

        video = CachedVideoGenerator(video, ModelCache())
    return video  # type: ignore[no-any-return]


def _sim_clip(options: SimVideoOptions, duration_s: float) -> Any:
    from tadreamer.sim.camera import CameraConfig
    from tadreamer.sim.imagination import ImaginationConfig

    base = ImaginationConfig()
    camera = CameraConfig(
        options.width or base.camera.width,
        options.height or base.camera.height,
        options.hfov_deg or base.camera.hfov_deg,
    )
    return ImaginationConfig(camera=camera, fps=options.fps or base.fps, duration_s=duration_s)


def build_recon(
    name: str,
    *,
    model: str | None = None,
    weights: str | Path | None = None,
    device: str = "auto",
    options: Any = None,
) -> Reconstructor:
    """The reconstruction backend ``name`` with its weights loaded (``model`` and ``weights`` only
    where the backend takes them; ``options`` its record, default when None)."""
    spec = backend_spec("recon", name, "--backend")
    for what, value in (("model", model), ("weights", weights)):
        if value is not None and what not in spec.takes:
            raise ConfigError(f"the {name} backend takes no --{what}")
    options = options if options is not None else spec.options()
    cls = spec.load()
    if spec.options is NoOptions:
        return cls()  # type: ignore[no-any-return]
    if spec.options is NavDreamerOptions:
        return cls.load(device=device, weights=weights, process_res=options.process_res)  # type: ignore[no-any-return]
    from tadreamer.backends.recon.da3 import DA3Options as Da3Load

    load = Da3Load(model=model or "da3-large", weights=None if weights is None else Path(weights),
                   process_res=options.process_res, device=device, half=options.half)  # fmt: skip
    return cls.load(load)  # type: ignore[no-any-return]
