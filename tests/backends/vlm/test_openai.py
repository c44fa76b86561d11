"""The OpenAI-compatible VLM against a scripted server (httpx.MockTransport under the real openai SDK)."""

from __future__ import annotations

import asyncio
import json
import logging

import httpx
import numpy as np
import pytest
from pydantic import BaseModel

from tadreamer.backends.errors import BackendError, ModelReplyError
from tadreamer.backends.vlm.openai import OpenAIVLM
from tadreamer.errors import ConfigError
from tadreamer.imagine.protocols import ImagePart, TextPart, VideoPart
from tadreamer.io.video import write_video

FAKE_KEY = "sk-test-FAKE-KEY-0123456789abcdef"
BASE = "http://vlm.test/v1"


class Verdict(BaseModel):
    valid: bool
    violations: list[str]


class Segment(BaseModel):
    takeoff_s: float
    land_s: float | None = None


class Modes(BaseModel):
    segments: list[Segment]


def completion(content: str, *, finish: str = "stop", prompt: int = 100, answer: int = 7) -> dict:
    return {
        "id": "chatcmpl-1",
        "object": "chat.completion",
        "created": 0,
        "model": "test-vl",
        "choices": [
            {"index": 0, "message": {"role": "assistant", "content": content}, "finish_reason": finish}
        ],
        "usage": {"prompt_tokens": prompt, "completion_tokens": answer, "total_tokens": prompt + answer},
    }


class Server:
    """Scripted replies in order; records every request body."""

    def __init__(self, *replies: httpx.Response) -> None:
        self.replies = list(replies)
        self.bodies: list[dict] = []
        self.headers: list[httpx.Headers] = []

    def __call__(self, request: httpx.Request) -> httpx.Response:
        assert request.url.path == "/v1/chat/completions"
        self.bodies.append(json.loads(request.content))
        self.headers.append(request.headers)
        return self.replies.pop(0)


def make_vlm(server: Server, **kwargs) -> OpenAIVLM:
    client = httpx.AsyncClient(transport=httpx.MockTransport(server))
    return OpenAIVLM("test-vl", BASE, env={"OPENAI_API_KEY": FAKE_KEY}, http_client=client, **kwargs)


def ask(vlm: OpenAIVLM, parts, schema=Verdict, seed=7):
    return asyncio.run(vlm.structured("verdict", "You judge videos.", parts, schema, seed=seed))


def test_happy_path_sends_schema_image_and_seed_and_counts_usage():
    server = Server(httpx.Response(200, json=completion('{"valid": true, "violations": []}')))
    vlm = make_vlm(server)
    reply = ask(vlm, [TextPart("Is it valid?"), ImagePart(b"\x89PNG-bytes", label="candidate 1")])
    assert reply.value == Verdict(valid=True, violations=[])
    assert reply.usage.input_tokens == 100 and reply.usage.output_tokens == 7 and reply.usage.requests == 1
    assert not reply.usage.cached and reply.raw == '{"valid": true, "violations": []}'
    body = server.bodies[0]
    assert body["model"] == "test-vl" and body["seed"] == 7
    fmt = body["response_format"]
    assert fmt["type"] == "json_schema" and fmt["json_schema"]["name"] == "Verdict"
    assert fmt["json_schema"]["strict"] is True
    assert fmt["json_schema"]["schema"]["additionalProperties"] is False
    assert body["messages"][0] == {"role": "system", "content": "You judge videos."}
    content = body["messages"][1]["content"]
    assert content[0] == {"type": "text", "text": "Is it valid?"}
    assert content[1] == {"type": "text", "text": "candidate 1"}
    assert content[2]["image_url"]["url"].startswith("data:image/png;base64,")
    assert server.headers[0]["authorization"] == f"Bearer {FAKE_KEY}"


def test_video_part_becomes_timestamped_frames(tmp_path):
    frames = np.zeros((17, 32, 48, 3), np.uint8)
    frames[:, :, :, 0] = np.arange(17, dtype=np.uint8)[:, None, None] * 10
    video = write_video(tmp_path / "c.mp4", frames, fps=8.0)  # 2 s: samples at 0, 0.5, ... 2.0
    server = Server(
        httpx.Response(200, json=completion('{"segments": [{"takeoff_s": 0.5, "land_s": null}]}'))
    )
    reply = ask(make_vlm(server), [VideoPart(video, interval_s=0.5, label="candidate 0")], schema=Modes)
    assert reply.value.segments[0].takeoff_s == 0.5 and reply.value.segments[0].land_s is None
    content = server.bodies[0]["messages"][1]["content"]
    texts = [c["text"] for c in content if c["type"] == "text"]
    assert texts == ["candidate 0", "t=0 s", "t=0.5 s", "t=1 s", "t=1.5 s", "t=2 s"]
    images = [c for c in content if c["type"] == "image_url"]
    assert len(images) == 5 and images[0]["image_url"]["url"].startswith("data:image/jpeg;base64,")
    # strict schemas list every property as required, the optional one as nullable
    segment = server.bodies[0]["response_format"]["json_schema"]["schema"]["$defs"]["Segment"]
    assert segment["required"] == ["takeoff_s", "land_s"] and segment["additionalProperties"] is False


def test_max_frames_keeps_first_and_last_sample(tmp_path):
    video = write_video(tmp_path / "c.mp4", np.zeros((33, 16, 16, 3), np.uint8), fps=8.0)  # 9 samples
    server = Server(httpx.Response(200, json=completion('{"valid": false, "violations": ["cut"]}')))
    ask(make_vlm(server), [VideoPart(video, interval_s=0.5, max_frames=3)])
    texts = [c["text"] for c in server.bodies[0]["messages"][1]["content"] if c["type"] == "text"]
    assert texts == ["t=0 s", "t=2 s", "t=4 s"]


def test_invalid_json_gets_one_retry_quoting_the_field_path():
    server = Server(
        httpx.Response(200, json=completion('{"valid": "maybe", "violations": []}')),
        httpx.Response(200, json=completion('{"valid": false, "violations": ["new actor"]}', prompt=150)),
    )
    reply = ask(make_vlm(server), [TextPart("judge")])
    assert reply.value == Verdict(valid=False, violations=["new actor"])
    assert reply.usage.requests == 2 and reply.usage.input_tokens == 250 and reply.usage.output_tokens == 14
    retry = server.bodies[1]["messages"]
    assert retry[2] == {"role": "assistant", "content": '{"valid": "maybe", "violations": []}'}
    assert "valid: Input should be a valid boolean" in retry[3]["content"]


def test_twice_invalid_is_a_clear_failure():
    server = Server(
        httpx.Response(200, json=completion("I think it is fine.")),
        httpx.Response(200, json=completion('{"violations": []}')),
    )
    with pytest.raises(
        ModelReplyError, match=r"verdict reply does not match Verdict after one retry: valid: Field"
    ):
        ask(make_vlm(server), [TextPart("judge")])
    assert "Invalid JSON" in server.bodies[1]["messages"][3]["content"]


def test_fenced_json_is_accepted_in_json_object_mode():
    server = Server(httpx.Response(200, json=completion('```json\n{"valid": true, "violations": []}\n```')))
    vlm = make_vlm(server, structured_output="json_object")
    assert ask(vlm, [TextPart("judge")]).value.valid is True
    body = server.bodies[0]
    assert body["response_format"] == {"type": "json_object"}
    assert "JSON schema" in body["messages"][0]["content"]  # json_object mode needs the word JSON


def test_dashscope_hosts_default_to_json_object():
    env = {"OPENAI_API_KEY": FAKE_KEY}
    assert OpenAIVLM(
        "qwen-vl-max", "https://dashscope.aliyuncs.com/compatible-mode/v1", env=env
    ).structured_output == ("json_object")
    assert OpenAIVLM("llava", "http://localhost:11434/v1", env=env).structured_output == "json_schema"


@pytest.mark.parametrize(
    "url",
    [
        "https://dashscope-intl.aliyuncs.com/compatible-mode/v1",
        "https://dashscope-us.aliyuncs.com/compatible-mode/v1",
        "https://cn-hongkong.dashscope.aliyuncs.com/compatible-mode/v1",
        # Model Studio's recommended workspace-dedicated and trial domains (Base URL overview)
        "https://ws-1a2b3c.cn-beijing.maas.aliyuncs.com/compatible-mode/v1",
        "https://ws-1a2b3c.ap-southeast-1.maas.aliyuncs.com/compatible-mode/v1",
        "https://trial.cn-beijing.maas.aliyuncs.com/compatible-mode/v1",
    ],
)
def test_every_model_studio_host_defaults_to_json_object(url):
    # strict json_schema is documented for some text models only: a Qwen-VL call would be refused
    vlm = OpenAIVLM("qwen-vl-max", url, env={"OPENAI_API_KEY": FAKE_KEY})
    assert vlm.structured_output == "json_object"


def test_429_is_retried_by_the_sdk_and_counted():
    server = Server(
        httpx.Response(429, headers={"retry-after-ms": "1"}, json={"error": {"message": "slow down"}}),
        httpx.Response(200, json=completion('{"valid": true, "violations": []}')),
    )
    reply = ask(make_vlm(server), [TextPart("judge")])
    assert reply.value.valid and reply.usage.requests == 2 and len(server.bodies) == 2


def test_400_fails_fast_with_the_server_message():
    server = Server(
        httpx.Response(
            400, json={"error": {"message": "image_url is not supported by this model", "code": "bad"}}
        ),
        httpx.Response(200, json=completion('{"valid": true, "violations": []}')),
    )
    with pytest.raises(BackendError, match=r"HTTP 400\): image_url is not supported by this model \[bad\]"):
        ask(make_vlm(server), [TextPart("judge")])
    assert len(server.bodies) == 1


def test_401_names_the_variable_and_never_echoes_the_key(caplog):
    caplog.set_level(logging.DEBUG)
    server = Server(
        httpx.Response(401, json={"error": {"message": f"Incorrect API key provided: {FAKE_KEY}"}})
    )
    vlm = make_vlm(server, api_key_env="OPENAI_API_KEY")
    with pytest.raises(BackendError) as info:
        ask(vlm, [TextPart("judge")])
    assert "$OPENAI_API_KEY" in str(info.value) and FAKE_KEY not in str(info.value)
    assert FAKE_KEY not in caplog.text and FAKE_KEY not in repr(vlm)


def test_missing_key_names_the_variable():
    with pytest.raises(ConfigError, match=r"set the environment variable MY_VLM_KEY"):
        OpenAIVLM("m", BASE, api_key_env="MY_VLM_KEY", env={})


def test_cache_identity_has_no_credentials():
    vlm = OpenAIVLM("m", "https://user:pw@host.test/v1/?token=abc", env={"OPENAI_API_KEY": FAKE_KEY})
    identity = json.dumps(vlm.cache_identity())
    assert "https://host.test/v1" in identity
    assert FAKE_KEY not in identity and "pw" not in identity and "abc" not in identity
