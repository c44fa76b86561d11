"""Mode repair: where the calibrated route's mode labels disagree with the measured map.

The modes come from the imagined video, so they can be wrong about the world. With
``modes="repair"`` (``tadreamer plan``'s and the pipeline's default, ``--mode-policy``):

- a **ground leg the map blocks** becomes take-off, flight and landing around the blocked part:
  the robot rolls as far towards the next waypoint as its ground reaches (the take-off point is
  the cell of the start's ground nearest the goal whose climb column is free), flies over, lands
  on the goal's ground at the landing cell nearest the take-off, and rolls on;
- a **flight between two ground waypoints whose ground path is free** rolls instead, when the
  instruction prefers the ground (``prefer_ground``: "fly only if you must") and rolling costs
  less energy than flying by the robot's ``[power]`` figures.

Energies are estimates at the planner's nominal pace (``planner.nominal_speed_fraction`` of
the speed limits): rolling the ground guide path at ``P_ground``; flying as climb, the straight
legs through the flight's waypoints, and descent at ``P_air`` (a lower bound of the flight, so
a flight is only replaced when rolling is cheaper than its best case). With ``modes="strict"``
the labels are obeyed or the plan fails naming the blocked leg.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from tadreamer.frames import FloatArray
from tadreamer.planning.config import RobotConfig
from tadreamer.planning.diagnose import explain_ground_block
from tadreamer.planning.errors import PlanningInfeasibleError
from tadreamer.planning.mapping import PlanningMap
from tadreamer.planning.profiles import rest_to_rest
from tadreamer.planning.search import air_checker, straight_leg_free
from tadreamer.planning.segments import (
    PreparedWaypoint,
    free_air_point,
    ground_components,
    ground_leg,
    mode_runs,
)
from tadreamer.types import Mode

__all__ = ["MODE_POLICIES", "ModeRepair", "repair_modes"]

#: How the planner treats the waypoints' mode labels.
MODE_POLICIES = ("strict", "repair")
#: Take-off candidates tried (nearest the goal first) before the repair gives up.
_TAKEOFF_CANDIDATES = 64


@dataclass(frozen=True)
class ModeRepair:
    """One change to the mode labels: the leg between input waypoints ``leg`` (a, b) went from
    ``before`` to ``after`` because of ``reason``. Energies in J (estimates, see the module
    docstring): ``energy_labelled_j`` of the labelled leg (None where it was infeasible),
    ``energy_repaired_j`` of the replacement, ``energy_straight_roll_j`` of rolling the straight
    distance (the yardstick for a forced flight). ``points`` (world) are the take-off and landing
    points of a forced flight, or the skipped flight waypoints' indices are in ``skipped``."""

    leg: tuple[int, int]
    before: Mode
    after: Mode
    reason: str
    energy_repaired_j: float
    energy_labelled_j: float | None = None
    energy_straight_roll_j: float | None = None
    points: tuple[tuple[float, float, float], ...] = ()
    skipped: tuple[int, ...] = ()

    def to_dict(self) -> dict[str, Any]:
        """The trajectory JSON's record: leg, from, to, reason, energy_j {…}, and the take-off and
        landing points or the skipped waypoints."""
        energy: dict[str, float | None] = {"repaired": self.energy_repaired_j}
        if self.energy_labelled_j is not None:
            energy["labelled"] = self.energy_labelled_j
            energy["saved"] = self.energy_labelled_j - self.energy_repaired_j
        if self.energy_straight_roll_j is not None:
            energy["spent"] = self.energy_repaired_j - self.energy_straight_roll_j
        out: dict[str, Any] = {
            "leg": list(self.leg),
            "from": self.before.value,
            "to": self.after.value,
            "reason": self.reason,
            "energy_j": energy,
        }
        if self.points:
            out["takeoff"], out["landing"] = list(self.points[0]), list(self.points[1])
        if self.skipped:
            out["skipped_waypoints"] = list(self.skipped)
        return out


def repair_modes(
    world: PlanningMap, prepared: list[PreparedWaypoint], robot: RobotConfig, prefer_ground: bool
) -> tuple[list[PreparedWaypoint], list[ModeRepair]]:
    """The waypoints with repaired modes and the list of changes (see the module docstring)."""
    repairs: list[ModeRepair] = []
    out = _roll_where_cheaper(world, prepared, robot, repairs) if prefer_ground else list(prepared)
    return _fly_over_blocks(world, out, robot, repairs), repairs


def _nominal(robot: RobotConfig) -> tuple[float, float]:
    f = robot.planner.nominal_speed_fraction
    return f * robot.ground.max_speed, f * robot.air.max_speed


def _roll_energy(length: float, robot: RobotConfig) -> float:
    return robot.power.ground * length / _nominal(robot)[0]


def _path_length(poly: FloatArray) -> float:
    return float(np.sum(np.linalg.norm(np.diff(poly, axis=0), axis=1)))


def _flight_energy(world: PlanningMap, points: FloatArray, robot: RobotConfig) -> float:
    """Climb at the first point, the straight legs through ``points`` (K, 3) at take-off height
    or above, descent at the last: P_air × time."""
    h, _ = world.terrain.height_at(points)
    up = np.array([0.0, 0.0, robot.takeoff_height])
    climb = rest_to_rest(np.zeros(3), up, robot.takeoff.speed, robot.air.max_acceleration).duration
    descent = rest_to_rest(up, np.zeros(3), robot.landing.speed, robot.air.max_acceleration).duration
    lifted = points.copy()
    lifted[:, 2] = np.maximum(points[:, 2], h + robot.takeoff_height)
    return robot.power.air * (climb + descent + _path_length(lifted) / _nominal(robot)[1])


def _roll_where_cheaper(
    world: PlanningMap, prepared: list[PreparedWaypoint], robot: RobotConfig, repairs: list[ModeRepair]
) -> list[PreparedWaypoint]:
    """Drop the flights between ground waypoints whose ground path is free and cheaper."""
    runs = mode_runs(tuple(w.mode for w in prepared))
    drop: set[int] = set()
    for s in range(1, len(runs) - 1):
        mode, idx = runs[s]
        if mode is not Mode.AIR:
            continue
        g0, g1 = prepared[runs[s - 1][1][-1]], prepared[runs[s + 1][1][0]]
        poly = ground_leg(world, g0.position, g1.position, robot)
        if poly is None:
            continue
        length = _path_length(poly)
        e_roll = _roll_energy(length, robot)
        air_pts = np.array([g0.position, *(prepared[i].position for i in idx), g1.position])
        e_fly = _flight_energy(world, air_pts, robot)
        if e_roll >= e_fly:
            continue
        drop.update(idx)
        repairs.append(
            ModeRepair(
                (g0.index, g1.index),
                Mode.AIR,
                Mode.GROUND,
                f"a ground path of {length:.1f} m joins waypoints {g0.index} and {g1.index}, and rolling it "
                f"takes {e_roll:.0f} J against at least {e_fly:.0f} J to fly "
                "(prefer ground: fly only if you must)",
                e_roll,
                energy_labelled_j=e_fly,
                skipped=tuple(prepared[i].index for i in idx),
            )
        )
    return [w for k, w in enumerate(prepared) if k not in drop]


def _fly_over_blocks(
    world: PlanningMap, prepared: list[PreparedWaypoint], robot: RobotConfig, repairs: list[ModeRepair]
) -> list[PreparedWaypoint]:
    """Replace each blocked ground leg by roll → take-off → flight → landing → roll."""
    out: list[PreparedWaypoint] = []
    components = None
    for k, w in enumerate(prepared):
        out.append(w)
        nxt = prepared[k + 1] if k + 1 < len(prepared) else None
        if nxt is None or w.mode is not Mode.GROUND or nxt.mode is not Mode.GROUND:
            continue
        if ground_leg(world, w.position, nxt.position, robot) is not None:
            continue
        if components is None:
            components = ground_components(world, robot)
        blocked = explain_ground_block(world, w.position, nxt.position, robot.radius, robot)
        detour = _detour(world, w, nxt, robot, components)
        if isinstance(detour, str):
            runs = mode_runs(tuple(p.mode for p in prepared))
            seg = next(s for s, (_, idx) in enumerate(runs) if k in idx)
            raise PlanningInfeasibleError(
                seg, Mode.GROUND, w.index, nxt.index, f"{blocked}; no flight around it either: {detour}"
            )
        takeoff, middle, landing = detour
        out.extend(
            PreparedWaypoint(w.index, p.copy(), p, None, m, inserted=True)
            for p, m in ((takeoff, Mode.GROUND), (middle, Mode.AIR), (landing, Mode.GROUND))
        )
        d_before = float(np.linalg.norm(takeoff[:2] - w.position[:2]))
        d_after = float(np.linalg.norm(nxt.position[:2] - landing[:2]))
        e = _roll_energy(d_before + d_after, robot) + _flight_energy(
            world, np.array([takeoff, middle, landing]), robot
        )
        repairs.append(
            ModeRepair(
                (w.index, nxt.index),
                Mode.GROUND,
                Mode.AIR,
                f"{blocked}: it takes off at {world.show(takeoff)} and lands at {world.show(landing)}",
                e,
                energy_straight_roll_j=_roll_energy(
                    float(np.linalg.norm(nxt.position[:2] - w.position[:2])), robot
                ),
                points=(tuple(world.to_world(takeoff).tolist()), tuple(world.to_world(landing).tolist())),
            )
        )
    return out


def _detour(
    world: PlanningMap,
    a: PreparedWaypoint,
    b: PreparedWaypoint,
    robot: RobotConfig,
    components: np.ndarray,
) -> tuple[FloatArray, FloatArray, FloatArray] | str:
    """Take-off point on a's ground nearest b (free climb column), landing point on b's ground
    nearest the take-off (flat, free, known, free descent column), and a flight waypoint midway
    at take-off height above the higher of the two; or why there is none."""
    t = world.terrain
    grid = t.grid
    reach = robot.landing.search_radius
    la = _ground_near(world, components, a.position, reach)
    lb = _ground_near(world, components, b.position, reach)
    if not la or not lb:
        return f"a waypoint has no ground with room for the body within {reach:g} m"
    if la == lb:
        return "both ends are on the same ground, but the body does not fit through the way between them"
    safe = robot.radius + robot.planner.safety_margin
    roomy = world.band.sdf >= safe
    cells_a = np.argwhere((components == la) & roomy)
    if len(cells_a) == 0:
        return "the start's ground has no room to take off"
    centers = grid.center_of(cells_a)
    order = np.argsort(np.linalg.norm(centers - b.position[None, :2], axis=1), kind="stable")
    check = air_checker(world, robot.radius, -np.inf)
    step = 0.5 * world.esdf.grid.resolution
    takeoff = None
    for c in centers[order[:_TAKEOFF_CANDIDATES]]:
        p = _on_ground(world, c, robot)
        top = p + np.array([0.0, 0.0, robot.takeoff_height])
        if straight_leg_free(p, top, check, step):
            takeoff = p
            break
    if takeoff is None:
        return "no free take-off column on the start's ground near the block"
    land_ok = (
        roomy
        & (t.slope <= math.radians(robot.landing.max_slope_deg))
        & (t.roughness <= robot.ground.max_roughness)
        & t.known
        & (components == lb)
    )
    cells_b = np.argwhere(land_ok)
    if len(cells_b) == 0:
        return "the goal's ground has no flat free landing cell"
    centers = grid.center_of(cells_b)
    order = np.argsort(np.linalg.norm(centers - takeoff[None, :2], axis=1), kind="stable")
    landing = None
    for c in centers[order[:_TAKEOFF_CANDIDATES]]:
        p = _on_ground(world, c, robot)
        if straight_leg_free(p, p + np.array([0.0, 0.0, robot.takeoff_height]), check, step):
            landing = p
            break
    if landing is None:
        return "no free landing column on the goal's ground near the block"
    ground_top = max(takeoff[2], landing[2]) - robot.ride_height
    middle = np.concatenate([0.5 * (takeoff[:2] + landing[:2]), [ground_top + robot.takeoff_height]])
    middle = free_air_point(world, middle, robot, safe, robot.landing.search_radius)
    if middle is None:
        return "no free air above the block within the landing search radius"
    return takeoff, middle, landing


def _ground_near(world: PlanningMap, components: np.ndarray, position: FloatArray, reach: float) -> int:
    """The ground label of ``position``'s cell, else of the nearest labelled cell within ``reach``
    m (x–y): a calibrated waypoint a little off its ground (beside an obstacle's margin, over a
    gap) still names the ground it is on; 0 when there is none that near."""
    t = world.terrain
    label = int(t.cell_values(components, position[None, :2])[0])
    if label:
        return label
    cells = np.argwhere(components > 0)
    if len(cells) == 0:
        return 0
    d = np.linalg.norm(t.grid.center_of(cells) - position[None, :2], axis=1)
    k = int(np.argmin(d))
    return int(components[tuple(cells[k])]) if d[k] <= reach else 0


def _on_ground(world: PlanningMap, xy: FloatArray, robot: RobotConfig) -> FloatArray:
    h, _ = world.terrain.height_at(np.asarray(xy)[None, :2])
    return np.array([xy[0], xy[1], h[0] + robot.ride_height])
