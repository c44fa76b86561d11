"""The run report: one self-contained HTML file (figures embedded as base64 PNG, one inline script
for the rotatable 3D view, no external resources) built from the files of a run directory.

Sections: a banner when any part was simulated; the instruction, the navigation prompt and the
run's status; every imagine round with its candidates (thumbnails, verdicts, reasons); the
selected video's frames over its mode timeline; the geometric-feedback decisions; the imagined
cloud against the measured one before and after calibration (top and side views) with the
calibration's figures; depth-error maps with MADE and MARDE (when the observation has a ToF depth
image); the trajectory's top and side views by mode with take-offs and landings, the calibrated
and (in simulation) the true goal; a 3D view to rotate (:mod:`.viewer`); metrics, timings,
spend and versions. The outcome comes first: the ground-truth verdict of a simulated run, or what
a run on real data can check. A stage that did not run leaves its section saying so.
"""

from __future__ import annotations

import html
import math
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from tadreamer.errors import InputFileError, TadreamerError
from tadreamer.io.atomic import read_json, write_text_atomic
from tadreamer.io.calibrate_result import CalibrateResult

__all__ = ["render_report", "verdict_status", "write_report"]

_CSS = """
body{font-family:system-ui,-apple-system,'Segoe UI',sans-serif;margin:0;color:#222;background:#fafafa}
main{max-width:1200px;margin:0 auto;padding:1rem 1.5rem 3rem}
h1{font-size:1.6rem;margin:.5rem 0}h2{font-size:1.25rem;border-bottom:2px solid #ddd;padding-bottom:.2rem;
margin-top:2rem}h3{font-size:1.05rem;margin:1.2rem 0 .4rem}
.banner{background:#b00020;color:#fff;padding:.8rem 1.5rem;font-weight:600;font-size:1.05rem}
.status{display:inline-block;padding:.15rem .6rem;border-radius:.3rem;color:#fff;font-weight:600}
.ok,.reached{background:#2e7d32}.failed,.missed,.collides{background:#b00020}
.running,.interrupted,.doubt,.planned{background:#ef6c00}.doubtful{color:#ef6c00;font-weight:600}
table{border-collapse:collapse;margin:.4rem 0 1rem;font-size:.9rem;background:#fff}
th,td{border:1px solid #ddd;padding:.3rem .55rem;text-align:left;vertical-align:top}
th{background:#f0f0f0}td.num{text-align:right;font-variant-numeric:tabular-nums}
.valid{color:#2e7d32;font-weight:600}.invalid{color:#b00020;font-weight:600}
.selected{outline:3px solid #1f77b4}.card{display:inline-block;margin:.3rem;padding:.4rem;background:#fff;
border:1px solid #ddd;border-radius:.3rem;vertical-align:top;max-width:360px;font-size:.85rem}
figure{margin:.6rem 0}figure img{max-width:100%;height:auto;border:1px solid #ddd;background:#fff}
figcaption{font-size:.85rem;color:#555}.note{color:#555;font-size:.9rem}code{background:#eee;padding:0 .2rem}
blockquote{margin:.4rem 0;padding:.4rem .8rem;background:#fff;border-left:4px solid #1f77b4}
"""


def write_report(run_root: str | Path, path: str | Path | None = None) -> Path:
    """Render the report of the run in ``run_root`` and write it (atomically) to ``path``
    (default ``run_root/report.html``)."""
    root = Path(run_root)
    target = Path(path) if path is not None else root / "report.html"
    write_text_atomic(target, render_report(root))
    return target


def render_report(run_root: str | Path) -> str:
    """The report's HTML text for the run in ``run_root`` (reads ``run.json`` and the stage folders;
    a mission folder without run.json gets :func:`~tadreamer.report.mission.render_mission_report`)."""
    root = Path(run_root)
    from tadreamer.report.mission import has_mission, mission_section, render_mission_report

    if not (root / "run.json").exists() and has_mission(root):  # a mission folder (`tadreamer mission`)
        return render_mission_report(root)
    manifest = read_json(root / "run.json")
    if not isinstance(manifest, dict):
        raise InputFileError(root / "run.json", "expected the run manifest (a JSON object)")
    r = _Run(root, manifest)
    body = [
        r.banner(),
        "<main>",
        r.header(),
        r.imagination(),
        r.selected_video(),
        r.feedback(),
        r.calibration(),
        r.trajectory(),
        mission_section(root),
        r.view_3d(),
        r.metrics(),
        "</main>",
    ]
    title = f"tadreamer run {_e(root.name)}"
    return (
        "<!DOCTYPE html>\n<html lang='en'><head><meta charset='utf-8'>"
        f"<meta name='viewport' content='width=device-width, initial-scale=1'><title>{title}</title>"
        f"<style>{_CSS}</style></head><body>" + "\n".join(b for b in body if b) + "</body></html>\n"
    )


def _e(value: Any) -> str:
    return html.escape(str(value), quote=True)


def _num(value: Any, digits: int = 3, unit: str = "") -> str:
    if isinstance(value, bool):
        return "yes" if value else "no"
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "n/a"
    if isinstance(value, int) and not isinstance(value, bool):
        return f"{value}{unit}"  # counts (take-offs, repairs) stay whole numbers
    if isinstance(value, float):
        return f"{value:.{digits}f}{unit}"
    return _e(value)


def _table(head: Sequence[str], rows: Iterable[Sequence[Any]], numeric: Sequence[int] = ()) -> str:
    out = ["<table><tr>" + "".join(f"<th>{_e(h)}</th>" for h in head) + "</tr>"]
    for row in rows:
        cells = []
        for k, cell in enumerate(row):
            cls = " class='num'" if k in numeric else ""
            cells.append(f"<td{cls}>{cell}</td>")
        out.append("<tr>" + "".join(cells) + "</tr>")
    return "".join(out) + "</table>"


def _img(uri: str, alt: str, caption: str = "") -> str:
    cap = f"<figcaption>{caption}</figcaption>" if caption else ""
    return f"<figure><img src='{uri}' alt='{_e(alt)}'>{cap}</figure>"


class _Run:
    """The run folder's files, read on demand; each method renders one section."""

    def __init__(self, root: Path, manifest: Mapping[str, Any]) -> None:
        self.root = root
        self.m = manifest
        self.stages: Mapping[str, Any] = manifest.get("stages", {})

    def _json(self, rel: str) -> Any:
        path = self.root / rel
        return read_json(path) if path.is_file() else None

    def _done(self, stage: str) -> bool:
        return self.stages.get(stage, {}).get("status") == "ok"

    # ------------------------------------------------------------------ sections

    def banner(self) -> str:
        backends = self.m.get("backends_used") or {}
        sim = [f"{kind} ({v.get('backend')})" for kind, v in backends.items() if v.get("backend") == "sim"]
        obs = self.stages.get("observation", {}).get("source")
        if obs == "sim":
            sim.insert(0, "observation (simulator)")
        if not sim and not self.m.get("simulated"):
            return ""
        return (
            "<div class='banner' role='alert'>SIMULATED: "
            f"{_e(', '.join(sim) or 'sim backends')} — nothing in this report is a model's output or a "
            "real robot's measurement (tadreamer.sim)</div>"
        )

    def header(self) -> str:
        status = str(self.m.get("status", "unknown"))
        prompt = self._json("imagine/prompt.json") or {}
        instruction = prompt.get("instruction") or self.m.get("config", {}).get("observation", {}).get(
            "instruction"
        )
        if instruction is None and (self.root / "observation" / "instruction.txt").is_file():
            instruction = (self.root / "observation" / "instruction.txt").read_text(encoding="utf-8").strip()
        label, css = self.status()
        parts = [
            f"<h1>tadreamer run <code>{_e(self.root.name)}</code></h1>",
            f"<p>Status: <span class='status {css}'>{_e(label)}</span> · run {_e(status)} · created "
            f"{_e(self.m.get('created', ''))} · updated {_e(self.m.get('updated', ''))}</p>",
        ]
        if self.m.get("error"):
            parts.append(f"<p class='invalid'>Error: {_e(self.m['error'])}</p>")
        parts.append(self.outcome())
        parts.append("<h2>Instruction and navigation prompt</h2>")
        parts.append(f"<blockquote>{_e(instruction or '(none)')}</blockquote>")
        if prompt:
            parts.append(
                _table(
                    ["part", "text"],
                    [
                        ["route (d_route)", _e(prompt.get("route", ""))],
                        ["mode (d_mode)", _e(prompt.get("mode", ""))],
                        ["stop (d_stop)", _e(prompt.get("stop", ""))],
                        ["video prompt", _e(prompt.get("video_prompt", ""))],
                    ],
                )
            )
        else:
            parts.append("<p class='note'>The imagine stage wrote no navigation prompt.</p>")
        return "\n".join(parts)

    def doubts(self) -> list[Mapping[str, Any]]:
        """The decisions that accepted a candidate with doubts (taken again after rejections)."""
        return [d for d in self.m.get("decisions", []) if d.get("decision") == "accepted-with-doubts"]

    def status(self) -> tuple[str, str]:
        """The status shown, and its CSS class: the ground-truth verdict where there is one (a
        simulated run), else the run's status; a plan accepted with doubts says so."""
        status = str(self.m.get("status", "unknown"))
        verdict = self.m.get("verdict") or {}
        if verdict and "error" not in verdict:
            word = verdict_status(verdict)
            css = "reached" if word == "reached" else "missed"
            return (f"goal {word}" if word in ("reached", "missed") else word), css
        if status != "ok":
            return status, status if status in ("failed", "running", "interrupted") else "failed"
        if self.doubts():
            return "planned, with doubts (not checked against truth)", "doubt"
        return "planned (real data: not checked against truth)", "planned"

    def outcome(self) -> str:
        """What the run achieved: the ground-truth verdict (simulation), else what can be checked."""
        parts = ["<h2>Outcome</h2>"]
        verdict = self.m.get("verdict") or {}
        if verdict.get("error"):
            parts.append(f"<p class='invalid'>The run could not be judged: {_e(verdict['error'])}</p>")
        elif verdict:
            parts.append(_verdict_table(verdict))
        for d in self.doubts():
            parts.append(
                f"<p class='doubtful'>Accepted with doubts: {_e(d.get('candidate', ''))} — "
                f"{_e(d.get('reason', ''))}</p>"
            )
        checks = self._checkable()
        if checks:
            head = "What the run itself can check"
            head += "" if verdict else " (no ground truth on real data)"
            parts.append(f"<h3>{head}</h3>" + _table(["check", "value"], checks, (1,)))
        if len(parts) == 1:
            parts.append("<p class='note'>Nothing was planned, so there is nothing to check.</p>")
        return "\n".join(parts)

    def _checkable(self) -> list[list[str]]:
        """Figures a run on real data can be checked by: the planned end against the calibrated
        goal, the unobserved and imagined length, the waypoints' bounds (when calibrated with them)."""
        doc = self._json("plan/trajectory.json")
        waypoints = self._json("plan/waypoints.json") or self._json("calibrate/waypoints.json")
        rows: list[list[str]] = []
        if doc and doc.get("samples"):
            end = np.asarray(doc["samples"][-1]["position"], dtype=float)
            if waypoints and waypoints.get("waypoints"):
                goal = np.asarray(waypoints["waypoints"][-1]["position"], dtype=float)
                rows.append(
                    [
                        "planned end to the calibrated goal (last waypoint)",
                        _num(float(np.linalg.norm(end - goal)), 2, " m"),
                    ]
                )
            m = doc.get("metrics", {})
            if "unobserved_length_m" in m:
                rows.append(
                    [
                        "length through unobserved space",
                        f"{_num(m['unobserved_length_m'], 2, ' m')} "
                        f"({_num(100 * float(m.get('unobserved_fraction', 0.0)), 0, ' %')} of the path)",
                    ]
                )
            if "imagined_length_m" in m:
                rows.append(["length over imagined geometry only", _num(m["imagined_length_m"], 2, " m")])
        found = self._bounds(len((waypoints or {}).get("waypoints", [])))
        bounds = [] if found is None else found.tolist()
        if bounds:
            rows.append(
                [
                    "waypoint bounds (uncertainty per waypoint)",
                    f"{_num(min(bounds), 2)}–{_num(max(bounds), 2, ' m')}, last {_num(bounds[-1], 2, ' m')}",
                ]
            )
        return rows

    def imagination(self) -> str:
        parts = ["<h2>Imagined candidate videos</h2>"]
        folders = [("imagine", self._json("imagine/imagine.json"))]
        for entry in self.m.get("feedback", {}).get("corrective", []):
            folders.append((entry["folder"], self._json(f"{entry['folder']}/imagine.json")))
        attempts = self.m.get("feedback", {}).get("attempts", [])
        tried: dict[str, Any] = {}
        for a in attempts:  # the last verdict of a candidate counts (a doubtful one may be taken again)
            tried[str(a.get("candidate"))] = a
        accepted = next(
            (str(a["candidate"]) for a in attempts if str(a.get("verdict", "")).startswith("accepted")), None
        )
        any_round = False
        shown = 0  # rounds numbered through the run: a corrective round continues the count
        for folder, record in folders:
            if not record:
                continue
            selection = record.get("selection") or {}
            for rnd in record.get("rounds", []):
                any_round = True
                shown += 1
                fix = rnd.get("prompt", {}).get("fix") or ""
                where = (
                    ""
                    if folder == "imagine"
                    else f" — corrective, from geometric feedback ({_e(folder)}/round-{rnd['round']})"
                )
                parts.append(
                    f"<h3>Round {shown}{where}: {rnd.get('valid', 0)}/{len(rnd.get('candidates', []))} "
                    "valid</h3>"
                )
                if fix:
                    parts.append(f"<p>Corrective prompt P_fix: <em>{_e(fix)}</em></p>")
                cards = []
                prefix = "" if folder == "imagine" else f"{Path(folder).name}/"  # as the pipeline names them
                for c in rnd.get("candidates", []):
                    name = f"{prefix}round-{rnd['round']}/candidate-{c['candidate']}"
                    attempt = tried.get(name)
                    if accepted is not None:  # the candidate the plan was made from
                        chosen = name == accepted
                    else:
                        chosen = folder == "imagine" and (
                            selection.get("round"),
                            selection.get("candidate"),
                        ) == (
                            rnd["round"],
                            c["candidate"],
                        )
                    cards.append(self._candidate_card(folder, name, c, chosen, attempt))
                parts.append("<div>" + "".join(cards) + "</div>")
        if not any_round:
            parts.append("<p class='note'>No imagine round finished in this run.</p>")
        elif (sel := (folders[0][1] or {}).get("selection")) is not None:
            parts.append(
                f"<p>VLM selection: <b>round {sel['round']}, candidate {sel['candidate']}</b> — "
                f"{_e(sel.get('reason', ''))}</p>"
            )
        return "\n".join(parts)

    def _candidate_card(
        self, folder: str, name: str, c: Mapping[str, Any], chosen: bool, attempt: Mapping[str, Any] | None
    ) -> str:
        from tadreamer.report.figures import png_data_uri, thumbnail_strip

        verdict = (
            "<span class='valid'>valid</span>" if c.get("valid") else "<span class='invalid'>invalid</span>"
        )
        reasons = "; ".join(c.get("violations", [])) or ("no violation" if c.get("valid") else "")
        thumb = "<p class='note'>(no video)</p>"
        if c.get("video"):
            frames = _three_frames(self.root / folder / str(c["video"]))
            if frames is not None:
                uri = png_data_uri(thumbnail_strip(frames))
                thumb = f"<img src='{uri}' alt='{_e(name)}: first, middle and last frame'>"
        extra = ""
        if attempt is not None:
            verdict_word = str(attempt.get("verdict"))
            doubtful = verdict_word == "accepted-with-doubts" or (
                verdict_word == "accepted" and attempt.get("tolerated_doubts")
            )
            if doubtful:
                extra = "<br>geometric feedback: <b class='doubtful'>accepted with doubts</b>"
            else:
                extra = f"<br>geometric feedback: <b>{_e(verdict_word)}</b>"
            if attempt.get("reasons") and (doubtful or verdict_word != "accepted"):
                extra += f" — {_e('; '.join(attempt['reasons']))}"
        cls = "card selected" if chosen else "card"
        return (
            f"<div class='{cls}'>{thumb}<br><b>{_e(name)}</b> (seed {_e(c.get('seed'))}): {verdict}"
            f"<br>{_e(reasons)}{extra}</div>"
        )

    def selected_video(self) -> str:
        from tadreamer.report.figures import figure_data_uri, timeline_figure
        from tadreamer.types import ModeTimeline

        parts = ["<h2>Selected video and mode timeline</h2>"]
        from tadreamer.io.reconstruct_record import RECONSTRUCT_FILE, read_reconstruct_record

        if not (self.root / "reconstruct" / RECONSTRUCT_FILE).is_file():
            parts.append("<p class='note'>No video was reconstructed in this run.</p>")
            return "\n".join(parts)
        try:
            recon = read_reconstruct_record(self.root / "reconstruct")
            video = self.root / recon.video
            modes = self._json(recon.modes) or {}
            from tadreamer.io.video import sample_frames

            sampled = sample_frames(video, max(0.5, _duration(modes) / 8))
            timeline = ModeTimeline.from_dict(modes, duration_s=sampled.info.duration_s)
            fig = timeline_figure(sampled.frames, sampled.times, timeline)
            parts.append(
                _img(
                    figure_data_uri(fig),
                    "selected video frames and mode timeline",
                    f"{_e(recon.candidate)} ({_e(recon.video)}); modes from {_e(recon.modes)}; "
                    f"reconstructed by {_e(recon.backend)}: {recon.frames} frames, "
                    f"{recon.points} points, first-frame hfov {_num(recon.hfov_deg, 1, '°')}",
                )
            )
        except (TadreamerError, KeyError, ValueError) as exc:
            parts.append(f"<p class='invalid'>The selected video could not be shown: {_e(exc)}</p>")
        return "\n".join(parts)

    def feedback(self) -> str:
        parts = ["<h2>Geometric feedback</h2>"]
        decisions = self.m.get("decisions", [])
        if not decisions:
            parts.append("<p class='note'>No decision was recorded (the run stopped before calibration).</p>")
            return "\n".join(parts)
        rows = [
            [
                _e(d.get("stage")),
                (
                    f"<span class='doubtful'>{_e(d.get('decision'))}</span>"
                    if "doubt" in str(d.get("decision"))
                    else _e(d.get("decision"))
                ),
                _e(d.get("candidate", "")),
                _e(d.get("reason", "")),
            ]
            for d in decisions
        ]
        parts.append(_table(["stage", "decision", "candidate", "reason"], rows))
        return "\n".join(parts)

    def calibration(self) -> str:
        parts = ["<h2>Calibration: imagined against measured</h2>"]
        accepted = self._calibration_block("", "the accepted attempt")
        if accepted is None:
            parts.append("<p class='note'>No video was calibrated and accepted in this run.</p>")
        else:
            block, result = accepted
            parts.append(block)
            if result is not None:
                parts.append(self._depth(result))
        attempts = {int(a.get("attempt", 0)): a for a in self.m.get("feedback", {}).get("attempts", [])}
        folders = sorted(
            (p for p in (self.root / "feedback").glob("attempt-*") if (p / "calibrate").is_dir()),
            key=lambda p: int(p.name.split("-")[-1]) if p.name.split("-")[-1].isdigit() else 0,
        )
        if folders:
            parts.append(
                "<h3>Every other attempt (geometric feedback)</h3><p class='note'>Each candidate that was "
                "reconstructed and calibrated but not used, with why.</p>"
            )
        for folder in folders:
            number = int(folder.name.split("-")[-1]) if folder.name.split("-")[-1].isdigit() else 0
            a = attempts.get(number, {})
            why = "; ".join(a.get("reasons", [])) or _plan_failure(self.m, number)
            title = f"attempt {number}: {a.get('candidate', '?')} — {a.get('verdict', 'not used')}" + (
                f" ({why})" if why else ""
            )
            attempt = self._calibration_block(f"feedback/{folder.name}/", f"attempt {number}")
            if attempt is not None:
                parts.append(f"<h4>{_e(title)}</h4>" + attempt[0])
        return "\n".join(parts)

    def _calibration_block(self, prefix: str, what: str) -> tuple[str, CalibrateResult | None] | None:
        """The figures table and the clouds figure of the calibration under ``prefix``
        (``""``: the run's own calibrate/; ``feedback/attempt-K/``: an attempt's) with the result
        read (None when it could not be read: the block says why), or None without one."""
        from tadreamer.io.calibrate_result import read_calibrate_result

        folder = self.root / f"{prefix}calibrate"
        if not (folder / "metrics.json").is_file() or not (folder / "calibration.json").is_file():
            return None
        try:
            result = read_calibrate_result(folder)
        except TadreamerError as exc:
            return f"<p class='invalid'>The calibration could not be read: {_e(exc)}</p>", None
        from tadreamer.io.clouds import read_cloud
        from tadreamer.io.observation import read_observation
        from tadreamer.report.figures import figure_data_uri
        from tadreamer.report.plots import calibration_figure
        from tadreamer.scaled_transform import rotation_angle

        c = result.calibration
        rows = [
            ["method", _e(c.method)],
            ["scale S* (x forward, y left, z up)", _e(np.round(c.scale, 4).tolist())],
            ["κ = s_y / s_x", _num(c.kappa, 4)],
            ["rotation", _num(math.degrees(rotation_angle(c.rotation)), 2, "°")],
            ["translation (m)", _e(np.round(c.translation, 3).tolist())],
            ["trimmed RMSE", _num(float(c.rmse), 4, " m")],
            ["overlap (share of matched points)", _num(float(c.overlap), 3)],
            ["iterations / converged", f"{c.iterations} / {'yes' if c.converged else 'no'}"],
            ["points imagined / measured", f"{result.imagined_points} / {result.measured_points}"],
            ["warnings", _e("; ".join(str(w) for w in c.warnings) or "none")],
            [
                "grounding",
                (
                    "<span class='valid'>usable</span>"
                    if result.grounding is not None and result.grounding.usable
                    else "<span class='invalid'>rejected</span>"
                ),
            ],
        ]
        parts = [_table(["figure", "value"], rows)]
        try:
            imagined = read_cloud(self.root / f"{prefix}reconstruct" / "imagined.ply").points
            obs = read_observation(self.root / "observation")
            fig = calibration_figure(
                imagined,
                obs.measured_in_start().points,
                c.apply_points(imagined),
                summary=f"{what}: RMSE {_num(float(c.rmse), 3)} m, overlap {_num(float(c.overlap), 2)}",
            )
            parts.append(
                _img(
                    figure_data_uri(fig),
                    f"{what}: imagined and measured clouds before and after calibration",
                    "start frame: imagined (colour) over measured (black), top (x–y) and side (x–z) views",
                )
            )
        except (TadreamerError, KeyError, ValueError) as exc:
            parts.append(f"<p class='invalid'>The clouds could not be drawn: {_e(exc)}</p>")
        return "\n".join(parts), result

    def _depth(self, result: CalibrateResult) -> str:
        depth, images = result.depth, result.depth_images
        if not depth or images is None:
            return (
                "<h3>Depth errors</h3><p class='note'>The observation has no ToF depth image to compare "
                "with.</p>"
            )
        from tadreamer.report.figures import depth_error_figure, figure_data_uri

        before, after = depth["before"], depth["after"]
        titles = (
            f"before: MADE {_num(before['made_m'], 3)} m, MARDE {_num(before['marde_percent'], 1)} %",
            f"after: MADE {_num(after['made_m'], 3)} m, MARDE {_num(after['marde_percent'], 1)} %",
        )
        fig = depth_error_figure(images.reference, images.before, images.after, titles)
        rows = [
            [label, _num(e["made_m"], 3), _num(e["marde_percent"], 2), _e(e["valid_pixels"])]
            for label, e in (("before calibration", before), ("after calibration", after))
        ]
        return (
            "<h3>Depth errors against the ToF depth image</h3>"
            + _table(["imagined cloud", "MADE (m)", "MARDE (%)", "common valid pixels"], rows, (1, 2, 3))
            + _img(figure_data_uri(fig), "depth error maps", "rendered into the ToF camera (z-buffer)")
        )

    def trajectory(self) -> str:
        parts = ["<h2>Trajectory</h2>"]
        if not (self.root / "plan" / "trajectory.json").is_file():
            parts.append("<p class='note'>No trajectory was planned in this run.</p>")
            return "\n".join(parts)
        from tadreamer.io.observation import read_observation
        from tadreamer.io.trajectory import read_trajectory
        from tadreamer.io.waypoints import read_waypoints
        from tadreamer.report.figures import figure_data_uri, trajectory_views_figure

        try:
            doc = read_trajectory(self.root / "plan" / "trajectory.json")
            waypoints = read_waypoints(self.root / "plan" / "waypoints.json")
            obs = read_observation(self.root / "observation")
            samples = (self._json("plan/trajectory.json") or {}).get("samples", [])
            n = len(doc.trajectory.position)
            imagined = np.array([bool(x.get("imagined")) for x in samples], dtype=bool)
            unobserved = np.array([bool(x.get("unobserved")) for x in samples], dtype=bool)
            goal = waypoints.positions[-1] if len(waypoints) else None
            fig = trajectory_views_figure(
                doc.trajectory,
                obs.measured_in_world().points,
                waypoints,
                imagined=imagined if len(imagined) == n else None,
                goal=goal,
                true_goal=self._true_goal(),
                bounds=self._bounds(len(waypoints)),
                unobserved=unobserved if len(unobserved) == n else None,
            )
            parts.append(
                _img(
                    figure_data_uri(fig),
                    "trajectory top and side views by mode",
                    "world frame: ground (green) and air (blue) over the measured map (grey); dashed where "
                    "the path rests on imagined geometry only; a pink band under it where it runs through "
                    "unobserved space; ▲ take-off, ▼ landing, ✕ calibrated goal"
                    + (", ★ true goal (simulation)" if self._true_goal() is not None else ""),
                )
            )
            m = doc.metrics
            rows = [
                [label, _num(m[key], digits, unit)]
                for key, label, digits, unit in _TRAJECTORY_METRICS
                if key in m
            ]
            parts.append(_table(["metric", "value"], rows, (1,)))
            warnings = m.get("warnings") or []
            if warnings:
                parts.append(
                    "<p class='doubtful'>Planner warnings:</p><ul>"
                    + "".join(f"<li>{_e(w)}</li>" for w in warnings)
                    + "</ul>"
                )
        except (TadreamerError, KeyError, ValueError) as exc:
            parts.append(f"<p class='invalid'>The trajectory could not be drawn: {_e(exc)}</p>")
        return "\n".join(parts)

    def view_3d(self) -> str:
        """The measured map, the calibrated imagined cloud and the trajectory by mode, rotatable."""
        from tadreamer.io.observation import read_observation
        from tadreamer.report.figures import UNOBSERVED_COLOUR
        from tadreamer.report.plots import MODE_COLOURS
        from tadreamer.report.viewer import Layer, viewer_html
        from tadreamer.types import Mode

        parts = ["<h2>3D view</h2>"]
        try:
            obs = read_observation(self.root / "observation")
        except TadreamerError as exc:
            parts.append(f"<p class='note'>No observation to show: {_e(exc)}</p>")
            return "\n".join(parts)
        layers = []
        calib = self._json("calibrate/calibration.json")
        ply = self.root / "reconstruct" / "imagined.ply"
        if calib and ply.is_file():
            from tadreamer.frames import transform_points
            from tadreamer.io.clouds import read_cloud
            from tadreamer.scaled_transform import ScaledTransform

            try:
                imagined = read_cloud(ply).points
                transform = ScaledTransform(calib["scale"], calib["rotation"], calib["translation"])
                world = transform_points(np.asarray(obs.T_world_start), transform.apply(imagined))
                layers.append(Layer("imagined cloud, calibrated", world, "#ff9f4a"))
            except (TadreamerError, KeyError, ValueError) as exc:
                parts.append(f"<p class='invalid'>The imagined cloud could not be read: {_e(exc)}</p>")
        layers.append(Layer("measured map", obs.measured_in_world().points, "#555555"))
        doc = self._json("plan/trajectory.json")
        if doc and doc.get("samples"):
            samples = doc["samples"]
            modes = [str(x.get("mode")) for x in samples]
            colours = [MODE_COLOURS.get(Mode(m), "#000") if m in ("ground", "air") else "#000" for m in modes]
            layers.append(
                Layer(
                    "trajectory (green ground, blue air; dashed: imagined only; pink band: unobserved)",
                    np.array([x["position"] for x in samples], dtype=float),
                    MODE_COLOURS[Mode.AIR],
                    kind="path",
                    colors=colours[:-1],
                    dashed=[bool(x.get("imagined")) for x in samples[:-1]],
                    banded=[bool(x.get("unobserved")) for x in samples[:-1]],
                    band_color=UNOBSERVED_COLOUR,
                )
            )
        parts.append(viewer_html(layers))
        return "\n".join(parts)

    def _bounds(self, n: int) -> np.ndarray | None:
        """Each planned waypoint's bound ``uncertainty_m`` (m) when the calibration gave them."""
        for rel in ("plan/waypoints.json", "calibrate/waypoints.json", "calibrate/calibration.json"):
            doc = self._json(rel) or {}
            listed = doc.get("waypoints")
            rows = listed.get("waypoints") if isinstance(listed, dict) else listed
            values = [w.get("uncertainty_m") for w in rows or [] if isinstance(w, dict)]
            if len(values) == n and all(isinstance(v, int | float) for v in values):
                return np.asarray(values, dtype=float)
        return None

    def _true_goal(self) -> np.ndarray | None:
        """The simulator's goal (the true route's end, ``world``) when the observation is simulated."""
        route = self._json("observation/route_world.json")
        if not route or not (self.root / "observation" / "scenario.json").is_file():
            return None
        try:
            return np.asarray(route["waypoints"][-1]["position"], dtype=float)
        except (KeyError, IndexError, TypeError):
            return None

    def metrics(self) -> str:
        parts = ["<h2>Stages, timings, spend and versions</h2>"]
        rows = [
            [_e(name), _e(entry.get("status")), _num(entry.get("seconds"), 2, " s")]
            for name, entry in self.stages.items()
            if name != "report"
        ]
        parts.append(_table(["stage", "status", "wall time"], rows, (2,)))
        spend = self.m.get("spend") or {}
        if spend:
            parts.append(
                "<h3>Spend</h3>" + _table(["item", "total"], [[_e(k), _e(v)] for k, v in spend.items()], (1,))
            )
        backends = self.m.get("backends_used") or {}
        if backends:
            rows = [[_e(kind), _e(v.get("backend")), _e(v.get("model", ""))] for kind, v in backends.items()]
            parts.append("<h3>Backends</h3>" + _table(["part", "backend", "model"], rows))
        versions = self.m.get("versions") or {}
        parts.append(
            "<h3>Versions</h3>"
            + _table(["package", "version"], [[_e(k), _e(v)] for k, v in versions.items()])
        )
        return "\n".join(parts)


#: The trajectory metrics the report shows: key, human name, digits, unit.
_TRAJECTORY_METRICS = (
    ("length_m", "length", 2, " m"),
    ("duration_s", "duration", 1, " s"),
    ("time_ground_s", "time on the ground", 1, " s"),
    ("time_air_s", "time in the air", 1, " s"),
    ("takeoffs", "take-offs", 0, ""),
    ("landings", "landings", 0, ""),
    ("min_clearance_m", "smallest clearance to the map", 2, " m"),
    ("energy_j", "energy (estimate)", 0, " J"),
    ("unobserved_length_m", "length through unobserved space", 2, " m"),
    ("imagined_length_m", "length over imagined geometry only", 2, " m"),
)


def _plan_failure(manifest: Mapping[str, Any], attempt: int) -> str:
    """Why attempt ``attempt`` was not used when no calibration warning said so (its plan failed)."""
    for d in manifest.get("decisions", []):
        if d.get("attempt") == attempt and d.get("decision") not in ("accepted", "next-candidate"):
            return str(d.get("reason", ""))
    return ""


def verdict_status(verdict: Mapping[str, Any]) -> str:
    """One word for a ground-truth verdict (run.json's ``verdict``): ``reached`` (every check
    passed), else the first failed check's ``missed`` (goal), ``collides``, ``wrong modes``;
    ``nothing planned`` without a trajectory. The report and the CLI's summary say the same."""
    if verdict.get("goal_error_m") is None:
        return "nothing planned"
    for key, word in (("reached", "missed"), ("collision_free", "collides"), ("modes", "wrong modes")):
        if not verdict.get(key):
            return word
    return "reached"


def _yes(value: Any, yes: str, no: str) -> str:
    if value is None:
        return "<span class='note'>n/a</span>"
    return f"<span class='valid'>{yes}</span>" if value else f"<span class='invalid'>{no}</span>"


def _verdict_table(v: Mapping[str, Any]) -> str:
    tol = v.get("goal_tolerance_m")
    modes = "→".join(v.get("planned_modes") or []) or "none"
    rows = [
        [
            "goal reached",
            _yes(v.get("reached"), "yes", "no") + f" (within {_num(tol, 2, ' m')}, x–y and height)",
        ],
        ["goal error (trajectory end to the true goal)", _num(v.get("goal_error_m"), 2, " m")],
        ["collision-free against the exact scene", _yes(v.get("collision_free"), "yes", "no")],
        [
            "mode sequence",
            _yes(v.get("modes"), "as expected", "not as expected")
            + f": {_e(modes)} (expected {_e('→'.join(v.get('expected_modes') or []))})",
        ],
    ]
    if v.get("note"):
        rows.append(["note", _e(v["note"])])
    return (
        "<p>Judged against the simulated scenario's ground truth "
        f"(<code>{_e(v.get('scenario', ''))}</code>), as <code>tadreamer bench pipeline</code> does:</p>"
        + _table(["ground truth", "result"], rows)
    )


def _three_frames(video: Path) -> list[np.ndarray] | None:
    from tadreamer.io.video import read_video

    try:
        frames, _ = read_video(video)
    except TadreamerError:
        return None
    n = len(frames)
    return [frames[0], frames[n // 2], frames[-1]]


def _duration(modes: Mapping[str, Any]) -> float:
    d = modes.get("duration_s")
    return float(d) if isinstance(d, int | float) else 5.0
