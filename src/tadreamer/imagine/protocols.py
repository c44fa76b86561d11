"""What the imagination loop needs from its models: a vision-language model and a video generator.

The loop (:mod:`tadreamer.imagine`) sees only these Protocols and the records below; backends
(OpenAI-compatible VLMs, DashScope Wan, diffusers Wan, the simulator) live in
:mod:`tadreamer.backends` and are chosen by name from a table, so the stage never imports one.
Both calls are ``async`` so a round's candidates are generated and judged concurrently.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Generic, Protocol, TypeVar, runtime_checkable

from pydantic import BaseModel

__all__ = [
    "ImagePart",
    "Part",
    "StructuredReply",
    "TextPart",
    "Usage",
    "VideoBudget",
    "VideoGenerator",
    "VideoPart",
    "VideoRequest",
    "VideoResult",
    "VisionLanguageModel",
]

ReplyT = TypeVar("ReplyT", bound=BaseModel)


# --------------------------------------------------------------------------- VLM messages


@dataclass(frozen=True)
class TextPart:
    """Plain text in a user message."""

    text: str


@dataclass(frozen=True)
class ImagePart:
    """One image, as encoded bytes (PNG or JPEG: ``mime`` says which).

    ``label`` is an optional caption the client puts before the image as a text part
    (for example ``"t=1.5 s"`` for a video frame, or ``"candidate 2"``).
    """

    data: bytes
    mime: str = "image/png"
    label: str | None = None


@dataclass(frozen=True)
class VideoPart:
    """A video file shown to the VLM as timestamped frames.

    An OpenAI-compatible client samples ``path`` every ``interval_s`` seconds (at most
    ``max_frames`` frames) and sends, per frame, a text part ``"t=<time> s"`` followed by the
    image. ``label`` introduces the whole video (for example ``"candidate 3"``). The simulator's
    VLM reads the video's sidecar instead of its pixels, and says so in its replies.
    """

    path: Path
    interval_s: float = 0.5
    max_frames: int = 16
    label: str | None = None


Part = TextPart | ImagePart | VideoPart


@dataclass(frozen=True)
class Usage:
    """What one model call cost: tokens in/out, requests made (retries included), seconds of video."""

    input_tokens: int = 0
    output_tokens: int = 0
    requests: int = 0
    video_seconds: float = 0.0
    cached: bool = False

    def __add__(self, other: Usage) -> Usage:
        return Usage(
            self.input_tokens + other.input_tokens,
            self.output_tokens + other.output_tokens,
            self.requests + other.requests,
            self.video_seconds + other.video_seconds,
            self.cached and other.cached,
        )


@dataclass(frozen=True)
class StructuredReply(Generic[ReplyT]):
    """A validated structured reply and what it cost."""

    value: ReplyT
    usage: Usage = field(default_factory=Usage)
    raw: str = ""  # the model's text as received (for the run record)


@runtime_checkable
class VisionLanguageModel(Protocol):
    """A VLM that answers with JSON matching a pydantic schema.

    ``task`` names the request ("navigation", "verdict", "selection", "correction", "modes") so
    backends can log, cache and (for the simulator) answer it; ``system`` is the instruction
    prompt (P_sem, P_eval, ...), ``parts`` the user content in order. Implementations validate the
    reply against ``schema`` and raise :class:`tadreamer.errors.TadreamerError` subclasses with a
    clear message when the model does not comply (after their own retry).
    """

    name: str  # backend name, e.g. "openai" or "sim"
    model: str  # model identifier sent to the service (or "sim-judge")

    async def structured(
        self, task: str, system: str, parts: Sequence[Part], schema: type[ReplyT], *, seed: int | None = None
    ) -> StructuredReply[ReplyT]: ...


# --------------------------------------------------------------------------- video generation


@dataclass(frozen=True)
class VideoRequest:
    """One image-to-video generation: first frame, prompt, seed and generation parameters."""

    first_frame: Path  # the observation's I_0 (PNG/JPEG)
    prompt: str  # P_nav ⊕ P_gen ⊕ P_fix, already length-limited
    seed: int
    negative_prompt: str = ""
    duration_s: float = 5.0
    resolution: str = "720P"
    #: Where the first frame was taken relative to the first frame of the task (a mission's first
    #: observation): the body pose T_start_body, 16 values row-major, from the odometry; None: it is
    #: that first frame. A model ignores it (the frame is its condition); the simulator renders
    #: from it (a mission re-imagining mid-route).
    first_pose: tuple[float, ...] | None = None


@dataclass(frozen=True)
class VideoResult:
    """A finished (or failed) generation. ``path`` is the MP4 on disk when ``ok``.

    ``failure`` says why a candidate has no usable video (task FAILED, video undecodable, ...):
    the loop then marks the candidate invalid with that reason instead of crashing.
    """

    path: Path | None
    seed: int
    backend: str
    model: str
    task_id: str | None = None
    failure: str | None = None
    usage: Usage = field(default_factory=Usage)

    @property
    def ok(self) -> bool:
        return self.failure is None and self.path is not None


@runtime_checkable
class VideoGenerator(Protocol):
    """An image-to-video model. ``generate`` writes the MP4 to ``out`` (atomically).

    ``state`` is a small JSON file the backend may use to persist progress (a remote task id
    before polling), so a crashed run resumes instead of paying twice; it is the caller's to keep.
    """

    name: str  # backend name: "dashscope", "diffusers" or "sim"
    model: str

    async def generate(self, request: VideoRequest, out: Path, state: Path) -> VideoResult: ...


@runtime_checkable
class VideoBudget(Protocol):
    """Generations shared with other runs (a batch's ``--budget-videos``, across its workers).

    ``reserve(count)`` grants at most ``count`` generations for good (0 once the budget is spent);
    the loop asks before each round and runs only the candidates granted, as with its own
    ``budget_videos``. ``label`` names the budget in messages ("the batch's budget of 40 videos").
    """

    label: str

    def reserve(self, count: int) -> int: ...
