"""Trajectory JSON read back: the plan command's contract, errors that name the file."""

from __future__ import annotations

import numpy as np
import pytest

from tadreamer.errors import InputFileError
from tadreamer.io import write_json_atomic
from tadreamer.io.trajectory import read_trajectory
from tadreamer.types import Event, Mode, Trajectory


def _trajectory() -> Trajectory:
    t = np.array([0.0, 0.5, 1.0, 1.5])
    p = np.array([[0, 0, 0.2], [0, 0, 0.2], [0, 0, 1.0], [0.5, 0, 1.2]], dtype=float)
    return Trajectory(
        t,
        p,
        np.ones_like(p) * 0.1,
        np.zeros_like(p),
        np.array([0.0, 0.1, 0.2, 0.3]),
        ("ground", "air", "air", "air"),
        (None, "takeoff", None, None),
    )


def test_round_trip_keeps_samples_robot_and_metrics(tmp_path):
    traj = _trajectory()
    doc = {
        "robot": {"radius": 0.3},
        "samples": [s.to_dict() for s in traj.samples()],
        "metrics": {"length_m": 1},
    }
    write_json_atomic(tmp_path / "t.json", doc)
    back = read_trajectory(tmp_path / "t.json")
    for name in ("t", "position", "velocity", "acceleration", "yaw"):
        assert np.array_equal(getattr(back.trajectory, name), getattr(traj, name))
    assert back.trajectory.modes == (Mode.GROUND, Mode.AIR, Mode.AIR, Mode.AIR)
    assert back.trajectory.events[1] is Event.TAKEOFF
    assert back.robot == {"radius": 0.3} and back.metrics == {"length_m": 1}


@pytest.mark.parametrize(
    ("content", "problem"),
    [
        ("[]", "must hold a JSON object"),
        ('{"samples": []}', "non-empty 'samples'"),
        ('{"samples": [{"t": 0, "mode": "ground"}]}', "sample 0 lacks position"),
        ('{"samples": [{"t": 0, "position": [0, 0, 0], "mode": "swim"}]}', "swim"),
        ('{"samples": [{"t": 0, "position": [0, 0, 0], "mode": "air", "event": "crash"}]}', "crash"),
        (
            '{"samples": [{"t": 1, "position": [0,0,0], "mode": "air"},'
            ' {"t": 0, "position": [0,0,0], "mode": "air"}]}',
            "strictly increasing",
        ),
        ('{"samples": [{"t": "soon", "position": [0, 0, 0], "mode": "air"}]}', "malformed samples"),
    ],
)
def test_malformed_files_name_the_file_and_problem(tmp_path, content, problem):
    path = tmp_path / "bad.json"
    path.write_text(content)
    with pytest.raises(InputFileError, match=problem) as info:
        read_trajectory(path)
    assert str(info.value).startswith(str(path))


def test_missing_file(tmp_path):
    with pytest.raises(InputFileError, match="file not found"):
        read_trajectory(tmp_path / "none.json")
