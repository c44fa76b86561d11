"""Scripted fake backends for the loop: a VLM answering from per-task functions, a video
generator writing tiny real MP4s (or failing as told). Both record every call."""

from __future__ import annotations

import asyncio
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
from PIL import Image

from tadreamer.imagine.protocols import (
    Part,
    StructuredReply,
    TextPart,
    Usage,
    VideoPart,
    VideoRequest,
    VideoResult,
)
from tadreamer.io.video import write_video

NAV = {"route": "Drive forward to the door.", "mode": "Ground only.", "stop": "Stop at the door."}


@dataclass
class Call:
    task: str
    system: str
    parts: tuple[Part, ...]
    schema: type
    seed: int | None

    @property
    def text(self) -> str:
        return "\n".join(p.text for p in self.parts if isinstance(p, TextPart))

    @property
    def videos(self) -> list[VideoPart]:
        return [p for p in self.parts if isinstance(p, VideoPart)]


def _default_verdict(call: Call) -> dict[str, Any]:
    return {"valid": True, "violations": []}


@dataclass
class FakeVLM:
    """Answers each task from a function of the call (a dict the schema validates)."""

    verdict: Callable[[Call], dict[str, Any]] = _default_verdict
    selection: Callable[[Call], dict[str, Any]] = lambda call: {"best": 0, "reason": "first shown"}
    correction: Callable[[Call], dict[str, Any]] = lambda call: {"fix": "No people or moving objects."}
    modes: Callable[[Call], dict[str, Any]] = lambda call: {"segments": []}
    navigation: Callable[[Call], dict[str, Any]] = lambda call: dict(NAV)
    name: str = "fake"
    model: str = "fake-vlm"
    calls: list[Call] = field(default_factory=list)

    async def structured(self, task, system, parts: Sequence[Part], schema, *, seed=None):
        call = Call(task, system, tuple(parts), schema, seed)
        self.calls.append(call)
        await asyncio.sleep(0)
        value = schema.model_validate(getattr(self, task)(call))
        return StructuredReply(value, Usage(input_tokens=100, output_tokens=10, requests=1), raw="{}")

    def tasks(self, task: str) -> list[Call]:
        return [c for c in self.calls if c.task == task]


def tiny_video(path: Path, seconds: float = 2.0, fps: float = 4.0, shade: int = 0) -> Path:
    n = round(seconds * fps) + 1
    frames = np.zeros((n, 16, 16, 3), dtype=np.uint8)
    frames[..., 0] = np.linspace(0, 200, n, dtype=np.uint8)[:, None, None]
    frames[..., 1] = shade
    return write_video(path, frames, fps=fps)


@dataclass
class FakeVideo:
    """Writes a 2 s MP4 per request; ``outcome(request)`` may return "fail:<why>" or "garbage"."""

    outcome: Callable[[VideoRequest], str] = lambda request: "ok"
    delay_s: float = 0.0
    name: str = "fake"
    model: str = "fake-i2v"
    requests: list[VideoRequest] = field(default_factory=list)
    in_flight: int = 0
    peak_in_flight: int = 0

    async def generate(self, request: VideoRequest, out: Path, state: Path) -> VideoResult:
        self.requests.append(request)
        self.in_flight += 1
        self.peak_in_flight = max(self.peak_in_flight, self.in_flight)
        try:
            await asyncio.sleep(self.delay_s)
            what = self.outcome(request)
            usage = Usage(requests=1, video_seconds=2.0)
            task_id = f"task-{request.seed}"
            if what.startswith("fail:"):
                return VideoResult(None, request.seed, self.name, self.model, task_id, what[5:], usage)
            if what == "garbage":
                out.write_bytes(b"this is not an mp4")
            else:
                tiny_video(out, shade=request.seed % 256)
            return VideoResult(out, request.seed, self.name, self.model, task_id, None, usage)
        finally:
            self.in_flight -= 1


@pytest.fixture
def fakes() -> SimpleNamespace:
    """The fake classes (tests construct them with their own scripts)."""
    return SimpleNamespace(VLM=FakeVLM, Video=FakeVideo, tiny_video=tiny_video, NAV=NAV)


@pytest.fixture
def first_frame(tmp_path: Path) -> Path:
    path = tmp_path / "obs" / "000000.png"
    path.parent.mkdir(parents=True)
    # within DashScope's documented first-frame limits (legacy models: 360-2000 px)
    Image.fromarray(np.full((400, 480, 3), 120, dtype=np.uint8)).save(path)
    return path
