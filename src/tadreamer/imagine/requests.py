"""The loop's VLM requests that are asked again outside it: select among candidate videos, and
annotate the modes of the chosen one.

The geometric feedback (:mod:`tadreamer.pipeline.grounding`) asks them for the next candidate
after a rejection; one code path keeps its requests the loop's (same parts, schema and seed).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from tadreamer.imagine.config import ImagineConfig
from tadreamer.imagine.prompt_set import PromptSet
from tadreamer.imagine.protocols import Part, StructuredReply, TextPart, VideoPart, VisionLanguageModel
from tadreamer.imagine.schemas import Modes, Selection, modes_schema, selection_schema

__all__ = ["request_modes", "request_selection"]


async def request_selection(
    vlm: VisionLanguageModel,
    prompts: PromptSet,
    navigation: str,
    videos: Sequence[Path],
    config: ImagineConfig,
) -> StructuredReply[Selection]:
    """The VLM's choice among ``videos`` (shown as "candidate i"); ``best`` indexes them."""
    parts: list[Part] = [TextPart(f"Navigation prompt: {navigation}")]
    interval, most = config.frame_interval_s, config.max_frames
    parts += [VideoPart(v, interval, most, f"candidate {i}") for i, v in enumerate(videos)]
    return await vlm.structured(
        "selection", prompts.select, parts, selection_schema(len(videos)), seed=config.seed
    )


async def request_modes(
    vlm: VisionLanguageModel,
    prompts: PromptSet,
    navigation: str,
    video: Path,
    duration_s: float,
    config: ImagineConfig,
) -> StructuredReply[Modes]:
    """The VLM's take-off and landing times in ``video`` (``duration_s`` long)."""
    parts: list[Part] = [
        TextPart(f"Navigation prompt: {navigation}"),
        TextPart(f"The video is {duration_s:.2f} s long."),
        VideoPart(video, config.frame_interval_s, config.max_frames, None),
    ]
    return await vlm.structured("modes", prompts.modes, parts, modes_schema(duration_s), seed=config.seed)
