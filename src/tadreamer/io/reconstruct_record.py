"""``reconstruct/reconstruct.json``: what the reconstruct stage made of one candidate video, as a
frozen record with one writer and one reader (the stage's other files, ``imagined.ply``,
``waypoints.json``, ``frames.npz``, ``hfov.json``, have theirs in :mod:`tadreamer.reconstruct`)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any

from tadreamer.errors import InputFileError
from tadreamer.io.atomic import read_json, write_json_atomic

__all__ = ["RECONSTRUCT_FILE", "ReconstructRecord", "read_reconstruct_record", "write_reconstruct_record"]

RECONSTRUCT_FILE = "reconstruct.json"


@dataclass(frozen=True)
class ReconstructRecord:
    """The ``candidate`` reconstructed, its ``video`` and ``modes`` files (relative to the run
    folder), the ``backend`` and its ``source`` label ("sim" for simulation), the counts of
    ``frames`` and fused ``points``, the first frame's ``hfov_deg``, the waypoints' mode sequence
    and the stage's ``timing`` (s)."""

    candidate: str
    video: str
    modes: str
    backend: str
    source: str
    frames: int
    points: int
    hfov_deg: float
    modes_sequence: tuple[str, ...]
    timing: Mapping[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "modes_sequence", tuple(self.modes_sequence))
        object.__setattr__(self, "timing", MappingProxyType({k: float(v) for k, v in self.timing.items()}))

    def to_dict(self) -> dict[str, Any]:
        return {
            "candidate": self.candidate,
            "video": self.video,
            "modes": self.modes,
            "backend": self.backend,
            "source": self.source,
            "frames": self.frames,
            "points": self.points,
            "hfov_deg": self.hfov_deg,
            "modes_sequence": list(self.modes_sequence),
            "timing": dict(self.timing),
        }


def write_reconstruct_record(folder: str | Path, record: ReconstructRecord) -> Path:
    return write_json_atomic(Path(folder) / RECONSTRUCT_FILE, record.to_dict())


def read_reconstruct_record(folder: str | Path) -> ReconstructRecord:
    """Read back :func:`write_reconstruct_record`; errors name the file and the key."""
    path = Path(folder) / RECONSTRUCT_FILE
    data = read_json(path)
    try:
        return ReconstructRecord(
            candidate=str(data["candidate"]),
            video=str(data["video"]),
            modes=str(data["modes"]),
            backend=str(data["backend"]),
            source=str(data["source"]),
            frames=int(data["frames"]),
            points=int(data["points"]),
            hfov_deg=float(data["hfov_deg"]),
            modes_sequence=tuple(str(m) for m in data["modes_sequence"]),
            timing=dict(data.get("timing") or {}),
        )
    except KeyError as exc:
        raise InputFileError(path, f"lacks the key {exc.args[0]!r}") from None
    except (TypeError, ValueError, AttributeError) as exc:
        raise InputFileError(path, f"is malformed: {exc}") from None
