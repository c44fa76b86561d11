"""The [mission] table: defaults, and one error line naming the key for every bad value."""

from __future__ import annotations

import pytest

from tadreamer.errors import ConfigError
from tadreamer.mission import MissionConfig, load_mission_file


def test_defaults_and_a_round_trip():
    cfg = MissionConfig()
    assert cfg.loop == "closed" and cfg.goal_tolerance_m == 0.5 and cfg.recalibrate == "warm"
    assert MissionConfig.from_dict(cfg.to_dict()) == cfg


@pytest.mark.parametrize(
    ("table", "message"),
    [
        ({"horizon": 2}, "mission.horizon: unknown key"),
        ({"horizon_m": -1.0}, "mission.horizon_m: must be a number > 0"),
        ({"horizon_m": "far"}, "mission.horizon_m: must be a number"),
        ({"max_iterations": 2.5}, "mission.max_iterations: must be an integer"),
        ({"loop": "half"}, "mission.loop: must be one of closed, open"),
        ({"recalibrate": True}, "mission.recalibrate: must be a string"),
    ],
)
def test_a_bad_value_names_its_key(table, message):
    with pytest.raises(ConfigError, match=message.replace("(", r"\(")):
        MissionConfig.from_dict(table)


def test_the_file_reader_names_the_file_and_the_key(tmp_path):
    f = tmp_path / "run.toml"
    f.write_text(
        '[run]\nout = "out"\n[mission]\nhorizon_m = 3.0\n[mission.sim]\nscenario = "notice"\nseed = 2\n'
    )
    spec = load_mission_file(f)
    assert spec.out == tmp_path / "out" and spec.mission.horizon_m == 3.0
    assert (spec.scenario, spec.seed) == ("notice", 2)
    f.write_text("[mission]\nmax_wall_s = 0\n")
    with pytest.raises(ConfigError, match=r"run\.toml: mission\.max_wall_s: must be a number > 0"):
        load_mission_file(f)
    f.write_text("[mission.sim]\nseed = -1\n")
    with pytest.raises(ConfigError, match=r"mission\.sim\.seed: must be >= 0"):
        load_mission_file(f)
    f.write_text("[run]\n")
    with pytest.raises(ConfigError, match="no \\[mission\\] table"):
        load_mission_file(f)
    with pytest.raises(ConfigError, match="not found"):
        load_mission_file(tmp_path / "missing.toml")
