"""Crash anywhere, resume, pay nothing twice (issue 23, part 2).

A loopback HTTP server (a real socket, so the client can die mid-request) speaks the DashScope
video protocol (submit, task poll, task list, result download) and the OpenAI chat protocol (the
VLM), with seeded faults: 429 + Retry-After, 500, 503, dropped connections (a dropped submit after
the task was created: a reply lost in flight) and cut-off downloads. A 2-round ``tadreamer imagine``
runs against it in a process of its own (forked from a warmed-up interpreter, :data:`ZYGOTE`) and is
killed with SIGKILL at seeded points (after the k-th request the server receives from it, before or
after answering), then resumed until it finishes. Asserted:
each candidate's task was created once, the same selection as an uninterrupted run, every MP4 in
OUT decodes, and neither API key is anywhere under OUT.

The server's VLM reads the candidates' frames: a video is red when its prompt carries the
round-1 correction (valid), grey otherwise; among valid ones the greenest (its seed) is selected.
"""

from __future__ import annotations

import base64
import collections
import concurrent.futures
import contextlib
import hashlib
import http.server
import io
import json
import os
import select
import signal
import socket
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any
from urllib.parse import parse_qs, urlsplit

import numpy as np
import pytest
from PIL import Image

import tadreamer
from tadreamer.io.video import sample_frames, write_video

pytestmark = pytest.mark.slow

DASHSCOPE_KEY = "sk-ds-LOOPBACK-KEY-5f0c2a9e71d3"
OPENAI_KEY = "sk-oa-LOOPBACK-KEY-8b47e1c06a2f"
MODEL = "wan2.6-i2v"
FIX = "Keep one continuous shot."
NAV = {"route": "Drive forward to the door.", "mode": "Ground only.", "stop": "Stop at the door."}
KILLS = 20  # SIGKILLs at least, over the chains of resumed runs
WORKERS = 2  # chains run side by side
KILL_AT_SUBMIT = 0  # kill_at: at the first submit the server receives
FAULT_P = 0.12  # chance an API request's arrival gets a fault (never two in a row)
API_FAULTS = ("429", "500", "503", "reset")  # injected in turn
DOWNLOAD_FAULT_P = 0.6
DOWNLOAD_FAULTS = ("truncate", "reset", "truncate", "503")
RETRY_AFTER_S = 1


class Loopback(http.server.ThreadingHTTPServer):
    """Holds the tasks, the fault plan, the armed kill and what was received."""

    daemon_threads = True

    def __init__(self, faults: bool, seed: int, workdir: Path) -> None:
        super().__init__(("127.0.0.1", 0), Handler)
        self.faults, self.seed, self.workdir = faults, seed, workdir
        self.protocol_errors: list[str] = []
        self.lock = threading.Lock()
        self.tasks: dict[str, dict[str, Any]] = {}
        self.created: collections.Counter[int] = collections.Counter()  # tasks per video seed
        self.seen: collections.Counter[str] = collections.Counter()  # arrivals per request key
        self.faulted: dict[str, str] = {}  # key → fault of its previous arrival
        self.injected: collections.Counter[Any] = collections.Counter()  # per kind, and per kinds tuple
        self.throttled: dict[str, float] = {}  # key → when its 429 was sent
        self.retry_gaps: list[float] = []
        self.lost_replies = 0
        self.unauthorised: list[str] = []
        self.listings = 0
        self.run: Run | None = None
        self.kill_pending = False
        self.kill_at: int | None = None
        self.kill_after_reply = False
        self.received = 0
        self.thread = threading.Thread(target=self.serve_forever, daemon=True)
        self.thread.start()

    def handle_error(self, request: Any, client_address: Any) -> None:
        """A connection the client (or a fault) dropped is part of the plan; anything else is kept."""
        exc = sys.exc_info()[1]
        if not isinstance(exc, OSError | ValueError):
            self.protocol_errors.append(f"{type(exc).__name__}: {exc}")

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.server_address[1]}"

    def arm(self, kill_at: int | None, after_reply: bool) -> None:
        """Kill the next run at its ``kill_at``-th request (before or after answering it)."""
        with self.lock:
            self.run, self.kill_pending = None, False
            self.kill_at, self.kill_after_reply, self.received = kill_at, after_reply, 0
            self.throttled.clear()  # a new process never saw the last one's Retry-After replies

    def attach(self, run: Run | None) -> None:
        """The run the armed kill is for (a kill due before it was known happens now)."""
        with self.lock:
            self.run, pending = run, self.kill_pending
        if run is not None and pending:
            run.kill()

    def dying(self, kill_now: bool) -> bool:
        """Whether the client was killed with the request now being handled in flight."""
        with self.lock:
            return kill_now and not self.kill_after_reply

    def kill(self) -> None:
        with self.lock:
            run = self.run
            self.kill_pending = run is None
        if run is not None:
            run.kill()

    def fault_for(self, key: str, kinds: tuple[str, ...], p: float = FAULT_P) -> str | None:
        """The fault of this arrival of request ``key``: chosen by a hash of the key (so the
        scheduling of concurrent requests does not move it) with probability ``p``, the kinds in
        turn; never two in a row for one request, so every retry budget suffices."""
        with self.lock:
            n = self.seen[key]
            self.seen[key] += 1
            if key in self.throttled:
                self.retry_gaps.append(time.monotonic() - self.throttled.pop(key))
            previous = self.faulted.pop(key, None)
            if not self.faults or previous is not None:
                return None
            digest = hashlib.sha256(f"{self.seed}|{key}|{n}".encode()).digest()
            (u,) = struct.unpack(">Q", digest[:8])
            if u / 2**64 >= p:
                return None
            fault = kinds[self.injected[kinds] % len(kinds)]
            self.injected[kinds] += 1
            self.faulted[key] = fault
            self.injected[fault] += 1
            return fault

    def new_task(self, body: dict[str, Any], workdir: Path) -> str:
        prompt, seed = body["input"]["prompt"], int(body["parameters"]["seed"])
        with self.lock:
            task_id = f"task-{len(self.tasks) + 1:03d}"
            self.created[seed] += 1
        valid = FIX in prompt
        frames = np.zeros((9, 32, 32, 3), dtype=np.uint8)
        frames[..., 0] = 200 if valid else 60
        frames[..., 1] = 30 + seed % 190
        frames[..., 2] = 60
        video = write_video(workdir / f"{task_id}.mp4", frames, fps=4.0).read_bytes()
        with self.lock:
            self.tasks[task_id] = {"model": body["model"], "prompt": prompt, "seed": seed, "polls": 0,
                                   "created_ms": int(time.time() * 1000), "video": video}  # fmt: skip
        return task_id


class Handler(http.server.BaseHTTPRequestHandler):
    protocol_version = "HTTP/1.1"
    server: Loopback
    kill_now = False

    def log_message(self, format: str, *args: Any) -> None:
        return None

    def do_GET(self) -> None:
        self.handle_request("GET", b"")

    def do_POST(self) -> None:
        length = int(self.headers.get("Content-Length", 0))
        self.handle_request("POST", self.rfile.read(length))

    # ------------------------------------------------------------------ dispatch

    def handle_request(self, method: str, body: bytes) -> None:
        srv = self.server
        with srv.lock:
            srv.received += 1
            at_submit = srv.kill_at == KILL_AT_SUBMIT and self.path.endswith("/video-synthesis")
            kill_now = srv.received == srv.kill_at or at_submit
            if at_submit:
                srv.kill_at = None
            after = srv.kill_after_reply
        self.kill_now = kill_now
        if kill_now and not after:
            srv.kill()  # the client dies with this request in flight; the server still handles it
        with contextlib.suppress(BrokenPipeError, ConnectionResetError):
            self.route(method, urlsplit(self.path), body)
        if kill_now and after:
            srv.kill()  # the reply was sent; the client dies while acting on it

    def route(self, method: str, url: Any, body: bytes) -> None:
        path, query = url.path, parse_qs(url.query)
        if path.startswith("/files/"):
            self.download(path)
            return
        key = DASHSCOPE_KEY if path.startswith("/api/v1/") else OPENAI_KEY
        if self.headers.get("Authorization") != f"Bearer {key}":
            self.server.unauthorised.append(path)
            self.reply(401, {"code": "InvalidApiKey", "message": "bad key"})
            return
        if method == "POST" and path == "/api/v1/services/aigc/video-generation/video-synthesis":
            self.submit(json.loads(body))
        elif method == "GET" and path == "/api/v1/tasks":
            self.listing(query)
        elif method == "GET" and path.startswith("/api/v1/tasks/"):
            self.poll(path.rsplit("/", 1)[1])
        elif method == "POST" and path == "/v1/chat/completions":
            self.chat(json.loads(body), body)
        else:
            self.reply(404, {"code": "NotFound", "message": path})

    # ------------------------------------------------------------------ DashScope

    def submit(self, body: dict[str, Any]) -> None:
        srv = self.server
        key = f"submit|{body['parameters']['seed']}|{_digest(body['input']['prompt'])}"
        fault = srv.fault_for(key, API_FAULTS)
        with srv.lock:
            if srv.faults and not srv.tasks and fault is None:
                fault = "reset"  # the run's first submit always loses its reply
                srv.faulted[key] = fault
                srv.injected[fault] += 1
        if self.refused(fault if fault != "reset" else None, key):
            return
        task_id = srv.new_task(body, srv.workdir)
        if fault == "reset" or srv.dying(self.kill_now):  # the task exists, its reply is lost in flight
            with srv.lock:
                srv.lost_replies += 1
            if fault == "reset":
                self.reset()
                return
        self.reply(
            200, {"request_id": "req-" + task_id, "output": {"task_id": task_id, "task_status": "PENDING"}}
        )

    def poll(self, task_id: str) -> None:
        srv = self.server
        with srv.lock:
            task = srv.tasks.get(task_id)
            n = 0 if task is None else task["polls"]
        key = f"poll|{None if task is None else task['seed']}|{n}"
        if self.refused(srv.fault_for(key, API_FAULTS), key):
            return
        if task is None:
            self.reply(200, {"output": {"task_id": task_id, "task_status": "UNKNOWN"}})
            return
        with srv.lock:
            task["polls"] += 1
        output: dict[str, Any] = {"task_id": task_id, "task_status": "RUNNING" if n == 0 else "SUCCEEDED",
                                  "orig_prompt": task["prompt"]}  # fmt: skip
        reply: dict[str, Any] = {"request_id": f"poll-{task_id}-{n}", "output": output}
        if n > 0:
            output["video_url"] = f"{srv.url}/files/{task_id}.mp4?Expires=1&Signature=x"
            reply["usage"] = {"video_duration": 2, "duration": 2, "video_count": 1}
        self.reply(200, reply)

    def listing(self, query: dict[str, list[str]]) -> None:
        srv = self.server
        key = f"list|{query['model_name'][0]}|{query['page_no'][0]}"
        if self.refused(srv.fault_for(key, API_FAULTS), key):
            return
        for name in ("start_time", "end_time"):
            if not (len(query[name][0]) == 14 and query[name][0].isdigit()):
                srv.protocol_errors.append(f"{name} is not YYYYMMDDhhmmss: {query}")
        page, size = int(query["page_no"][0]), int(query["page_size"][0])
        with srv.lock:
            srv.listings += 1
            rows = [
                {
                    "task_id": i,
                    "model_name": t["model"],
                    "gmt_create": t["created_ms"],
                    "status": "RUNNING",
                    "request_id": "req-" + i,
                    "api_key_id": "ak-1",
                    "region": "loopback",
                }
                for i, t in srv.tasks.items()
                if t["model"] == query["model_name"][0]
            ]
        pages = max(1, -(-len(rows) // size))
        data = rows[(page - 1) * size : page * size]
        self.reply(200, {"request_id": "list", "data": data, "total": len(rows), "total_page": pages,
                         "page_no": page, "page_size": size})  # fmt: skip

    def download(self, path: str) -> None:
        srv = self.server
        if "authorization" in {k.lower() for k in self.headers}:
            srv.unauthorised.append(path + " (a key sent to the storage URL)")
        task_id = path.rsplit("/", 1)[1].removesuffix(".mp4")
        video = srv.tasks[task_id]["video"]
        fault = srv.fault_for(f"download|{srv.tasks[task_id]['seed']}", DOWNLOAD_FAULTS, p=DOWNLOAD_FAULT_P)
        if fault == "reset":
            self.reset()
            return
        if fault == "503":
            self.reply(503, {"code": "ServiceUnavailable", "message": "busy"})
            return
        self.send_response(200)
        self.send_header("Content-Type", "video/mp4")
        self.send_header("Content-Length", str(len(video)))
        self.end_headers()
        if fault == "truncate":  # the connection drops half-way through the body
            self.wfile.write(video[: len(video) // 2])
            self.wfile.flush()
            self.reset()
            return
        self.wfile.write(video)

    # ------------------------------------------------------------------ OpenAI chat

    def chat(self, request: dict[str, Any], raw: bytes) -> None:
        name = request["response_format"]["json_schema"]["name"]
        key = f"chat|{name}|{_digest(raw)}"
        if self.refused(self.server.fault_for(key, API_FAULTS), key):
            return
        content = request["messages"][1]["content"]
        if name == "NavigationPrompt":
            answer: dict[str, Any] = dict(NAV)
        elif name == "Verdict":
            valid = _colours(content)[0][0] > 130
            answer = {"valid": valid, "violations": [] if valid else ["scene cut"]}
        elif name == "Correction":
            answer = {"fix": FIX}
        elif name == "Selection":
            greens = [g for _, g in _colours(content)]
            answer = {"best": int(np.argmax(greens)), "reason": "the greenest candidate"}
        elif name == "Modes":
            answer = {"segments": []}
        else:
            self.reply(400, {"error": {"message": f"unknown schema {name}", "code": "bad"}})
            return
        self.reply(200, {
            "id": "chatcmpl-loopback", "object": "chat.completion", "created": 0, "model": request["model"],
            "choices": [{"index": 0, "finish_reason": "stop",
                         "message": {"role": "assistant", "content": json.dumps(answer)}}],
            "usage": {"prompt_tokens": 20, "completion_tokens": 5, "total_tokens": 25},
        })  # fmt: skip

    # ------------------------------------------------------------------ replies and faults

    def refused(self, fault: str | None, key: str) -> bool:
        """Answer the fault instead of the request; True when one was answered."""
        if fault == "429":
            self.reply(429, {"code": "Throttling.RateQuota", "message": "slow down"},
                       {"Retry-After": str(RETRY_AFTER_S)})  # fmt: skip
            with self.server.lock:
                self.server.throttled[key] = time.monotonic()
            return True
        if fault in ("500", "503"):
            self.reply(int(fault), {"code": "InternalError", "message": "try again"})
            return True
        if fault == "reset":
            self.reset()
            return True
        return False

    def reply(self, status: int, body: dict[str, Any], headers: dict[str, str] | None = None) -> None:
        data = json.dumps(body).encode()
        self.send_response(status)
        self.send_header("Content-Type", "application/json")
        self.send_header("Content-Length", str(len(data)))
        for k, v in (headers or {}).items():
            self.send_header(k, v)
        self.end_headers()
        self.wfile.write(data)

    def reset(self) -> None:
        """Drop the connection with a TCP reset (SO_LINGER 0)."""
        self.connection.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
        self.close_connection = True
        self.connection.close()


def _digest(data: str | bytes) -> str:
    return hashlib.sha256(data.encode() if isinstance(data, str) else data).hexdigest()


def _colours(content: list[dict[str, Any]]) -> list[tuple[float, float]]:
    """(red, green) means of the first frame shown of each video (after each "candidate i" label,
    or the only video)."""
    firsts, take = [], True
    for part in content:
        if part["type"] == "text" and part["text"].startswith("candidate "):
            take = True
        elif part["type"] == "image_url" and take:
            data = base64.b64decode(part["image_url"]["url"].split(",", 1)[1])
            rgb = np.asarray(Image.open(io.BytesIO(data)).convert("RGB"), dtype=float)
            firsts.append((float(rgb[..., 0].mean()), float(rgb[..., 1].mean())))
            take = False
    return firsts


# --------------------------------------------------------------------------- the runs


@pytest.fixture
def scene(tmp_path) -> dict[str, Path]:
    image = tmp_path / "obs" / "000000.png"
    image.parent.mkdir()
    Image.fromarray(np.full((400, 480, 3), 120, dtype=np.uint8)).save(image)
    return {"image": image, "root": tmp_path}


def _config(root: Path, server: Loopback, name: str) -> Path:
    path = root / f"{name}.toml"
    path.write_text(f"""
[imagine]
candidates = 3
max_rounds = 2
seed = 11
duration_s = 2.0
resolution = "480P"

[imagine.vlm]
backend = "openai"
model = "qwen-vl-loopback"
base_url = "{server.url}/v1"

[imagine.vlm.options]
timeout_s = 20

[imagine.video]
backend = "dashscope"
model = "{MODEL}"
base_url = "{server.url}/api/v1"

[imagine.video.options]
timeout_s = 20
poll_interval_s = 0.05
poll_max_interval_s = 0.1
retry_base_delay_s = 0.05
""")
    return path


def _env(root: Path) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if "proxy" not in k.lower()}
    src = str(Path(tadreamer.__file__).resolve().parents[1])
    env.update(
        PYTHONPATH=os.pathsep.join([src, env.get("PYTHONPATH", "")]).rstrip(os.pathsep),
        DASHSCOPE_API_KEY=DASHSCOPE_KEY,
        OPENAI_API_KEY=OPENAI_KEY,
        TADREAMER_CACHE_DIR=str(root / "cache"),
        NO_PROXY="127.0.0.1,localhost",
        OMP_NUM_THREADS="1",
        OPENBLAS_NUM_THREADS="1",  # no BLAS threads in the zygote: forking it stays safe
    )
    return env


#: A warmed-up interpreter that forks one ``tadreamer imagine`` per request (stdin: a JSON line
#: ``{"argv", "log"}``; stdout: ``{"pid"}`` when it started, ``{"status"}`` when it ended), so that
#: 20+ runs do not each pay the imports (it halves the test's CPU time). It stays single-threaded
#: (no BLAS threads either), so forking it is safe; each child is a process of its own, killed with
#: SIGKILL like any other.
ZYGOTE = """
import json, os, sys
import openai, tadreamer.backends.video.dashscope, tadreamer.backends.vlm.openai, tadreamer.imagine.loop
from tadreamer.cli.app import main
print(json.dumps({"ready": os.getpid()}), flush=True)
for line in sys.stdin:
    job = json.loads(line)
    pid = os.fork()
    if pid == 0:
        log = os.open(job["log"], os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        os.dup2(os.open(os.devnull, os.O_RDONLY), 0)
        os.dup2(log, 1)
        os.dup2(log, 2)
        sys.argv = ["tadreamer", *job["argv"]]
        code = 1
        try:
            main()
            code = 0
        except SystemExit as exc:
            code = exc.code if isinstance(exc.code, int) else int(exc.code is not None)
        finally:
            sys.stdout.flush()
            sys.stderr.flush()
            os._exit(code)
    print(json.dumps({"pid": pid}), flush=True)
    _, status = os.waitpid(pid, 0)
    print(json.dumps({"status": os.waitstatus_to_exitcode(status)}), flush=True)
"""


class Zygote:
    """The forking interpreter of one worker."""

    def __init__(self, env: dict[str, str]) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, "-c", ZYGOTE], env=env, text=True, stdin=subprocess.PIPE, stdout=subprocess.PIPE
        )
        self.pid = json.loads(self.read(120))["ready"]

    def read(self, timeout_s: float) -> str:
        assert self.proc.stdout is not None
        ready, _, _ = select.select([self.proc.stdout], [], [], timeout_s)
        assert ready, f"the zygote said nothing for {timeout_s} s"
        return self.proc.stdout.readline()

    def start(self, argv: list[str], log: Path) -> Run:
        assert self.proc.stdin is not None
        self.proc.stdin.write(json.dumps({"argv": argv, "log": str(log)}) + "\n")
        self.proc.stdin.flush()
        return Run(self, json.loads(self.read(60))["pid"])

    def close(self) -> None:
        if self.proc.stdin is not None:
            self.proc.stdin.close()
        self.proc.wait(timeout=30)


class Run:
    """One forked run: killed only while it is still the zygote's unreaped child."""

    def __init__(self, zygote: Zygote, pid: int) -> None:
        self.zygote, self.pid, self.ended = zygote, pid, False

    def kill(self) -> None:
        try:
            status = Path(f"/proc/{self.pid}/status").read_text()
        except OSError:
            return
        fields = dict(line.split(":\t", 1) for line in status.splitlines() if ":\t" in line)
        if not self.ended and fields.get("PPid", "").strip() == str(self.zygote.pid):
            os.kill(self.pid, signal.SIGKILL)

    def wait(self, timeout_s: float) -> int:
        try:
            status = int(json.loads(self.zygote.read(timeout_s))["status"])
        except AssertionError:
            self.kill()
            raise
        self.ended = True
        return status


def _imagine(
    server: Loopback,
    zygote: Zygote,
    scene: dict[str, Path],
    out: Path,
    config: Path,
    *,
    resume: bool,
    kill_at: int | None = None,
    after_reply: bool = False,
) -> tuple[int, str]:
    """One ``tadreamer imagine`` into ``out``: its exit status (-9: killed) and its output."""
    argv = ["imagine", "--image", str(scene["image"]), "--instruction", "drive to the door"]
    argv += ["--out", str(out), "--config", str(config), "--no-cache", "--quiet"]
    argv += ["--resume"] if resume else []
    log = out.with_name(out.name + ".log")
    server.arm(kill_at, after_reply)
    run = zygote.start(argv, log)
    server.attach(run)
    try:
        rc = run.wait(240)
    finally:
        server.arm(None, False)
    return rc, log.read_text(errors="replace")


def _server(scene: dict[str, Path], faults: bool, seed: int) -> Loopback:
    work = scene["root"] / f"server-{seed}-{faults}"
    work.mkdir()
    return Loopback(faults, seed, work)


def _check_out(out: Path) -> None:
    videos = sorted(out.rglob("*.mp4"))
    assert len(videos) == 6, videos  # 3 candidates in each of the 2 rounds
    for video in videos:
        assert len(sample_frames(video, 0.5).frames) >= 2, video  # decodes
    for path in out.rglob("*"):
        if path.is_file():
            data = path.read_bytes()
            assert DASHSCOPE_KEY.encode() not in data and OPENAI_KEY.encode() not in data, path


def _kill_chains(scene: dict[str, Path], worker: int, expected: dict[str, Any],
                 seeds: list[int]) -> tuple[int, list[Loopback]]:  # fmt: skip
    """Chains of runs, each killed at a seeded request and resumed until one finishes, until this
    worker has killed KILLS / WORKERS times; each chain's OUT checked against the uninterrupted run."""
    zygote = Zygote(_env(scene["root"]))
    try:
        return _chains(zygote, scene, worker, expected, seeds)
    finally:
        zygote.close()


def _chains(zygote: Zygote, scene: dict[str, Path], worker: int, expected: dict[str, Any],
            seeds: list[int]) -> tuple[int, list[Loopback]]:  # fmt: skip
    rng = np.random.default_rng(23 + worker)
    kills, servers = 0, []
    while kills < KILLS // WORKERS:
        chain = f"{worker}-{len(servers) + 1}"
        server = _server(scene, faults=True, seed=100 * worker + len(servers) + 1)
        servers.append(server)
        config, out = _config(scene["root"], server, f"chain-{chain}"), scene["root"] / f"chain-{chain}"
        resume, runs = False, 0
        while True:
            runs += 1
            assert runs < 40, f"chain {chain} does not finish"
            kill_at = int(rng.integers(1, 14)) if kills < KILLS // WORKERS else None
            after_reply = bool(rng.integers(0, 2))
            if runs == 1 and len(servers) == 1:  # each worker's first run dies with its first submit
                kill_at, after_reply = KILL_AT_SUBMIT, False  # in flight: the resumed run must find it
            rc, err = _imagine(server, zygote, scene, out, config, resume=resume, kill_at=kill_at,
                               after_reply=after_reply)  # fmt: skip
            resume = True
            if rc == -signal.SIGKILL:
                kills += 1
                continue
            assert rc == 0, f"chain {chain}, run {runs} (killed at request {kill_at}): exit {rc}: {err}"
            break
        server.shutdown()
        assert json.loads((out / "selection.json").read_text()) == expected
        record = json.loads((out / "imagine.json").read_text())
        assert record["status"] == "ok" and record["selection"] == expected
        # each candidate's task created once, lost replies included (the task list resolved them)
        assert sorted(server.created) == seeds and set(server.created.values()) == {1}, server.created
        assert server.unauthorised == [] and server.protocol_errors == []
        _check_out(out)
    return kills, servers


def test_sigkill_anywhere_then_resume_pays_once_and_selects_as_an_uninterrupted_run(scene):
    # the uninterrupted run, without faults
    clean = _server(scene, faults=False, seed=0)
    whole = scene["root"] / "whole"
    zygote = Zygote(_env(scene["root"]))
    try:
        rc, err = _imagine(clean, zygote, scene, whole, _config(scene["root"], clean, "clean"), resume=False)
    finally:
        zygote.close()
    assert rc == 0, err
    clean.shutdown()
    expected = json.loads((whole / "selection.json").read_text())
    assert expected["round"] == 2  # round 1 was rejected, the correction made round 2 valid
    seeds = sorted(clean.created)
    assert len(seeds) == 6 and set(clean.created.values()) == {1}
    _check_out(whole)

    # two workers (the suite's second core), each killing its chains at KILLS / 2 seeded points
    with concurrent.futures.ThreadPoolExecutor(WORKERS) as pool:
        jobs = [pool.submit(_kill_chains, scene, w, expected, seeds) for w in range(WORKERS)]
        done = [job.result() for job in jobs]
    kills = sum(k for k, _ in done)
    servers = [server for _, chains in done for server in chains]

    injected = sum((s.injected for s in servers), collections.Counter())
    assert kills >= KILLS
    assert all(injected[f] > 0 for f in ("429", "500", "503", "reset", "truncate")), injected
    # replies lost in flight (a dropped submit, a client killed mid-submit), found in the task list
    assert sum(s.lost_replies for s in servers) >= len(servers) and sum(s.listings for s in servers) >= 1
    gaps = [g for s in servers for g in s.retry_gaps]
    assert gaps and min(gaps) >= RETRY_AFTER_S  # every 429's Retry-After was honoured
