"""The report's mission section: `tadreamer mission` writes OUT/report.html from its own files
(parsed here as HTML, one check in Chromium), and the section reads what it finds defensively."""

from __future__ import annotations

import json
import re
import shutil
from html.parser import HTMLParser
from pathlib import Path

import pytest
from typer.testing import CliRunner

from tadreamer.cli import app
from tadreamer.report.html import render_report

pytestmark = pytest.mark.slow


@pytest.fixture(scope="session")
def mission_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Two iterations of a simulated mission on red-box-1 (seed 0) through the CLI."""
    root = tmp_path_factory.mktemp("mission-report")
    cfg = root / "run.toml"
    cfg.write_text(
        '[run]\nout = "run"\n[mission]\nmax_iterations = 2\n[mission.sim]\nscenario = "red-box-1"\n'
    )
    result = CliRunner().invoke(app, ["mission", "--config", str(cfg), "-q"])
    assert result.exit_code in (0, 1) and "Traceback" not in result.output, result.output
    assert "report: " in result.output and "report.html" in result.output
    return root / "run"


class _Page(HTMLParser):
    """The tags, headings and table rows of a page (and whether every element closed)."""

    VOID = frozenset({"meta", "img", "input", "br", "hr", "link"})

    def __init__(self) -> None:
        super().__init__()
        self.open: list[str] = []
        self.mismatched: list[str] = []
        self.headings: list[str] = []
        self.tables: list[list[list[str]]] = []
        self.images: list[str] = []
        self.scripts: list[dict[str, str | None]] = []
        self._text: list[str] | None = None
        self._cell: list[str] | None = None

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        if tag == "img":
            self.images.append(dict(attrs).get("src") or "")
        if tag in self.VOID:
            return
        self.open.append(tag)
        if tag == "script":
            self.scripts.append(dict(attrs))
        if tag in ("h2", "h3"):
            self._text = []
        if tag == "table":
            self.tables.append([])
        if tag == "tr":
            self.tables[-1].append([])
        if tag in ("td", "th"):
            self._cell = []

    def handle_endtag(self, tag: str) -> None:
        if tag in self.VOID:
            return
        if not self.open or self.open[-1] != tag:
            self.mismatched.append(tag)
            return
        self.open.pop()
        if tag in ("h2", "h3") and self._text is not None:
            self.headings.append("".join(self._text).strip())
            self._text = None
        if tag in ("td", "th") and self._cell is not None:
            self.tables[-1][-1].append("".join(self._cell).strip())
            self._cell = None

    def handle_data(self, data: str) -> None:
        for sink in (self._text, self._cell):
            if sink is not None:
                sink.append(data)


def _parse(text: str) -> _Page:
    page = _Page()
    page.feed(text)
    page.close()
    return page


def _table_after(page: _Page, first_header: str) -> list[list[str]]:
    return next(t for t in page.tables if t and t[0] and t[0][0] == first_header)


def test_the_mission_report_is_one_self_contained_well_formed_page(mission_run):
    text = (mission_run / "report.html").read_text(encoding="utf-8")
    assert text.startswith("<!DOCTYPE html>") and "SIMULATED" in text
    page = _parse(text)
    assert page.open == [], page.open
    assert not page.mismatched, page.mismatched
    assert not re.search(r"(src|href)=['\"]?(https?:|//|file:)", text)
    assert len(page.images) == 2 and all(s.startswith("data:image/png;base64,") for s in page.images)
    assert [s.get("type") for s in page.scripts] == ["application/json", None]  # the 3D view, inline
    for heading in (
        "Mission (closed loop)", "The map and the waypoint bounds per iteration",
        "Each replanned trajectory over the executed path", "Iterations", "Re-imaginations", "3D view",
    ):  # fmt: skip
        assert heading in page.headings, (heading, page.headings)
    iterations = _table_after(page, "iteration")
    folders = sorted((mission_run / "mission").glob("iter-*"))
    assert len(iterations) - 1 == len(folders) == 2  # one row per iteration
    assert iterations[1][5].startswith("cold") and iterations[2][5].startswith("warm")
    summary = json.loads((mission_run / "mission" / "summary.json").read_text())
    assert summary["reason"] in text


def test_the_ground_truth_verdict_is_shown_and_the_status_follows_it(mission_run, tmp_path):
    summary = json.loads((mission_run / "mission" / "summary.json").read_text())
    judge = summary["judge"]
    keys = {"reached", "collision_free", "modes_ok", "goal_error_m", "true_goal", "expected_modes"}
    assert keys <= set(judge)
    page = _parse(render_report(mission_run))
    truth = _table_after(page, "ground truth")
    rows = {r[0]: r[1] for r in truth[1:]}
    assert rows["goal error (true end to the true goal)"] == f"{judge['goal_error_m']:.2f} m"
    assert rows["goal reached (the true path's end, within 0.5 m x–y and height)"] == (
        "yes" if judge["reached"] else "no"
    )
    copy = tmp_path / "run"
    shutil.copytree(mission_run, copy)
    for reached, word in ((True, "goal reached"), (False, "goal missed")):
        doc = {**summary, "judge": {**judge, "reached": reached, "collision_free": True, "modes_ok": True}}
        (copy / "mission" / "summary.json").write_text(json.dumps(doc))
        assert f"Ground truth (simulation): {word}" in _parse(render_report(copy)).headings
    doc = {k: v for k, v in summary.items() if k not in ("judge", "source")}  # a replay: no truth
    (copy / "mission" / "summary.json").write_text(json.dumps(doc))
    (copy / "mission" / "truth.json").unlink()
    html = render_report(copy)
    assert "No ground truth" in html and "SIMULATED" not in html and "not checked against truth" in html


def test_every_iteration_states_the_bounds_of_the_route_ahead(mission_run):
    """Warm re-calibrations state uncertainty_m as cold ones do (before, only iteration 0 had them)."""
    for folder in sorted((mission_run / "mission").glob("iter-*")):
        waypoints = json.loads((folder / "waypoints.json").read_text())["waypoints"]
        bounds = [w.get("uncertainty_m") for w in waypoints[1:]]  # the first is where the robot is
        assert bounds and all(isinstance(b, float) and b > 0 for b in bounds), (folder.name, bounds)
    page = _parse(render_report(mission_run))
    assert all(row[7].endswith(" m") for row in _table_after(page, "iteration")[1:])  # largest bound


ROUND = {"iteration": 1, "reason": "the route ahead is blocked", "videos": 2, "error": None}


@pytest.mark.parametrize(
    "where",
    [
        (
            "summary.json",
            "reimagination",
            {"count": 1, "max": 2, "reasons": [ROUND["reason"]], "rounds": [ROUND]},
        ),
        ("iter-1/iteration.json", "reimagination", {k: v for k, v in ROUND.items() if k != "iteration"}),
    ],
)
def test_re_imagination_rounds_are_shown_with_their_reasons(mission_run, tmp_path, where):
    rel, key, value = where
    copy = tmp_path / "run"
    shutil.copytree(mission_run, copy)
    path = copy / "mission" / rel
    doc = json.loads(path.read_text())
    doc[key] = value
    path.write_text(json.dumps(doc))
    if rel != "summary.json":  # the summary's record of none would hide the iteration's own round
        summary = json.loads((copy / "mission" / "summary.json").read_text())
        (copy / "mission" / "summary.json").write_text(json.dumps({**summary, "reimagination": None}))
    page = _parse(render_report(copy))
    assert "Re-imaginations (1)" in page.headings
    records = next(t for t in page.tables if t[0] == ["iteration", "reason", "details"])
    assert records[1][:2] == ["1", "the route ahead is blocked"], records


def test_a_count_without_records_and_an_unreadable_file_are_said_not_hidden(mission_run, tmp_path):
    copy = tmp_path / "run"
    shutil.copytree(mission_run, copy)
    summary = json.loads((copy / "mission" / "summary.json").read_text())
    (copy / "mission" / "summary.json").write_text(json.dumps({**summary, "reimaginations": 2}))
    (copy / "mission" / "iter-1" / "trajectory.json").write_text("{not json")
    html = render_report(copy)
    assert "2 re-imagination(s) counted, but the files hold no record of them" in html
    assert "Some mission files could not be read" in html and "iter-1/trajectory.json" in html
    assert "1 plan(s)" in html  # the other iteration's plan is still drawn


def test_the_mission_report_renders_in_chromium(mission_run, browser):
    driver = browser.driver
    driver.get((mission_run / "report.html").resolve().as_uri())
    assert "tadreamer mission" in driver.title
    images = driver.execute_script("return Array.from(document.images).map(i => [i.alt, i.naturalWidth])")
    assert len(images) == 2 and all(w > 0 for _, w in images), images
    assert driver.execute_script("return window.tadreamerViewer.layers") == 4  # map, executed, truth, plan
    errors = [e for e in driver.get_log("browser") if e.get("level") in ("SEVERE", "ERROR")]
    assert not errors, errors
