"""The generate–judge–correct loop of paper Sec. III-A/B, over the two model Protocols.

1. P_nav = F_VLM(I_obs, ℓ; P_sem): the navigation prompt (route, mode, stop).
2. For each round r = 1 … R_max: n candidates V_j^(r) = G(I_0, P_nav ⊕ P_gen ⊕ P_fix^(r), ζ_j^(r)),
   generated concurrently, each judged as soon as it exists (valid flag b_j, violations E_j).
   A failed generation makes its candidate invalid with the reason.
3. Any valid candidate → the VLM selects V_best among the valid ones (with one valid candidate
   there is nothing to compare, and no call is made). None valid → P_fix^(r+1) =
   F_update(P_fix^(r), ∪_j E_j) and the next round.
4. The mode timeline M* = F_mode(V_best) from the selected video's timestamped frames.

Every artifact is written as soon as it exists (:mod:`tadreamer.imagine.artifacts`) and kept when
the run fails: all rounds rejected (:class:`NoUsableVideoError`), the ``budget_videos`` limit
reached (:class:`BudgetExhaustedError`), or a backend error. The budget counts generations
requested: a round the budget cannot fully pay for runs only the candidates it can pay for
(the first ones, with the seeds they would have had anyway), and a round it cannot pay for
at all is not started.
"""

from __future__ import annotations

import asyncio
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from tadreamer.errors import InputFileError, TadreamerError, ValidationError
from tadreamer.imagine import artifacts
from tadreamer.imagine.config import ImagineConfig
from tadreamer.imagine.errors import BudgetExhaustedError, NoUsableVideoError
from tadreamer.imagine.prompt_set import PromptSet
from tadreamer.imagine.protocols import (
    ImagePart,
    Part,
    TextPart,
    VideoBudget,
    VideoGenerator,
    VideoPart,
    VideoRequest,
    VisionLanguageModel,
)
from tadreamer.imagine.records import (
    CandidateRecord,
    ImagineEvent,
    ImagineResult,
    RoundRecord,
    SelectedVideo,
    Spend,
)
from tadreamer.imagine.requests import request_modes, request_selection
from tadreamer.imagine.resume import kept_candidate
from tadreamer.imagine.schemas import (
    Correction,
    Modes,
    NavigationPrompt,
    Verdict,
)
from tadreamer.imagine.seeds import candidate_seed
from tadreamer.imagine.video_prompt import VideoPrompt, combine_prompt
from tadreamer.io.images import IMAGE_MIME
from tadreamer.io.video import probe_video

__all__ = ["ObservationFrame", "imagine", "run_imagine"]


EventSink = Callable[[ImagineEvent], None]


@dataclass(frozen=True)
class ObservationFrame:
    """One frame of the observation clip I_obs: an image file and its time (s) from the first."""

    path: Path
    t: float | None = None


def imagine(
    first_frame: str | Path,
    instruction: str,
    vlm: VisionLanguageModel,
    video: VideoGenerator,
    out: str | Path,
    *,
    frames: Sequence[ObservationFrame] = (),
    config: ImagineConfig | None = None,
    prompts: PromptSet | None = None,
    on_event: EventSink | None = None,
    budget: VideoBudget | None = None,
    resume: bool = False,
    first_pose: Sequence[float] | None = None,
) -> ImagineResult:
    """Blocking form of :func:`run_imagine` (runs its own event loop)."""
    return asyncio.run(
        run_imagine(
            first_frame,
            instruction,
            vlm,
            video,
            out,
            frames=frames,
            config=config,
            prompts=prompts,
            on_event=on_event,
            budget=budget,
            resume=resume,
            first_pose=first_pose,
        )
    )


async def run_imagine(
    first_frame: str | Path,
    instruction: str,
    vlm: VisionLanguageModel,
    video: VideoGenerator,
    out: str | Path,
    *,
    frames: Sequence[ObservationFrame] = (),
    config: ImagineConfig | None = None,
    prompts: PromptSet | None = None,
    on_event: EventSink | None = None,
    budget: VideoBudget | None = None,
    resume: bool = False,
    first_pose: Sequence[float] | None = None,
) -> ImagineResult:
    """Imagine a navigation video for ``instruction`` from the observation's first frame.

    ``first_frame`` is I_0 (the video model's condition); ``frames`` the observation clip
    I_obs shown to the VLM (default: I_0 alone). Writes into folder ``out`` (created; files of
    an earlier run are overwritten, see :func:`tadreamer.imagine.artifacts.clear_outputs`).
    Returns the selected video and its mode timeline; raises :class:`~tadreamer.imagine.errors.ImagineError`
    when no video could be selected (everything written stays in ``out``). ``budget`` is a budget
    shared with other runs (a batch's): each round runs only the candidates it grants.
    ``resume``: continue an interrupted run in ``out`` (:mod:`tadreamer.imagine.resume`): its
    finished candidates are kept, the others generated through the backend's own resumable state.
    ``first_pose``: the first frame's body pose relative to the task's first frame (16 values,
    :attr:`VideoRequest.first_pose`), passed to every generation request.
    """
    run = _Run(
        out=Path(out),
        first_frame=_check_image(Path(first_frame)),
        instruction=_check_instruction(instruction),
        frames=tuple(frames) or (ObservationFrame(Path(first_frame), 0.0),),
        vlm=vlm,
        video=video,
        config=config or ImagineConfig(),
        prompts=prompts or PromptSet.default(),
        on_event=on_event,
        shared_budget=budget,
        resume=resume,
        first_pose=None if first_pose is None else tuple(float(v) for v in first_pose),
    )
    run.out.mkdir(parents=True, exist_ok=True)
    if resume:
        artifacts.clear_temporaries(run.out)
    status, error = "failed", None
    try:
        # 1. Navigation prompt from the observation and the instruction.
        await run.navigation_prompt()
        # 2.–3. Rounds of generation and judging until one has a valid candidate.
        selected = None
        for r in range(1, run.config.max_rounds + 1):
            round_ = await run.generation_round(r)
            if round_.valid:
                selected = await run.select(round_)
                break
            if r == run.config.max_rounds:
                raise NoUsableVideoError(run.exhausted_message(), run.out)
            if run.budget_left() == 0:
                raise BudgetExhaustedError(run.budget_message(r + 1), run.out)
            await run.correct(round_)
        assert selected is not None
        # 4. Mode timeline of the selected video.
        result = await run.annotate_modes(selected)
        status = "ok"
        return result
    except (KeyboardInterrupt, asyncio.CancelledError):
        status, error = "interrupted", "interrupted"
        raise
    except BaseException as exc:
        error = str(exc) if isinstance(exc, TadreamerError) else f"{type(exc).__name__}: {exc}"
        raise
    finally:
        run.timings["total_s"] = time.perf_counter() - run.started
        artifacts.write_record(run.out, run.record(status, error))


@dataclass
class _Run:
    """State of one run; each method is one step of the loop and writes its artifacts."""

    out: Path
    first_frame: Path
    instruction: str
    frames: tuple[ObservationFrame, ...]
    vlm: VisionLanguageModel
    video: VideoGenerator
    config: ImagineConfig
    prompts: PromptSet
    on_event: EventSink | None
    shared_budget: VideoBudget | None = None
    resume: bool = False
    first_pose: tuple[float, ...] | None = None
    navigation: NavigationPrompt | None = None
    fix: str = ""
    rounds: list[RoundRecord] = field(default_factory=list)
    selection: SelectedVideo | None = None
    modes: Modes | None = None
    spend: Spend = field(default_factory=Spend)
    seeds: set[int] = field(default_factory=set)
    timings: dict[str, Any] = field(default_factory=dict)
    started: float = field(default_factory=time.perf_counter)

    # ------------------------------------------------------------------ steps

    async def navigation_prompt(self) -> NavigationPrompt:
        t0 = time.perf_counter()
        parts: list[Part] = [TextPart(f"Instruction: {self.instruction}")]
        parts += [_image_part(f) for f in _spread(self.frames, self.config.observation_frames)]
        reply = await self.vlm.structured(
            "navigation", self.prompts.sem, parts, NavigationPrompt, seed=self.config.seed
        )
        self.spend = self.spend.with_vlm(reply.usage)
        self.navigation = reply.value
        self.timings["navigation_s"] = time.perf_counter() - t0
        artifacts.write_prompt(
            self.out,
            instruction=self.instruction,
            navigation=reply.value,
            prompt=self.video_prompt(),
            negative_prompt=self.prompts.negative,
            backends=self.backends(),
            simulated=self.simulated,
        )
        self.emit("navigation", message=reply.value.text())
        return reply.value

    async def generation_round(self, r: int) -> RoundRecord:
        n = min(self.config.candidates, self.budget_left())
        if self.shared_budget is not None and n > 0:
            n = int(await asyncio.to_thread(self.shared_budget.reserve, n))
            if n <= 0:
                raise BudgetExhaustedError(
                    f"{self.shared_budget.label} is spent before round {r}; artifacts kept in {self.out}",
                    self.out,
                )
        prompt = self.video_prompt()
        seeds = []
        for j in range(1, n + 1):
            seeds.append(candidate_seed(self.config.seed, r, j, self.seeds))
            self.seeds.add(seeds[-1])
        self.spend = self.spend.with_generations(n)
        self.emit("round", r, message=f"{n} candidates" + (f"; fix: {prompt.fix}" if prompt.fix else ""))
        t0 = time.perf_counter()
        outcomes = await asyncio.gather(
            *(self.candidate(r, j, seed, prompt) for j, seed in enumerate(seeds, start=1)),
            return_exceptions=True,
        )
        wall = time.perf_counter() - t0
        records = tuple(o for o in outcomes if isinstance(o, CandidateRecord))
        round_ = RoundRecord(r, prompt, records, n < self.config.candidates, wall)
        self.rounds.append(round_)
        self.timings.setdefault("rounds_s", []).append(wall)
        for o in outcomes:
            if isinstance(o, BaseException):
                raise o
        return round_

    async def candidate(self, r: int, j: int, seed: int, prompt: VideoPrompt) -> CandidateRecord:
        """Generate one candidate, check its file, judge it; write its record (on resume, a
        finished one is kept as it is)."""
        if self.resume:
            kept = kept_candidate(
                self.out, r, j, seed=seed, prompt=prompt.text, backend=self.video.name, model=self.video.model
            )
            if kept is not None:
                state = "valid" if kept.valid else "; ".join(kept.violations)
                self.emit("judged", r, j, f"kept from the interrupted run: {state}")
                return kept
        path = artifacts.candidate_video(self.out, r, j)
        path.parent.mkdir(parents=True, exist_ok=True)
        request = VideoRequest(
            first_frame=self.first_frame,
            prompt=prompt.text,
            seed=seed,
            negative_prompt=self.prompts.negative,
            duration_s=self.config.duration_s,
            resolution=self.config.resolution,
            first_pose=self.first_pose,
        )
        self.emit("generating", r, j, f"seed {seed}")
        t0 = time.perf_counter()
        result = await self.video.generate(request, path, artifacts.candidate_state(self.out, r, j))
        generate_s = time.perf_counter() - t0
        self.spend = self.spend.with_video(result.usage)
        failure, duration = result.failure, None
        if failure is None and result.path is None:
            failure = "the backend returned no video"
        if failure is None:
            assert result.path is not None
            try:
                duration = (await asyncio.to_thread(probe_video, result.path)).duration_s
            except InputFileError as exc:
                failure = f"video undecodable: {exc.problem}"
        self.emit("generated", r, j, failure or f"{duration:.1f} s video")
        base = {
            "round": r,
            "candidate": j,
            "seed": seed,
            "root_seed": self.config.seed,
            "prompt": prompt.text,
            "backend": result.backend,
            "model": result.model,
            "task_id": result.task_id,
            "usage": result.usage,
            "generate_s": generate_s,
        }
        if failure is not None:
            record = CandidateRecord(
                **base,
                video=None,
                valid=False,
                violations=(f"generation failed: {failure}",),
                failure=failure,
            )
        else:
            assert result.path is not None and duration is not None
            t1 = time.perf_counter()
            verdict = await self.vlm.structured(
                "verdict",
                self.prompts.eval,
                [
                    TextPart(f"Navigation prompt: {self.nav().text()}"),
                    self.video_part(result.path, f"candidate {j}"),
                ],
                Verdict,
                seed=self.config.seed,
            )
            self.spend = self.spend.with_vlm(verdict.usage)
            violations = tuple(verdict.value.violations)
            if not verdict.value.valid and not violations:
                violations = ("rejected by the judge without a stated reason",)
            record = CandidateRecord(
                **base,
                video=_relative(result.path, self.out),
                valid=verdict.value.valid,
                violations=violations,
                judge=f"{self.vlm.name}/{self.vlm.model}",
                judge_reply=verdict.raw,
                duration_s=duration,
                judge_usage=verdict.usage,
                judge_s=time.perf_counter() - t1,
            )
        artifacts.write_candidate(self.out, record, simulated=self.simulated)
        self.emit("judged", r, j, "valid" if record.valid else "; ".join(record.violations))
        return record

    async def select(self, round_: RoundRecord) -> CandidateRecord:
        t0 = time.perf_counter()
        valid = round_.valid
        if len(valid) == 1:
            chosen, reason = valid[0], "the only valid candidate of its round"
        else:
            videos = [self.out / c.video for c in valid if c.video]
            reply = await request_selection(self.vlm, self.prompts, self.nav().text(), videos, self.config)
            self.spend = self.spend.with_vlm(reply.usage)
            chosen, reason = valid[reply.value.best], reply.value.reason
        assert chosen.video is not None
        self.selection = SelectedVideo(round_.round, chosen.candidate, chosen.video, reason)
        artifacts.write_selection(self.out, self.selection, simulated=self.simulated)
        self.timings["selection_s"] = time.perf_counter() - t0
        self.emit("selected", round_.round, chosen.candidate, reason)
        return chosen

    async def correct(self, round_: RoundRecord) -> str:
        t0 = time.perf_counter()
        listed = "\n".join(f"- {v}" for v in round_.violations)
        parts: list[Part] = [
            TextPart(f"Navigation prompt: {self.nav().text()}"),
            TextPart(f"Corrective prompt of round {round_.round}: {self.fix or '(empty)'}"),
            TextPart(f"Violations found in the round's {len(round_.candidates)} candidates:\n{listed}"),
        ]
        reply = await self.vlm.structured(
            "correction", self.prompts.fix, parts, Correction, seed=self.config.seed
        )
        self.spend = self.spend.with_vlm(reply.usage)
        self.fix = reply.value.fix
        self.timings.setdefault("corrections_s", []).append(time.perf_counter() - t0)
        self.emit("correction", round_.round + 1, message=self.fix)
        return self.fix

    async def annotate_modes(self, chosen: CandidateRecord) -> ImagineResult:
        t0 = time.perf_counter()
        assert chosen.video is not None and chosen.duration_s is not None and self.selection is not None
        duration = chosen.duration_s
        video = self.out / chosen.video
        reply = await request_modes(self.vlm, self.prompts, self.nav().text(), video, duration, self.config)
        self.spend = self.spend.with_vlm(reply.usage)
        self.modes = reply.value
        timeline = reply.value.timeline(duration)
        artifacts.write_modes(self.out, reply.value, duration, simulated=self.simulated)
        self.timings["modes_s"] = time.perf_counter() - t0
        self.emit("modes", message=_describe(timeline.segments))
        return ImagineResult(
            out=self.out,
            navigation=self.nav(),
            rounds=tuple(self.rounds),
            selection=self.selection,
            modes=reply.value,
            timeline=timeline,
            spend=self.spend,
            timings=self.timings,
        )

    # ------------------------------------------------------------------ helpers

    def nav(self) -> NavigationPrompt:
        assert self.navigation is not None, "navigation prompt not computed yet"
        return self.navigation

    def video_prompt(self) -> VideoPrompt:
        return combine_prompt(self.nav(), self.prompts.gen, self.fix, self.config.prompt_limit)

    def video_part(self, path: Path, label: str | None) -> VideoPart:
        return VideoPart(path, self.config.frame_interval_s, self.config.max_frames, label)

    def budget_left(self) -> int:
        if self.config.budget_videos is None:
            return self.config.candidates
        return max(0, self.config.budget_videos - self.spend.generations)

    def budget_message(self, next_round: int) -> str:
        return (
            f"budget of {self.config.budget_videos} generated videos spent before round {next_round}; "
            f"no valid candidate so far ({self._rejections()}); artifacts kept in {self.out}"
        )

    def exhausted_message(self) -> str:
        return (
            f"no valid candidate in {len(self.rounds)} round(s) ({self._rejections()}); "
            f"artifacts kept in {self.out}"
        )

    def _rejections(self) -> str:
        counts: dict[str, int] = {}
        for round_ in self.rounds:
            for c in round_.candidates:
                for v in c.violations:
                    counts[v] = counts.get(v, 0) + 1
        return (
            ", ".join(f"{v} ×{k}" for v, k in sorted(counts.items(), key=lambda kv: -kv[1])) or "none judged"
        )

    def emit(
        self, kind: str, round_: int | None = None, candidate: int | None = None, message: str = ""
    ) -> None:
        if self.on_event is not None:
            self.on_event(ImagineEvent(kind, round_, candidate, message))

    def backends(self) -> dict[str, dict[str, str]]:
        return {
            "vlm": {"backend": self.vlm.name, "model": self.vlm.model},
            "video": {"backend": self.video.name, "model": self.video.model},
        }

    @property
    def simulated(self) -> bool:
        return "sim" in (self.vlm.name, self.video.name)

    def record(self, status: str, error: str | None) -> dict[str, Any]:
        """imagine.json: what ran, what it decided, what it cost (no secret ever reaches it)."""
        simulated = self.simulated
        data: dict[str, Any] = {
            "status": status,
            "error": error,
            "simulated": simulated,
            "instruction": self.instruction,
            "first_frame": str(self.first_frame),
            "observation_frames": [str(f.path) for f in self.frames],
            "backends": self.backends(),
            "config": self.config.to_dict(),
            "prompts": self.prompts.to_dict(),
            "navigation": None if self.navigation is None else self.navigation.model_dump(),
            "rounds": [r.to_dict() for r in self.rounds],
            "fixes": [r.prompt.fix for r in self.rounds if r.prompt.fix],
            "selection": None if self.selection is None else self.selection.to_dict(),
            "modes": None if self.modes is None else self.modes.to_dict(),
            "spend": self.spend.to_dict(),
            "timings": self.timings,
        }
        if simulated:
            data["note"] = (
                "simulation: sim backends rendered and/or judged these videos "
                "(tadreamer.sim); nothing here is a model's output"
            )
        return data


# --------------------------------------------------------------------------- inputs


def _check_image(path: Path) -> Path:
    if not path.is_file():
        raise InputFileError(path, "image not found" if not path.exists() else "not a file")
    if path.suffix.lower() not in IMAGE_MIME:
        raise InputFileError(path, f"unsupported image type {path.suffix!r}; use PNG, JPEG or WebP")
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(path) as img:
            img.verify()
    except (UnidentifiedImageError, OSError, SyntaxError) as exc:
        raise InputFileError(path, f"not a readable image ({exc})") from None
    return path


def _check_instruction(text: str) -> str:
    text = " ".join(text.split())
    if not text:
        raise ValidationError("the instruction is empty")
    return text


def _image_part(frame: ObservationFrame) -> ImagePart:
    path = _check_image(frame.path)
    label = None if frame.t is None else f"t={frame.t:.2f} s"
    return ImagePart(path.read_bytes(), IMAGE_MIME[path.suffix.lower()], label)


def _spread(frames: Sequence[ObservationFrame], count: int) -> list[ObservationFrame]:
    """At most ``count`` frames, evenly spread, first and last included."""
    if len(frames) <= count:
        return list(frames)
    if count == 1:
        return [frames[0]]
    step = (len(frames) - 1) / (count - 1)
    return [frames[round(k * step)] for k in range(count)]


def _relative(path: Path, root: Path) -> str:
    try:
        return path.resolve().relative_to(root.resolve()).as_posix()
    except ValueError:
        return str(path)


def _describe(segments: tuple[tuple[float, float | None], ...]) -> str:
    if not segments:
        return "ground only"
    return ", ".join(
        f"air {a:g}–{'end' if b is None else f'{b:g}'} s" for a, b in segments if math.isfinite(a)
    )
