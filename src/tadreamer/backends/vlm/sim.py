"""``sim`` VLM: a scripted judge for simulated candidates. It looks at no pixels.

Answers each of the loop's requests by rule, deterministically, and says so in every reply's raw
text (``"source"``), which the loop stores with each verdict:

- navigation: route, mode and stop written from the scenario's ground-truth route, modes and
  target (distances in the ``start`` frame; no times);
- verdict: the candidate's ground-truth failure labels, read from its simulation sidecar
  (``<stem>.sim.json``, written by the sim video backend); every violation text ends with
  "(sim judge: ground-truth label)";
- selection: no preference among valid candidates (in ground truth they are equally correct):
  the first one shown (index 0);
- correction: one constraint per failure kind found in the violations or the previous
  corrective prompt (:data:`tadreamer.backends.video.sim.FIX_PHRASES`, the paper's wording for new
  actors and moving objects), in a fixed order;
- modes: the scenario's true mode timeline, read via the selected video's sidecar.

A video without a sidecar (not rendered by the sim video backend) is an error naming the file.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from typing import Any

import numpy as np

from tadreamer.backends.video.sim import FIX_PHRASES
from tadreamer.errors import ConfigError, ValidationError
from tadreamer.imagine.protocols import Part, ReplyT, StructuredReply, TextPart, Usage, VideoPart
from tadreamer.sim.imagination import VIOLATIONS, Failure
from tadreamer.sim.scenarios import Scenario, get_scenario
from tadreamer.sim.sidecar import read_sidecar

__all__ = ["GROUND_TRUTH_NOTE", "SimVLM"]

#: Appended to every violation the sim judge reports.
GROUND_TRUTH_NOTE = "(sim judge: ground-truth label)"
_SOURCES = {
    "navigation": "sim VLM: navigation prompt scripted from the scenario's ground-truth route and modes",
    "verdict": "sim judge: read the candidate's ground-truth failure labels from its sidecar; no pixels seen",
    "selection": "sim judge: no preference among valid candidates; picked the first shown",
    "correction": "sim VLM: one scripted constraint per failure kind named in the request",
    "modes": "sim VLM: the scenario's ground-truth mode timeline, read via the video's sidecar",
}


class SimVLM:
    """A :class:`~tadreamer.imagine.protocols.VisionLanguageModel` answering from ground truth.

    ``scenario`` is the built-in scenario the navigation prompt is written for; verdicts and modes
    come from each video's own sidecar.
    """

    name = "sim"
    model = "sim-judge"

    def __init__(self, scenario: str) -> None:
        self.scenario = get_scenario(scenario).name

    def __repr__(self) -> str:
        return f"SimVLM(scenario={self.scenario!r}, scripted)"

    def cache_identity(self) -> dict[str, Any]:
        return {"backend": self.name, "model": self.model, "scenario": self.scenario}

    async def structured(
        self, task: str, system: str, parts: Sequence[Part], schema: type[ReplyT], *, seed: int | None = None
    ) -> StructuredReply[ReplyT]:
        answer = {
            "navigation": self._navigation,
            "verdict": self._verdict,
            "selection": self._selection,
            "correction": self._correction,
            "modes": self._modes,
        }.get(task)
        if answer is None:
            raise ConfigError(
                f"the sim VLM answers navigation, verdict, selection, correction and modes, not {task!r}"
            )
        data = answer(parts)
        value = schema.model_validate(data)
        raw = json.dumps({**data, "source": _SOURCES[task]})
        return StructuredReply(value=value, usage=Usage(requests=1), raw=raw)

    # ------------------------------------------------------------------ answers

    def _navigation(self, parts: Sequence[Part]) -> dict[str, Any]:
        return navigation_for(get_scenario(self.scenario))

    def _verdict(self, parts: Sequence[Part]) -> dict[str, Any]:
        spec = read_sidecar(_one_video(parts, "verdict").path)
        violations = [f"{VIOLATIONS[kind]} {GROUND_TRUTH_NOTE}" for kind, _ in spec.failures]
        return {"valid": not violations, "violations": violations}

    def _selection(self, parts: Sequence[Part]) -> dict[str, Any]:
        videos = [p for p in parts if isinstance(p, VideoPart)]
        if not videos:
            raise ValidationError("sim judge: a selection request needs candidate videos")
        for v in videos:
            read_sidecar(v.path)  # only simulated candidates
        return {"best": 0, "reason": "sim judge: all shown candidates are valid in ground truth; first shown"}

    def _correction(self, parts: Sequence[Part]) -> dict[str, Any]:
        text = "\n".join(p.text for p in parts if isinstance(p, TextPart))
        lowered = text.lower()
        kinds = [
            k
            for k in sorted(FIX_PHRASES, key=lambda f: f.value)
            if VIOLATIONS[k] in lowered or FIX_PHRASES[k].lower() in lowered
        ]
        fix = " ".join(FIX_PHRASES[k] for k in kinds) or "Follow the navigation prompt exactly."
        return {"fix": fix}

    def _modes(self, parts: Sequence[Part]) -> dict[str, Any]:
        spec = read_sidecar(_one_video(parts, "modes").path)
        timeline = spec.scenario_object().timeline  # from the pose it was rendered from
        return {"segments": [{"takeoff_s": a, "land_s": b} for a, b in timeline.segments]}


def navigation_for(scenario: Scenario) -> dict[str, str]:
    """Route, mode and stop of ``scenario`` in words, from its ground-truth route (``start`` frame)."""
    route = scenario.route_in_start
    pos, modes = route.positions, [w.mode.value for w in route]
    target = scenario.target.replace("-", " ")
    end = pos[-1]
    lateral = pos[:, 1]
    words = [f"Move forward about {end[0]:.0f} m toward the {target}"]
    peak = int(np.argmax(np.abs(lateral)))
    if abs(lateral[peak]) > 0.5 and abs(end[1]) < 0.5 * abs(lateral[peak]):
        words.append(f"detouring about {abs(lateral[peak]):.1f} m to the {_side(lateral[peak])} and back")
    elif abs(end[1]) > 0.5:
        words.append(f"ending about {abs(end[1]):.1f} m to the {_side(end[1])}")
    climb = end[2] - pos[0][2]
    if climb > 0.3:
        words.append(f"rising about {climb:.1f} m")
    segments = scenario.timeline.segments
    if not segments:
        mode = "Ground locomotion the whole way; do not take off."
    else:
        first_air = modes.index("air")
        dist = float(np.linalg.norm(pos[first_air, :2] - pos[0, :2]))
        mode = f"Drive on the ground for about {dist:.1f} m, then take off"
        mode += (
            " and stay airborne to the end."
            if segments[-1][1] is None
            else ", fly over the obstacle and land."
        )
    state = "hovering in the air" if segments and segments[-1][1] is None else "on the ground"
    return {"route": ", ".join(words) + ".", "mode": mode, "stop": f"Stop at the {target}, {state}."}


def _side(y: float) -> str:
    return "left" if y > 0 else "right"


def _one_video(parts: Sequence[Part], task: str) -> VideoPart:
    videos = [p for p in parts if isinstance(p, VideoPart)]
    if len(videos) != 1:
        raise ValidationError(f"sim judge: a {task} request needs exactly one video, got {len(videos)}")
    return videos[0]


# Every failure kind must have a violation text and a corrective phrase.
assert set(VIOLATIONS) == set(FIX_PHRASES) == set(Failure)
