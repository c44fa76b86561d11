"""Closed-loop missions: execute, re-observe, grow the map, re-calibrate and replan.

:func:`run_mission` runs the loop over a :class:`World` (``observe``, ``execute``) and an
:class:`Imaginer`; the simulator, a recorded bag or a robot implement the world. The package
never imports :mod:`tadreamer.sim`. See docs/mission.md.
"""

from tadreamer.mission.config import MissionConfig, MissionFile, load_mission_file
from tadreamer.mission.loop import Decision, Iteration, MissionResult, decide, run_mission
from tadreamer.mission.measured_map import MapUpdate, MeasuredMap
from tadreamer.mission.recalibrate import Recalibration, recalibrate
from tadreamer.mission.world import Imagination, Imaginer, World
from tadreamer.robot_state import Execution, RobotState, Sensing

__all__ = [
    "Decision",
    "Execution",
    "Imagination",
    "Imaginer",
    "Iteration",
    "MapUpdate",
    "MeasuredMap",
    "MissionConfig",
    "MissionFile",
    "MissionResult",
    "Recalibration",
    "RobotState",
    "Sensing",
    "World",
    "decide",
    "load_mission_file",
    "recalibrate",
    "run_mission",
]
