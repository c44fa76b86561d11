"""What ``tadreamer sim list`` shows of each built-in scenario, without building any (a scenario's
terrain takes a second to sample, and importing the simulator half a second). Kept equal to the
built scenarios by tests/sim/test_catalog.py."""

from __future__ import annotations

from typing import NamedTuple

__all__ = ["CATALOG", "ScenarioEntry"]


class ScenarioEntry(NamedTuple):
    """A scenario's name, title, setting, expected mode sequence and instruction."""

    name: str
    title: str
    indoor: bool
    modes: tuple[str, ...]
    instruction: str


CATALOG: tuple[ScenarioEntry, ...] = (
    ScenarioEntry(
        "slope", "Slope", False, ("ground",),
        "Drive up the grassy slope and stop in front of the bench at the top.",
    ),
    ScenarioEntry(
        "grassland", "Grassland", False, ("ground",),
        "Cross the grass to the red flag and stop next to it; stay on the ground.",
    ),
    ScenarioEntry(
        "kfc", "KFC", False, ("ground", "air"),
        "Fly up over the stairs to the KFC sign and hover in front of it.",
    ),
    ScenarioEntry(
        "notice", "Notice", True, ("ground", "air", "ground"),
        "Go to the notice board on the far wall and land in front of it.",
    ),
    ScenarioEntry(
        "red-box-1", "Red Box 1", True, ("ground",),
        "Go to the spot just behind the red box. Save energy: fly only if you must.",
    ),
    ScenarioEntry(
        "red-box-2", "Red Box 2", True, ("ground", "air", "ground"),
        "Go to the red box behind the barrier. Save energy: fly only if you must.",
    ),
    ScenarioEntry(
        "square", "Square", False, ("ground",),
        "Go to the blue information board on the upper level of the square; stay on the ground if you "
        "can.",
    ),
)  # fmt: skip
