"""Waypoints JSON: ``{"frame": "start"|"world", "waypoints": [{"t", "position", "yaw", "mode"}]}``;
a calibrated waypoint also states ``uncertainty_m`` (its 95 % radius, m)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from tadreamer.errors import InputFileError, ValidationError
from tadreamer.io.atomic import read_json, write_json_atomic
from tadreamer.types import Waypoint, Waypoints

__all__ = ["read_waypoints", "waypoints_from_dict", "waypoints_to_dict", "write_waypoints"]


def waypoints_to_dict(waypoints: Waypoints) -> dict[str, Any]:
    """The contract's object; a waypoint with a stated bound also gets ``uncertainty_m`` (m, 95 %)."""
    return {"frame": waypoints.frame.value, "waypoints": [_waypoint_dict(w) for w in waypoints]}


def _waypoint_dict(w: Waypoint) -> dict[str, Any]:
    out: dict[str, Any] = {
        "t": w.t, "position": [float(v) for v in w.position], "yaw": w.yaw, "mode": w.mode.value,
    }  # fmt: skip
    if w.uncertainty_m is not None:
        out["uncertainty_m"] = w.uncertainty_m
    return out


def waypoints_from_dict(data: Any, require_mode: bool = False) -> Waypoints:
    """Parse the waypoint contract; raises ValidationError naming the offending entry.

    A waypoint without ``mode`` is ``ground`` unless ``require_mode`` (the planner's reading:
    a missing label must not silently mean rolling), then an error naming the waypoint. A missing or
    null ``uncertainty_m`` means no bound (files from before issue 21)."""
    if not isinstance(data, dict):
        raise ValidationError("waypoints file must hold a JSON object with 'frame' and 'waypoints'")
    if "frame" not in data:
        raise ValidationError("waypoints file lacks 'frame' ('start' or 'world')")
    entries = data.get("waypoints")
    if not isinstance(entries, list):
        raise ValidationError("waypoints file lacks a 'waypoints' list")
    items = []
    for i, e in enumerate(entries):
        if not isinstance(e, dict):
            raise ValidationError(f"waypoint {i} is not an object")
        missing = [k for k in ("t", "position", *(("mode",) if require_mode else ())) if k not in e]
        if missing:
            raise ValidationError(f"waypoint {i} lacks {', '.join(missing)}")
        try:
            items.append(
                Waypoint(e["t"], e["position"], e.get("yaw"), e.get("mode", "ground"), e.get("uncertainty_m"))
            )
        except (ValidationError, TypeError, ValueError) as exc:
            raise ValidationError(f"waypoint {i}: {exc}") from None
    return Waypoints(data["frame"], tuple(items))


def read_waypoints(path: str | Path, require_mode: bool = False) -> Waypoints:
    p = Path(path)
    try:
        wps = waypoints_from_dict(read_json(p), require_mode)
    except ValidationError as exc:
        raise InputFileError(p, str(exc)) from None
    if len(wps) == 0:
        raise InputFileError(p, "the waypoints list is empty")
    return wps


def write_waypoints(path: str | Path, waypoints: Waypoints) -> Path:
    return write_json_atomic(path, waypoints_to_dict(waypoints))
