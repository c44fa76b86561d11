"""What the DashScope client's tests share: a real tiny MP4 to serve, a first frame within both
protocols' documented limits, and the client wired to a scripted server (httpx.MockTransport)
with a fake key and no jitter, so a test states only what it changes."""

from __future__ import annotations

from collections.abc import Awaitable, Callable
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest
from PIL import Image

from tadreamer.backends.video.dashscope import DashScopeWan
from tadreamer.io.video import write_video

FAKE_KEY = "sk-dashscope-FAKE-KEY-fedcba9876543210"
BASE = "https://dashscope.test/api/v1"


@pytest.fixture(scope="module")
def mp4_bytes(tmp_path_factory: pytest.TempPathFactory) -> bytes:
    path = tmp_path_factory.mktemp("video") / "v.mp4"
    frames = np.random.default_rng(0).integers(0, 255, (8, 32, 32, 3), dtype=np.uint8)
    return write_video(path, frames, fps=8.0).read_bytes()


@pytest.fixture
def frame(tmp_path: Path) -> Path:
    """A first frame within both protocols' documented limits (480×400 RGB PNG)."""
    path = tmp_path / "first.png"
    Image.fromarray(np.full((400, 480, 3), 90, dtype=np.uint8)).save(path)
    return path


def scripted_client(
    server: Callable[[httpx.Request], httpx.Response],
    *,
    sleep: Callable[[float], Awaitable[None]],
    base_url: str = BASE,
    rand: Callable[[], float] = lambda: 0.0,
    **kwargs: Any,
) -> DashScopeWan:
    """The client against ``server`` (answers every request), with ``FAKE_KEY`` in its env and
    ``sleep`` instead of real waits; ``rand`` 0: no jitter."""
    return DashScopeWan(
        base_url=base_url,
        env={"DASHSCOPE_API_KEY": FAKE_KEY},
        transport=httpx.MockTransport(server),
        sleep=sleep,
        rand=rand,
        **kwargs,
    )
