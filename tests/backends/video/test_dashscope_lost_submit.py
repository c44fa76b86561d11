"""DashScope Wan: a submit whose reply was lost is found in the task list, never paid twice (issue 23)."""

from __future__ import annotations

import asyncio
import json
from pathlib import Path

import httpx
import pytest

from tadreamer.backends.video.dashscope import DashScopeWan
from tadreamer.backends.video.dashscope_tasks import LostSubmitError, format_time, prompt_digest
from tadreamer.imagine.protocols import VideoRequest

from .conftest import FAKE_KEY, scripted_client

NOW = 1_800_000_000.0  # the wall clock the client and the fake server share
PROMPT = "fly over the wall"


class Server:
    """Tasks by id (model, creation time, prompt); the submit can lose its reply after creating one."""

    def __init__(self, video: bytes, lose_replies: int = 0, list_status: int = 200) -> None:
        self.video = video
        self.tasks: dict[str, dict] = {}
        self.lose_replies = lose_replies
        self.list_status = list_status
        self.requests: list[httpx.Request] = []

    def add(self, task_id: str, created: float, prompt: str | None = PROMPT, model: str = "wan2.6-i2v"):
        self.tasks[task_id] = {"model": model, "created": created, "prompt": prompt}

    def count(self, method: str, part: str) -> int:
        return sum(1 for r in self.requests if r.method == method and part in r.url.path)

    def __call__(self, request: httpx.Request) -> httpx.Response:
        self.requests.append(request)
        path = request.url.path
        if request.method == "POST" and path.endswith("/video-synthesis"):
            task_id = f"task-{len(self.tasks) + 1}"
            self.add(task_id, NOW, json.loads(request.content)["input"]["prompt"])
            if self.lose_replies:
                self.lose_replies -= 1
                raise httpx.ReadError("connection reset by peer", request=request)
            return httpx.Response(200, json={"output": {"task_id": task_id, "task_status": "PENDING"}})
        if request.method == "GET" and path == "/api/v1/tasks":
            if self.list_status != 200:
                return httpx.Response(self.list_status, json={"code": "AccessDenied", "message": "no"})
            p = request.url.params
            data = [
                {
                    "task_id": i,
                    "model_name": t["model"],
                    "gmt_create": int(t["created"] * 1000),
                    "status": "RUNNING",
                    "request_id": "r",
                }
                for i, t in self.tasks.items()
                if t["model"] == p["model_name"]
            ]
            return httpx.Response(200, json={"data": data, "total": len(data), "total_page": 1,
                                             "page_no": 1, "page_size": int(p["page_size"])})  # fmt: skip
        if request.method == "GET" and path.startswith("/api/v1/tasks/"):
            task_id = path.rsplit("/", 1)[1]
            output = {"task_id": task_id, "task_status": "SUCCEEDED", "video_url": "https://oss.test/v.mp4"}
            if self.tasks[task_id]["prompt"] is not None:
                output["orig_prompt"] = self.tasks[task_id]["prompt"]
            return httpx.Response(200, json={"output": output, "usage": {"video_duration": 5}})
        if request.method == "GET" and str(request.url) == "https://oss.test/v.mp4":
            return httpx.Response(200, content=self.video)
        return httpx.Response(404, json={"code": "NotFound", "message": path})


def client(server: Server, **kwargs) -> DashScopeWan:
    async def no_wait(_: float) -> None:
        return None

    return scripted_client(server, sleep=no_wait, model="wan2.6-i2v", wall=lambda: NOW, **kwargs)


def generate(gen: DashScopeWan, frame: Path, out: Path, candidate: int = 1, seed: int = 3):
    req = VideoRequest(first_frame=frame, prompt=PROMPT, seed=seed)
    round_dir = out / "round-1"
    video, state = round_dir / f"candidate-{candidate}.mp4", round_dir / f"candidate-{candidate}.task.json"
    return asyncio.run(gen.generate(req, video, state)), state


def intent_left_by_a_crash(gen: DashScopeWan, frame: Path, state: Path, seed: int = 3) -> None:
    """The state file of a process killed while its submit was in flight."""
    req = VideoRequest(first_frame=frame, prompt=PROMPT, seed=seed)
    state.parent.mkdir(parents=True, exist_ok=True)
    fingerprint = gen._fingerprint(req)
    state.write_text(json.dumps({
        "version": 2, "backend": "dashscope", "model": gen.model, "fingerprint": fingerprint,
        "task_id": "", "status": "submitting",
        "intent": {"model": gen.model, "fingerprint": fingerprint, "prompt_sha256": prompt_digest(PROMPT),
                   "sent_at": NOW - 5, "until": None},
    }))  # fmt: skip


def test_a_reply_lost_in_flight_is_found_in_the_task_list_and_not_paid_twice(mp4_bytes, frame, tmp_path):
    server = Server(mp4_bytes, lose_replies=1)
    result, state = generate(client(server), frame, tmp_path)
    assert result.ok and result.task_id == "task-1"
    assert server.count("POST", "video-synthesis") == 1 and list(server.tasks) == ["task-1"]
    listing = next(r for r in server.requests if r.url.path == "/api/v1/tasks")
    assert listing.url.params["model_name"] == "wan2.6-i2v" and listing.url.params["page_no"] == "1"
    start, end = listing.url.params["start_time"], listing.url.params["end_time"]
    assert len(start) == 14 and start < format_time(NOW) < end  # YYYYMMDDhhmmss around the submit
    assert listing.headers["Authorization"] == f"Bearer {FAKE_KEY}"
    assert json.loads(state.read_text())["task_id"] == "task-1"


def test_a_killed_runs_intent_adopts_the_task_it_made(mp4_bytes, frame, tmp_path):
    server = Server(mp4_bytes)
    gen = client(server)
    state = tmp_path / "round-1" / "candidate-1.task.json"
    intent_left_by_a_crash(gen, frame, state)
    server.add("task-lost", NOW - 4)  # the task the killed process's submit made
    server.add("task-other", NOW - 3)  # another candidate's, owned by its state file
    (tmp_path / "round-1" / "candidate-2.task.json").write_text(
        json.dumps({"backend": "dashscope", "task_id": "task-other", "status": "submitted"})
    )
    server.add("task-yesterday", NOW - 86_000)  # outside the window
    result, _ = generate(gen, frame, tmp_path)
    assert result.ok and result.task_id == "task-lost"
    assert server.count("POST", "video-synthesis") == 0
    assert json.loads(state.read_text())["status"] == "SUCCEEDED"


def test_an_intent_that_made_no_task_is_submitted_again(mp4_bytes, frame, tmp_path):
    server = Server(mp4_bytes)
    gen = client(server)
    state = tmp_path / "round-1" / "candidate-1.task.json"
    intent_left_by_a_crash(gen, frame, state)
    result, _ = generate(gen, frame, tmp_path)
    assert result.ok and result.task_id == "task-1" and server.count("POST", "video-synthesis") == 1


def test_two_tasks_that_may_be_it_stop_the_run_naming_both(mp4_bytes, frame, tmp_path):
    server = Server(mp4_bytes)
    gen = client(server)
    state = tmp_path / "round-1" / "candidate-1.task.json"
    intent_left_by_a_crash(gen, frame, state)
    server.add("task-a", NOW - 4)
    server.add("task-b", NOW - 2, prompt=None)  # its query does not say its prompt
    server.add("task-c", NOW - 1, prompt="another run's prompt")  # narrowed out by orig_prompt
    with pytest.raises(LostSubmitError) as info:
        generate(gen, frame, tmp_path)
    message = str(info.value)
    assert "\n" not in message and str(state) in message and "(task-a, task-b;" in message
    assert "task-c" not in message and "delete candidate-1.task.json" in message
    assert server.count("POST", "video-synthesis") == 0
    assert json.loads(state.read_text())["status"] == "submitting"  # kept for the next try


def test_the_prompt_picks_the_one_task_among_several(mp4_bytes, frame, tmp_path):
    server = Server(mp4_bytes)
    gen = client(server)
    intent_left_by_a_crash(gen, frame, tmp_path / "round-1" / "candidate-1.task.json")
    server.add("task-mine", NOW - 4)
    server.add("task-theirs", NOW - 3, prompt="another run's prompt")
    result, _ = generate(gen, frame, tmp_path)
    assert result.ok and result.task_id == "task-mine" and server.count("POST", "video-synthesis") == 0


def test_an_unreadable_task_list_stops_the_run_without_submitting(mp4_bytes, frame, tmp_path):
    server = Server(mp4_bytes, list_status=403)
    gen = client(server)
    state = tmp_path / "round-1" / "candidate-1.task.json"
    intent_left_by_a_crash(gen, frame, state)
    with pytest.raises(LostSubmitError, match=r"task list could not be read \(HTTP 403"):
        generate(gen, frame, tmp_path)
    assert server.count("POST", "video-synthesis") == 0


def test_a_siblings_lost_submit_is_resolved_before_a_new_one(mp4_bytes, frame, tmp_path):
    """Candidate 2's new submit waits until candidate 1's lost one is resolved: the new task
    cannot be mistaken for the lost one."""
    server = Server(mp4_bytes)
    gen = client(server)
    sibling = tmp_path / "round-1" / "candidate-1.task.json"
    intent_left_by_a_crash(gen, frame, sibling, seed=4)
    server.add("task-lost", NOW - 4)
    result, _ = generate(gen, frame, tmp_path, candidate=2)
    assert result.ok and result.task_id == "task-2" and server.count("POST", "video-synthesis") == 1
    assert json.loads(sibling.read_text())["task_id"] == "task-lost"
    again, _ = generate(gen, frame, tmp_path, candidate=1, seed=4)
    assert again.task_id == "task-lost" and server.count("POST", "video-synthesis") == 1


def test_the_poll_and_retry_options_reach_the_policies(mp4_bytes):
    gen = client(Server(mp4_bytes), poll_interval_s=0.1, poll_max_interval_s=0.2, retry_attempts=7)
    assert (gen.poll.first_s, gen.poll.max_interval_s, gen.poll.deadline_s) == (0.1, 0.2, 1800.0)
    assert (gen.retry.max_attempts, gen.retry.base_delay_s) == (7, 1.0)
