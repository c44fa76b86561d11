"""Continuing an interrupted imagine run in its own folder (``tadreamer imagine --resume``).

A candidate whose record (``round-K/candidate-J.json``) was written is finished: it is kept,
video and verdict, when the record is for the same seed, prompt and video backend and its video
(if it has one) still decodes; nothing is generated or judged again. Every other candidate is
generated again through the backend, which resumes from its own state file
(``candidate-J.task.json``): a submitted DashScope task is polled, never resubmitted, and a video
whose download was cut short is downloaded again (:mod:`tadreamer.backends.video.dashscope`).
A killed run may leave the temporary files of its atomic writes (``.NAME.XXXX.tmp.SUFFIX``, from
:func:`tadreamer.io.atomic.atomic_path`); :func:`tadreamer.imagine.artifacts.clear_temporaries`
removes them before the run goes on (and ``clear_outputs`` with them), so every file left in OUT is
a whole one.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from tadreamer.errors import InputFileError
from tadreamer.imagine import artifacts
from tadreamer.imagine.records import CandidateRecord
from tadreamer.io.atomic import read_json
from tadreamer.io.video import probe_video

__all__ = ["kept_candidate"]


def kept_candidate(
    out: Path, round_: int, candidate: int, *, seed: int, prompt: str, backend: str, model: str
) -> CandidateRecord | None:
    """The finished candidate ``round_``/``candidate`` of an earlier run in ``out``, or None when
    it must be generated (no record, a record for another request, or a video that no longer
    decodes). The kept record costs nothing in this run (zero usage)."""
    path = artifacts.candidate_json(out, round_, candidate)
    if not path.is_file():
        return None
    try:
        data: dict[str, Any] = read_json(path)
    except InputFileError:
        return None
    same = (data.get("seed"), data.get("prompt"), data.get("backend"), data.get("model"))
    if same != (seed, prompt, backend, model):
        return None
    video = data.get("video")
    if video is not None:
        try:
            probe_video(artifacts.round_dir(out, round_) / str(video))
        except InputFileError:
            return None
    verdict = data.get("verdict") or {}
    timings = data.get("timings") or {}
    return CandidateRecord(
        round=round_,
        candidate=candidate,
        seed=seed,
        root_seed=int((data.get("seed_sequence") or {}).get("entropy", 0)),
        video=None if video is None else f"{artifacts.round_dir(Path(''), round_).as_posix()}/{video}",
        prompt=prompt,
        backend=backend,
        model=model,
        task_id=data.get("task_id"),
        valid=bool(verdict.get("valid")),
        violations=tuple(str(v) for v in verdict.get("violations", [])),
        failure=data.get("failure"),
        judge=data.get("judge"),
        judge_reply=str(data.get("judge_reply", "")),
        duration_s=data.get("duration_s"),
        generate_s=float(timings.get("generate_s", 0.0)),
        judge_s=float(timings.get("judge_s", 0.0)),
    )
