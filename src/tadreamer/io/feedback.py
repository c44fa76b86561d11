"""The geometric feedback's records and their file forms: the verdict on one calibrated video
(:class:`Grounding`, ``calibrate/metrics.json`` ``grounding``) and the attempts (``run.json``
``feedback.attempts``).

An attempt is one candidate video reconstructed, calibrated and (when grounded) planned. What was
tried (:class:`AttemptPlan`: the candidate, how it was chosen, the planner's mode policy) and how
it ended (:class:`Attempt`: a :class:`Verdict`, its reasons, the hashes of its inputs, where its
folders were archived) are frozen records; decisions read their fields (``verdict``,
``fallback``, ``doubtful``), never their text. :func:`attempt_to_dict` / :func:`attempt_from_dict`
are the one dict form, flat as ``run.json`` has always held it (``fallback`` added).
:class:`Reselection` is the VLM's choice of the next candidate (``feedback/attempt-K/selection.json``).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path
from types import MappingProxyType
from typing import Any

from tadreamer.errors import InputFileError, ValidationError
from tadreamer.io.atomic import read_json, write_json_atomic

__all__ = [
    "Attempt",
    "AttemptPlan",
    "BlockedLeg",
    "Fallback",
    "Grounding",
    "Reselection",
    "Verdict",
    "attempt_from_dict",
    "attempt_to_dict",
    "read_reselection",
    "write_reselection",
]


@dataclass(frozen=True)
class Grounding:
    """The verdict on one calibrated video: ``usable`` or not; the ``reasons`` that void it (no
    other candidate can make them acceptable); the ``doubts`` (an unobservable scale axis the route
    needs: the axis keeps its stage-1 value; another candidate of the same scene may observe it,
    so a video with doubts gives way to one without, but the last valid candidate is taken with
    them, said so); the ``notes`` (warnings that only qualify it)."""

    usable: bool
    reasons: tuple[str, ...] = ()
    notes: tuple[str, ...] = ()
    doubts: tuple[str, ...] = ()

    @property
    def doubtful(self) -> bool:
        """Only doubts stand against it (no reason voids it)."""
        return not self.usable and not self.reasons and bool(self.doubts)

    def to_dict(self) -> dict[str, Any]:
        return {
            "usable": self.usable,
            "reasons": list(self.reasons),
            "doubts": list(self.doubts),
            "notes": list(self.notes),
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Grounding:
        return cls(
            bool(data["usable"]),
            tuple(data.get("reasons", ())),
            tuple(data.get("notes", ())),
            tuple(data.get("doubts", ())),
        )


class Verdict(str, Enum):
    """How an attempt ended (the JSON holds the value string)."""

    ACCEPTED = "accepted"  # grounded by calibration and planned
    REJECTED = "rejected"  # calibration says the video's geometry cannot be grounded
    PLAN_INFEASIBLE = "plan-infeasible"  # grounded, but a leg of its route cannot be planned


class Fallback(str, Enum):
    """A candidate tried again as a last resort: with its doubts accepted, or with mode repair."""

    DOUBTFUL = "doubtful"
    REPAIR = "repair"


@dataclass(frozen=True)
class BlockedLeg:
    """The leg the planner could not plan (``PlanningInfeasibleError``'s fields)."""

    segment: int
    mode: str
    first_waypoint: int
    last_waypoint: int
    reason: str

    def to_dict(self) -> dict[str, Any]:
        return {
            "segment": self.segment,
            "mode": self.mode,
            "first_waypoint": self.first_waypoint,
            "last_waypoint": self.last_waypoint,
            "reason": self.reason,
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> BlockedLeg:
        return cls(
            int(data["segment"]),
            str(data["mode"]),
            int(data["first_waypoint"]),
            int(data["last_waypoint"]),
            str(data["reason"]),
        )


def _frozen(mapping: Mapping[str, Any]) -> Mapping[str, Any]:
    return MappingProxyType(dict(mapping))


@dataclass(frozen=True)
class AttemptPlan:
    """What an attempt tries: ``candidate`` (its name, e.g. ``round-1/candidate-2``), its ``video``
    and ``modes`` files (relative to the run folder), why it was chosen (``chosen_by``, for
    people), the planner's mode policy ``plan_modes``, whether doubts are tolerated, which
    :class:`Fallback` it is (None for a fresh candidate) and, when the feedback asked the VLM
    to choose it, the files of that choice and the hash they were made from."""

    number: int
    candidate: str
    video: str
    modes: str
    chosen_by: str
    plan_modes: str = "strict"
    tolerate_doubts: bool = False
    fallback: Fallback | None = None
    selection_file: str | None = None
    selection_basis: str | None = None
    selection_files: Mapping[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "selection_files", _frozen(self.selection_files))
        if self.fallback is not None:
            object.__setattr__(self, "fallback", Fallback(self.fallback))


@dataclass(frozen=True)
class Attempt:
    """One finished attempt: its :class:`AttemptPlan`, the :class:`Verdict`, the ``reasons``
    (reject: what voids or doubts it; accept: its doubts and notes), the ``stage`` that decided,
    ``doubtful`` (rejected for doubts alone: a fallback may take it), the blocked ``leg`` of a
    plan-infeasible one, the hashes of its inputs per stage (``basis``, for resume) and, when its
    folders were archived, where (``archive``), their manifest entries and their files' hashes."""

    plan: AttemptPlan
    verdict: Verdict
    reasons: tuple[str, ...]
    stage: str
    basis: Mapping[str, Any]
    doubtful: bool = False
    leg: BlockedLeg | None = None
    archive: str | None = None
    stages: Mapping[str, Any] = field(default_factory=dict)
    files: Mapping[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "verdict", Verdict(self.verdict))
        object.__setattr__(self, "reasons", tuple(self.reasons))
        for name in ("basis", "stages", "files"):
            object.__setattr__(self, name, _frozen(getattr(self, name)))

    @property
    def number(self) -> int:
        return self.plan.number

    @property
    def candidate(self) -> str:
        return self.plan.candidate


def attempt_to_dict(attempt: Attempt) -> dict[str, Any]:
    """The ``run.json`` form of an attempt (plain values)."""
    p = attempt.plan
    return {
        "attempt": p.number,
        "candidate": p.candidate,
        "video": p.video,
        "modes": p.modes,
        "chosen_by": p.chosen_by,
        "fallback": None if p.fallback is None else p.fallback.value,
        "plan_modes": p.plan_modes,
        "tolerated_doubts": p.tolerate_doubts,
        "selection_file": p.selection_file,
        "selection_basis": p.selection_basis,
        "selection_files": dict(p.selection_files),
        "basis": _plain(attempt.basis),
        "verdict": attempt.verdict.value,
        "reasons": list(attempt.reasons),
        "stage": attempt.stage,
        "doubtful": attempt.doubtful,
        "leg": None if attempt.leg is None else attempt.leg.to_dict(),
        "archive": attempt.archive,
        "stages": _plain(attempt.stages),
        "files": dict(attempt.files),
    }


def attempt_from_dict(data: Mapping[str, Any]) -> Attempt:
    """Read back :func:`attempt_to_dict`'s output; raises ValidationError on a missing key or an
    unknown verdict (keys added later default, so older run folders still resume)."""
    try:
        fallback = data.get("fallback")
        plan = AttemptPlan(
            number=int(data["attempt"]),
            candidate=str(data["candidate"]),
            video=str(data["video"]),
            modes=str(data["modes"]),
            chosen_by=str(data.get("chosen_by", "")),
            plan_modes=str(data.get("plan_modes", "strict")),
            tolerate_doubts=bool(data.get("tolerated_doubts", False)),
            fallback=None if fallback is None else Fallback(fallback),
            selection_file=data.get("selection_file"),
            selection_basis=data.get("selection_basis"),
            selection_files=dict(data.get("selection_files") or {}),
        )
        leg = data.get("leg")
        return Attempt(
            plan=plan,
            verdict=Verdict(data["verdict"]),
            reasons=tuple(str(r) for r in data.get("reasons", ())),
            stage=str(data.get("stage", "feedback")),
            basis=dict(data.get("basis") or {}),
            doubtful=bool(data.get("doubtful", False)),
            leg=None if leg is None else BlockedLeg.from_dict(leg),
            archive=data.get("archive"),
            stages=dict(data.get("stages") or {}),
            files=dict(data.get("files") or {}),
        )
    except KeyError as exc:
        raise ValidationError(f"a feedback attempt lacks the key {exc.args[0]!r}") from None
    except (TypeError, ValueError) as exc:
        raise ValidationError(f"a feedback attempt is malformed: {exc}") from None


def _plain(value: Any) -> Any:
    """Mappings (frozen or not) as dicts, all the way down."""
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value


@dataclass(frozen=True)
class Reselection:
    """The VLM's choice of the next candidate after a rejection: the candidate (``round``,
    ``candidate``, ``candidate_name``, ``video`` relative to the run folder), the VLM's ``reason``,
    the ``chosen_by`` line the decisions show, and the imagine folder it was chosen from."""

    round: int
    candidate: int
    candidate_name: str
    video: str
    reason: str
    chosen_by: str
    source: str

    def to_dict(self) -> dict[str, Any]:
        return {
            "round": self.round,
            "candidate": self.candidate,
            "candidate_name": self.candidate_name,
            "video": self.video,
            "reason": self.reason,
            "chosen_by": self.chosen_by,
            "from": self.source,
        }


def write_reselection(path: Path, selection: Reselection, *, simulated: bool = False) -> Path:
    """The reselection's file; ``simulated``: a sim VLM chose (labelled ``"source": "sim"``)."""
    data = selection.to_dict()
    return write_json_atomic(path, {"source": "sim", **data} if simulated else data)


def read_reselection(path: Path) -> Reselection:
    """Read back :func:`write_reselection`; errors name the file."""
    data = read_json(path)
    try:
        return Reselection(
            int(data["round"]),
            int(data["candidate"]),
            str(data["candidate_name"]),
            str(data["video"]),
            str(data["reason"]),
            str(data["chosen_by"]),
            str(data["from"]),
        )
    except KeyError as exc:
        raise InputFileError(path, f"lacks the key {exc.args[0]!r}") from None
    except (TypeError, ValueError) as exc:
        raise InputFileError(path, f"is malformed: {exc}") from None
