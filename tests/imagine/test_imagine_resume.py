"""``imagine(..., resume=True)``: an interrupted run continues in its folder (issue 23, part 2)."""

from __future__ import annotations

import json
import shutil

from tadreamer.imagine.config import ImagineConfig
from tadreamer.imagine.loop import imagine


def _two_rounds(fakes):
    """Round 1 all invalid, round 2 valid: a correction between them."""

    def verdict(call):
        if call.videos[0].path.parent.name == "round-2":
            return {"valid": True, "violations": []}
        return {"valid": False, "violations": ["scene cut"]}

    return fakes.VLM(verdict=verdict), fakes.Video()


def test_a_resumed_run_keeps_its_finished_candidates_and_makes_the_same_selection(
    tmp_path, first_frame, fakes
):
    config = ImagineConfig(candidates=3, seed=5)
    vlm, video = _two_rounds(fakes)
    whole = imagine(first_frame, "go", vlm, video, tmp_path / "whole", config=config)
    # a run killed in round 2: candidate 2 finished, 1 and 3 not yet (one half written)
    cut = tmp_path / "cut"
    shutil.copytree(tmp_path / "whole", cut)
    for name in ("imagine.json", "selection.json", "modes.json"):
        (cut / name).unlink()
    (cut / "round-2" / "candidate-1.json").unlink()
    (cut / "round-2" / "candidate-1.mp4").unlink()
    (cut / "round-2" / "candidate-3.json").unlink()
    (cut / "round-2" / "candidate-3.mp4").write_bytes(b"\x00\x00\x00\x18ftypmp42 half a download")
    vlm2, video2 = _two_rounds(fakes)
    resumed = imagine(first_frame, "go", vlm2, video2, cut, config=config, resume=True)
    assert sorted(r.seed for r in video2.requests) == sorted(
        c.seed for c in whole.rounds[1].candidates if c.candidate in (1, 3)
    )  # only the unfinished ones: nothing finished is generated (paid for) twice
    assert [c.task for c in vlm2.calls].count("verdict") == 2  # the kept ones are not judged again
    assert resumed.selection.to_dict() == whole.selection.to_dict()
    assert json.loads((cut / "selection.json").read_text()) == json.loads(
        (tmp_path / "whole" / "selection.json").read_text()
    )
    assert (cut / "round-2" / "candidate-3.mp4").stat().st_size > 100  # downloaded again


def test_a_candidate_recorded_for_another_request_is_generated_again(tmp_path, first_frame, fakes):
    config = ImagineConfig(candidates=2, seed=5)
    vlm, video = fakes.VLM(), fakes.Video()
    imagine(first_frame, "go", vlm, video, tmp_path / "out", config=config)
    record = tmp_path / "out" / "round-1" / "candidate-2.json"
    data = json.loads(record.read_text())
    record.write_text(json.dumps({**data, "seed": data["seed"] + 1}))
    video2 = fakes.Video()
    imagine(first_frame, "go", fakes.VLM(), video2, tmp_path / "out", config=config, resume=True)
    assert [r.seed for r in video2.requests] == [data["seed"]]


def test_resume_on_a_folder_that_does_not_exist_starts_afresh(tmp_path, first_frame, fakes):
    video = fakes.Video()
    result = imagine(
        first_frame,
        "go",
        fakes.VLM(),
        video,
        tmp_path / "new",
        config=ImagineConfig(candidates=2),
        resume=True,
    )
    assert len(video.requests) == 2 and result.selection is not None


def test_resume_removes_the_temporaries_a_killed_write_left(tmp_path, first_frame, fakes):
    config = ImagineConfig(candidates=2, seed=5)
    out = tmp_path / "out"
    imagine(first_frame, "go", fakes.VLM(), fakes.Video(), out, config=config)
    # what atomic_path leaves when the process dies mid-write (its names: .STEM.XXXX.tmp.SUFFIX)
    half = out / "round-1" / ".candidate-1.k2j4h8.tmp.mp4"
    half.write_bytes(b"\x00\x00\x00\x18ftypmp42 cut")
    stray = out / ".imagine.abc123.tmp.json"
    stray.write_text("{")
    mine = out / "round-1" / "notes.tmp.txt"  # not one of ours: kept
    mine.write_text("keep")
    imagine(first_frame, "go", fakes.VLM(), fakes.Video(), out, config=config, resume=True)
    assert not half.exists() and not stray.exists() and mine.exists()
