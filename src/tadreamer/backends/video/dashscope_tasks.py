"""Finding the DashScope task a lost submit created, in DashScope's task list (by time and model).

A submit whose reply never arrived (a dropped connection, a killed process) may still have created
a paid task. DashScope's asynchronous-task API lists an account's tasks: ``GET {base}/tasks`` with
``start_time`` / ``end_time`` (``YYYYMMDDhhmmss``), ``model_name``, ``status``, ``page_no`` and
``page_size``; the reply has ``data`` (one entry per task: ``task_id``, ``model_name``, ``status``,
``gmt_create``, ``start_time``, ``end_time``, ``request_id``, ``api_key_id``, …), ``total``,
``total_page``, ``page_no`` and ``page_size``. Sources: Model Studio, "Asynchronous task management
API" (query one task, query tasks in batch, cancel;
https://www.alibabacloud.com/help/en/model-studio/manage-asynchronous-tasks), and the official SDKs
that call it: dashscope-sdk-python ``dashscope/client/base_api.py`` (``list``: the query parameters,
``start_time`` "for example: 20230420000000") and dashscope-sdk-java ``task/AsyncTaskListResult``
and ``common/AsyncTaskInfo`` (the reply's fields). A task's own query (``GET {base}/tasks/{id}``)
of a Wan video task also returns ``output.orig_prompt``, the prompt it was submitted with
(the Wan image-to-video API reference's reply example).

Nothing in a listed task names the request that made it, so a lost submit is matched by what the
listing does give: the model, and a creation time inside the submit's window, among the tasks no
state file of the run already owns; when several remain, their ``orig_prompt`` narrows them. One
match is adopted, none means the request never became a task (submitting again pays once), and
anything else stops the run with :class:`LostSubmitError` naming the tasks, never submitting again
on a guess. The listing's time zone is not documented, so the query window is widened by a day
each side and the tasks are placed in time here, by ``gmt_create`` (ms since the epoch).
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Awaitable, Callable, Iterable, Mapping
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import httpx

from tadreamer.backends.errors import BackendError

__all__ = [
    "CLOCK_SKEW_S",
    "Intent",
    "ListedTask",
    "LostSubmitError",
    "find_task",
    "format_time",
    "prompt_digest",
]

#: How far DashScope's clock may be from ours when a task's creation time is placed in a window.
CLOCK_SKEW_S = 120.0
#: The query window's widening each side (the listing's time zone is not documented).
_QUERY_MARGIN_S = 24 * 3600.0
PAGE_SIZE = 100
#: Pages read at most (tasks are kept 24 h; more than this many is a busier account than we search).
MAX_PAGES = 50

#: ``fetch(path, params)``: a GET of ``{base}{path}`` with the key; the raw response.
Fetch = Callable[[str, Mapping[str, Any] | None], Awaitable[httpx.Response]]


class LostSubmitError(BackendError):
    """A submit's reply was lost and the task list cannot tell whether (or which) task it made."""


def prompt_digest(prompt: str) -> str:
    return hashlib.sha256(prompt.encode("utf-8")).hexdigest()


@dataclass(frozen=True)
class Intent:
    """What a state file records just before a submit: enough to find the task if the reply is lost.

    ``sent_at``: wall-clock time (s since the epoch) before the request left; ``until``: when the
    client gave up on its reply (None: the process died waiting, so the window runs to ``sent_at``
    plus the longest a submit may take).
    """

    model: str
    fingerprint: str
    prompt_sha256: str
    sent_at: float
    until: float | None = None

    def window(self, longest_s: float) -> tuple[float, float]:
        end = self.until if self.until is not None else self.sent_at + longest_s
        return self.sent_at - CLOCK_SKEW_S, end + CLOCK_SKEW_S

    def to_dict(self) -> dict[str, Any]:
        return {
            "model": self.model,
            "fingerprint": self.fingerprint,
            "prompt_sha256": self.prompt_sha256,
            "sent_at": self.sent_at,
            "until": self.until,
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Intent:
        until = data.get("until")
        return cls(
            model=str(data["model"]),
            fingerprint=str(data["fingerprint"]),
            prompt_sha256=str(data.get("prompt_sha256", "")),
            sent_at=float(data["sent_at"]),
            until=None if until is None else float(until),
        )


@dataclass(frozen=True)
class ListedTask:
    """One entry of the task list: its id, model, creation time (s since the epoch) and status."""

    task_id: str
    model: str | None
    created: float | None
    status: str


def format_time(epoch_s: float) -> str:
    """``YYYYMMDDhhmmss`` (UTC), the listing's time format."""
    return datetime.fromtimestamp(epoch_s, timezone.utc).strftime("%Y%m%d%H%M%S")


def _epoch(value: Any) -> float | None:
    """A listed time as seconds since the epoch: ms (``gmt_create``) or s; None when unreadable."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        return None
    return float(value) / 1000.0 if value > 1e11 else float(value)


def parse_page(body: Mapping[str, Any]) -> tuple[list[ListedTask], int]:
    """The tasks of one listing page and the number of pages."""
    tasks = []
    for entry in body.get("data") or []:
        if not isinstance(entry, dict) or not entry.get("task_id"):
            continue
        created = _epoch(entry.get("gmt_create"))
        if created is None:
            created = _epoch(entry.get("start_time"))
        model = None if entry.get("model_name") is None else str(entry["model_name"])
        tasks.append(ListedTask(str(entry["task_id"]), model, created, str(entry.get("status", ""))))
    pages = body.get("total_page")
    return tasks, int(pages) if isinstance(pages, int) and pages > 0 else 1


def in_window(
    tasks: Iterable[ListedTask], model: str, window: tuple[float, float], claimed: set[str]
) -> list[ListedTask]:
    """The tasks of ``model`` created inside ``window`` (or at an unknown time) that no one owns."""
    lo, hi = window
    return [
        t
        for t in tasks
        if t.task_id not in claimed
        and (t.model is None or t.model == model)
        and (t.created is None or lo <= t.created <= hi)
    ]


async def find_task(
    fetch: Fetch, intent: Intent, longest_s: float, claimed: set[str], where: Path
) -> str | None:
    """The id of the task ``intent``'s submit created, or None when it created none.

    Raises :class:`LostSubmitError` (one line naming ``where``, the state file, and the possible
    tasks) when the list cannot be read or more than one task may be it.
    """
    lo, hi = intent.window(longest_s)
    when = f"submitted {format_time(intent.sent_at)} UTC"
    tasks: list[ListedTask] = []
    page = 1
    while True:
        params = {
            "model_name": intent.model,
            "start_time": format_time(lo - _QUERY_MARGIN_S),
            "end_time": format_time(hi + _QUERY_MARGIN_S),
            "page_no": page,
            "page_size": PAGE_SIZE,
        }
        try:
            response = await fetch("/tasks", params)
        except BackendError as exc:
            raise _unavailable(where, intent, when, str(exc)) from None
        if response.status_code != 200:
            raise _unavailable(where, intent, when, f"HTTP {response.status_code}: {response.text[:200]}")
        try:
            body = response.json()
        except ValueError:
            body = None
        if not isinstance(body, dict):
            why = f"the reply is not a JSON object: {response.text[:200]!r}"
            raise _unavailable(where, intent, when, why)
        found, pages = parse_page(body)
        tasks += found
        if page >= pages or not found:
            break
        page += 1
        if page > MAX_PAGES:
            raise _unavailable(where, intent, when, f"more than {MAX_PAGES} pages of tasks to search")
    matches = in_window(tasks, intent.model, (lo, hi), claimed)
    if len(matches) > 1 and intent.prompt_sha256:
        matches = [t for t in matches if await _same_prompt(fetch, t.task_id, intent.prompt_sha256)]
    if len(matches) == 1:
        return matches[0].task_id
    if not matches:
        return None
    ids = ", ".join(t.task_id for t in matches)
    raise LostSubmitError(
        f"{where}: the submit's reply was lost and DashScope lists {len(matches)} {intent.model} tasks "
        f'that may be it ({ids}; {when}); write the one that is this candidate\'s as "task_id" in '
        f"{where.name} and resume, or delete {where.name} to submit again (paying again if one was)"
    )


async def _same_prompt(fetch: Fetch, task_id: str, digest: str) -> bool:
    """Whether task ``task_id`` was submitted with the prompt of ``digest`` (True when it does not say)."""
    try:
        response = await fetch(f"/tasks/{task_id}", None)
        output = response.json().get("output") or {} if response.status_code == 200 else {}
    except (BackendError, ValueError, AttributeError):
        return True
    prompt = output.get("orig_prompt") if isinstance(output, dict) else None
    return not isinstance(prompt, str) or prompt_digest(prompt) == digest


def _unavailable(where: Path, intent: Intent, when: str, why: str) -> LostSubmitError:
    return LostSubmitError(
        f"{where}: the submit's reply was lost and DashScope's task list could not be read ({why}); "
        f'a {intent.model} task ({when}) may exist: resume later, write its id as "task_id" in '
        f"{where.name}, or delete {where.name} to submit again (paying again if it exists)"
    )
