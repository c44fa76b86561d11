"""The loop's :class:`~tadreamer.mission.world.Imaginer` over the real imagine and reconstruct stages.

One round is what ``tadreamer run`` does with the observation's first frame: the
generate–judge–correct loop (:func:`tadreamer.imagine.loop.imagine`: VLM navigation prompt,
candidates, verdicts, selection, mode timeline) into ``OUT/imagine-K/``, then the reconstruction
of the selected video (:func:`tadreamer.reconstruct.reconstruct_video`). The backends are
whatever the run config names (built by :func:`tadreamer.pipeline.mission.stage_imaginer` through
the backend registry): remote services, local models or the simulator. The observation's frame is
written as ``OUT/imagine-K/observation.png``; its odometry pose relative to the mission's first
observation goes with every generation request of a later round (``VideoRequest.first_pose``:
a model ignores it, the simulator renders from it).
A simulated backend anywhere labels the imagination ``"sim"``.
"""

from __future__ import annotations

import math
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from PIL import Image

from tadreamer.errors import ValidationError
from tadreamer.mission.world import Imagination, Sensing

if TYPE_CHECKING:
    from tadreamer.imagine.config import ImagineConfig
    from tadreamer.imagine.prompt_set import PromptSet
    from tadreamer.imagine.protocols import VideoGenerator, VisionLanguageModel
    from tadreamer.reconstruct.protocols import Reconstructor

__all__ = ["StageImaginer"]


class StageImaginer:
    """Imagine rounds through the imagine and reconstruct stages' library functions.

    ``out``: the folder each round writes ``imagine-K/`` into (None: a temporary folder per round,
    removed once the route is reconstructed); ``interval_s``: the reconstruction's sampling;
    ``camera_hfov``: the real camera's hfov (rad) when known; ``simulated``: whether any backend
    is a simulation (the imagination is then labelled ``"sim"``)."""

    def __init__(
        self,
        vlm: VisionLanguageModel,
        video: VideoGenerator,
        recon: Reconstructor,
        *,
        config: ImagineConfig,
        prompts: PromptSet,
        interval_s: float = 0.5,
        out: Path | None = None,
        camera_hfov: float | None = None,
        simulated: bool = False,
    ) -> None:
        self.vlm, self.video, self.recon = vlm, video, recon
        self.config, self.prompts, self.interval_s = config, prompts, interval_s
        self.out, self.camera_hfov, self.simulated = out, camera_hfov, simulated
        self.rounds = 0
        self._T_first_world: np.ndarray | None = None  # the first observation's pose, inverted

    def fresh(self, out: Path | None) -> StageImaginer:
        """The same backends and settings for a new mission, its rounds under ``out``."""
        return StageImaginer(
            self.vlm, self.video, self.recon, config=self.config, prompts=self.prompts,
            interval_s=self.interval_s, out=out, camera_hfov=self.camera_hfov, simulated=self.simulated,
        )  # fmt: skip

    def imagine(self, observation: Sensing, instruction: str) -> Imagination:
        if observation.image is None:
            raise ValidationError("the observation has no RGB frame: an imagine round starts from one")
        k, self.rounds = self.rounds, self.rounds + 1
        T_world_body = np.asarray(observation.T_world_body, dtype=np.float64)
        if self._T_first_world is None:
            self._T_first_world = np.linalg.inv(T_world_body)
        pose = None if k == 0 else (self._T_first_world @ T_world_body).reshape(-1).tolist()
        if self.out is not None:
            return self._round(self.out / f"imagine-{k}", observation, instruction, pose)
        with tempfile.TemporaryDirectory(prefix="tadreamer-imagine-") as tmp:
            return self._round(Path(tmp), observation, instruction, pose)

    def _round(
        self, folder: Path, observation: Sensing, instruction: str, pose: list[float] | None
    ) -> Imagination:
        from tadreamer.imagine.loop import imagine
        from tadreamer.reconstruct import reconstruct_video

        folder.mkdir(parents=True, exist_ok=True)
        frame = folder / "observation.png"
        Image.fromarray(np.ascontiguousarray(observation.image, dtype=np.uint8)).save(frame)
        result = imagine(
            frame,
            instruction,
            self.vlm,
            self.video,
            folder,
            config=self.config,
            prompts=self.prompts,
            first_pose=pose,
        )
        rec = reconstruct_video(
            result.video_path, self.recon, timeline=result.timeline, interval_s=self.interval_s
        )
        hfov = self.camera_hfov if self.camera_hfov is None else float(self.camera_hfov)
        if hfov is not None and not 0 < hfov < math.pi:
            raise ValidationError(f"camera hfov must be in (0, π) rad, got {hfov}")
        source = "sim" if self.simulated else rec.source
        return Imagination(rec.reconstruction, result.timeline, hfov, source, result.spend.generations)
