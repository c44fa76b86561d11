"""Run directory (manifest, resume, stage timings, secrets) and atomic writes."""

import json
import os

import pytest

from tadreamer.errors import InputFileError
from tadreamer.io.atomic import (
    atomic_path,
    ensure_not_input,
    read_json,
    write_bytes_atomic,
    write_json_atomic,
    write_text_atomic,
)
from tadreamer.io.rundir import MANIFEST, RunDirectory, package_versions, redact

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


def test_resume_keeps_the_manifest(tmp_path):
    run = RunDirectory.create(tmp_path / "run", {"a": 1})
    run.record_stage("imagine", status="ok", input_hash="abc")
    created = run.manifest["created"]
    again = RunDirectory.create(tmp_path / "run")
    assert again.manifest["created"] == created
    assert again.manifest["stages"]["imagine"]["input_hash"] == "abc"
    assert again.manifest["config"] == {"a": 1}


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
