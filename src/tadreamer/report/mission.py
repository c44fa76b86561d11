"""The report's mission section, from the files ``tadreamer mission`` writes (``RUN/mission/``,
:mod:`tadreamer.mission.files`), and the whole page for a mission folder (it has no run.json).

What it reads, all optional and each checked as it is read (a file that cannot be read makes its
part of the section say so, never the whole report fail):

- ``mission/summary.json``: ``status``, ``reason``, ``loop``, the counts, ``seconds``,
  ``iteration_s``, ``notes``, ``config.max_map_points``; in simulation ``source: "sim"`` and
  ``judge`` (``reached``, ``collision_free``, ``modes_ok`` (or ``modes``), ``success``,
  ``goal_error_m``; ``true_goal`` and ``expected_modes`` when given);
- ``mission/iter-K/iteration.json`` (``t``, ``position``, ``mode``, ``map.points``,
  ``recalibration.how``, ``plan_error``, ``until``, ``stopped_by``, ``seconds.iteration_s``,
  ``warnings``), ``calibration.json`` (``calibration.rmse``, ``calibration.overlap``),
  ``waypoints.json`` (each waypoint's ``uncertainty_m``: the bounds of the route ahead) and
  ``trajectory.json`` (``samples[].position``, ``samples[].mode``: the replanned trajectory);
- ``mission/executed.json`` (the executed path, the robot's estimates), ``mission/truth.json``
  (the true path, simulation only) and ``mission/map.ply`` (the final measured map);
- re-imaginations (:mod:`tadreamer.mission.reimagine`): the rounds of ``summary.json``'s
  ``reimagination`` (``rounds``), else each ``iteration.json``'s ``reimagination``; each
  round's ``reason`` and its other plain fields are shown; a count (``summary.reimaginations``)
  without records says so.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from tadreamer.errors import TadreamerError
from tadreamer.io.atomic import read_json
from tadreamer.report.html import _CSS, _e, _img, _num, _table, _yes
from tadreamer.types import Mode

__all__ = ["has_mission", "mission_section", "render_mission_report"]

_ITER = re.compile(r"^iter-(\d+)$")


def has_mission(root: str | Path) -> bool:
    """Whether ``root`` holds a mission's files (``mission/summary.json`` or an ``iter-K/``)."""
    folder = Path(root) / "mission"
    return (folder / "summary.json").is_file() or bool(_iteration_folders(folder))


def _iteration_folders(folder: Path) -> list[tuple[int, Path]]:
    if not folder.is_dir():
        return []
    found = [(int(m.group(1)), p) for p in folder.iterdir() if p.is_dir() and (m := _ITER.match(p.name))]
    return sorted(found)


@dataclass(frozen=True)
class _Iter:
    """One iteration's files as read (None where absent or unreadable; ``problems`` says which)."""

    index: int
    record: Mapping[str, Any]
    calibration: Mapping[str, Any] | None
    bounds: list[float]  # each waypoint's uncertainty_m ahead, NaN where none was stated
    plan: tuple[np.ndarray, tuple[Mode, ...]] | None
    problems: tuple[str, ...]


class _Mission:
    """A run folder's ``mission/`` files, read once."""

    def __init__(self, root: Path) -> None:
        self.root = root
        self.folder = root / "mission"
        self.problems: list[str] = []
        self.summary: Mapping[str, Any] = self._dict("summary.json") or {}
        self.iterations = [self._iteration(k, p) for k, p in _iteration_folders(self.folder)]

    def _read(self, rel: str, problems: list[str]) -> Any:
        path = self.folder / rel
        if not path.is_file():
            return None
        try:
            return read_json(path)
        except TadreamerError as exc:
            problems.append(str(exc))
            return None

    def _dict(self, rel: str, problems: list[str] | None = None) -> Mapping[str, Any] | None:
        sink = self.problems if problems is None else problems
        value = self._read(rel, sink)
        if value is not None and not isinstance(value, dict):
            sink.append(f"{self.folder / rel}: expected a JSON object")
            return None
        return value

    def _iteration(self, k: int, path: Path) -> _Iter:
        problems: list[str] = []
        rel = path.name
        record = self._dict(f"{rel}/iteration.json", problems) or {}
        calibration = self._dict(f"{rel}/calibration.json", problems)
        waypoints = self._dict(f"{rel}/waypoints.json", problems) or {}
        bounds = []
        for w in waypoints.get("waypoints") or []:
            u = w.get("uncertainty_m") if isinstance(w, dict) else None
            bounds.append(float(u) if isinstance(u, int | float) and math.isfinite(u) else math.nan)
        trajectory = self._dict(f"{rel}/trajectory.json", problems)
        plan = _samples(trajectory, f"{path}/trajectory.json", problems) if trajectory else None
        return _Iter(k, record, calibration, bounds, plan, tuple(problems))

    def executed(self) -> tuple[np.ndarray, tuple[Mode, ...]] | None:
        return _samples(self._dict("executed.json"), f"{self.folder}/executed.json", self.problems)

    def truth(self) -> tuple[np.ndarray, tuple[Mode, ...]] | None:
        return _samples(self._dict("truth.json"), f"{self.folder}/truth.json", self.problems)

    def map_points(self) -> np.ndarray | None:
        path = self.folder / "map.ply"
        if not path.is_file():
            return None
        from tadreamer.io.clouds import read_cloud

        try:
            return read_cloud(path).points
        except TadreamerError as exc:
            self.problems.append(str(exc))
            return None

    def verdict(self) -> Mapping[str, Any] | None:
        judge = self.summary.get("judge")
        return judge if isinstance(judge, dict) else None

    def reimaginations(self) -> list[dict[str, Any]]:
        """Every re-imagination round recorded (see the module docstring), with its iteration."""
        spend = self.summary.get("reimagination")
        if isinstance(spend, dict) and isinstance(spend.get("rounds"), list):
            return [r for r in spend["rounds"] if isinstance(r, dict)]
        out: list[dict[str, Any]] = []
        for it in self.iterations:  # a summary without them: each iteration's own round
            record = it.record.get("reimagination")
            if isinstance(record, dict):
                out.append({"iteration": it.index, **record})
        return out


def _samples(
    doc: Mapping[str, Any] | None, name: str, problems: list[str]
) -> tuple[np.ndarray, tuple[Mode, ...]] | None:
    """``samples[].position`` (N, 3) and ``samples[].mode`` of a path file."""
    if not doc:
        return None
    try:
        samples = doc["samples"]
        p = np.array([s["position"] for s in samples], dtype=float).reshape(-1, 3)
        modes = tuple(Mode(s.get("mode", "ground")) for s in samples)
    except (KeyError, TypeError, ValueError) as exc:
        problems.append(f"{name}: unreadable samples ({exc})")
        return None
    return (p, modes) if len(p) else None


def _runs(modes: Sequence[Mode]) -> list[str]:
    """The run-length mode sequence (ground→air→ground)."""
    out: list[str] = []
    for m in modes:
        if not out or out[-1] != m.value:
            out.append(m.value)
    return out


def _finite(values: Sequence[float]) -> list[float]:
    return [v for v in values if math.isfinite(v)]


def verdict_word(verdict: Mapping[str, Any]) -> str:
    """``reached`` when every check passed, else the first failed one's word (as the run report)."""
    modes = verdict.get("modes_ok", verdict.get("modes"))
    for value, word in (
        (verdict.get("reached"), "missed"),
        (verdict.get("collision_free"), "collides"),
        (modes, "wrong modes"),
    ):
        if not value:
            return word
    return "reached"


# ---------------------------------------------------------------------------- the section


def mission_section(root: str | Path) -> str:
    """The mission section's HTML (empty when ``root`` has no mission files)."""
    root = Path(root)
    if not has_mission(root):
        return ""
    m = _Mission(root)
    parts = [
        "<h2>Mission (closed loop)</h2>"
        if m.summary.get("loop", "closed") == "closed"
        else "<h2>Mission</h2>"
    ]
    parts.append(_overview(m))
    parts.append(_verdict(m))
    parts.append(_growth(m))
    parts.append(_views(m))
    parts.append(_iteration_table(m))
    parts.append(_reimaginations(m))
    problems = m.problems + [p for it in m.iterations for p in it.problems]
    if problems:
        parts.append(
            "<p class='invalid'>Some mission files could not be read:</p><ul>"
            + "".join(f"<li>{_e(p)}</li>" for p in problems)
            + "</ul>"
        )
    return "\n".join(p for p in parts if p)


def _overview(m: _Mission) -> str:
    s = m.summary
    if not s:
        return (
            "<p class='invalid'>The mission did not finish: no mission/summary.json "
            f"({len(m.iterations)} iteration(s) recorded).</p>"
        )
    status = str(s.get("status", "unknown"))
    css = "reached" if status == "reached" else "failed"
    rows = [
        ["loop", _e(s.get("loop", ""))],
        ["the loop's decision", f"<span class='status {css}'>{_e(status)}</span> {_e(s.get('reason', ''))}"],
        [
            "iterations / re-calibrations / re-imaginations",
            " / ".join(_num(_count(s.get(k))) for k in ("iterations", "recalibrations", "reimaginations")),
        ],
        ["videos imagined", _num(s.get("videos"))],
        ["robot time", _num(s.get("robot_s"), 1, " s")],
        ["measured map at the end", f"{_num(s.get('map_points'))} points"],
        ["wall time (whole mission)", _num(s.get("seconds"), 1, " s")],
        [
            "one iteration (map update + re-calibration + replan): median / max",
            f"{_num(s.get('median_iteration_s'), 2, ' s')} / {_num(s.get('max_iteration_s'), 2, ' s')}",
        ],
    ]
    goal = s.get("goal") or {}
    if isinstance(goal, dict) and goal.get("position") is not None:
        rows.append(
            [
                "the loop's goal (world)",
                f"{_e(np.round(np.asarray(goal['position'], dtype=float), 2).tolist())}, "
                f"{_e(goal.get('mode', ''))}",
            ]
        )
    out = _table(["mission", "value"], rows)
    notes = [str(n) for n in s.get("notes") or []]
    if notes:
        out += "<p class='note'>Notes:</p><ul>" + "".join(f"<li>{_e(n)}</li>" for n in notes) + "</ul>"
    return out


def _count(value: Any) -> Any:
    return len(value) if isinstance(value, list) else value


def _verdict(m: _Mission) -> str:
    v = m.verdict()
    if v is None:
        if m.summary.get("source") == "sim":
            return (
                "<p class='invalid'>A simulated mission without its ground-truth verdict (summary.json "
                "has no judge).</p>"
            )
        return (
            "<p class='note'>No ground truth: the mission was not simulated (nothing to judge against).</p>"
        )
    truth = m.truth()
    modes_ok = v.get("modes_ok", v.get("modes"))
    seq = "→".join(_runs(truth[1])) if truth is not None else "n/a"
    expected = v.get("expected_modes")
    rows = [
        ["success", _yes(v.get("success", verdict_word(v) == "reached"), "yes", "no")],
        [
            "goal reached (the true path's end, within 0.5 m x–y and height)",
            _yes(v.get("reached"), "yes", "no"),
        ],
        ["goal error (true end to the true goal)", _num(v.get("goal_error_m"), 2, " m")],
        ["collision-free against the exact scene", _yes(v.get("collision_free"), "yes", "no")],
        [
            "mode sequence",
            _yes(modes_ok, "as expected", "not as expected")
            + f": {_e(seq)}"
            + (f" (expected {_e('→'.join(str(x) for x in expected))})" if isinstance(expected, list) else ""),
        ],
    ]
    word = verdict_word(v)
    return (
        f"<h3>Ground truth (simulation): <span class='status {'reached' if word == 'reached' else 'missed'}'>"
        f"goal {_e(word)}</span></h3>"
        "<p>Judged on the robot's true path (<code>mission/truth.json</code>) against the exact scene, as "
        "<code>tadreamer bench mission</code> does, never on the planner's map:</p>"
        + _table(["ground truth", "result"], rows)
    )


def _growth(m: _Mission) -> str:
    rows = [it for it in m.iterations if isinstance(it.record.get("map"), dict)]
    if not rows:
        return ""
    from tadreamer.report.figures import figure_data_uri
    from tadreamer.report.mission_figures import growth_figure

    points = [float(it.record["map"].get("points", math.nan)) for it in rows]
    biggest = [max(_finite(it.bounds), default=math.nan) for it in rows]
    last = [it.bounds[-1] if it.bounds else math.nan for it in rows]
    cap = (m.summary.get("config") or {}).get("max_map_points")
    fig = growth_figure(
        [it.index for it in rows], points, biggest, last, float(cap) if isinstance(cap, int | float) else None
    )
    stated = sum(1 for b in biggest if math.isfinite(b))
    caption = (
        "left: the measured map's size after each iteration's execution (voxelised, bounded); right: the "
        f"largest and the goal's waypoint bound (95 %) of the route still ahead — stated in {stated} of "
        f"{len(rows)} iterations"
    )
    if stated < len(rows):
        caption += " (gaps: that iteration's calibration stated no bound)"
    return "<h3>The map and the waypoint bounds per iteration</h3>" + _img(
        figure_data_uri(fig), "map size and waypoint bounds per iteration", _e(caption)
    )


def _views(m: _Mission) -> str:
    from tadreamer.report.figures import figure_data_uri
    from tadreamer.report.mission_figures import Path3, mission_views_figure

    plans = [Path3(it.plan[0], it.plan[1], str(it.index)) for it in m.iterations if it.plan is not None]
    executed, truth = m.executed(), m.truth()
    if not plans and executed is None:
        return "<h3>Trajectories</h3><p class='note'>Nothing was planned or executed.</p>"
    goal = (m.summary.get("goal") or {}).get("position")
    v = m.verdict() or {}
    true_goal = v.get("true_goal")
    fig = mission_views_figure(
        plans,
        None if executed is None else Path3(*executed),
        None if truth is None else Path3(*truth),
        m.map_points(),
        None if goal is None else np.asarray(goal, dtype=float),
        None if true_goal is None else np.asarray(true_goal, dtype=float),
    )
    return "<h3>Each replanned trajectory over the executed path</h3>" + _img(
        figure_data_uri(fig),
        "replanned trajectories over the executed path, top and side views",
        f"world frame: {len(plans)} plan(s), thin, numbered by iteration; the executed path (the robot's "
        "estimates) thick; green ground, blue air; the final measured map grey"
        + ("; the true path black dashed" if truth is not None else ""),
    )


def _iteration_table(m: _Mission) -> str:
    if not m.iterations:
        return "<p class='note'>No iteration was recorded.</p>"
    rows = []
    for it in m.iterations:
        r = it.record
        recal = r.get("recalibration") or {}
        cal = (it.calibration or {}).get("calibration") or {}
        secs = r.get("seconds") or {}
        plan = (
            "planned"
            if r.get("plan_error") is None and it.plan is not None
            else f"no plan: {r.get('plan_error') or 'none written'}"
        )
        pos = r.get("position")
        notes = [str(w) for w in r.get("warnings") or []]
        rows.append(
            [
                _e(it.index),
                _num(r.get("t"), 1),
                _e(np.round(np.asarray(pos, dtype=float), 2).tolist()) if pos is not None else "n/a",
                _e(r.get("mode", "")),
                _num((r.get("map") or {}).get("points")),
                _e(recal.get("how", "-"))
                + (
                    f" (RMSE {_num(cal.get('rmse'), 3)} m, overlap {_num(cal.get('overlap'), 2)})"
                    if cal
                    else ""
                ),
                _num(max(len(it.bounds) - 1, 0)),  # the first is where the robot is
                _num(max(_finite(it.bounds), default=None), 2, " m"),
                _e(plan),
                f"{_num(r.get('until'), 1, ' s')}, {_e(r.get('stopped_by', ''))}",
                _num(secs.get("iteration_s"), 2, " s"),
                _e("; ".join(notes)),
            ]
        )
    head = [
        "iteration", "t (s)", "from (world, m)", "mode", "map points", "re-calibration", "waypoints ahead",
        "largest bound", "plan", "executed", "iteration time", "notes",
    ]  # fmt: skip
    return "<h3>Iterations</h3>" + _table(head, rows, (0, 1, 4, 6, 7, 10))


def _reimaginations(m: _Mission) -> str:
    records = m.reimaginations()
    counted = _count(m.summary.get("reimaginations"))
    if not records:
        if isinstance(counted, int) and counted > 0:
            return (
                f"<h3>Re-imaginations</h3><p class='doubtful'>{counted} re-imagination(s) counted, but the "
                "files hold no record of them.</p>"
            )
        return "<h3>Re-imaginations</h3><p class='note'>None: the route imagined at the start was kept.</p>"
    rows = []
    for r in records:
        reason = r.get("reason", r.get("why", ""))
        rest = {
            k: v
            for k, v in r.items()
            if k not in ("iteration", "reason", "why") and isinstance(v, str | int | float | bool)
        }
        rows.append(
            [_e(r.get("iteration", "")), _e(reason), _e("; ".join(f"{k}: {v}" for k, v in rest.items()))]
        )
    return f"<h3>Re-imaginations ({len(records)})</h3>" + _table(["iteration", "reason", "details"], rows)


# ---------------------------------------------------------------------------- the page


def render_mission_report(root: str | Path) -> str:
    """The whole report of a mission folder (``observation/``, ``mission/``; no run.json)."""
    root = Path(root)
    m = _Mission(root)
    sim = m.summary.get("source") == "sim"
    banner = (
        "<div class='banner' role='alert'>SIMULATED: the world, its sensors and the imagination "
        "(tadreamer.sim) — nothing in this report is a model's output or a real robot's measurement</div>"
        if sim
        else ""
    )
    instruction_file = root / "observation" / "instruction.txt"
    instruction = instruction_file.read_text(encoding="utf-8").strip() if instruction_file.is_file() else ""
    v = m.verdict()
    if v is not None:
        word = verdict_word(v)
        label, css = f"goal {word}", "reached" if word == "reached" else "missed"
    else:
        status = str(m.summary.get("status", "unfinished"))
        label = f"{status} (not checked against truth)"
        css = "planned" if status == "reached" else "failed"
    scenario = m.summary.get("scenario")
    where = f" · scenario <code>{_e(scenario)}</code>, seed {_e(m.summary.get('seed'))}" if scenario else ""
    body = [
        banner,
        "<main>",
        f"<h1>tadreamer mission <code>{_e(root.name)}</code></h1>",
        f"<p>Status: <span class='status {css}'>{_e(label)}</span>{where}</p>",
        "<h2>Instruction</h2>",
        f"<blockquote>{_e(instruction or '(none)')}</blockquote>",
        mission_section(root) or "<p class='invalid'>No mission files in this folder.</p>",
        _view_3d(m),
        "</main>",
    ]
    return (
        "<!DOCTYPE html>\n<html lang='en'><head><meta charset='utf-8'>"
        "<meta name='viewport' content='width=device-width, initial-scale=1'>"
        f"<title>tadreamer mission {_e(root.name)}</title><style>{_CSS}</style></head><body>"
        + "\n".join(b for b in body if b)
        + "</body></html>\n"
    )


def _view_3d(m: _Mission) -> str:
    """The final map, the executed path by mode, the true path and the last plan, rotatable."""
    from tadreamer.report.plots import MODE_COLOURS
    from tadreamer.report.viewer import Layer, viewer_html

    layers = []
    points = m.map_points()
    if points is not None:
        layers.append(Layer("measured map (end)", points, "#555555"))
    for name, path, colour in (
        ("executed path (green ground, blue air)", m.executed(), None),
        ("true path (simulation)", m.truth(), "#000000"),
    ):
        if path is None:
            continue
        p, modes = path
        colours = [colour or MODE_COLOURS[x] for x in modes[:-1]]
        layers.append(
            Layer(
                name,
                p,
                colour or MODE_COLOURS[Mode.GROUND],
                kind="path",
                colors=colours,
                dashed=[colour is not None] * (len(p) - 1),
            )
        )
    last = next((it.plan for it in reversed(m.iterations) if it.plan is not None), None)
    if last is not None:
        layers.append(Layer("last plan", last[0], "#ff7f0e", kind="path", dashed=[True] * (len(last[0]) - 1)))
    return "<h2>3D view</h2>" + viewer_html(layers)
