"""The loop end to end with the sim backends (rendered candidates, scripted judge)."""

from __future__ import annotations

import json

import pytest

from tadreamer.backends.video.sim import SimVideoGenerator
from tadreamer.backends.vlm.sim import GROUND_TRUTH_NOTE, SimVLM
from tadreamer.imagine.config import ImagineConfig
from tadreamer.imagine.loop import imagine
from tadreamer.sim.camera import CameraConfig
from tadreamer.sim.imagination import ImaginationConfig
from tadreamer.sim.sidecar import read_sidecar

SMALL = ImaginationConfig(camera=CameraConfig(48, 36), fps=4.0)


def _run(tmp_path, scenario, first_frame, **config):
    out = tmp_path / scenario
    result = imagine(
        first_frame,
        "go",
        SimVLM(scenario),
        SimVideoGenerator(scenario, config=SMALL),
        out,
        config=ImagineConfig(**{"candidates": 2, **config}),
    )
    return result, out


def test_kfc_needs_a_corrective_round_and_gets_the_true_timeline(tmp_path, first_frame):
    result, out = _run(tmp_path, "kfc", first_frame, seed=0)
    assert len(result.rounds) == 2
    round1, round2 = result.rounds
    assert not round1.valid
    assert round1.violations == (f"newly introduced actor {GROUND_TRUTH_NOTE}",)
    assert result.fixes == ("No people or moving objects.",)
    assert round2.prompt.text.endswith("Corrections: No people or moving objects.")
    assert result.selection.round == 2
    assert result.timeline.segments == ((1.25, None),)  # take off, airborne to the end
    # The selected video really is a valid simulated candidate.
    assert read_sidecar(result.video_path).failures == ()
    record = json.loads((out / "imagine.json").read_text())
    assert record["simulated"] is True and "simulation" in record["note"]
    assert record["backends"]["video"] == {"backend": "sim", "model": "sim-video"}
    cand = json.loads((out / "round-1/candidate-1.json").read_text())
    assert "sim judge: read the candidate's ground-truth failure labels" in cand["judge_reply"]
    assert (out / "round-1/candidate-1.sim.json").is_file()
    # every JSON file the sim backends' run wrote says so (issue 22: modes and selection did not)
    for path in sorted(out.rglob("*.json")):
        data = json.loads(path.read_text())
        assert data.get("source") == "sim" or data.get("simulated") is True, path.name


@pytest.mark.parametrize(("scenario", "segments"), [("notice", ((1.5, 5.0),)), ("slope", ())])
def test_scenarios_with_usable_first_rounds_select_in_round_one(tmp_path, first_frame, scenario, segments):
    result, _ = _run(tmp_path, scenario, first_frame, seed=2, candidates=3)
    assert result.selection.round == 1
    assert result.timeline.segments == segments
