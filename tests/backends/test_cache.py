"""The content-addressed cache: hits make no request, keys follow content, secrets never reach the disk."""

from __future__ import annotations

import asyncio
import json
import logging
from pathlib import Path

import httpx
import numpy as np
import pytest
from PIL import Image
from pydantic import BaseModel

from tadreamer.backends.cache import CachedVideoGenerator, CachedVLM, ModelCache, default_cache_dir
from tadreamer.backends.video.dashscope import DashScopeWan
from tadreamer.backends.vlm.openai import OpenAIVLM
from tadreamer.imagine.protocols import (
    ImagePart,
    StructuredReply,
    TextPart,
    Usage,
    VideoGenerator,
    VideoPart,
    VideoRequest,
    VideoResult,
    VisionLanguageModel,
)
from tadreamer.io.video import write_video

FAKE_KEY = "sk-cache-FAKE-KEY-00112233445566778899"


class Fix(BaseModel):
    fix: str


class CountingVLM:
    name = "fake"
    model = "fake-vl"

    def __init__(self) -> None:
        self.calls = 0

    async def structured(self, task, system, parts, schema, *, seed=None):
        self.calls += 1
        raw = json.dumps({"fix": f"answer {self.calls}"})
        return StructuredReply(schema.model_validate_json(raw), Usage(10, 2, 1), raw)


class CountingVideo:
    name = "fake"
    model = "fake-wan"

    def __init__(self, fail: bool = False) -> None:
        self.calls = 0
        self.fail = fail

    async def generate(self, request, out, state):
        self.calls += 1
        if self.fail:
            return VideoResult(None, request.seed, self.name, self.model, "t", failure="task FAILED")
        frames = np.full((4, 16, 16, 3), request.seed % 255, np.uint8)
        write_video(out, frames, fps=4.0)
        return VideoResult(
            Path(out),
            request.seed,
            self.name,
            self.model,
            f"task-{self.calls}",
            usage=Usage(requests=3, video_seconds=1.0),
        )


def ask(vlm, parts, seed=1, system="fix it"):
    return asyncio.run(vlm.structured("correction", system, parts, Fix, seed=seed))


def test_the_wrappers_satisfy_the_protocols(tmp_path):
    cache = ModelCache(tmp_path)
    assert isinstance(CachedVLM(CountingVLM(), cache), VisionLanguageModel)
    assert isinstance(CachedVideoGenerator(CountingVideo(), cache), VideoGenerator)


def test_a_vlm_hit_makes_no_call_and_costs_nothing(tmp_path):
    inner = CountingVLM()
    vlm = CachedVLM(inner, ModelCache(tmp_path))
    parts = [TextPart("what went wrong"), ImagePart(b"png-bytes-1")]
    first = ask(vlm, parts)
    second = ask(vlm, parts)
    assert inner.calls == 1 and second.value == first.value == Fix(fix="answer 1")
    assert first.usage == Usage(10, 2, 1) and second.usage == Usage(cached=True)
    assert second.raw == first.raw and (vlm.stats.hits, vlm.stats.misses) == (1, 1)


@pytest.mark.parametrize(
    "change",
    [
        {"seed": 2},
        {"system": "fix it differently"},
        {"parts": [TextPart("what went wrong"), ImagePart(b"png-bytes-2")]},
        {"parts": [TextPart("what went wrong?"), ImagePart(b"png-bytes-1")]},
    ],
)
def test_the_key_follows_seed_prompt_and_image_content(tmp_path, change):
    inner = CountingVLM()
    vlm = CachedVLM(inner, ModelCache(tmp_path))
    base = {"parts": [TextPart("what went wrong"), ImagePart(b"png-bytes-1")], "seed": 1, "system": "fix it"}
    ask(vlm, **base)
    ask(vlm, **{**base, **change})
    assert inner.calls == 2


def test_a_video_part_is_keyed_by_its_file_content(tmp_path):
    a = write_video(tmp_path / "a.mp4", np.zeros((4, 16, 16, 3), np.uint8), fps=4.0)
    b = write_video(tmp_path / "b.mp4", np.zeros((4, 16, 16, 3), np.uint8), fps=4.0)
    c = write_video(tmp_path / "c.mp4", np.full((4, 16, 16, 3), 200, np.uint8), fps=4.0)
    inner = CountingVLM()
    vlm = CachedVLM(inner, ModelCache(tmp_path / "cache"))
    ask(vlm, [VideoPart(a)])
    ask(vlm, [VideoPart(b)])  # same bytes, other name: a hit
    ask(vlm, [VideoPart(c)])
    assert inner.calls == 2


def test_a_damaged_entry_is_a_miss(tmp_path):
    inner = CountingVLM()
    cache = ModelCache(tmp_path)
    vlm = CachedVLM(inner, cache)
    ask(vlm, [TextPart("x")])
    (entry,) = (tmp_path / "v1" / "vlm").rglob("*.json")
    entry.write_text("{not json")
    assert ask(vlm, [TextPart("x")]).value == Fix(fix="answer 2") and inner.calls == 2


def test_a_video_hit_copies_the_stored_video_and_makes_no_call(tmp_path):
    frame = tmp_path / "first.png"
    frame.write_bytes(b"image")
    inner = CountingVideo()
    gen = CachedVideoGenerator(inner, ModelCache(tmp_path / "cache"))
    request = VideoRequest(first_frame=frame, prompt="go", seed=5)
    first = asyncio.run(gen.generate(request, tmp_path / "r1" / "c0.mp4", tmp_path / "s0.json"))
    second = asyncio.run(gen.generate(request, tmp_path / "r2" / "c0.mp4", tmp_path / "s1.json"))
    assert inner.calls == 1 and second.ok and second.task_id == first.task_id == "task-1"
    assert second.path.read_bytes() == first.path.read_bytes()
    assert second.usage == Usage(cached=True) and first.usage.video_seconds == 1.0
    asyncio.run(
        gen.generate(VideoRequest(first_frame=frame, prompt="go", seed=6), tmp_path / "x.mp4", tmp_path / "s")
    )
    frame.write_bytes(b"another image")
    asyncio.run(gen.generate(request, tmp_path / "y.mp4", tmp_path / "s2"))
    assert inner.calls == 3


def test_failed_generations_are_not_stored(tmp_path):
    frame = tmp_path / "first.png"
    frame.write_bytes(b"image")
    inner = CountingVideo(fail=True)
    gen = CachedVideoGenerator(inner, ModelCache(tmp_path / "cache"))
    request = VideoRequest(first_frame=frame, prompt="go", seed=5)
    for _ in range(2):
        assert not asyncio.run(gen.generate(request, tmp_path / "c.mp4", tmp_path / "s.json")).ok
    assert inner.calls == 2 and not list((tmp_path / "cache").rglob("*.json"))


def test_cache_dir_precedence(tmp_path):
    assert (
        default_cache_dir({"TADREAMER_CACHE_DIR": str(tmp_path / "a"), "XDG_CACHE_HOME": "/x"})
        == tmp_path / "a"
    )
    assert default_cache_dir({"XDG_CACHE_HOME": str(tmp_path)}) == tmp_path / "tadreamer"
    assert default_cache_dir({}) == Path.home() / ".cache" / "tadreamer"
    assert ModelCache(tmp_path / "b").root == tmp_path / "b"


# --------------------------------------------------------------------------- with the real clients


def completion(content: str) -> dict:
    return {
        "id": "c",
        "object": "chat.completion",
        "created": 0,
        "model": "m",
        "choices": [
            {"index": 0, "message": {"role": "assistant", "content": content}, "finish_reason": "stop"}
        ],
        "usage": {"prompt_tokens": 5, "completion_tokens": 3, "total_tokens": 8},
    }


def test_a_cached_openai_vlm_makes_no_request_and_stores_no_key(tmp_path, caplog):
    caplog.set_level(logging.DEBUG)
    seen: list[httpx.Request] = []

    def server(request: httpx.Request) -> httpx.Response:
        seen.append(request)
        return httpx.Response(200, json=completion('{"fix": "keep the camera level"}'))

    client = httpx.AsyncClient(transport=httpx.MockTransport(server))
    inner = OpenAIVLM("m", "http://vlm.test/v1", env={"OPENAI_API_KEY": FAKE_KEY}, http_client=client)
    vlm = CachedVLM(inner, ModelCache(tmp_path / "cache"))
    assert ask(vlm, [TextPart("x")]).value.fix == "keep the camera level"
    again = ask(vlm, [TextPart("x")])
    assert len(seen) == 1 and again.usage.cached and again.usage.requests == 0
    for path in (tmp_path / "cache").rglob("*"):
        if path.is_file():
            assert FAKE_KEY.encode() not in path.read_bytes()
    assert FAKE_KEY not in caplog.text


def test_a_cached_dashscope_generation_makes_no_request_and_stores_no_key(tmp_path, caplog):
    caplog.set_level(logging.DEBUG)
    video = write_video(tmp_path / "served.mp4", np.zeros((4, 16, 16, 3), np.uint8), fps=4.0).read_bytes()
    seen: list[httpx.Request] = []

    def server(request: httpx.Request) -> httpx.Response:
        seen.append(request)
        if request.method == "POST":
            return httpx.Response(200, json={"output": {"task_id": "t-9", "task_status": "PENDING"}})
        if "/tasks/" in str(request.url):
            return httpx.Response(
                200, json={"output": {"task_status": "SUCCEEDED", "video_url": "https://o.test/v.mp4"}}
            )
        return httpx.Response(200, content=video)

    frame = tmp_path / "first.jpg"
    Image.fromarray(np.full((400, 480, 3), 100, dtype=np.uint8)).save(frame)  # within the limits

    async def no_sleep(_: float) -> None:
        return None

    inner = DashScopeWan(
        "wan2.6-i2v",
        "https://ds.test/api/v1",
        env={"DASHSCOPE_API_KEY": FAKE_KEY},
        transport=httpx.MockTransport(server),
        sleep=no_sleep,
    )
    gen = CachedVideoGenerator(inner, ModelCache(tmp_path / "cache"))
    request = VideoRequest(first_frame=frame, prompt="go", seed=5)
    assert asyncio.run(
        gen.generate(request, tmp_path / "run1" / "c.mp4", tmp_path / "run1" / "c.state.json")
    ).ok
    n = len(seen)
    again = asyncio.run(
        gen.generate(request, tmp_path / "run2" / "c.mp4", tmp_path / "run2" / "c.state.json")
    )
    assert again.ok and again.task_id == "t-9" and len(seen) == n and again.usage.requests == 0
    for path in tmp_path.rglob("*"):
        if path.is_file():
            assert FAKE_KEY.encode() not in path.read_bytes(), path
    assert FAKE_KEY not in caplog.text
