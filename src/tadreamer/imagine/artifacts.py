"""The stage's output folder: file names, and one atomic writer per file.

::

    OUT/prompt.json                     P_nav (route, mode, stop), the round-1 video prompt, backends
    OUT/round-K/candidate-J.mp4         a candidate video (K, J from 1)
    OUT/round-K/candidate-J.json        seed, task id, backend, verdict {valid, violations}, failure, usage
    OUT/round-K/candidate-J.task.json   the video backend's resumable state (a remote task id)
    OUT/selection.json                  {"round", "candidate", "video", "reason"}
    OUT/modes.json                      {"duration_s", "segments": [{"takeoff_s", "land_s"}]}

With a sim backend, candidate-J.json, selection.json and modes.json also start with
``"source": "sim"`` (prompt.json and imagine.json say ``simulated``).
    OUT/imagine.json                    the run record: status, rounds, fixes, spend, timings, backends

Backends may add files beside a candidate video (the simulator's ``candidate-J.sim.json``).
"""

from __future__ import annotations

import re
import shutil
from pathlib import Path
from typing import Any

from tadreamer.imagine.records import CandidateRecord, SelectedVideo
from tadreamer.imagine.schemas import Modes, NavigationPrompt
from tadreamer.imagine.video_prompt import VideoPrompt
from tadreamer.io.atomic import write_json_atomic

__all__ = [
    "MODES_FILE",
    "PROMPT_FILE",
    "RECORD_FILE",
    "SELECTION_FILE",
    "candidate_json",
    "candidate_state",
    "candidate_video",
    "clear_outputs",
    "clear_temporaries",
    "write_candidate",
    "write_modes",
    "write_prompt",
    "write_record",
    "write_selection",
]

PROMPT_FILE = "prompt.json"
SELECTION_FILE = "selection.json"
MODES_FILE = "modes.json"
RECORD_FILE = "imagine.json"
_ROUND_DIR = re.compile(r"round-\d+")
_TASK_STATE = re.compile(r"candidate-\d+\.task\.json")


def round_dir(out: Path, round_: int) -> Path:
    return out / f"round-{round_}"


def candidate_video(out: Path, round_: int, candidate: int) -> Path:
    return round_dir(out, round_) / f"candidate-{candidate}.mp4"


def candidate_json(out: Path, round_: int, candidate: int) -> Path:
    return round_dir(out, round_) / f"candidate-{candidate}.json"


def candidate_state(out: Path, round_: int, candidate: int) -> Path:
    return round_dir(out, round_) / f"candidate-{candidate}.task.json"


#: The names :func:`tadreamer.io.atomic.atomic_path` gives its temporary files.
_TEMPORARY = re.compile(r"^\.[^/]+\.tmp(\.[A-Za-z0-9]+)?$")


def clear_temporaries(out: Path) -> list[Path]:
    """Remove the half-written temporary files a killed run left in ``out`` and its round folders;
    returns them."""
    removed = []
    for folder in (out, *sorted(out.glob("round-*"))):
        if not folder.is_dir():
            continue
        for path in sorted(folder.iterdir()):
            if path.is_file() and _TEMPORARY.match(path.name):
                path.unlink(missing_ok=True)
                removed.append(path)
    return removed


def clear_outputs(out: Path) -> None:
    """Remove an earlier run's artifacts from ``out`` (for ``--force``), keeping task state files.

    Only the files this stage writes are touched: other files in the folder stay. Task state
    files stay so that a re-run after a crash resumes a paid remote task instead of resubmitting
    it (the backend checks that the state matches its request).
    """
    for name in (PROMPT_FILE, SELECTION_FILE, MODES_FILE, RECORD_FILE):
        (out / name).unlink(missing_ok=True)
    if not out.is_dir():
        return
    clear_temporaries(out)
    for folder in out.iterdir():
        if not (folder.is_dir() and _ROUND_DIR.fullmatch(folder.name)):
            continue
        for item in folder.iterdir():
            if _TASK_STATE.fullmatch(item.name):
                continue
            if item.name.startswith("candidate-"):
                if item.is_dir():
                    shutil.rmtree(item)
                else:
                    item.unlink()


def write_prompt(
    out: Path,
    *,
    instruction: str,
    navigation: NavigationPrompt,
    prompt: VideoPrompt,
    negative_prompt: str,
    backends: dict[str, dict[str, str]],
    simulated: bool = False,
) -> Path:
    return write_json_atomic(
        out / PROMPT_FILE,
        {
            **navigation.model_dump(),
            "instruction": instruction,
            "video_prompt": prompt.text,
            "video_prompt_shortened": list(prompt.shortened),
            "negative_prompt": negative_prompt,
            "backends": backends,
            "simulated": simulated,
        },
    )


def _labelled(data: dict[str, Any], simulated: bool) -> dict[str, Any]:
    """``data`` with ``"source": "sim"`` first when a sim backend made or judged it."""
    return {"source": "sim", **data} if simulated else data


def write_candidate(out: Path, record: CandidateRecord, *, simulated: bool = False) -> Path:
    path = candidate_json(out, record.round, record.candidate)
    return write_json_atomic(path, _labelled(record.to_dict(), simulated))


def write_selection(out: Path, selection: SelectedVideo, *, simulated: bool = False) -> Path:
    return write_json_atomic(out / SELECTION_FILE, _labelled(selection.to_dict(), simulated))


def write_modes(out: Path, modes: Modes, duration_s: float, *, simulated: bool = False) -> Path:
    """modes.json; ``simulated``: the mode timeline came from a sim VLM (labelled ``"source": "sim"``)."""
    data = {"duration_s": duration_s, **modes.to_dict()}
    return write_json_atomic(out / MODES_FILE, _labelled(data, simulated))


def write_record(out: Path, record: dict[str, Any]) -> Path:
    return write_json_atomic(out / RECORD_FILE, record)
