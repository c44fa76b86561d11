import json

import numpy as np
import pytest

from tadreamer.errors import InputFileError
from tadreamer.io.waypoints import read_waypoints, write_waypoints
from tadreamer.types import Mode, Waypoints


def test_round_trip(tmp_path):
    wps = Waypoints.from_arrays("world", [0, 0.5], [[0, 0, 0], [1, 2, 3]], [0.1, np.nan], ["ground", "air"])
    write_waypoints(tmp_path / "w.json", wps)
    data = json.loads((tmp_path / "w.json").read_text())
    assert data["frame"] == "world"
    assert data["waypoints"][1] == {"t": 0.5, "position": [1.0, 2.0, 3.0], "yaw": None, "mode": "air"}
    back = read_waypoints(tmp_path / "w.json")
    assert back.modes == (Mode.GROUND, Mode.AIR)
    assert np.allclose(back.positions, wps.positions)


@pytest.mark.parametrize(
    ("content", "message"),
    [
        ("{", "invalid JSON at line 1"),
        ('{"waypoints": []}', "lacks 'frame'"),
        ('{"frame": "start", "waypoints": []}', "list is empty"),
        ('{"frame": "start", "waypoints": [{"t": 0}]}', "waypoint 0 lacks position"),
        (
            '{"frame": "start", "waypoints": [{"t": 0, "position": [0, 0, 0], "mode": "swim"}]}',
            "unknown mode",
        ),
        ('{"frame": "map", "waypoints": [{"t": 0, "position": [0, 0, 0]}]}', "unknown frame"),
    ],
)
def test_bad_files(tmp_path, content, message):
    path = tmp_path / "w.json"
    path.write_text(content)
    with pytest.raises(InputFileError, match=message):
        read_waypoints(path)
