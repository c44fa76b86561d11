"""The run's model backends, chosen by name from the config and built only when a stage needs them.

Choosing and building is the backend registry's (:mod:`tadreamer.backends.registry`); this
module binds it to a run config. A resumed run whose imagine and reconstruct stages are skipped
never builds a VLM, a video model or a reconstruction network (no key is read, no weights
loaded). Real VLM and video backends are wrapped in the content-addressed model cache
(``tadreamer.backends.cache``): a re-run, or a run resumed after a crash, gets every finished
call and generation back without paying again. The sim backends are not cached (they cost
nothing and the cache would drop the sidecar they rely on).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from tadreamer.backends.registry import (
    DEFAULT_KEY_ENV,
    DEFAULT_VLM_MODEL,
    BackendChoice,
    build_recon,
    build_video,
    build_vlm,
    choose,
    is_simulated,
)
from tadreamer.schema import SettingError

if TYPE_CHECKING:
    from tadreamer.backends.video.limits import VideoSlots
    from tadreamer.imagine.protocols import VideoBudget, VideoGenerator, VisionLanguageModel
    from tadreamer.pipeline.config import RunConfig
    from tadreamer.reconstruct.protocols import Reconstructor

__all__ = ["DEFAULT_KEY_ENV", "DEFAULT_VLM_MODEL", "BackendChoice", "Backends", "choose_backends"]


def choose_backends(config: RunConfig) -> BackendChoice:
    """The backends from ``[imagine.vlm]``, ``[imagine.video]``, ``[imagine.sim]`` and
    ``[reconstruct]``, checked whole by the backend registry (names, options, coherence; as
    ``tadreamer imagine`` checks them); an error names the config file and the key."""
    settings = config.imagine
    try:
        return choose(
            settings.section("vlm"),
            settings.section("video"),
            settings.section("sim"),
            config.reconstruct.backend,
            config.reconstruct.options,
        )
    except SettingError as exc:
        raise exc.at(config.source) from None


class Backends:
    """Lazily built backends of one run. Tests inject their own (``vlm=``, ``video=``, ``recon=``).

    A batch passes what its runs share: ``budget`` (its ``--budget-videos``, which the imagine loop
    asks before each round) and ``video_slots`` (its rate limit, which a remote video backend
    waits on before each generation: ``tadreamer.backends.video.limits``).
    """

    def __init__(
        self,
        config: RunConfig,
        choice: BackendChoice,
        *,
        vlm: VisionLanguageModel | None = None,
        video: VideoGenerator | None = None,
        recon: Reconstructor | None = None,
        budget: VideoBudget | None = None,
        video_slots: VideoSlots | None = None,
    ) -> None:
        self.config = config
        self.choice = choice
        self._vlm, self._video, self._recon = vlm, video, recon
        self.budget, self.video_slots = budget, video_slots

    @property
    def vlm(self) -> VisionLanguageModel:
        if self._vlm is None:
            self._vlm = build_vlm(self.choice, cache=self.config.cache)
        return self._vlm

    @property
    def video(self) -> VideoGenerator:
        if self._video is None:
            seconds, cache = self.config.imagine.config.duration_s, self.config.cache
            self._video = build_video(self.choice, seconds, cache=cache, slots=self.video_slots)
        return self._video

    @property
    def recon(self) -> Reconstructor:
        if self._recon is None:
            r = self.config.reconstruct
            options = self.choice.recon_options
            self._recon = build_recon(
                r.backend, model=r.model, weights=r.weights, device=r.device, options=options
            )
        return self._recon

    def names(self) -> dict[str, dict[str, str]]:
        """The backends' names as built (or as chosen, for those not built in this run)."""
        c = self.choice
        vlm = (self._vlm.name, self._vlm.model) if self._vlm is not None else (c.vlm, c.vlm_model)
        video = (self._video.name, self._video.model) if self._video is not None else (c.video, c.video_model)
        recon = self._recon.name if self._recon is not None else c.recon
        sim_judge = self.choice.specs["vlm"].simulated
        return {
            "vlm": {"backend": vlm[0], "model": "sim-judge" if sim_judge else str(vlm[1])},
            "video": {"backend": video[0], "model": str(video[1] or "")},
            "reconstruct": {"backend": recon, "model": str(self.config.reconstruct.model or "")},
        }

    @property
    def simulated(self) -> bool:
        kinds = {"vlm": "vlm", "video": "video", "reconstruct": "recon"}
        return any(is_simulated(kinds[k], v["backend"]) for k, v in self.names().items())
