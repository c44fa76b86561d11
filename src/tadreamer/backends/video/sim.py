"""``sim`` video backend: candidates rendered by the simulator, with failures injected at the
rates of the paper's Table I. A simulation, never a model's output.

Each request renders one candidate of a built-in scenario (:mod:`tadreamer.sim.scenarios`) through
:func:`tadreamer.sim.sidecar.render_candidate`: the MP4, and beside it ``<stem>.sim.json`` with
everything needed to re-create the candidate (for the sim reconstruction backend) and its
ground-truth failures (for the sim judge). The first frame's pixels are not used: the simulator
renders its scenario's own view, from the scenario's start, or from the request's ``first_pose``
when it has one (a mission re-imagining mid-route: that pose relative to the mission's first
frame, put at the scenario's start; the rest of the true route from there, in the scenario's
static scene; the sidecar records the pose).

**Failure model (a simulation of prompt adherence, not a measurement).** A candidate gets at
most one injected failure. Under the default prompts it fails with probability ``1 - usable``,
the share of usable first-round videos in the paper's Table I (slope 4/5, grassland 2/5, kfc
0/5, notice 5/5, red-box-1 2/5, red-box-2 0/5, square 2/5), and the failure's kind is drawn
from the scenario's weights: the paper names the kind only where no first-round video was
usable (kfc: an external object entering → ``new-actor``; red-box-2: obstacle movement →
``moving-object``); for the others the kinds are our choice. When the prompt names a failure
(:data:`FIX_PATTERNS`: "No people or moving objects.", "All objects are stationary and do not
move.", as the paper's P_fix did), that kind's probability is multiplied by its
:data:`ADHERENCE` factor: 0.05 for new actors (kfc had 5/5 usable in round 2), 0.8 for moving
objects (red-box-2 had 1/5). Zoom-only motion and cuts have no corrective phrase: the default
P_gen already asks for neither, and repeating it is modelled as no gain. Everything is drawn
from the request's seed (and the scenario's name): the same request gives the same candidate.
"""

from __future__ import annotations

import re
import zlib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from tadreamer.errors import ConfigError, ValidationError
from tadreamer.imagine.protocols import Usage, VideoRequest, VideoResult
from tadreamer.sim.imagination import Failure, ImaginationConfig
from tadreamer.sim.scenarios import get_scenario, list_scenarios
from tadreamer.sim.sidecar import CandidateSpec
from tadreamer.sim.workers import render_candidate_in_worker

__all__ = [
    "ADHERENCE",
    "FIX_PATTERNS",
    "FIX_PHRASES",
    "TABLE_I",
    "FailureRates",
    "SimVideoGenerator",
]

_SALT = 0x5EED_F417  # separates the failure draw from the render's own use of the seed


@dataclass(frozen=True)
class FailureRates:
    """P(usable) of a candidate under the default prompts, and how its failure kind is drawn."""

    usable: float
    kinds: Mapping[Failure, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not 0.0 <= self.usable <= 1.0:
            raise ValidationError(f"usable rate must be in [0, 1], but got {self.usable}")
        total = sum(self.kinds.values())
        if self.usable < 1.0 and not (total > 0 and all(w >= 0 for w in self.kinds.values())):
            raise ValidationError("failure kinds need positive weights when usable < 1")
        object.__setattr__(self, "kinds", {k: w / total for k, w in self.kinds.items()} if total else {})

    def probabilities(self, prompt: str) -> dict[Failure, float]:
        """P(failure of each kind) for a candidate generated from ``prompt``."""
        base = {k: (1.0 - self.usable) * w for k, w in self.kinds.items()}
        return {k: p * (ADHERENCE[k] if _names(prompt, k) else 1.0) for k, p in base.items()}


_MO, _NA, _ZO, _SC = Failure.MOVING_OBJECT, Failure.NEW_ACTOR, Failure.ZOOM_ONLY, Failure.SCENE_CUT

#: Round-1 usable share per scenario (paper Table I) and the failure kinds drawn otherwise.
TABLE_I: dict[str, FailureRates] = {
    "slope": FailureRates(0.8, {_ZO: 0.5, _SC: 0.5}),
    "grassland": FailureRates(0.4, {_NA: 0.5, _ZO: 0.5}),
    "kfc": FailureRates(0.0, {_NA: 1.0}),  # Table I: "External object entering"
    "notice": FailureRates(1.0),
    "red-box-1": FailureRates(0.4, {_MO: 0.5, _ZO: 0.5}),
    "red-box-2": FailureRates(0.0, {_MO: 1.0}),  # Table I: "Obstacle movement"
    "square": FailureRates(0.4, {_NA: 0.5, _SC: 0.5}),
}

#: A prompt "names" a failure kind when one of these (case-insensitive) matches.
FIX_PATTERNS: dict[Failure, re.Pattern[str]] = {
    _NA: re.compile(r"\bno (?:people|persons?|one|new actors?|actors?)\b|\bnobody\b", re.IGNORECASE),
    _MO: re.compile(
        r"\bstationary\b|\b(?:do|does|will) not move\b|\bno (?:people or )?moving objects?\b|\bmotionless\b",
        re.IGNORECASE,
    ),
}
#: What the sim judge writes as P_fix for each kind (the paper's wording where it has one).
FIX_PHRASES: dict[Failure, str] = {
    _NA: "No people or moving objects.",
    _MO: "All objects are stationary and do not move.",
    _ZO: "The camera moves forward through the scene; no zooming in place.",
    _SC: "One continuous shot without cuts.",
}
#: Factor on a kind's probability once the prompt names it (kinds absent here: no effect).
ADHERENCE: dict[Failure, float] = {_NA: 0.05, _MO: 0.8}


def _names(prompt: str, kind: Failure) -> bool:
    pattern = FIX_PATTERNS.get(kind)
    return bool(pattern and pattern.search(prompt))


class SimVideoGenerator:
    """A :class:`~tadreamer.imagine.protocols.VideoGenerator` rendering simulated candidates.

    ``scenario``: a built-in scenario name. ``config``: clip settings (camera size, fps; its
    duration must match the requests'). ``rates``: the failure model (default: :data:`TABLE_I`
    for the scenario). Renders run in worker processes (:mod:`tadreamer.sim.workers`) so a round's
    candidates overlap.
    """

    name = "sim"
    model = "sim-video"

    def __init__(
        self,
        scenario: str,
        *,
        config: ImaginationConfig | None = None,
        # The pipeline's, the demo's and the batch's figures (docs/benchmarks.md) were measured with
        # the route untied from the depth; the tied model (the sim's default since issue 21) comes
        # here once they are measured again under it.
        distortion: str = "independent",
        rates: FailureRates | None = None,
    ) -> None:
        if scenario not in list_scenarios():
            get_scenario(scenario)  # raises, listing the valid names
        self.scenario = scenario
        self.config = config or ImaginationConfig()
        self.distortion = distortion
        self.rates = rates if rates is not None else TABLE_I.get(scenario, FailureRates(1.0))
        # Scenarios with equal rates draw independently (a stable hash, not Python's salted one).
        self._scenario_key = zlib.crc32(scenario.encode("utf-8"))

    def __repr__(self) -> str:
        return f"SimVideoGenerator(scenario={self.scenario!r}, simulated)"

    def cache_identity(self) -> dict[str, Any]:
        return {
            "backend": self.name,
            "model": self.model,
            "scenario": self.scenario,
            "config": self.config.to_dict(),
            "distortion": self.distortion,
            "usable": self.rates.usable,
            "kinds": {k.value: w for k, w in self.rates.kinds.items()},
        }

    def failures_for(self, request: VideoRequest) -> tuple[Failure, ...]:
        """The failure this request's candidate gets (empty: a usable video). Deterministic."""
        probabilities = self.rates.probabilities(request.prompt)
        draw = float(np.random.default_rng([request.seed, _SALT, self._scenario_key]).random())
        edge = 0.0
        for kind in sorted(probabilities, key=lambda k: k.value):  # fixed order
            edge += probabilities[kind]
            if draw < edge:
                return (kind,)
        return ()

    def spec_for(self, request: VideoRequest) -> CandidateSpec:
        if abs(request.duration_s - self.config.duration_s) > 1e-9:
            raise ConfigError(
                f"the sim video backend renders {self.config.duration_s:g} s clips (the scenarios' "
                f"routes), but {request.duration_s:g} s were requested"
            )
        return CandidateSpec(
            self.scenario,
            seed=request.seed,
            failures=tuple((k, None) for k in self.failures_for(request)),
            distortion=self.distortion,
            config=self.config,
            start_pose=request.first_pose,
        )

    async def generate(self, request: VideoRequest, out: Path, state: Path) -> VideoResult:
        spec = self.spec_for(request)
        await render_candidate_in_worker(spec, Path(out))
        return VideoResult(
            path=Path(out),
            seed=request.seed,
            backend=self.name,
            model=self.model,
            task_id=f"sim-{self.scenario}-{request.seed}",
            usage=Usage(requests=1, video_seconds=self.config.duration_s),
        )
