"""The run report: one self-contained HTML file, checked as text and in a real headless browser."""

from __future__ import annotations

import json
import re
import shutil

import pytest

from tadreamer.report.html import render_report, write_report

pytestmark = pytest.mark.slow


def test_the_report_is_self_contained_and_has_every_section(finished_run):
    html = (finished_run / "report.html").read_text(encoding="utf-8")
    assert html.startswith("<!DOCTYPE html>") and "SIMULATED" in html
    for heading in (
        "Instruction and navigation prompt", "Imagined candidate videos", "Selected video and mode timeline",
        "Geometric feedback", "Calibration: imagined against measured", "Depth errors against the ToF",
        "Trajectory", "Stages, timings, spend and versions",
    ):  # fmt: skip
        assert heading in html, heading
    sources = re.findall(r"<img src='([^']+)'", html)
    assert len(sources) >= 6 and all(s.startswith("data:image/png;base64,") for s in sources)
    assert not re.search(r"(src|href)=['\"]?(https?:|//|file:)", html)  # nothing fetched from anywhere
    scripts = re.findall(r"<script([^>]*)>", html)
    assert scripts == [" type='application/json' id='td3d-data'", ""]  # the 3D view's data and code, inline
    assert "fetch(" not in html and "XMLHttpRequest" not in html and "import(" not in html
    prompt = json.loads((finished_run / "imagine" / "prompt.json").read_text())
    assert prompt["route"] in html.replace("&#x27;", "'")
    assert "MADE" in html and "MARDE" in html and "take-off" in html


def test_a_simulated_run_states_its_ground_truth_verdict_and_the_status_follows_it(finished_run, tmp_path):
    verdict = json.loads((finished_run / "run.json").read_text())["verdict"]
    assert {"reached", "collision_free", "modes", "goal_error_m"} <= set(verdict)
    assert verdict["source"] == "sim"
    html = render_report(finished_run)
    assert "Judged against the simulated scenario's ground truth" in html
    assert f"{verdict['goal_error_m']:.2f} m" in html
    shown = "goal reached" if verdict["success"] else "goal missed"
    assert shown in html
    # the same run, had it missed the goal: no green status
    run = tmp_path / "run"
    shutil.copytree(finished_run, run)
    manifest = json.loads((run / "run.json").read_text())
    manifest["verdict"] = {**verdict, "reached": False, "success": False, "goal_error_m": 2.46}
    (run / "run.json").write_text(json.dumps(manifest))
    missed = render_report(run)
    assert "<span class='status missed'>goal missed</span>" in missed and "2.46 m" in missed
    assert "status ok" not in missed and "status reached" not in missed


def test_a_run_on_real_data_says_what_it_can_check(finished_run, tmp_path):
    run = tmp_path / "run"
    shutil.copytree(finished_run, run)
    manifest = json.loads((run / "run.json").read_text())
    del manifest["verdict"]
    manifest["decisions"] = [
        {"stage": "feedback", "decision": "accepted-with-doubts", "candidate": "round-1/candidate-2",
         "reason": "unobservable-axis in every candidate"}
    ]  # fmt: skip
    (run / "run.json").write_text(json.dumps(manifest))
    for rel in ("plan/waypoints.json", "calibrate/waypoints.json", "calibrate/calibration.json"):
        doc = json.loads((run / rel).read_text())  # a calibration from before the bounds: none
        rows = doc["waypoints"]["waypoints"] if rel.endswith("calibration.json") else doc["waypoints"]
        for w in rows:
            w.pop("uncertainty_m", None)
        (run / rel).write_text(json.dumps(doc))
    html = render_report(run)
    assert "planned end to the calibrated goal" in html and "length through unobserved space" in html
    assert "length over imagined geometry only" in html and "no ground truth on real data" in html
    assert "status doubt" in html and "Accepted with doubts" in html and "goal reached" not in html
    assert "waypoint bounds" not in html  # none were calibrated
    waypoints = json.loads((run / "plan" / "waypoints.json").read_text())
    for k, w in enumerate(waypoints["waypoints"]):
        w["uncertainty_m"] = 0.1 + 0.05 * k
    (run / "plan" / "waypoints.json").write_text(json.dumps(waypoints))
    last = 0.1 + 0.05 * (len(waypoints["waypoints"]) - 1)
    assert f"0.10–{last:.2f} m, last {last:.2f} m" in render_report(run)  # shown when present


def test_a_failed_run_shows_every_attempts_geometry_and_numbers_rounds_through(finished_run, tmp_path):
    run = tmp_path / "run"
    shutil.copytree(finished_run, run)
    attempt = run / "feedback" / "attempt-1"
    attempt.mkdir(parents=True)
    for stage in ("reconstruct", "calibrate"):
        shutil.move(run / stage, attempt / stage)
    shutil.rmtree(run / "plan")
    manifest = json.loads((run / "run.json").read_text())
    manifest.update(status="failed", error="no candidate video could be grounded and planned")
    manifest["feedback"]["attempts"][0]["verdict"] = "rejected"
    manifest["feedback"]["attempts"][0]["reasons"] = ["plan-infeasible: segment 0 is blocked"]
    corrective = run / "feedback" / "imagine-1"
    shutil.copytree(run / "imagine", corrective)
    manifest["feedback"]["corrective"] = [{"folder": "feedback/imagine-1"}]
    (run / "run.json").write_text(json.dumps(manifest))
    html = render_report(run)
    assert "No video was calibrated and accepted in this run." in html
    assert "attempt 1: " in html and "plan-infeasible: segment 0 is blocked" in html
    assert "attempt 1: imagined and measured clouds before and after calibration" in html
    rounds = re.findall(r"<h3>Round (\d+)", html)
    assert rounds == [str(k) for k in range(1, len(rounds) + 1)] and len(rounds) >= 2  # not "Round 1" again
    assert "corrective, from geometric feedback (feedback/imagine-1/round-1)" in html


def test_a_run_that_stopped_early_still_gets_a_report_saying_so(finished_run, tmp_path):
    run = tmp_path / "run"
    shutil.copytree(finished_run, run)
    for stage in ("reconstruct", "calibrate", "plan"):
        shutil.rmtree(run / stage)
    manifest = json.loads((run / "run.json").read_text())
    manifest.update(status="failed", error="imagine: no valid candidate in 3 round(s)", decisions=[])
    (run / "run.json").write_text(json.dumps(manifest))
    html = render_report(run)
    assert "no valid candidate in 3 round(s)" in html
    assert "No video was reconstructed in this run." in html and "No trajectory was planned" in html
    path = write_report(run, tmp_path / "out.html")
    assert path.read_text(encoding="utf-8") == html


def test_the_report_renders_in_chromium_without_errors_and_with_every_image(finished_run, browser):
    driver = browser.driver
    driver.get((finished_run / "report.html").resolve().as_uri())
    assert "tadreamer run" in driver.title
    assert driver.execute_script("return document.readyState") == "complete"
    images = driver.execute_script(
        "return Array.from(document.images).map(i => [i.alt, i.complete, i.naturalWidth, i.naturalHeight])"
    )
    assert len(images) >= 6
    broken = [alt for alt, complete, w, h in images if not (complete and w > 0 and h > 0)]
    assert not broken, broken
    errors = [e for e in driver.get_log("browser") if e.get("level") in ("SEVERE", "ERROR")]
    assert not errors, errors
    banner = driver.execute_script("return document.querySelector('.banner').innerText")
    assert banner.startswith("SIMULATED")
    sections = driver.execute_script(
        "return Array.from(document.querySelectorAll('h2')).map(h => h.innerText)"
    )
    assert "Trajectory" in sections and "Geometric feedback" in sections and "3D view" in sections
    assert sections.index("Outcome") < sections.index("Imagined candidate videos")


def test_the_3d_view_draws_and_rotates_in_chromium(finished_run, browser):
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.by import By

    driver = browser.driver
    driver.get((finished_run / "report.html").resolve().as_uri())
    assert driver.execute_script("return window.tadreamerViewer.layers") == 3  # imagined, measured, path
    canvas = driver.find_element(By.ID, "td3d")
    driver.execute_script("arguments[0].scrollIntoView()", canvas)
    drawn = "return document.getElementById('td3d').toDataURL()"
    blank = driver.execute_script(
        "var c = document.createElement('canvas'); c.width = 960; c.height = 560;"
        "var x = c.getContext('2d'); x.fillStyle = '#fff'; x.fillRect(0, 0, 960, 560); return c.toDataURL()"
    )
    before = driver.execute_script(drawn)
    assert before != blank  # something is drawn
    yaw = driver.execute_script("return window.tadreamerViewer.state.yaw")
    ActionChains(driver).move_to_element(canvas).click_and_hold().move_by_offset(120, 40).release().perform()
    assert driver.execute_script("return window.tadreamerViewer.state.yaw") != yaw
    assert driver.execute_script(drawn) != before  # the drag rotated the view
    driver.find_element(By.CSS_SELECTOR, "#td3d-box button[data-view='top']").click()
    assert driver.execute_script("return window.tadreamerViewer.state.pitch") > 1.5
    errors = [e for e in driver.get_log("browser") if e.get("level") in ("SEVERE", "ERROR")]
    assert not errors, errors


def test_the_3d_view_bands_the_samples_the_trajectory_file_marks_unobserved(finished_run):
    html = (finished_run / "report.html").read_text(encoding="utf-8")
    data = json.loads(html.split("id='td3d-data'>", 1)[1].split("</script>", 1)[0])
    samples = json.loads((finished_run / "plan" / "trajectory.json").read_text())["samples"]
    flags = [bool(s["unobserved"]) for s in samples[:-1]]
    assert any(flags)  # notice: the landing behind the cabinets passes space no sensor ray crossed
    (path,) = [layer for layer in data["layers"] if layer["kind"] == "path"]
    assert path["band"] == flags and "pink band: unobserved" in path["name"]
    assert "a pink band under it where it runs through unobserved space" in html
