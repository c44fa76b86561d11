"""DashScope Wan image-to-video over REST (async httpx): submit, persist the task id, poll, download.

The protocol, as DashScope's public documentation gives it (pages cited in docs/backends.md):

1. ``POST {base}/services/aigc/video-generation/video-synthesis`` with ``X-DashScope-Async: enable``
   and ``Authorization: Bearer $DASHSCOPE_API_KEY``. wan2.7 models take the first frame as
   ``input.media = [{"type": "first_frame", "url": …}]``; wan2.2–2.6 (and wanx2.1) take the legacy
   ``input.img_url``. ``parameters``: ``resolution`` (720P|1080P; the legacy models also 480P),
   ``duration`` (whole seconds), ``seed`` (0…2³¹−1), ``prompt_extend``, ``watermark``. The reply
   carries ``output.task_id``, valid for 24 h.
2. Before the submit, an intent (time window, model, request fingerprint) is written to the
   caller's ``state`` file, and the task id replaces it as soon as the reply arrives, BEFORE
   polling: a crashed run resumes polling the same task instead of paying for a second one. A
   submit whose reply was lost (a dropped connection, a killed process) is looked up in
   DashScope's task list by its window and model (:mod:`tadreamer.backends.video.dashscope_tasks`):
   the task found is adopted, a request that made no task is submitted again, and an ambiguous
   or unreadable list stops the run naming the task(s) that may exist. Submits of one client are
   serialised (intent, request, task id) and the intents left by a crash are resolved before any
   new submit, so at most one submit of a run is ever unresolved.
3. ``GET {base}/tasks/{task_id}`` with backoff until ``task_status`` is SUCCEEDED, FAILED, CANCELED
   or UNKNOWN (PENDING and RUNNING go on). ``output.video_url`` expires after 24 h: it is
   downloaded at once, without the DashScope key (it is a signed storage URL).
4. A local first frame reaches the API through DashScope's temporary storage (``GET {base}/uploads
   ?action=getPolicy&model=…``, a form POST to the returned host, an ``oss://`` URL valid 48 h,
   sent with ``X-DashScope-OssResourceResolve: enable``), or as a ``data:`` URI where the docs say
   the field takes Base64 (the legacy ``img_url``). ``image_transport="auto"`` picks the upload for
   wan2.7's ``media`` and the data URI for ``img_url``.

Retries (429, 5xx, connection errors; exponential backoff with jitter, a deadline) come from
:mod:`tadreamer.backends.http`; any other 4xx fails fast with the server's ``code``/``message``.
A FAILED/CANCELED/UNKNOWN task, a failed download or an undecodable video is a
``VideoResult(failure=…)``: that candidate is invalid, the run goes on.
"""

from __future__ import annotations

import asyncio
import base64
import hashlib
import logging
import math
import os
import random
import re
import time
import weakref
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Literal

import httpx

from tadreamer.backends.errors import BackendError, scrub
from tadreamer.backends.http import Clock, RetryPolicy, Sleep, request_with_retry, service_error
from tadreamer.backends.video.dashscope_tasks import Intent, find_task, prompt_digest
from tadreamer.backends.video.image_limits import check_first_frame
from tadreamer.errors import ConfigError, InputFileError, ValidationError
from tadreamer.imagine.protocols import Usage, VideoRequest, VideoResult
from tadreamer.io.atomic import atomic_path, read_json, write_json_atomic
from tadreamer.io.video import probe_video

__all__ = [
    "DEFAULT_BASE_URL",
    "DEFAULT_MODEL",
    "DashScopeWan",
    "PollPolicy",
    "request_body",
]

log = logging.getLogger(__name__)

#: China (Beijing) region. Singapore: https://dashscope-intl.aliyuncs.com/api/v1 (its own keys; the
#: temporary upload of a local first frame exists in both regions).
DEFAULT_BASE_URL = "https://dashscope.aliyuncs.com/api/v1"
DEFAULT_MODEL = "wan2.7-i2v"
SERVICE = "DashScope"
SUBMIT_PATH = "/services/aigc/video-generation/video-synthesis"
TERMINAL = frozenset({"SUCCEEDED", "FAILED", "CANCELED", "UNKNOWN"})
MAX_SEED = 2**31 - 1
MAX_NEGATIVE_CHARS = 500
_MIME = {
    ".png": "image/png",
    ".jpg": "image/jpeg",
    ".jpeg": "image/jpeg",
    ".bmp": "image/bmp",
    ".webp": "image/webp",
}
_STATE_VERSION = 2
#: A state file's status while its submit is unresolved (an intent, no task id yet).
SUBMITTING = "submitting"
#: A resolved intent whose request made no task (the next run submits it).
NOT_CREATED = "not-created"
#: Reuse an uploaded first frame for this long (temporary files live 48 h).
UPLOAD_REUSE_S = 24 * 3600.0

Protocol = Literal["auto", "media", "legacy"]
ImageTransport = Literal["auto", "upload", "data-uri"]


@dataclass(frozen=True)
class PollPolicy:
    """How to wait for a task: ``first_s``, then ×``factor`` per poll up to ``max_interval_s``.

    After ``deadline_s`` of polling the candidate fails with "still running"; its task id stays in
    the state file, so a later run resumes the same task (the docs suggest polling every ~15 s; Wan
    tasks take 1–5 minutes).
    """

    first_s: float = 5.0
    factor: float = 1.5
    max_interval_s: float = 30.0
    deadline_s: float = 1800.0

    def __post_init__(self) -> None:
        if not (self.first_s > 0 and self.factor >= 1 and self.max_interval_s >= self.first_s):
            raise ValidationError(f"poll intervals need 0 < first <= max and factor >= 1, but got {self}")
        if not (math.isfinite(self.deadline_s) and self.deadline_s > 0):
            raise ValidationError(f"poll deadline must be > 0 s, but got {self.deadline_s}")

    def interval(self, poll: int) -> float:
        """Seconds to wait before poll number ``poll`` (1-based)."""
        return min(self.max_interval_s, self.first_s * self.factor ** (poll - 1))


def protocol_for(model: str) -> Literal["media", "legacy"]:
    """wan2.7 and later take ``input.media``; wan2.2–2.6 and wanx2.1 the legacy ``input.img_url``."""
    match = re.match(r"^wanx?(\d+)\.(\d+)", model)
    if not match:
        raise ConfigError(
            f"cannot tell which DashScope protocol the video model {model!r} speaks; "
            "pass protocol='media' (wan2.7+) or protocol='legacy' (wan2.2-2.6)"
        )
    return "media" if (int(match.group(1)), int(match.group(2))) >= (2, 7) else "legacy"


def request_body(
    model: str,
    protocol: Literal["media", "legacy"],
    image_url: str,
    request: VideoRequest,
    *,
    prompt_extend: bool,
    watermark: bool,
) -> dict[str, Any]:
    """The JSON body of the submit request."""
    inputs: dict[str, Any] = {"prompt": request.prompt}
    if request.negative_prompt:
        inputs["negative_prompt"] = request.negative_prompt
    if protocol == "media":
        inputs["media"] = [{"type": "first_frame", "url": image_url}]
    else:
        inputs["img_url"] = image_url
    return {
        "model": model,
        "input": inputs,
        "parameters": {
            "resolution": request.resolution,
            "duration": round(request.duration_s),
            "prompt_extend": prompt_extend,
            "watermark": watermark,
            "seed": request.seed,
        },
    }


class DashScopeWan:
    """A :class:`tadreamer.imagine.protocols.VideoGenerator` on DashScope's Wan image-to-video.

    ``transport`` replaces httpx's network transport (tests use ``httpx.MockTransport``); ``sleep``,
    ``rand``, ``clock`` and ``wall`` (the time an intent records) make the waits testable without
    waiting. ``poll`` / ``retry`` are whole policies; without them they are built from ``poll_*``
    and ``retry_*`` (the TOML options of ``[imagine.video.options]``).
    """

    name = "dashscope"

    def __init__(
        self,
        model: str = DEFAULT_MODEL,
        base_url: str = DEFAULT_BASE_URL,
        *,
        api_key_env: str = "DASHSCOPE_API_KEY",
        protocol: Protocol = "auto",
        image_transport: ImageTransport = "auto",
        prompt_extend: bool = False,
        watermark: bool = False,
        max_prompt_chars: int = 800,
        retry: RetryPolicy | None = None,
        poll: PollPolicy | None = None,
        timeout_s: float = 60.0,
        poll_interval_s: float = 5.0,
        poll_max_interval_s: float = 30.0,
        poll_deadline_s: float = 1800.0,
        retry_attempts: int = 5,
        retry_base_delay_s: float = 1.0,
        transport: httpx.AsyncBaseTransport | None = None,
        sleep: Sleep = asyncio.sleep,
        rand: Callable[[], float] = random.random,
        clock: Clock = time.monotonic,
        wall: Clock = time.time,
        env: Mapping[str, str] | None = None,
    ) -> None:
        if protocol not in ("auto", "media", "legacy"):
            raise ConfigError(f"protocol must be auto, media or legacy, not {protocol!r}")
        if image_transport not in ("auto", "upload", "data-uri"):
            raise ConfigError(f"image_transport must be auto, upload or data-uri, not {image_transport!r}")
        env = os.environ if env is None else env
        key = env.get(api_key_env, "")
        if not key:
            raise ConfigError(f"the DashScope API key is missing: set the environment variable {api_key_env}")
        self.model = model
        self.base_url = base_url.rstrip("/")
        self.api_key_env = api_key_env
        self.protocol: Literal["media", "legacy"] = protocol_for(model) if protocol == "auto" else protocol
        if image_transport == "auto":
            image_transport = "upload" if self.protocol == "media" else "data-uri"
        self.image_transport: Literal["upload", "data-uri"] = image_transport
        self.prompt_extend = prompt_extend
        self.watermark = watermark
        self.max_prompt_chars = max_prompt_chars
        self.retry = retry or RetryPolicy(max_attempts=retry_attempts, base_delay_s=retry_base_delay_s)
        self.poll = poll or PollPolicy(
            first_s=poll_interval_s, max_interval_s=poll_max_interval_s, deadline_s=poll_deadline_s
        )
        self.timeout_s = timeout_s
        self._key = key
        self._uploads: dict[tuple[str, str], tuple[float, str]] = {}  # (model, sha256) → (when, oss URL)
        self._locks: dict[str, tuple[weakref.ref[asyncio.AbstractEventLoop], asyncio.Lock]] = {}
        self._owned: set[str] = set()  # task ids this client submitted or adopted
        self._transport = transport
        self._sleep = sleep
        self._rand = rand
        self._clock = clock
        self._wall = wall

    def __repr__(self) -> str:
        return f"DashScopeWan(model={self.model!r}, base_url={self.base_url!r}, key from ${self.api_key_env})"

    def cache_identity(self) -> dict[str, Any]:
        """What besides the request determines the video (for the cache key; no credentials)."""
        return {
            "backend": self.name,
            "model": self.model,
            "base_url": self.base_url,
            "protocol": self.protocol,
            "prompt_extend": self.prompt_extend,
            "watermark": self.watermark,
        }

    # ----------------------------------------------------------------------- generate

    async def generate(self, request: VideoRequest, out: Path, state: Path) -> VideoResult:
        """Submit (or resume) the task, poll it, download the MP4 to ``out``."""
        out, state = Path(out), Path(state)
        self._check(request)
        fingerprint = self._fingerprint(request)
        calls = _Counter()
        async with httpx.AsyncClient(transport=self._transport, timeout=self.timeout_s) as client:
            record = self._resumable(state, fingerprint)
            if record is not None and record.get("status") == "SUCCEEDED" and _decodes(out):
                seconds = float(record.get("video_seconds", 0.0))
                return self._result(request, out, str(record["task_id"]), None, seconds, calls)
            if record is None:
                async with self._lock("submit"):  # one submit at a time: at most one is ever unresolved
                    await self._settle(client, state, calls)
                    record = self._resumable(state, fingerprint)
                    if record is None:
                        task_id = await self._submit(client, request, state, fingerprint, calls)
            if record is not None:
                task_id = str(record["task_id"])
                log.info("%s: resuming task %s from %s", SERVICE, task_id, state)
            return await self._finish(client, request, out, state, fingerprint, task_id, calls)

    def _check(self, request: VideoRequest) -> None:
        """Refuse, before paying, what the API would refuse."""
        if len(request.prompt) > self.max_prompt_chars:
            raise ValidationError(
                f"the video prompt has {len(request.prompt)} characters; {self.model} takes at most "
                f"{self.max_prompt_chars}"
            )
        if len(request.negative_prompt) > MAX_NEGATIVE_CHARS:
            raise ValidationError(
                f"the negative prompt has {len(request.negative_prompt)} characters; "
                f"at most {MAX_NEGATIVE_CHARS}"
            )
        d = request.duration_s
        if not (math.isfinite(d) and abs(d - round(d)) < 1e-9 and 2 <= round(d) <= 15):
            raise ValidationError(f"DashScope Wan takes a whole number of seconds in 2-15, but got {d}")
        allowed = ("720P", "1080P") if self.protocol == "media" else ("480P", "720P", "1080P")
        if request.resolution not in allowed:
            raise ValidationError(
                f"{self.model} takes resolution {' or '.join(allowed)}, not {request.resolution!r}"
            )
        if not 0 <= request.seed <= MAX_SEED:
            raise ValidationError(f"DashScope seeds are 0..{MAX_SEED}, but got {request.seed}")
        if Path(request.first_frame).suffix.lower() not in _MIME:
            raise InputFileError(request.first_frame, f"the first frame must be one of {', '.join(_MIME)}")
        if not Path(request.first_frame).is_file():
            raise InputFileError(request.first_frame, "file not found")
        check_first_frame(request.first_frame, self.protocol, self.model)

    # ----------------------------------------------------------------------- the steps

    async def _submit(
        self, client: httpx.AsyncClient, request: VideoRequest, state: Path, fingerprint: str, calls: _Counter
    ) -> str:
        """Submit once, the intent recorded first; a lost reply is looked up in the task list (the
        task found is adopted; a request that made none is sent again, within the retry policy)."""
        image_url = await self._image_url(client, Path(request.first_frame), calls)
        headers = {**self._auth(), "X-DashScope-Async": "enable"}
        if image_url.startswith("oss://"):
            headers["X-DashScope-OssResourceResolve"] = "enable"
        flags = {"prompt_extend": self.prompt_extend, "watermark": self.watermark}
        body = request_body(self.model, self.protocol, image_url, request, **flags)
        previous = _read_record(state)
        superseded = _owned_ids(previous) if previous else []
        attempt = 0
        while True:
            attempt += 1
            intent = Intent(self.model, fingerprint, prompt_digest(request.prompt), self._wall())
            self._save_intent(state, intent, superseded)
            try:
                response = await self._send(
                    client,
                    "POST",
                    self.base_url + SUBMIT_PATH,
                    calls,
                    json=body,
                    headers=headers,
                    resend_after_send_errors=False,  # a submit that reached the server may be paid for
                )
                lost = None
            except BackendError as exc:
                response, lost = None, exc
            if response is not None and response.status_code != 200:
                _restore(state, previous)  # DashScope answered: the request made no task
                raise service_error(SERVICE, f"submitting {self.model}", response, self._key)
            if response is not None:
                task_id = _get(response, "output", "task_id")
                if task_id:
                    task_id = str(task_id)
                    break
                why = f"the submit reply has no output.task_id: {response.text[:200]}"
            else:
                why = str(lost)
            intent = Intent(**{**intent.to_dict(), "until": self._wall()})
            self._save_intent(state, intent, superseded)
            log.warning("%s: %s; looking the task up in the task list", SERVICE, why)
            fetch = self._fetcher(client, calls)
            found = await find_task(fetch, intent, self._longest_submit_s(), self._claimed(state), state)
            if found:
                task_id = found
                log.info("%s: task %s (the lost submit's) found in the task list", SERVICE, task_id)
                break
            if attempt >= self.retry.max_attempts:
                self._save(state, fingerprint, "", NOT_CREATED, superseded=superseded)
                raise BackendError(f"{SERVICE}: submitting {self.model}: {why} (no task was created)")
            log.info("%s: the lost submit made no task; submitting again", SERVICE)
        self._owned.add(task_id)
        self._save(state, fingerprint, task_id, "submitted", superseded=superseded)
        log.info("%s: task %s submitted (%s, seed %d)", SERVICE, task_id, self.model, request.seed)
        return task_id

    async def _settle(self, client: httpx.AsyncClient, state: Path, calls: _Counter) -> None:
        """Resolve every unresolved intent of the run ``state`` belongs to (a crash's lost
        submits), oldest first, before anything new is submitted: each gets the task found in
        the task list, or NOT_CREATED."""
        pending = []
        for path, record in _run_records(state):
            mine = record.get("backend") == self.name and record.get("status") == SUBMITTING
            if mine and record.get("intent") and not record.get("task_id"):
                pending.append((float(record["intent"].get("sent_at", 0.0)), path, record))
        for _, path, record in sorted(pending, key=lambda p: (p[0], str(p[1]))):
            intent = Intent.from_dict(record["intent"])
            fetch = self._fetcher(client, calls)
            found = await find_task(fetch, intent, self._longest_submit_s(), self._claimed(state), path)
            if found:
                self._owned.add(found)
                log.info("%s: %s: the lost submit's task %s found in the task list", SERVICE, path, found)
            else:
                log.info("%s: %s: the lost submit made no task; it is submitted again", SERVICE, path)
            status = "submitted" if found else NOT_CREATED
            write_json_atomic(path, {**record, "task_id": found or "", "status": status, "updated": _now()})

    def _claimed(self, state: Path) -> set[str]:
        """Task ids the run already owns: those of its state files (superseded ones included) and
        those this client submitted."""
        owned = set(self._owned)
        for _, record in _run_records(state):
            owned.update(_owned_ids(record))
        return owned

    def _fetcher(self, client: httpx.AsyncClient, calls: _Counter) -> Any:
        async def fetch(path: str, params: Mapping[str, Any] | None) -> httpx.Response:
            url = self.base_url + path
            return await self._send(client, "GET", url, calls, params=params, headers=self._auth())

        return fetch

    def _longest_submit_s(self) -> float:
        """How long one submit may last, retries included (a killed run's window ends there)."""
        return self.retry.deadline_s + self.retry.max_delay_s + self.timeout_s

    async def _finish(
        self,
        client: httpx.AsyncClient,
        request: VideoRequest,
        out: Path,
        state: Path,
        fingerprint: str,
        task_id: str,
        calls: _Counter,
    ) -> VideoResult:
        output, usage = await self._wait(client, task_id, calls)
        status = str(output.get("task_status", ""))
        if status == "":
            failure = f"task {task_id} still running after {self.poll.deadline_s:g} s (rerun to resume it)"
            return self._result(request, None, task_id, failure, 0.0, calls)
        if status != "SUCCEEDED":
            failure = _task_failure(task_id, status, output)
            self._save(state, fingerprint, task_id, status, failure=failure)
            return self._result(request, None, task_id, failure, 0.0, calls)
        seconds = _billed_seconds(usage, request.duration_s)
        url = output.get("video_url")
        if not url:
            failure = f"task {task_id} SUCCEEDED without an output.video_url"
            self._save(state, fingerprint, task_id, "FAILED", failure=failure)
            return self._result(request, None, task_id, failure, seconds, calls)
        failure = await self._download(client, str(url), out, calls)
        status = "SUCCEEDED" if failure is None else "downloading"  # a rerun polls and downloads again
        self._save(state, fingerprint, task_id, status, seconds=seconds)
        return self._result(request, out if out.exists() else None, task_id, failure, seconds, calls)

    async def _wait(self, client: httpx.AsyncClient, task_id: str, calls: _Counter) -> tuple[dict, dict]:
        """Poll until a terminal status (its ``output`` and ``usage``), or ``({}, {})`` past the deadline."""
        start = self._clock()
        url = f"{self.base_url}/tasks/{task_id}"
        polls = 0
        while True:
            response = await self._send(client, "GET", url, calls, headers=self._auth())
            if response.status_code != 200:
                raise service_error(SERVICE, f"polling task {task_id}", response, self._key)
            body = _json(response, f"polling task {task_id}")
            output = body.get("output") or {}
            status = str(output.get("task_status", ""))
            if status in TERMINAL:
                log.info("%s: task %s %s", SERVICE, task_id, status)
                return output, body.get("usage") or {}
            polls += 1
            wait = self.poll.interval(polls)
            if self._clock() - start + wait > self.poll.deadline_s:
                return {}, {}
            log.debug("%s: task %s %s; next poll in %.0f s", SERVICE, task_id, status or "?", wait)
            await self._sleep(wait)

    async def _download(self, client: httpx.AsyncClient, url: str, out: Path, calls: _Counter) -> str | None:
        """Fetch the video at once (the URL expires); None on success, else why it failed."""
        try:
            response = await self._send(client, "GET", url, calls, follow_redirects=True)
        except BackendError as exc:
            return f"the video download failed: {exc}"
        if response.status_code != 200:
            return f"the video download failed: {service_error(SERVICE, 'download', response)}"
        with atomic_path(out) as tmp:
            tmp.write_bytes(response.content)
        try:
            probe_video(out)
        except InputFileError as exc:
            return f"the generated video is undecodable: {exc.problem}"
        return None

    async def _image_url(self, client: httpx.AsyncClient, image: Path, calls: _Counter) -> str:
        data = image.read_bytes()
        mime = _MIME[image.suffix.lower()]
        if self.image_transport == "data-uri":
            return f"data:{mime};base64,{base64.b64encode(data).decode('ascii')}"
        # A round's candidates share one first frame: upload it once (the URL lives 48 h).
        memo = (self.model, hashlib.sha256(data).hexdigest())
        async with self._lock("upload"):
            when, url = self._uploads.get(memo, (-math.inf, ""))
            if self._clock() - when > UPLOAD_REUSE_S:
                url = await self._upload(client, image, data, mime, calls)
                self._uploads[memo] = (self._clock(), url)
        return url

    def _lock(self, name: str) -> asyncio.Lock:
        """Lock ``name`` of the running event loop (an asyncio.Lock belongs to one loop)."""
        loop = asyncio.get_running_loop()
        held = self._locks.get(name)
        if held is None or held[0]() is not loop:
            held = (weakref.ref(loop), asyncio.Lock())
            self._locks[name] = held
        return held[1]

    async def _upload(
        self, client: httpx.AsyncClient, image: Path, data: bytes, mime: str, calls: _Counter
    ) -> str:
        """DashScope temporary storage: an upload policy, then a form POST; returns ``oss://<key>``."""
        response = await self._send(
            client,
            "GET",
            f"{self.base_url}/uploads",
            calls,
            params={"action": "getPolicy", "model": self.model},
            headers=self._auth(),
        )
        if response.status_code != 200:
            raise service_error(SERVICE, "getting an upload policy", response, self._key)
        policy = _json(response, "getting an upload policy").get("data") or {}
        needed = ("upload_host", "upload_dir", "oss_access_key_id", "signature", "policy")
        missing = [k for k in needed if not policy.get(k)]
        if missing:
            raise BackendError(f"{SERVICE}: the upload policy lacks {', '.join(missing)}")
        key = f"{policy['upload_dir']}/{hashlib.sha256(data).hexdigest()[:16]}{image.suffix.lower()}"
        form = {
            "OSSAccessKeyId": policy["oss_access_key_id"],
            "Signature": policy["signature"],
            "policy": policy["policy"],
            "key": key,
            "x-oss-object-acl": policy.get("x_oss_object_acl") or "private",
            "x-oss-forbid-overwrite": policy.get("x_oss_forbid_overwrite") or "true",
            "success_action_status": "200",
            "x-oss-content-type": mime,
        }
        files = {"file": (image.name, data, mime)}  # after the form fields, as OSS requires
        response = await self._send(client, "POST", str(policy["upload_host"]), calls, data=form, files=files)
        if response.status_code != 200:
            raise service_error(SERVICE, f"uploading {image.name} to temporary storage", response, self._key)
        log.info("%s: %s uploaded to temporary storage", SERVICE, image.name)
        return f"oss://{key}"

    # ----------------------------------------------------------------------- helpers

    async def _send(
        self, client: httpx.AsyncClient, method: str, url: str, calls: _Counter, **kwargs: Any
    ) -> httpx.Response:
        try:
            response, n = await request_with_retry(
                client,
                method,
                url,
                service=SERVICE,
                policy=self.retry,
                sleep=self._sleep,
                rand=self._rand,
                clock=self._clock,
                **kwargs,
            )
        except BackendError as exc:
            raise BackendError(scrub(str(exc), self._key)) from None
        calls.n += n
        return response

    def _auth(self) -> dict[str, str]:
        return {"Authorization": f"Bearer {self._key}"}

    def _fingerprint(self, request: VideoRequest) -> str:
        """What makes two requests the same task (so a state file is only resumed for its own request)."""
        digest = hashlib.sha256(Path(request.first_frame).read_bytes()).hexdigest()
        fields = (
            self.model,
            self.protocol,
            request.prompt,
            request.negative_prompt,
            request.seed,
            round(request.duration_s),
            request.resolution,
            self.prompt_extend,
            self.watermark,
            digest,
        )
        return hashlib.sha256(repr(fields).encode("utf-8")).hexdigest()

    def _resumable(self, state: Path, fingerprint: str) -> dict[str, Any] | None:
        """The state record when it holds a task id for this very request, else None."""
        if not state.exists():
            return None
        record = read_json(state)
        if not isinstance(record, dict) or record.get("backend") != self.name:
            raise InputFileError(state, "is not a DashScope task state file")
        if not record.get("task_id"):
            return None  # an unresolved or resolved-empty intent: _settle / _submit deal with it
        if record.get("fingerprint") != fingerprint:
            log.info("%s: %s belongs to another request; submitting anew", SERVICE, state)
            return None
        return record

    def _save(
        self,
        state: Path,
        fingerprint: str,
        task_id: str,
        status: str,
        *,
        seconds: float = 0.0,
        failure: str = "",
        superseded: list[str] | None = None,
    ) -> None:
        record: dict[str, Any] = {
            "version": _STATE_VERSION,
            "backend": self.name,
            "model": self.model,
            "fingerprint": fingerprint,
            "task_id": task_id,
            "status": status,
            "updated": _now(),
        }
        if seconds:
            record["video_seconds"] = seconds
        if failure:
            record["failure"] = failure
        old = _read_record(state) if superseded is None else None
        superseded = superseded if superseded is not None else (old or {}).get("superseded", [])
        if superseded:
            record["superseded"] = superseded  # tasks of earlier requests here: still this run's
        write_json_atomic(state, record)

    def _save_intent(self, state: Path, intent: Intent, superseded: list[str]) -> None:
        """The record of a submit about to be sent: no task id yet, what finds it if the reply is lost."""
        record: dict[str, Any] = {
            "version": _STATE_VERSION,
            "backend": self.name,
            "model": self.model,
            "fingerprint": intent.fingerprint,
            "task_id": "",
            "status": SUBMITTING,
            "intent": intent.to_dict(),
            "updated": _now(),
        }
        if superseded:
            record["superseded"] = superseded
        write_json_atomic(state, record)

    def _result(
        self,
        request: VideoRequest,
        path: Path | None,
        task_id: str,
        failure: str | None,
        seconds: float,
        calls: _Counter,
    ) -> VideoResult:
        return VideoResult(
            path=path,
            seed=request.seed,
            backend=self.name,
            model=self.model,
            task_id=task_id,
            failure=failure,
            usage=Usage(requests=calls.n, video_seconds=float(seconds)),
        )


@dataclass
class _Counter:
    n: int = 0


def _json(response: httpx.Response, what: str) -> dict[str, Any]:
    """The reply's JSON object, or a BackendError quoting the start of what came instead."""
    try:
        body = response.json()
    except ValueError:
        body = None
    if not isinstance(body, dict):
        raise BackendError(f"{SERVICE}: {what}: the reply is not a JSON object: {response.text[:200]!r}")
    return body


def _get(response: httpx.Response, *keys: str) -> Any:
    try:
        node: Any = response.json()
    except ValueError:
        return None
    for key in keys:
        node = node.get(key) if isinstance(node, dict) else None
    return node


def _task_failure(task_id: str, status: str, output: Mapping[str, Any]) -> str:
    if status == "UNKNOWN":
        return f"task {task_id} is UNKNOWN to DashScope (its id expired after 24 h, or is wrong)"
    code, message = output.get("code"), output.get("message")
    detail = ": ".join(str(x) for x in (code, message) if x)
    return f"task {task_id} {status}" + (f": {detail}" if detail else "")


def _billed_seconds(usage: Mapping[str, Any], requested: float) -> float:
    """Seconds of video the task reports (wan2.7: output_video_duration/duration; legacy: video_duration)."""
    for key in ("output_video_duration", "video_duration", "duration"):
        value = usage.get(key)
        if isinstance(value, (int, float)) and value > 0:
            return float(value)
    return float(requested)


def _decodes(path: Path) -> bool:
    try:
        probe_video(path)
    except InputFileError:
        return False
    return True


def _now() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


def _read_record(state: Path) -> dict[str, Any] | None:
    """The state file's JSON object, or None when there is none (or it is unreadable)."""
    if not state.is_file():
        return None
    try:
        record = read_json(state)
    except InputFileError:
        return None
    return record if isinstance(record, dict) else None


def _restore(state: Path, previous: dict[str, Any] | None) -> None:
    """Put back the state file as it was before an intent that made no task."""
    if previous is None:
        state.unlink(missing_ok=True)
    else:
        write_json_atomic(state, previous)


def _owned_ids(record: Mapping[str, Any]) -> list[str]:
    ids = [str(t) for t in record.get("superseded") or [] if t]
    if record.get("task_id"):
        ids.append(str(record["task_id"]))
    return ids


def _run_records(state: Path) -> list[tuple[Path, dict[str, Any]]]:
    """The state files of the run ``state`` belongs to (imagine's layout: ``OUT/round-K/*.task.json``;
    elsewhere the files beside it), with their records."""
    root = state.parent.parent if state.parent.name.startswith("round-") else state.parent
    paths = {*root.glob("round-*/*.task.json"), *state.parent.glob("*.task.json"), state}
    records = []
    for path in sorted(paths):
        record = _read_record(path)
        if record is not None:
            records.append((path, record))
    return records
