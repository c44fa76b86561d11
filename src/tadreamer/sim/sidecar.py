"""The simulation sidecar: what a sim-rendered candidate MP4 was made from, in a JSON beside it.

The sim video backend renders a candidate with :func:`render_candidate` (MP4 + sidecar); the sim
reconstruction backend reads the sidecar back (:func:`read_sidecar`) and re-creates the very same
:class:`~tadreamer.sim.imagination.Imagination` (:func:`simulate_from_spec`): same scenario, seed,
distortion, failures and clip settings, so its reconstruction is bit-identical to the one the
render produced. A video without a sidecar is not a simulated one, and the sim reconstruction
backend refuses it rather than guessing.

File: ``<video stem>.sim.json`` beside the video, written atomically *after* the video, with the
video's SHA-256 so a replaced or re-encoded video is detected::

    {"source": "sim", "format": 1, "video": "candidate-0.mp4", "video_sha256": "…",
     "spec": {"scenario": "kfc", "seed": 3, "failures": [{"kind": "scene-cut", "onset_s": null}],
              "distortion": "default" | {DistortionConfig fields}, "config": {ImaginationConfig fields},
              "start_pose": [16 values]}}   # only when rendered from a pose other than the start

A ``start_pose`` (T_start_body, row-major: the body pose relative to the scenario's start pose)
renders the candidate from there: the rest of the scenario's true route from that pose
(:func:`tadreamer.sim.rebase.rebase_scenario`).
"""

from __future__ import annotations

import hashlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from tadreamer.errors import InputFileError, ValidationError
from tadreamer.io.atomic import read_json, write_json_atomic
from tadreamer.sim.distortion import DistortionConfig, distortion_preset
from tadreamer.sim.imagination import (
    Failure,
    Imagination,
    ImaginationConfig,
    parse_failure,
    simulate_candidate,
)
from tadreamer.sim.rebase import rebase_scenario
from tadreamer.sim.scenarios import Scenario, get_scenario

__all__ = [
    "SIDECAR_FORMAT",
    "SIDECAR_SUFFIX",
    "CandidateSpec",
    "read_sidecar",
    "render_candidate",
    "sidecar_path",
    "simulate_from_spec",
    "write_sidecar",
]

SIDECAR_SUFFIX = ".sim.json"
SIDECAR_FORMAT = 1


@dataclass(frozen=True)
class CandidateSpec:
    """Everything :func:`~tadreamer.sim.imagination.simulate_candidate` needs, serialisable.

    ``failures``: ``(kind, onset_s | None)`` pairs as given (None: the kind's default onset);
    ``distortion``: a preset name (:data:`~tadreamer.sim.distortion.DISTORTION_PRESETS`) or a
    :class:`~tadreamer.sim.distortion.DistortionConfig` to draw the realisation from (seeded by
    ``seed``); ``config``: the clip settings; ``start_pose``: the body pose to render from
    relative to the scenario's start (16 values, row-major T_start_body), None for the start.
    ``source`` is always ``"sim"``.
    """

    scenario: str
    seed: int = 0
    failures: tuple[tuple[Failure, float | None], ...] = ()
    distortion: str | DistortionConfig = "default"
    config: ImaginationConfig = field(default_factory=ImaginationConfig)
    source: str = "sim"
    start_pose: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        get_scenario(self.scenario)  # unknown names list the valid ones
        if isinstance(self.seed, bool) or int(self.seed) != self.seed:
            raise ValidationError(f"candidate seed must be an integer, got {self.seed!r}")
        object.__setattr__(self, "seed", int(self.seed))
        object.__setattr__(self, "failures", _normalise_failures(self.failures))
        if isinstance(self.distortion, str):
            distortion_preset(self.distortion)  # validates the name
        elif not isinstance(self.distortion, DistortionConfig):
            raise ValidationError(
                "candidate distortion must be a preset name or a DistortionConfig, "
                f"got {type(self.distortion).__name__}"
            )
        if self.source != "sim":
            raise ValidationError(f"a simulation sidecar's source is 'sim', got {self.source!r}")
        if self.start_pose is not None:
            pose = np.asarray(self.start_pose, dtype=np.float64).reshape(-1)
            if pose.shape != (16,) or not np.all(np.isfinite(pose)):
                raise ValidationError("candidate start_pose must be 16 finite values (a row-major 4×4)")
            object.__setattr__(self, "start_pose", tuple(float(v) for v in pose))

    def scenario_object(self) -> Scenario:
        """The scenario the candidate is rendered in: from ``start_pose`` when it has one."""
        scenario = get_scenario(self.scenario)
        if self.start_pose is None:
            return scenario
        T_start_body = np.asarray(self.start_pose, dtype=np.float64).reshape(4, 4)
        return rebase_scenario(scenario, scenario.T_world_start @ T_start_body)

    @property
    def distortion_config(self) -> DistortionConfig:
        d = self.distortion
        return distortion_preset(d) if isinstance(d, str) else d

    def to_dict(self) -> dict[str, Any]:
        d = self.distortion
        out = {
            "scenario": self.scenario,
            "seed": self.seed,
            "failures": [{"kind": k.value, "onset_s": onset} for k, onset in self.failures],
            "distortion": d if isinstance(d, str) else d.to_dict(),
            "config": self.config.to_dict(),
        }
        if self.start_pose is not None:
            out["start_pose"] = list(self.start_pose)
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> CandidateSpec:
        """Inverse of :meth:`to_dict`; bad values raise ValidationError naming the field."""
        if not isinstance(data, Mapping):
            raise ValidationError("candidate spec must be a JSON object")
        unknown = set(data) - {"scenario", "seed", "failures", "distortion", "config", "start_pose"}
        if unknown:
            raise ValidationError(f"candidate spec has unknown fields: {', '.join(sorted(unknown))}")
        if "scenario" not in data:
            raise ValidationError("candidate spec is missing the field 'scenario'")
        failures = []
        for i, f in enumerate(data.get("failures", [])):
            if not isinstance(f, Mapping) or "kind" not in f:
                raise ValidationError(f"candidate spec failures[{i}] must be an object with a 'kind'")
            failures.append((parse_failure(str(f["kind"])), f.get("onset_s")))
        raw = data.get("distortion", "default")
        distortion: str | DistortionConfig
        if isinstance(raw, str):
            distortion = raw
        elif isinstance(raw, Mapping):
            distortion = _distortion_config_from_dict(raw)
        else:
            raise ValidationError("candidate spec 'distortion' must be a preset name or an object")
        config = ImaginationConfig.from_dict(data.get("config", {}))
        pose = data.get("start_pose")
        if pose is not None and not isinstance(pose, list):
            raise ValidationError("candidate spec 'start_pose' must be a list of 16 numbers")
        return cls(
            str(data["scenario"]), data.get("seed", 0), tuple(failures), distortion, config,
            start_pose=None if pose is None else tuple(pose),
        )  # fmt: skip


def simulate_from_spec(
    spec: CandidateSpec, *, video_path: str | Path | None = None, render_video: bool = False
) -> Imagination:
    """Re-create the candidate ``spec`` describes (deterministic: bit-identical on every call)."""
    failures = [kind if onset is None else (kind, onset) for kind, onset in spec.failures]
    return simulate_candidate(
        spec.scenario_object(),
        seed=spec.seed,
        distortion=spec.distortion_config,
        failures=failures,
        config=spec.config,
        render_video=render_video,
        video_path=video_path,
    )


def render_candidate(spec: CandidateSpec, video_path: str | Path) -> Imagination:
    """Render the candidate's MP4 at ``video_path`` and its sidecar beside it (in that order)."""
    imagination = simulate_from_spec(spec, video_path=video_path)
    write_sidecar(video_path, spec)
    return imagination


def sidecar_path(video_path: str | Path) -> Path:
    """``<video stem>.sim.json`` in the video's folder."""
    p = Path(video_path)
    return p.with_name(p.stem + SIDECAR_SUFFIX)


def write_sidecar(video_path: str | Path, spec: CandidateSpec) -> Path:
    """Write ``spec`` beside the (already written) video, with the video's SHA-256; atomic."""
    video = Path(video_path)
    if not video.is_file():
        raise InputFileError(video, "write the video before its simulation sidecar (file not found)")
    data = {
        "source": "sim",
        "format": SIDECAR_FORMAT,
        "video": video.name,
        "video_sha256": _sha256(video),
        "spec": spec.to_dict(),
    }
    return write_json_atomic(sidecar_path(video), data)


def read_sidecar(video_path: str | Path) -> CandidateSpec:
    """The spec a sim-rendered video was made from.

    Raises InputFileError naming the video when it has no sidecar (not a simulated video), and
    naming the sidecar when it is unreadable, of another format, or describes different bytes.
    """
    video = Path(video_path)
    side = sidecar_path(video)
    if not video.is_file():
        raise InputFileError(video, "file not found")
    if not side.is_file():
        raise InputFileError(
            video,
            f"no simulation sidecar {side.name} beside it: the sim reconstruction backend reads only "
            "videos rendered by the sim video backend (use --backend da3 or navdreamer for a real video)",
        )
    data = read_json(side)
    if not isinstance(data, dict) or data.get("source") != "sim":
        raise InputFileError(side, 'not a simulation sidecar (no "source": "sim")')
    if data.get("format") != SIDECAR_FORMAT:
        found = data.get("format")
        raise InputFileError(side, f"sidecar format {found!r}; this version reads {SIDECAR_FORMAT}")
    if data.get("video_sha256") != _sha256(video):
        raise InputFileError(side, f"describes another video than {video.name} (SHA-256 differs)")
    try:
        return CandidateSpec.from_dict(data.get("spec", {}))
    except ValidationError as exc:
        raise InputFileError(side, str(exc)) from None


def _normalise_failures(failures: Sequence[Any]) -> tuple[tuple[Failure, float | None], ...]:
    out = []
    for f in failures:
        kind, onset = f if isinstance(f, tuple | list) else (f, None)
        out.append((parse_failure(kind), None if onset is None else float(onset)))
    return tuple(out)


def _distortion_config_from_dict(data: Mapping[str, Any]) -> DistortionConfig:
    known = set(DistortionConfig.__dataclass_fields__)
    unknown = set(data) - known
    if unknown:
        raise ValidationError(f"distortion config has unknown fields: {', '.join(sorted(unknown))}")
    values = {k: tuple(v) if isinstance(v, list) else v for k, v in data.items()}
    try:
        return DistortionConfig(**values)
    except TypeError as exc:
        raise ValidationError(f"distortion config: {exc}") from None


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()
