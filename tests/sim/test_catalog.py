"""`sim list`'s catalogue says what the built scenarios are (it is read without building them)."""

from __future__ import annotations

import pytest

from tadreamer.cli.sim_catalog import CATALOG
from tadreamer.sim.scenarios import get_scenario, list_scenarios

pytestmark = pytest.mark.slow  # builds all seven scenarios


def test_the_catalogue_matches_every_built_scenario():
    assert [e.name for e in CATALOG] == list_scenarios()
    for entry in CATALOG:
        s = get_scenario(entry.name)
        built = (s.title, s.indoor, tuple(m.value for m in s.expected_modes), s.instruction)
        assert (entry.title, entry.indoor, entry.modes, entry.instruction) == built, entry.name
