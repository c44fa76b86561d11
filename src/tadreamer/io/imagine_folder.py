"""A finished imagine folder read back as one frozen record (``imagine/`` of a run, or a corrective
round's ``feedback/imagine-C/``).

The imagine loop writes the folder as it goes (:mod:`tadreamer.imagine.artifacts`: a crash keeps
every finished candidate); this is its reader for the stages after it: ``imagine.json`` (the
record: status, navigation prompt, rounds with their candidates), ``selection.json``,
``modes.json`` and each ``round-R/candidate-J.json`` (its duration).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any

from tadreamer.errors import InputFileError
from tadreamer.io.atomic import read_json

__all__ = ["ImagineCandidate", "ImagineFolder", "ImagineSelection", "read_imagine"]


@dataclass(frozen=True)
class ImagineCandidate:
    """One candidate as the later stages see it: ``round`` and ``candidate`` index, its ``name``
    (``round-R/candidate-J``, prefixed with a corrective round's folder), the ``video`` (None when
    generation failed), the judge's ``valid`` and ``violations``, its ``seed`` and ``duration_s``."""

    round: int
    candidate: int
    name: str
    video: Path | None
    valid: bool
    violations: tuple[str, ...] = ()
    seed: int | None = None
    duration_s: float | None = None

    @property
    def usable(self) -> bool:
        """Valid and with a video: a candidate the feedback may try."""
        return self.valid and self.video is not None


@dataclass(frozen=True)
class ImagineSelection:
    """The loop's selected video: its round, candidate index, video (relative to the folder) and
    the VLM's reason."""

    round: int
    candidate: int
    video: str
    reason: str


@dataclass(frozen=True, eq=False)
class ImagineFolder:
    """A finished imagine folder: the navigation prompt's three parts, the number of rounds, the
    selection, the mode timeline (``modes.json``'s object) and every candidate."""

    folder: Path
    route: str
    mode: str
    stop: str
    rounds: int
    selection: ImagineSelection
    modes: Mapping[str, Any]
    candidates: tuple[ImagineCandidate, ...]
    modes_file: Path = field(init=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "modes", MappingProxyType(dict(self.modes)))
        object.__setattr__(self, "modes_file", self.folder / "modes.json")

    @property
    def navigation_text(self) -> str:
        """The navigation prompt as the judges see it."""
        return f"Route: {self.route} Mode: {self.mode} Stop: {self.stop}"

    def candidate(self, round_: int, index: int) -> ImagineCandidate:
        for c in self.candidates:
            if c.round == round_ and c.candidate == index:
                return c
        raise InputFileError(self.folder, f"has no round-{round_}/candidate-{index}")

    @property
    def selected(self) -> ImagineCandidate:
        return self.candidate(self.selection.round, self.selection.candidate)

    @property
    def usable(self) -> tuple[ImagineCandidate, ...]:
        """The candidates the feedback may try (valid, with a video), in order."""
        return tuple(c for c in self.candidates if c.usable)


def read_imagine(folder: Path) -> ImagineFolder:
    """The imagine folder's record, selection, modes and candidates; errors name the file."""
    path = folder / "imagine.json"
    record = read_json(path)
    if not isinstance(record, dict) or record.get("status") != "ok":
        status = record.get("status") if isinstance(record, dict) else None
        raise InputFileError(path, f"records no finished imagine run (status {status!r})")
    selection_path = folder / "selection.json"
    selection = read_json(selection_path)
    modes = read_json(folder / "modes.json")
    prefix = "" if folder.name == "imagine" else f"{folder.name}/"  # corrective rounds: imagine-C/…
    try:
        candidates = []
        for r in record.get("rounds", []):
            for c in r.get("candidates", []):
                meta_path = folder / f"round-{r['round']}" / f"candidate-{c['candidate']}.json"
                meta = read_json(meta_path) if meta_path.is_file() else {}
                duration = meta.get("duration_s")
                candidates.append(
                    ImagineCandidate(
                        round=int(r["round"]),
                        candidate=int(c["candidate"]),
                        name=f"{prefix}round-{r['round']}/candidate-{c['candidate']}",
                        video=None if c.get("video") is None else folder / str(c["video"]),
                        valid=bool(c.get("valid")),
                        violations=tuple(str(v) for v in c.get("violations", [])),
                        seed=c.get("seed"),
                        duration_s=None if duration is None else float(duration),
                    )
                )
        nav = record.get("navigation") or {}
        rounds = len(record.get("rounds", []))
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        raise InputFileError(path, f"is malformed: {exc}") from None
    try:
        chosen = ImagineSelection(
            int(selection["round"]),
            int(selection["candidate"]),
            str(selection["video"]),
            str(selection.get("reason", "")),
        )
    except (KeyError, TypeError, ValueError) as exc:
        raise InputFileError(selection_path, f"is not a selection: {exc}") from None
    if not isinstance(modes, dict):
        raise InputFileError(folder / "modes.json", "must be a JSON object")
    return ImagineFolder(
        folder,
        str(nav.get("route", "")),
        str(nav.get("mode", "")),
        str(nav.get("stop", "")),
        rounds,
        chosen,
        modes,
        tuple(candidates),
    )
