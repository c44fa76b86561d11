"""DashScope Wan against a scripted server (httpx.MockTransport): submit, state, poll, download, retries."""

from __future__ import annotations

import asyncio
import json
import logging

import httpx
import numpy as np
import pytest
from PIL import Image

from tadreamer.backends.errors import BackendError
from tadreamer.backends.http import RetryPolicy
from tadreamer.backends.video.dashscope import DashScopeWan, PollPolicy, protocol_for
from tadreamer.errors import ConfigError, InputFileError, ValidationError
from tadreamer.imagine.protocols import VideoRequest
from tadreamer.io.video import probe_video

from .conftest import BASE, FAKE_KEY, scripted_client

VIDEO_URL = "https://result.oss.test/out.mp4?Expires=1&Signature=abc"


class FakeDashScope:
    """The server side: statuses to report per poll, what to answer on submit, a video to serve."""

    def __init__(self, video: bytes, statuses=("PENDING", "RUNNING", "SUCCEEDED"), submit=None, failure=None):
        self.video = video
        self.statuses = list(statuses)
        self.submit_replies = list(submit or [])
        self.failure = failure or {}
        self.requests: list[httpx.Request] = []
        self.crash_on_poll = False

    def count(self, method: str, path_part: str) -> int:
        return sum(1 for r in self.requests if r.method == method and path_part in str(r.url))

    def __call__(self, request: httpx.Request) -> httpx.Response:
        self.requests.append(request)
        url = str(request.url)
        if request.method == "POST" and url == BASE + "/services/aigc/video-generation/video-synthesis":
            if self.submit_replies:
                return self.submit_replies.pop(0)
            return httpx.Response(
                200, json={"request_id": "r1", "output": {"task_id": "task-1", "task_status": "PENDING"}}
            )
        if request.method == "GET" and url.startswith(BASE + "/tasks/"):
            if self.crash_on_poll:
                raise RuntimeError("the process died here")
            status = self.statuses.pop(0) if len(self.statuses) > 1 else self.statuses[0]
            output = {"task_id": url.rsplit("/", 1)[1], "task_status": status}
            body = {"request_id": "r2", "output": output}
            if status == "SUCCEEDED":
                output["video_url"] = VIDEO_URL
                body["usage"] = {"duration": 5, "output_video_duration": 5, "video_count": 1, "SR": 720}
            output.update(self.failure if status == "FAILED" else {})
            return httpx.Response(200, json=body)
        if request.method == "GET" and url == VIDEO_URL:
            return httpx.Response(200, content=self.video, headers={"content-type": "video/mp4"})
        if request.method == "GET" and url.startswith(BASE + "/uploads"):
            data = {
                "policy": "cG9saWN5",
                "signature": "c2ln",
                "upload_dir": "dashscope-instant/abc/2026",
                "upload_host": "https://upload.oss.test",
                "expire_in_seconds": 300,
                "max_file_size_mb": 100,
                "oss_access_key_id": "LTAI-oss-id",
                "x_oss_object_acl": "private",
                "x_oss_forbid_overwrite": "true",
            }
            return httpx.Response(200, json={"request_id": "r3", "data": data})
        if request.method == "POST" and url == "https://upload.oss.test":
            return httpx.Response(200)
        return httpx.Response(404, json={"code": "NotFound", "message": f"no route {request.method} {url}"})


class Sleeps:
    def __init__(self) -> None:
        self.waits: list[float] = []

    async def __call__(self, seconds: float) -> None:
        self.waits.append(seconds)


def make(server, sleeps=None, **kwargs) -> DashScopeWan:
    return scripted_client(server, sleep=sleeps or Sleeps(), **kwargs)


def run(gen, frame, tmp_path, seed=3, **request):
    req = VideoRequest(first_frame=frame, prompt="fly over the wall", seed=seed, **request)
    return asyncio.run(gen.generate(req, tmp_path / "round-1" / "candidate-0.mp4", tmp_path / "state.json"))


def test_happy_path_wan27_uploads_submits_polls_and_downloads(mp4_bytes, frame, tmp_path):
    server = FakeDashScope(mp4_bytes)
    sleeps = Sleeps()
    result = run(make(server, sleeps), frame, tmp_path, negative_prompt="cuts")
    assert result.ok and result.task_id == "task-1" and result.seed == 3
    assert result.path.read_bytes() == mp4_bytes and probe_video(result.path).frame_count == 8
    # getPolicy + OSS form + submit + 3 polls + download
    assert result.usage.requests == 7 and result.usage.video_seconds == 5.0
    submit = next(r for r in server.requests if r.method == "POST" and "video-synthesis" in str(r.url))
    assert submit.headers["X-DashScope-Async"] == "enable"
    assert submit.headers["Authorization"] == f"Bearer {FAKE_KEY}"
    assert submit.headers["X-DashScope-OssResourceResolve"] == "enable"
    body = json.loads(submit.content)
    assert body["model"] == "wan2.7-i2v"
    assert body["input"]["media"] == [{"type": "first_frame", "url": body["input"]["media"][0]["url"]}]
    assert body["input"]["media"][0]["url"].startswith("oss://dashscope-instant/abc/2026/")
    assert body["input"]["prompt"] == "fly over the wall" and body["input"]["negative_prompt"] == "cuts"
    assert body["parameters"] == {
        "resolution": "720P",
        "duration": 5,
        "prompt_extend": False,
        "watermark": False,
        "seed": 3,
    }
    policy = next(r for r in server.requests if "/uploads" in str(r.url))
    assert policy.url.params["action"] == "getPolicy" and policy.url.params["model"] == "wan2.7-i2v"
    upload = next(r for r in server.requests if str(r.url) == "https://upload.oss.test")
    assert "authorization" not in upload.headers  # the DashScope key goes to DashScope only
    assert b'name="OSSAccessKeyId"' in upload.content and upload.content.rstrip().endswith(b"--")
    download = next(r for r in server.requests if str(r.url) == VIDEO_URL)
    assert "authorization" not in download.headers
    assert sleeps.waits == [5.0, 7.5]  # PENDING, RUNNING, then SUCCEEDED
    state = json.loads((tmp_path / "state.json").read_text())
    assert state["task_id"] == "task-1" and state["status"] == "SUCCEEDED"


def test_legacy_models_send_img_url_as_a_data_uri(mp4_bytes, frame, tmp_path):
    server = FakeDashScope(mp4_bytes, statuses=["SUCCEEDED"])
    result = run(make(server, model="wan2.6-i2v"), frame, tmp_path, resolution="480P", duration_s=10.0)
    assert result.ok
    submit = next(r for r in server.requests if "video-synthesis" in str(r.url))
    body = json.loads(submit.content)
    assert body["input"]["img_url"].startswith("data:image/png;base64,") and "media" not in body["input"]
    assert body["parameters"]["duration"] == 10 and body["parameters"]["resolution"] == "480P"
    assert "X-DashScope-OssResourceResolve" not in submit.headers
    assert server.count("GET", "/uploads") == 0


def test_429_then_success_waits_as_told(mp4_bytes, frame, tmp_path):
    busy = httpx.Response(429, headers={"Retry-After": "3"}, json={"code": "Throttling", "message": "busy"})
    server = FakeDashScope(mp4_bytes, statuses=["SUCCEEDED"], submit=[busy])
    sleeps = Sleeps()
    result = run(make(server, sleeps, image_transport="data-uri"), frame, tmp_path)
    assert result.ok and server.count("POST", "video-synthesis") == 2
    assert sleeps.waits == [3.0]  # Retry-After beats the 0.5 s backoff
    assert result.usage.requests == 4


def test_5xx_backoff_is_exponential_and_stops_at_the_deadline(mp4_bytes, frame, tmp_path):
    down = [
        httpx.Response(503, json={"code": "ServiceUnavailable", "message": "try later"}) for _ in range(9)
    ]
    server = FakeDashScope(mp4_bytes, submit=down)
    sleeps = Sleeps()
    policy = RetryPolicy(max_attempts=10, base_delay_s=1.0, max_delay_s=30.0, deadline_s=20.0)
    gen = scripted_client(
        server,
        sleep=sleeps,
        rand=lambda: 0.999,
        retry=policy,
        image_transport="data-uri",
        clock=lambda: sum(sleeps.waits),
    )
    with pytest.raises(BackendError, match=r"HTTP 503 ServiceUnavailable\): try later"):
        run(gen, frame, tmp_path)
    assert [round(w) for w in sleeps.waits] == [1, 2, 4, 8]  # the next (16 s) would pass the 20 s deadline
    assert not (tmp_path / "state.json").exists()


def test_a_failed_task_is_an_invalid_candidate_with_the_reason(mp4_bytes, frame, tmp_path):
    failure = {"code": "InternalError.Algo", "message": "the image violates the content policy"}
    server = FakeDashScope(mp4_bytes, statuses=["RUNNING", "FAILED"], failure=failure)
    result = run(make(server, image_transport="data-uri"), frame, tmp_path)
    assert not result.ok and result.path is None and result.task_id == "task-1"
    assert result.failure == "task task-1 FAILED: InternalError.Algo: the image violates the content policy"
    assert result.usage.video_seconds == 0.0
    assert json.loads((tmp_path / "state.json").read_text())["status"] == "FAILED"


def test_an_undecodable_video_is_an_invalid_candidate(frame, tmp_path):
    server = FakeDashScope(b"<html>not a video</html>", statuses=["SUCCEEDED"])
    result = run(make(server, image_transport="data-uri"), frame, tmp_path)
    assert not result.ok and result.failure.startswith("the generated video is undecodable")


def test_resume_after_a_crash_between_submit_and_poll_never_resubmits(mp4_bytes, frame, tmp_path):
    first = FakeDashScope(mp4_bytes)
    first.crash_on_poll = True
    with pytest.raises(RuntimeError, match="the process died here"):
        run(make(first, image_transport="data-uri"), frame, tmp_path)
    state = json.loads((tmp_path / "state.json").read_text())
    assert state["task_id"] == "task-1" and state["status"] == "submitted"
    assert first.count("POST", "video-synthesis") == 1

    second = FakeDashScope(mp4_bytes, statuses=["RUNNING", "SUCCEEDED"])
    result = run(make(second, image_transport="data-uri"), frame, tmp_path)
    assert result.ok and result.task_id == "task-1"
    assert second.count("POST", "video-synthesis") == 0 and second.count("GET", "/tasks/task-1") == 2

    third = FakeDashScope(mp4_bytes)  # a finished task with its video on disk costs nothing
    again = run(make(third, image_transport="data-uri"), frame, tmp_path)
    assert again.ok and again.usage.requests == 0 and third.requests == []


def test_a_state_file_of_another_request_is_not_resumed(mp4_bytes, frame, tmp_path):
    run(
        make(FakeDashScope(mp4_bytes, statuses=["SUCCEEDED"]), image_transport="data-uri"),
        frame,
        tmp_path,
        seed=1,
    )
    server = FakeDashScope(mp4_bytes, statuses=["SUCCEEDED"])
    run(make(server, image_transport="data-uri"), frame, tmp_path, seed=2)
    assert server.count("POST", "video-synthesis") == 1


def test_a_400_fails_fast_with_the_server_code_and_message(mp4_bytes, frame, tmp_path):
    bad = httpx.Response(400, json={"code": "InvalidParameter", "message": "duration must be in [2, 15]"})
    server = FakeDashScope(mp4_bytes, submit=[bad])
    sleeps = Sleeps()
    with pytest.raises(BackendError, match=r"HTTP 400 InvalidParameter\): duration must be in \[2, 15\]"):
        run(make(server, sleeps, image_transport="data-uri"), frame, tmp_path)
    assert server.count("POST", "video-synthesis") == 1 and sleeps.waits == []


def test_a_401_never_shows_the_key(mp4_bytes, frame, tmp_path, caplog):
    caplog.set_level(logging.DEBUG)
    bad = httpx.Response(
        401, json={"code": "InvalidApiKey", "message": f"Invalid API-key provided: {FAKE_KEY}"}
    )
    with pytest.raises(BackendError) as info:
        run(make(FakeDashScope(mp4_bytes, submit=[bad]), image_transport="data-uri"), frame, tmp_path)
    assert "InvalidApiKey" in str(info.value) and FAKE_KEY not in str(info.value)
    assert FAKE_KEY not in caplog.text


def test_polling_past_the_deadline_keeps_the_task_for_a_rerun(mp4_bytes, frame, tmp_path):
    server = FakeDashScope(mp4_bytes, statuses=["RUNNING"])
    sleeps = Sleeps()
    gen = make(
        server,
        sleeps,
        image_transport="data-uri",
        poll=PollPolicy(first_s=10, factor=1, max_interval_s=10, deadline_s=35),
        clock=lambda: sum(sleeps.waits),
    )
    result = run(gen, frame, tmp_path)
    assert not result.ok and "still running" in result.failure and sleeps.waits == [10, 10, 10]
    assert json.loads((tmp_path / "state.json").read_text())["task_id"] == "task-1"


def test_the_key_never_reaches_the_state_file_or_the_outputs(mp4_bytes, frame, tmp_path, caplog):
    caplog.set_level(logging.DEBUG)
    run(make(FakeDashScope(mp4_bytes)), frame, tmp_path)
    for path in tmp_path.rglob("*"):
        if path.is_file():
            assert FAKE_KEY.encode() not in path.read_bytes(), path
    assert FAKE_KEY not in caplog.text


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("prompt", "x" * 801, "at most 800"),
        ("duration_s", 5.5, "whole number of seconds"),
        ("duration_s", 16.0, "whole number of seconds"),
        ("resolution", "480P", "720P or 1080P"),
        ("seed", -1, "seeds are 0.."),
    ],
)
def test_requests_the_api_would_refuse_are_refused_before_paying(
    mp4_bytes, frame, tmp_path, field, value, message
):
    server = FakeDashScope(mp4_bytes)
    fields = {"first_frame": frame, "prompt": "go", "seed": 1, field: value}
    with pytest.raises(ValidationError, match=message):
        asyncio.run(make(server).generate(VideoRequest(**fields), tmp_path / "o.mp4", tmp_path / "s.json"))
    assert server.requests == []


def test_missing_key_and_unknown_models_are_config_errors():
    with pytest.raises(ConfigError, match="set the environment variable DASHSCOPE_API_KEY"):
        DashScopeWan(env={})
    with pytest.raises(ConfigError, match="protocol='media'"):
        DashScopeWan("kling-v2", env={"DASHSCOPE_API_KEY": FAKE_KEY})
    assert protocol_for("wan2.7-i2v") == "media" and protocol_for("wan2.2-i2v-flash") == "legacy"
    assert protocol_for("wanx2.1-i2v-turbo") == "legacy" and protocol_for("wan3.0-video") == "media"


def test_a_round_uploads_its_shared_first_frame_once(mp4_bytes, frame, tmp_path):
    server = FakeDashScope(mp4_bytes, statuses=["SUCCEEDED"])
    gen = make(server)

    async def round_():
        requests = [VideoRequest(first_frame=frame, prompt="go", seed=s) for s in range(3)]
        return await asyncio.gather(
            *(gen.generate(r, tmp_path / f"c{r.seed}.mp4", tmp_path / f"s{r.seed}.json") for r in requests)
        )

    assert all(r.ok for r in asyncio.run(round_()))
    assert server.count("GET", "/uploads") == 1 and server.count("POST", "upload.oss.test") == 1
    assert server.count("POST", "video-synthesis") == 3


def test_a_poll_reply_that_is_not_json_is_a_clear_error(mp4_bytes, frame, tmp_path):
    class Garbled(FakeDashScope):
        def __call__(self, request):
            if "/tasks/" in str(request.url):
                return httpx.Response(200, text="<html>gateway</html>")
            return super().__call__(request)

    with pytest.raises(BackendError, match=r"polling task task-1: the reply is not a JSON object: '<html>"):
        run(make(Garbled(mp4_bytes), image_transport="data-uri"), frame, tmp_path)


def test_singapore_uploads_the_first_frame_to_its_own_temporary_storage(mp4_bytes, frame, tmp_path):
    # Model Studio, "Upload local files to get temporary URLs" (current edition): available in
    # Singapore (dashscope-intl.aliyuncs.com) and China (Beijing), each with its own API keys
    intl = "https://dashscope-intl.aliyuncs.com/api/v1"
    server = FakeDashScope(mp4_bytes, statuses=["SUCCEEDED"])
    seen: list[str] = []

    def singapore(request: httpx.Request) -> httpx.Response:
        seen.append(str(request.url))
        url = str(request.url).replace(intl, BASE)
        return server(httpx.Request(request.method, url, headers=request.headers, content=request.read()))

    gen = scripted_client(singapore, sleep=Sleeps(), base_url=intl)
    result = run(gen, frame, tmp_path)
    assert result.ok and gen.image_transport == "upload"
    assert any(u.startswith(intl + "/uploads?") and "action=getPolicy" in u for u in seen)
    submit = next(r for r in server.requests if "video-synthesis" in str(r.url))
    assert json.loads(submit.content)["input"]["media"][0]["url"].startswith("oss://")


@pytest.mark.parametrize(
    ("model", "size", "mode", "message"),
    [
        (
            "wan2.7-i2v",
            (200, 300),
            "RGB",
            r"is 200×300 px; wan2\.7-i2v takes 240-8000 px for width and height",
        ),
        (
            "wan2.6-i2v",
            (300, 400),
            "RGB",
            r"is 300×400 px; wan2\.6-i2v takes 360-2000 px for width and height",
        ),
        ("wan2.6-i2v", (2400, 1200), "RGB", r"is 2400×1200 px; wan2\.6-i2v takes 360-2000 px"),
        ("wan2.7-i2v", (2700, 300), "RGB", r"has aspect ratio 9\.0:1; wan2\.7-i2v takes 1:8 to 8:1"),
        (
            "wan2.7-i2v",
            (400, 300),
            "RGBA",
            r"is a PNG with a transparency channel, which wan2\.7-i2v does not take",
        ),
        ("wan2.6-i2v", (480, 400), "LA", r"is a PNG with a transparency channel"),
    ],
)
def test_a_first_frame_outside_the_documented_limits_is_refused_before_any_request(
    mp4_bytes, tmp_path, model, size, mode, message
):
    # legacy (wan2.2-2.6, img_url): 360-2000 px, <= 10 MB; wan2.7 (media): 240-8000 px, 1:8-8:1,
    # <= 20 MB; neither takes a transparent PNG
    path = tmp_path / "first.png"
    channels = {"RGB": 3, "RGBA": 4, "LA": 2}[mode]
    Image.fromarray(np.zeros((size[1], size[0], channels), dtype=np.uint8).squeeze(), mode=mode).save(path)
    server = FakeDashScope(mp4_bytes)
    with pytest.raises(InputFileError, match=message) as caught:
        run(make(server, model=model), path, tmp_path)
    assert str(path) in str(caught.value) and "\n" not in str(caught.value)
    assert server.requests == []  # nothing uploaded, nothing submitted, nothing paid


def test_a_first_frame_over_the_size_limit_is_refused(mp4_bytes, tmp_path):
    path = tmp_path / "first.png"
    noise = np.random.default_rng(0).integers(0, 256, (1900, 1900, 3), dtype=np.uint8)
    Image.fromarray(noise).save(path, compress_level=0)  # about 10.8 MB
    server = FakeDashScope(mp4_bytes)
    with pytest.raises(InputFileError, match=r"is 10\.8 MB; wan2\.6-i2v takes first frames of at most 10 MB"):
        run(make(server, model="wan2.6-i2v"), path, tmp_path)
    assert server.requests == []
