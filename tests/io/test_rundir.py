"""Run directory (manifest, resume, stage timings, secrets) and atomic writes."""

import hashlib
import json
import os

import pytest

from tadreamer.errors import ConfigError, InputFileError, ValidationError
from tadreamer.io.atomic import (
    atomic_path,
    ensure_not_input,
    read_json,
    write_bytes_atomic,
    write_json_atomic,
    write_text_atomic,
)
from tadreamer.io.rundir import (
    MANIFEST,
    STAGE_DIRS,
    RunDirectory,
    hash_config,
    hash_path,
    package_versions,
    redact,
)

# --------------------------------------------------------------------------- atomic writes


def test_atomic_path_replaces_only_on_success(tmp_path):
    target = tmp_path / "deep" / "out.ply"
    with atomic_path(target) as tmp:
        assert tmp.parent == target.parent and tmp.suffix == ".ply" and tmp != target
        tmp.write_text("new")
        assert not target.exists()  # nothing visible before the block ends
    assert target.read_text() == "new"

    def failing_writer() -> None:
        with atomic_path(target) as tmp:
            tmp.write_text("half")
            raise RuntimeError("writer failed")

    with pytest.raises(RuntimeError, match="writer failed"):
        failing_writer()
    assert target.read_text() == "new"
    assert sorted(p.name for p in target.parent.iterdir()) == ["out.ply"]


def test_write_helpers_round_trip(tmp_path):
    assert write_bytes_atomic(tmp_path / "a.bin", b"\x00\x01").read_bytes() == b"\x00\x01"
    assert write_text_atomic(tmp_path / "a.txt", "héllo").read_text(encoding="utf-8") == "héllo"
    data = {"a": [1, 2.5, None], "b": {"c": "d"}}
    path = write_json_atomic(tmp_path / "a.json", data)
    assert read_json(path) == data
    assert path.read_text().endswith("\n")


def test_json_refuses_nan_and_leaves_no_file(tmp_path):
    with pytest.raises(ValueError, match="JSON compliant"):
        write_json_atomic(tmp_path / "bad.json", {"x": float("nan")})
    assert list(tmp_path.iterdir()) == []


def test_read_json_errors_name_the_file(tmp_path):
    with pytest.raises(InputFileError, match=r"missing\.json: file not found"):
        read_json(tmp_path / "missing.json")
    with pytest.raises(InputFileError, match="is a directory"):
        read_json(tmp_path)
    (tmp_path / "bad.json").write_text('{"a": 1,\n "b": }')
    with pytest.raises(InputFileError, match=r"bad\.json: invalid JSON at line 2 column 7"):
        read_json(tmp_path / "bad.json")
    (tmp_path / "latin.json").write_bytes(b'{"a": "\xff"}')
    with pytest.raises(InputFileError, match="not a UTF-8"):
        read_json(tmp_path / "latin.json")


def test_ensure_not_input(tmp_path):
    cloud = tmp_path / "cloud.ply"
    ensure_not_input([tmp_path / "out.ply", None], [cloud, None])
    with pytest.raises(InputFileError, match="output path is also an input"):
        ensure_not_input([tmp_path / "sub" / ".." / "cloud.ply"], [cloud])


# --------------------------------------------------------------------------- run directory


def test_create_writes_manifest_with_versions_and_redacted_config(tmp_path):
    config = {"vlm": {"model": "qwen", "api_key": "sk-secret"}, "seeds": [1, 2], "token": "", "Password": "x"}
    run = RunDirectory.create(tmp_path / "run", config)
    manifest = json.loads((tmp_path / "run" / MANIFEST).read_text())
    assert manifest == run.manifest
    assert manifest["status"] == "running" and manifest["stages"] == {}
    assert manifest["config"]["vlm"] == {"model": "qwen", "api_key": "<redacted>"}
    assert manifest["config"]["Password"] == "<redacted>"
    assert manifest["config"]["token"] == ""  # empty values reveal nothing
    assert "sk-secret" not in (tmp_path / "run" / MANIFEST).read_text()
    versions = manifest["versions"]
    assert {"python", "platform", "numpy", "tadreamer"} <= set(versions)
    assert versions == package_versions()


def test_redact_walks_lists_and_leaves_other_values(tmp_path):
    assert redact([{"secret_key": "a"}, ("x", {"n": 1})]) == [{"secret_key": "<redacted>"}, ["x", {"n": 1}]]
    assert redact({"authorization": None, "keyframes": 3, "monkey": 1, "DASHSCOPE_API_KEY": "k"}) == {
        "authorization": None,
        "keyframes": 3,
        "monkey": 1,
        "DASHSCOPE_API_KEY": "<redacted>",
    }


def test_stages_record_timings_and_failures(tmp_path):
    run = RunDirectory.create(tmp_path / "run")
    with run.timed_stage("calibrate", method="ours"):
        pass
    with pytest.raises(ValueError, match="boom"), run.timed_stage("plan"):
        raise ValueError("boom")
    run.set_status("failed")
    stages = RunDirectory.open(tmp_path / "run").manifest["stages"]
    assert stages["calibrate"]["status"] == "ok" and stages["calibrate"]["method"] == "ours"
    assert stages["calibrate"]["seconds"] >= 0
    assert stages["plan"]["status"] == "failed"
    assert RunDirectory.open(tmp_path / "run").manifest["status"] == "failed"
    with pytest.raises(KeyboardInterrupt), run.timed_stage("imagine"):
        raise KeyboardInterrupt
    assert run.stage_record("imagine").status == "interrupted"
    assert not run.can_skip("imagine", {})


def test_resume_keeps_the_manifest(tmp_path):
    (tmp_path / "instruction.txt").write_text("go to the red box")
    run = RunDirectory.create(tmp_path / "run", {"a": 1})
    inputs = run.input_hashes({"instruction": tmp_path / "instruction.txt"})
    with run.timed_stage("imagine", inputs=inputs):
        pass
    created = run.manifest["created"]
    again = RunDirectory.create(tmp_path / "run")
    assert again.manifest["created"] == created
    assert again.stage_record("imagine").inputs == inputs
    assert again.manifest["config"] == {"a": 1}
    assert again.can_skip("imagine", inputs)


def test_paths_and_bad_roots(tmp_path):
    run = RunDirectory.create(tmp_path / "run")
    path = run.path("imagine", "round-1", "candidate-0.mp4")
    assert path.parent.is_dir() and path == tmp_path / "run" / "imagine" / "round-1" / "candidate-0.mp4"
    (tmp_path / "file").write_text("x")
    with pytest.raises(InputFileError, match="not a directory"):
        RunDirectory.create(tmp_path / "file")
    (tmp_path / "list").mkdir()
    (tmp_path / "list" / MANIFEST).write_text("[1, 2]")
    with pytest.raises(InputFileError, match="must be a JSON object"):
        RunDirectory.open(tmp_path / "list")


def test_manifest_is_never_half_written(tmp_path, monkeypatch):
    run = RunDirectory.create(tmp_path / "run", {"a": 1})
    before = (tmp_path / "run" / MANIFEST).read_text()

    def broken_replace(src, dst):
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", broken_replace)
    with pytest.raises(OSError, match="disk full"):
        run.record_stage("plan", status="ok")
    monkeypatch.undo()
    assert (tmp_path / "run" / MANIFEST).read_text() == before
    assert sorted(p.name for p in (tmp_path / "run").iterdir()) == [MANIFEST]


def test_atomic_outputs_get_default_permissions(tmp_path):
    import os
    import stat

    from tadreamer.io.atomic import write_text_atomic

    mask = os.umask(0o022)
    try:
        path = write_text_atomic(tmp_path / "out.txt", "x")
    finally:
        os.umask(mask)
    assert stat.S_IMODE(path.stat().st_mode) == 0o644


# --------------------------------------------------------------------------- content hashes


def _tree(root, files):
    for rel, data in files:
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        (root / rel).write_bytes(data)
    return root


def test_hash_path_of_a_file_is_its_sha256(tmp_path):
    (tmp_path / "a.bin").write_bytes(b"abc" * 1_000_000)  # more than one read chunk
    assert hash_path(tmp_path / "a.bin") == "sha256:" + hashlib.sha256(b"abc" * 1_000_000).hexdigest()
    with pytest.raises(InputFileError, match=r"nope\.ply: not found"):
        hash_path(tmp_path / "nope.ply")


def test_hash_path_of_a_folder_follows_names_and_contents_not_order(tmp_path):
    files = [("frames/000000.png", b"x"), ("frames/000001.png", b"y"), ("camera.json", b"{}")]
    a = hash_path(_tree(tmp_path / "a", files))
    assert hash_path(_tree(tmp_path / "b", files[::-1])) == a  # creation order does not matter
    assert hash_path(_tree(tmp_path / "c", [*files, (".camera.tmp.json", b"half")])) == a  # temp files
    assert hash_path(_tree(tmp_path / "d", [*files[:2], ("camera.json", b"{ }")])) != a
    assert hash_path(_tree(tmp_path / "e", [*files[:2], ("camera2.json", b"{}")])) != a
    assert hash_path(_tree(tmp_path / "f", files[:2])) != a


def test_hash_config_ignores_key_order_and_secrets(tmp_path):
    options = {"method": "ours", "icp": {"iterations": 30, "trim": 0.9}, "api_key": "sk-1"}
    same = {"icp": {"trim": 0.9, "iterations": 30}, "api_key": "sk-2", "method": "ours"}
    assert hash_config(options) == hash_config(same)
    assert hash_config(options) != hash_config({**options, "method": "isotropic"})
    assert hash_config({"seeds": [1, 2]}) != hash_config({"seeds": [2, 1]})
    with pytest.raises(ConfigError, match="finite JSON"):
        hash_config({"x": float("nan")})


# --------------------------------------------------------------------------- stages and resume


def _stage(run, stage, inputs, outputs):
    """A stage body that writes ``outputs`` ({name: text}) into its folder and records them."""
    with run.timed_stage(stage, inputs=inputs) as written:
        for name, text in outputs.items():
            written.add(write_text_atomic(run.stage_dir(stage) / name, text))


def test_a_stage_is_skipped_only_while_inputs_and_outputs_match(tmp_path):
    measured = tmp_path / "measured.ply"
    measured.write_text("cloud v1")
    run = RunDirectory.create(tmp_path / "run")
    inputs = run.input_hashes({"measured": measured}, options={"method": "ours"})
    assert set(inputs) == {"measured", "options"}
    assert not run.can_skip("calibrate", inputs)  # never ran
    _stage(run, "calibrate", inputs, {"calibration.json": "{}"})
    record = RunDirectory.open(tmp_path / "run").stage_record("calibrate")
    assert record.status == "ok" and record.seconds >= 0
    written = run.path("calibrate", "calibration.json")
    assert record.outputs == {"calibrate/calibration.json": hash_path(written)}
    assert run.can_skip("calibrate", inputs)

    assert not run.can_skip("calibrate", run.input_hashes({"measured": measured}, {"method": "isotropic"}))
    measured.write_text("cloud v2")
    assert not run.can_skip("calibrate", run.input_hashes({"measured": measured}, {"method": "ours"}))
    (run.root / "calibrate" / "calibration.json").unlink()
    assert not run.can_skip("calibrate", inputs)  # a missing output is written again


def test_an_output_changed_since_the_run_wrote_it_is_reported_not_overwritten(tmp_path):
    run = RunDirectory.create(tmp_path / "run")
    _stage(run, "plan", {}, {"trajectory.json": "{}"})
    edited = run.root / "plan" / "trajectory.json"
    edited.write_text('{"mine": true}')
    with pytest.raises(InputFileError, match=r"trajectory\.json: changed since this run's 'plan' stage"):
        run.can_skip("plan", {})
    with pytest.raises(InputFileError, match="changed since"):  # also when the inputs changed
        run.can_skip("plan", {"map": "sha256:other"})
    assert edited.read_text() == '{"mine": true}'


def test_a_changed_input_re_runs_its_stage_and_the_stages_after_it(tmp_path):
    """A stage's outputs are the next stage's inputs, so their hashes carry a change down the chain."""
    cloud = tmp_path / "measured.ply"
    cloud.write_text("v1")
    run = RunDirectory.create(tmp_path / "run")

    def pipeline(text):
        ran = []
        first = run.input_hashes({"measured": cloud})
        if not run.can_skip("reconstruct", first):
            _stage(run, "reconstruct", first, {"imagined.ply": text})
            ran.append("reconstruct")
        second = run.input_hashes({"imagined": run.path("reconstruct", "imagined.ply")})
        if not run.can_skip("calibrate", second):
            _stage(run, "calibrate", second, {"calibration.json": text.upper()})
            ran.append("calibrate")
        return ran

    assert pipeline("a") == ["reconstruct", "calibrate"]
    assert pipeline("a") == []
    cloud.write_text("v2")
    assert pipeline("b") == ["reconstruct", "calibrate"]
    assert RunDirectory.open(run.root).stage_record("calibrate").outputs == {
        "calibrate/calibration.json": hash_path(run.root / "calibrate" / "calibration.json")
    }


def test_a_stage_that_did_not_finish_is_never_skipped(tmp_path):
    run = RunDirectory.create(tmp_path / "run")

    def crashing_stage():
        with run.timed_stage("imagine", inputs={"p": "sha256:1"}) as out:
            out.add(write_text_atomic(run.stage_dir("imagine") / "prompt.json", "{}"))
            raise RuntimeError("crash")

    with pytest.raises(RuntimeError, match="crash"):
        crashing_stage()
    record = run.stage_record("imagine")
    assert record.status == "failed" and "imagine/prompt.json" in record.outputs
    assert not run.can_skip("imagine", {"p": "sha256:1"})
    # A killed process leaves "running" behind: resume must not take it as done.
    run.record_stage("imagine", status="running")
    assert not RunDirectory.open(run.root).can_skip("imagine", {"p": "sha256:1"})


def test_stage_folders_and_paths_stay_inside_the_run(tmp_path):
    run = RunDirectory.create(tmp_path / "run")
    assert [run.stage_dir(s).name for s in STAGE_DIRS] == list(STAGE_DIRS)
    with pytest.raises(ValidationError, match="unknown stage folder 'calibration'"):
        run.stage_dir("calibration")
    with pytest.raises(ValidationError, match="outside the run directory"):
        run.path("..", "elsewhere.json")
    (tmp_path / "outside.json").write_text("{}")
    with pytest.raises(ValidationError, match="outside the run directory"), run.timed_stage("plan") as out:
        out.add(tmp_path / "outside.json")


def test_a_corrupt_stage_entry_names_the_manifest(tmp_path):
    run = RunDirectory.create(tmp_path / "run")
    run.record_stage("plan", status="ok", outputs=["plan/trajectory.json"])
    with pytest.raises(InputFileError, match=r"run\.json: stage 'plan': 'outputs' must map names to hash"):
        RunDirectory.open(run.root).can_skip("plan", {})
    (run.root / MANIFEST).write_text('{"stages": {"plan": 3}}')
    with pytest.raises(InputFileError, match="'stages' must map stage names"):
        RunDirectory.open(run.root)


def test_a_stage_records_each_file_of_its_folder_and_a_rerun_replaces_only_its_own(tmp_path):
    run = RunDirectory.create(tmp_path / "run")
    folder = run.stage_dir("plan")
    (folder / "sub").mkdir()
    with run.timed_stage("plan", {"options": "sha256:1"}) as outputs:
        (folder / "trajectory.json").write_text("{}")
        (folder / "sub" / "a.csv").write_text("t\n")
        (folder / ".hidden.tmp").write_text("x")  # temp files of atomic writes are left out
        assert outputs.add_files(folder) == ["plan/sub/a.csv", "plan/trajectory.json"]
    record = run.stage_record("plan")
    assert set(record.outputs) == {"plan/sub/a.csv", "plan/trajectory.json"}
    run.check_replaceable("plan", folder)  # everything there is the stage's own, unchanged
    (folder / "mine.txt").write_text("mine")
    with pytest.raises(InputFileError, match=r"mine\.txt: was not written by this run's 'plan' stage"):
        run.check_replaceable("plan", folder)
    (folder / "mine.txt").unlink()
    (folder / "trajectory.json").write_text('{"edited": true}')
    with pytest.raises(InputFileError, match=r"trajectory\.json: changed since this run's 'plan' stage"):
        run.check_replaceable("plan", folder)
    with run.timed_stage("plan", {}) as outputs:
        outputs.reset()
    assert dict(run.stage_record("plan").outputs) == {}
    entry = run.pop_stage("plan")
    assert entry["status"] == "ok" and run.stage_record("plan") is None
    assert "plan" not in RunDirectory.open(tmp_path / "run").manifest["stages"]


def test_a_stage_killed_mid_write_may_replace_what_it_left_but_not_older_files(tmp_path):
    """SIGKILL inside a stage leaves its entry 'running' and files it never recorded: a resume
    may replace those (written after the stage started), never a file that was there before."""
    run = RunDirectory.create(tmp_path / "run")
    folder = tmp_path / "run" / "observation"
    folder.mkdir()
    older = folder / "mine.txt"
    older.write_text("the user's")
    os.utime(older, (1.0e9, 1.0e9))  # long before the stage started
    stage = run.timed_stage("observation")
    stage.__enter__()  # killed inside the body: never exits
    (folder / "camera.json").write_text("{half")
    resumed = RunDirectory.open(tmp_path / "run")
    assert resumed.stage_record("observation").status == "running"
    with pytest.raises(InputFileError, match=r"mine\.txt: was not written by this run's 'observation'"):
        resumed.check_replaceable("observation", folder)
    older.unlink()
    resumed.check_replaceable("observation", folder)  # only the killed stage's own file is left
    with run.timed_stage("calibrate"):
        pass
    assert "started" not in RunDirectory.open(tmp_path / "run").manifest["stages"]["calibrate"]
