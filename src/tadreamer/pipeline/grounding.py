"""Reconstruct → calibrate → plan over candidate videos until one is grounded and planned.

Attempt 1 is the imagine stage's selection. When calibration rejects it (:mod:`.feedback`) or the
planner finds a leg it cannot plan, the attempt's ``reconstruct/`` and ``calibrate/`` folders move
to ``feedback/attempt-K/`` (kept, with their manifest entries) and the next attempt starts: the
VLM selects again among the round's valid candidates not yet tried and annotates the modes of its
choice (``feedback/attempt-K/selection.json``, ``modes.json``); when none is left, a corrective
imagine round (``feedback/imagine-C/``) runs with the geometric fix in its generation prompt.
Which of these comes next is :func:`~tadreamer.pipeline.feedback.next_action` of the attempts so
far; this module carries the action out and stores the records through the run context.

On ``--resume`` an archived attempt whose inputs (the candidate video, its modes, the options,
the observation) still hash as recorded is not recomputed: its verdict is replayed. The first one
that differs, and every attempt after it, is computed again (its archive is removed first, after
checking that it is still what the run wrote).
"""

from __future__ import annotations

import asyncio
import functools
import os
import shutil
from collections.abc import Callable, Mapping, Sequence
from typing import TYPE_CHECKING, Any

from tadreamer.errors import InputFileError, TadreamerError, ValidationError
from tadreamer.io.feedback import (
    Attempt,
    AttemptPlan,
    BlockedLeg,
    Fallback,
    Reselection,
    Verdict,
    attempt_from_dict,
    attempt_to_dict,
    read_reselection,
    write_reselection,
)
from tadreamer.io.imagine_folder import ImagineCandidate, ImagineFolder
from tadreamer.io.observation import Observation
from tadreamer.io.rundir import MANIFEST, hash_config, hash_path, visible_files
from tadreamer.io.trajectory import TrajectoryDocument
from tadreamer.pipeline.context import RunContext
from tadreamer.pipeline.feedback import (
    GEOMETRIC_FIX,
    CorrectiveRound,
    Done,
    GiveUp,
    Pool,
    Reselect,
    Retry,
    TakeSelection,
    next_action,
)
from tadreamer.pipeline.stages import (
    calibrate_inputs,
    calibration_options,
    plan_inputs,
    reconstruct_inputs,
    replace_prompts,
    run_calibrate,
    run_imagine,
    run_plan,
    run_reconstruct,
)

if TYPE_CHECKING:
    from tadreamer.calibration import MeasuredCloud

__all__ = ["GroundingFailedError", "ground_and_plan"]


class GroundingFailedError(TadreamerError):
    """No candidate video could be grounded by calibration and planned (every attempt is recorded)."""


def ground_and_plan(
    ctx: RunContext, obs: Observation, imagined: ImagineFolder
) -> tuple[TrajectoryDocument, Attempt]:
    """The trajectory document and the accepted attempt (see the module docstring)."""
    settings = ctx.config.feedback
    repair = settings.enabled and ctx.config.plan.modes == "repair"
    old = _recorded_attempts(ctx)
    outcomes: list[ImagineFolder] = [imagined]
    attempts: list[Attempt] = []
    corrective: list[dict[str, Any]] = []
    closed = False  # a corrective round came back empty: the budget is spent or imagine failed
    document: TrajectoryDocument | None = None
    measured = _prepared_measured(ctx, obs)
    _store(ctx, attempts, corrective)
    while True:
        action = next_action(
            attempts,
            [_pool(i, o) for i, o in enumerate(outcomes)],
            enabled=settings.enabled,
            corrective_rounds=settings.corrective_rounds,
            corrective_closed=closed,
            repair=repair,
        )
        if isinstance(action, Done):
            assert document is not None
            return document, attempts[-1]
        if isinstance(action, GiveUp):
            last = attempts[-1]
            raise GroundingFailedError(
                f"no candidate video could be grounded and planned ({len(attempts)} tried; the last, "
                f"{last.candidate}: {'; '.join(last.reasons)}); every decision is in {ctx.root / MANIFEST}"
            )
        if isinstance(action, CorrectiveRound):
            tried = [a.candidate for a in attempts]
            found = _corrective_round(ctx, obs, action.number, tried)
            if found is None:
                closed = True
            else:
                outcomes.append(found[0])
                corrective.append(found[1])
                _store(ctx, attempts, corrective)
            continue
        # replay while every attempt so far is the recorded one
        replay = old if old[: len(attempts)] == tuple(attempts) else ()
        plan = _plan(ctx, action, outcomes, attempts, replay)
        previous = replay[plan.number - 1] if plan.number <= len(replay) else None
        if previous is not None and _replayable(ctx, previous, plan, obs):
            _decide_replayed(ctx, previous)
            attempts.append(previous)
        else:
            if replay:
                _discard(ctx, replay[plan.number - 1 :])
                old = ()
            attempt, document = _run_attempt(ctx, obs, plan, measured)
            attempts.append(attempt)
        _store(ctx, attempts, corrective)


def _store(ctx: RunContext, attempts: Sequence[Attempt], corrective: Sequence[dict[str, Any]]) -> None:
    """The feedback ledger into run.json (``feedback``: its attempts and corrective rounds)."""
    ctx.store_manifest(
        "feedback",
        {"attempts": [attempt_to_dict(a) for a in attempts], "corrective": [dict(c) for c in corrective]},
    )


def _recorded_attempts(ctx: RunContext) -> tuple[Attempt, ...]:
    """The attempts an earlier run of this folder recorded (for resume)."""
    records = ctx.run.manifest.get("feedback", {}).get("attempts", [])
    try:
        return tuple(attempt_from_dict(r) for r in records)
    except (ValidationError, AttributeError) as exc:
        raise InputFileError(ctx.root / MANIFEST, f"feedback.attempts: {exc}") from None


def _pool(index: int, outcome: ImagineFolder) -> Pool:
    return Pool(index, outcome.selected.name, tuple(c.name for c in outcome.usable))


# --------------------------------------------------------------------------- what the action tries


def _plan(
    ctx: RunContext,
    action: TakeSelection | Reselect | Retry,
    outcomes: Sequence[ImagineFolder],
    attempts: Sequence[Attempt],
    replay: Sequence[Attempt],
) -> AttemptPlan:
    """The attempt an action stands for (the VLM's choice asked, or replayed, for a reselection)."""
    number = len(attempts) + 1
    if isinstance(action, TakeSelection):
        pool = outcomes[action.pool]
        origin = "imagine selection" if action.pool == 0 else "corrective round selection"
        chosen = pool.selected
        assert chosen.video is not None  # a selection has a video
        return AttemptPlan(
            number,
            chosen.name,
            ctx.run.relative(chosen.video),
            ctx.run.relative(pool.modes_file),
            f"{origin}: {pool.selection.reason}",
        )
    if isinstance(action, Retry):
        first = action.attempt
        if action.fallback is Fallback.DOUBTFUL:
            chosen_by = (
                f"doubtful fallback: no valid candidate without doubts is left; attempt {first.number} "
                f"({first.candidate}) is taken with its doubts"
            )
            tolerate, modes = True, "strict"
        else:
            chosen_by = (
                f"repair fallback: no candidate could be planned with its video's modes; attempt "
                f"{first.number} ({first.candidate}) is planned with mode repair"
            )
            tolerate, modes = first.plan.tolerate_doubts, "repair"
        ctx.decide("feedback", "next-candidate", chosen_by, candidate=first.candidate, attempt=number)
        return AttemptPlan(
            number,
            first.candidate,
            first.plan.video,
            first.plan.modes,
            chosen_by,
            plan_modes=modes,
            tolerate_doubts=tolerate,
            fallback=action.fallback,
        )
    return _reselect(ctx, outcomes[action.pool], action.remaining, attempts, number, replay)


def _reselect(
    ctx: RunContext,
    pool: ImagineFolder,
    names: Sequence[str],
    attempts: Sequence[Attempt],
    number: int,
    replay: Sequence[Attempt],
) -> AttemptPlan:
    """The VLM's choice among the pool's remaining valid candidates and its modes, through the
    imagine loop's own requests; replayed from ``feedback/attempt-K/`` when made from the same
    pool, tries and remaining candidates."""
    from tadreamer.backends.registry import is_simulated
    from tadreamer.imagine import artifacts
    from tadreamer.imagine.requests import request_modes, request_selection

    remaining = [c for c in pool.usable if c.name in names]
    tried = [a.candidate for a in attempts]
    folder = ctx.root / "feedback" / f"attempt-{number}"
    selection_file, modes_file = folder / "selection.json", folder / "modes.json"
    basis = hash_config(
        {"pool": hash_path(pool.folder), "tried": tried, "remaining": [c.name for c in remaining]}
    )
    previous = replay[number - 1] if number <= len(replay) else None

    def plan(candidate: ImagineCandidate, chosen_by: str) -> AttemptPlan:
        files = {ctx.run.relative(p): hash_path(p) for p in (selection_file, modes_file)}
        assert candidate.video is not None
        return AttemptPlan(
            number,
            candidate.name,
            ctx.run.relative(candidate.video),
            ctx.run.relative(modes_file),
            chosen_by,
            selection_file=ctx.run.relative(selection_file),
            selection_basis=basis,
            selection_files=files,
        )

    if (
        previous is not None
        and previous.plan.selection_basis == basis
        and selection_file.is_file()
        and modes_file.is_file()
    ):
        _check_intact(ctx, previous.plan.selection_files)
        chosen = read_reselection(selection_file)
        candidate = next((c for c in remaining if c.name == chosen.candidate_name), None)
        if candidate is not None:
            ctx.decide(
                "feedback",
                "next-candidate",
                chosen.chosen_by,
                candidate=candidate.name,
                attempt=number,
                replayed=True,
            )
            return plan(candidate, chosen.chosen_by)
    imagine = ctx.config.imagine.config
    prompts = ctx.config.imagine.prompts
    vlm = ctx.backends.vlm
    navigation = pool.navigation_text
    if len(remaining) == 1:  # nothing to compare: no call
        index, reason = 0, "the only valid candidate not yet rejected"
    else:
        videos = [c.video for c in remaining if c.video is not None]
        reply = asyncio.run(request_selection(vlm, prompts, navigation, videos, imagine))
        index, reason = int(reply.value.best), str(reply.value.reason)
    candidate = remaining[index]
    chosen_by = f"VLM reselection among {len(remaining)} remaining valid candidate(s): {reason}"
    duration = float(candidate.duration_s or imagine.duration_s)
    assert candidate.video is not None
    modes = asyncio.run(request_modes(vlm, prompts, navigation, candidate.video, duration, imagine))
    folder.mkdir(parents=True, exist_ok=True)
    simulated = is_simulated("vlm", vlm.name)
    write_reselection(
        selection_file,
        Reselection(
            candidate.round,
            candidate.candidate,
            candidate.name,
            ctx.run.relative(candidate.video),
            reason,
            chosen_by,
            ctx.run.relative(pool.folder),
        ),
        simulated=simulated,
    )
    artifacts.write_modes(folder, modes.value, duration, simulated=simulated)
    ctx.decide("feedback", "next-candidate", chosen_by, candidate=candidate.name, attempt=number)
    return plan(candidate, chosen_by)


# --------------------------------------------------------------------------- one attempt


def _prepared_measured(ctx: RunContext, obs: Observation) -> Callable[[], MeasuredCloud]:
    """The observation's measured cloud prepared for calibration on first use, then reused by
    every candidate (its KD-tree, window and statistics are the same for all)."""
    from tadreamer.calibration import prepare_measured

    @functools.cache
    def measured() -> MeasuredCloud:
        return prepare_measured(obs.measured_in_start(), calibration_options(ctx))

    return measured


def _run_attempt(
    ctx: RunContext, obs: Observation, plan: AttemptPlan, measured: Callable[[], MeasuredCloud]
) -> tuple[Attempt, TrajectoryDocument | None]:
    """Reconstruct, calibrate and (if grounded) plan one candidate: its record, and the plan's
    document when it was accepted."""
    from tadreamer.planning import PlanningInfeasibleError

    name, number = plan.candidate, plan.number
    run_reconstruct(ctx, ctx.root / plan.video, ctx.root / plan.modes, name)
    calib = run_calibrate(ctx, ctx.root / "reconstruct", obs, measured)
    calib_folder = ctx.root / "calibrate"
    grounding = calib.grounding
    if grounding is None:
        raise InputFileError(calib_folder / "metrics.json", "records no grounding verdict")
    basis = _basis(ctx, plan, obs)
    if not grounding.usable and not (plan.tolerate_doubts and grounding.doubtful):
        why = (*grounding.reasons, *grounding.doubts)
        ctx.decide("calibrate", "rejected", "; ".join(why), candidate=name, attempt=number)
        archived = _archive(ctx, number, ("reconstruct", "calibrate"))
        rejected = Attempt(
            plan, Verdict.REJECTED, why, "calibrate", basis, doubtful=grounding.doubtful, **archived
        )
        return rejected, None
    if not grounding.usable:
        doubts = "; ".join(grounding.doubts)
        ctx.decide("calibrate", "accepted-with-doubts", doubts, candidate=name, attempt=number)
    try:
        document = run_plan(ctx, calib_folder, obs, plan.plan_modes)
    except PlanningInfeasibleError as exc:
        leg = BlockedLeg(exc.segment, exc.mode.value, exc.first_waypoint, exc.last_waypoint, exc.reason)
        plan_basis = ctx.run.input_hashes(*plan_inputs(ctx, calib_folder, obs.folder, plan.plan_modes))
        ctx.decide("plan", "plan-infeasible", str(exc), candidate=name, attempt=number, leg=leg.to_dict())
        # another candidate follows: make room for it
        archived = (
            _archive(ctx, number, ("reconstruct", "calibrate", "plan")) if ctx.config.feedback.enabled else {}
        )
        blocked = Attempt(
            plan,
            Verdict.PLAN_INFEASIBLE,
            (str(exc),),
            "plan",
            {**basis, "plan": plan_basis},
            leg=leg,
            **archived,
        )
        return blocked, None
    ctx.decide("feedback", "accepted", f"{name} calibrated and planned", candidate=name, attempt=number)
    accepted = Attempt(plan, Verdict.ACCEPTED, (*grounding.doubts, *grounding.notes), "plan", basis)
    return accepted, document


def _basis(ctx: RunContext, plan: AttemptPlan, obs: Observation) -> dict[str, Any]:
    """The hashes of the attempt's reconstruct and calibrate inputs (what a resume compares)."""
    recon_files, recon_options = reconstruct_inputs(ctx, ctx.root / plan.video, ctx.root / plan.modes)
    calib_files, calib_options = calibrate_inputs(ctx, ctx.root / "reconstruct", obs.folder)
    return {
        "reconstruct": ctx.run.input_hashes(recon_files, recon_options),
        "calibrate": ctx.run.input_hashes(calib_files, calib_options),
    }


def _archive(ctx: RunContext, number: int, stages: tuple[str, ...]) -> dict[str, Any]:
    """Move the attempt's stage folders to feedback/attempt-K/ and their manifest entries with
    them; where they went, the entries and the archived files' hashes."""
    target = ctx.root / "feedback" / f"attempt-{number}"
    target.mkdir(parents=True, exist_ok=True)
    entries = {}
    files: dict[str, str] = {}
    for stage in stages:
        entry = ctx.run.pop_stage(stage)
        if entry is not None:
            entries[stage] = entry
        source = ctx.root / stage
        if source.exists():
            dest = target / stage
            if dest.exists():
                shutil.rmtree(dest)
            os.replace(source, dest)
            for f in visible_files(dest):
                files[ctx.run.relative(f)] = hash_path(f)
    ctx.run.save()
    return {"archive": ctx.run.relative(target), "stages": entries, "files": files}


# --------------------------------------------------------------------------- resume


def _replayable(ctx: RunContext, previous: Attempt, plan: AttemptPlan, obs: Observation) -> bool:
    """True when an archived attempt's inputs hash as they do now and its files are intact."""
    if previous.verdict not in (Verdict.REJECTED, Verdict.PLAN_INFEASIBLE):
        return False
    if previous.candidate != plan.candidate:
        return False
    _check_intact(ctx, previous.files)
    archive = ctx.root / str(previous.archive or "")
    basis = previous.basis
    now_recon = ctx.run.input_hashes(*reconstruct_inputs(ctx, ctx.root / plan.video, ctx.root / plan.modes))
    if basis.get("reconstruct") != now_recon or not (archive / "reconstruct").is_dir():
        return False
    now_calib = ctx.run.input_hashes(*calibrate_inputs(ctx, archive / "reconstruct", obs.folder))
    if basis.get("calibrate") != now_calib:
        return False
    if previous.verdict is Verdict.PLAN_INFEASIBLE:
        modes = previous.plan.plan_modes
        now_plan = ctx.run.input_hashes(*plan_inputs(ctx, archive / "calibrate", obs.folder, modes))
        if basis.get("plan") != now_plan:
            return False
    return True


def _decide_replayed(ctx: RunContext, previous: Attempt) -> None:
    extra = {} if previous.leg is None else {"leg": previous.leg.to_dict()}
    ctx.decide(
        previous.stage,
        previous.verdict.value,
        "; ".join(previous.reasons),
        candidate=previous.candidate,
        attempt=previous.number,
        **extra,
        replayed=True,
    )


def _check_intact(ctx: RunContext, files: Mapping[str, str]) -> None:
    for rel, digest in files.items():
        path = ctx.root / rel
        if path.exists() and hash_path(path) != digest:
            raise InputFileError(
                path,
                "changed since this run's geometric feedback wrote it; move it out of the run folder "
                "to resume",
            )


def _discard(ctx: RunContext, records: Sequence[Attempt]) -> None:
    """Remove the archives of attempts that will be computed again (after checking them)."""
    for record in records:
        _check_intact(ctx, record.files)
        for rel in record.files:
            (ctx.root / rel).unlink(missing_ok=True)
        if record.archive and (ctx.root / record.archive).is_dir():
            shutil.rmtree(ctx.root / record.archive)


# --------------------------------------------------------------------------- corrective rounds


def _corrective_round(
    ctx: RunContext, obs: Observation, number: int, tried: Sequence[str]
) -> tuple[ImagineFolder, dict[str, Any]] | None:
    """One more imagine run with the geometric fix in P_gen and a seed of its own, and its ledger
    entry; None when the budget is spent or the round selects nothing (said in the decisions)."""
    from tadreamer.imagine.errors import ImagineError

    base = ctx.config.imagine.config
    spent = sum(
        _generations(ctx, s) for s in ["imagine", *(f"feedback/imagine-{k}" for k in range(1, number))]
    )
    budget = None if base.budget_videos is None else base.budget_videos - spent
    if budget is not None and budget < 1:
        ctx.decide("feedback", "no-corrective-round", f"the budget of {base.budget_videos} videos is spent")
        return None
    config = base.replace(seed=base.seed + number, budget_videos=budget, max_rounds=base.max_rounds)
    prompts = replace_prompts(ctx.config.imagine.prompts, f"{ctx.config.imagine.prompts.gen} {GEOMETRIC_FIX}")
    reason = f"every valid candidate was rejected ({', '.join(tried)}); generation prompt + '{GEOMETRIC_FIX}'"
    ctx.decide("feedback", "corrective-round", reason, round=number, seed=config.seed)
    folder = ctx.root / "feedback" / f"imagine-{number}"
    try:
        pool = run_imagine(
            ctx,
            obs,
            stage=f"feedback/imagine-{number}",
            folder=folder,
            config=config,
            prompts=prompts,
            extra={"corrective_round": number},
        )
    except ImagineError as exc:
        ctx.decide("feedback", "corrective-round-failed", str(exc), round=number)
        return None
    return pool, {"round": number, "folder": ctx.run.relative(folder), "seed": config.seed, "reason": reason}


def _generations(ctx: RunContext, stage: str) -> int:
    record = ctx.run.stage_record(stage)
    spend = record.info.get("spend", {}) if record is not None else {}
    return int(spend.get("generations", 0)) if isinstance(spend, dict) else 0
