"""Robot and planner configuration: typed frozen dataclasses, loaded from TOML, saved with every plan.

A robot TOML file holds the physical robot at top level and in the ``[ground]``, ``[air]``,
``[takeoff]``, ``[landing]`` and ``[power]`` tables, plus an optional ``[planner]`` table (map
resolution, cost margins, sampling) with nested ``[planner.terrain]``, ``[planner.weights]``,
``[planner.stopping]`` and ``[planner.fallback]`` (the second optimisation round). Each field's
``doc`` (in its metadata) is its help text. Every key is optional; unknown keys and out-of-range
values raise :class:`~tadreamer.schema.SettingError` (a ConfigError) naming the file and the key
(the shared schema, :mod:`tadreamer.schema`). Units: metres, seconds, radians unless the key name
says ``_deg``; power in watts.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from tadreamer.errors import ConfigError
from tadreamer.io.tomlfile import read_toml
from tadreamer.schema import SettingError, check_range, parse_record

__all__ = [
    "UNKNOWN_POLICIES",
    "AirLimits",
    "CostWeights",
    "FallbackRound",
    "GroundLimits",
    "LandingConfig",
    "PlannerOptions",
    "PowerModel",
    "RobotConfig",
    "StoppingCriteria",
    "TakeoffConfig",
    "TerrainOptions",
    "airborne_lidar_robot",
    "load_robot_config",
    "robot_config_from_dict",
]


def _param(
    default: float, *, minimum: float = 0.0, strict: bool = True, maximum: float | None = None, doc: str = ""
) -> Any:
    """A numeric field with a lower bound (``> minimum`` when strict, else ``>=``) and an
    optional upper bound (``<= maximum``); ``doc`` is its help text."""
    meta = {"minimum": minimum, "strict": strict, "maximum": maximum, "doc": doc}
    return field(default=default, metadata=meta)


def _choice(default: str, choices: tuple[str, ...], *, doc: str = "") -> Any:
    """A string field that must be one of ``choices``; ``doc`` is its help text."""
    return field(default=default, metadata={"choices": choices, "doc": doc})


#: What the planner assumes of space no sensor ray has crossed (``planner.unknown``).
UNKNOWN_POLICIES = ("free", "occupied")


@dataclass(frozen=True)
class GroundLimits:
    """Rolling mode. The body centre rides ``RobotConfig.ride_height`` above the terrain."""

    max_speed: float = _param(1.0, doc="m/s, 3-D speed limit while rolling")
    max_acceleration: float = _param(1.0, doc="m/s², 3-D acceleration limit while rolling")
    max_curvature: float = _param(2.0, doc="1/m, κ_max of the planar path (turning radius 0.5 m)")
    max_yaw_rate: float = _param(1.5, doc="rad/s; ground yaw follows the heading, so κ·v <= this")
    max_slope_deg: float = _param(25.0, doc="deg, steeper terrain cells are not traversable")
    max_roughness: float = _param(0.05, doc="m, RMS terrain residual over the footprint")
    max_step: float = _param(0.12, doc="m, points higher than this above the terrain are obstacles")
    tracking_error: float = _param(
        0.0,
        strict=False,
        doc="m, the tracking controller's bound on the body's lateral error while rolling: every "
        "clearance the plan keeps from obstacles includes it (0: the robot follows the plan exactly)",
    )


@dataclass(frozen=True)
class AirLimits:
    """Flying mode."""

    max_speed: float = _param(2.0, doc="m/s")
    max_acceleration: float = _param(2.0, doc="m/s²")
    max_yaw_rate: float = _param(1.0, doc="rad/s, limit of the smooth air yaw profile")
    min_flight_height: float = _param(0.8, doc="m, body centre above the terrain while flying")
    tracking_error: float = _param(
        0.0,
        strict=False,
        doc="m, the tracking controller's bound on the body's position error while flying: every "
        "clearance the plan keeps from obstacles includes it (0: the robot follows the plan exactly)",
    )


@dataclass(frozen=True)
class TakeoffConfig:
    """Explicit vertical take-off from a stop on the ground."""

    speed: float = _param(0.5, doc="m/s, peak vertical climb speed")
    height: float = _param(0.0, strict=False, doc="m above terrain to climb to; 0 = min_flight_height")


@dataclass(frozen=True)
class LandingConfig:
    """Explicit vertical landing onto a checked landing cell."""

    speed: float = _param(0.3, doc="m/s, peak vertical descent speed")
    max_slope_deg: float = _param(12.0, doc="deg, steepest terrain a landing cell may have")
    search_radius: float = _param(1.5, doc="m, how far from the reference a landing cell may be")


@dataclass(frozen=True)
class PowerModel:
    """Mean electrical power per mode for the energy estimate (default P_air/P_ground = 7)."""

    ground: float = _param(20.0, doc="W while rolling or stopped on the ground")
    air: float = _param(140.0, doc="W while flying, climbing or descending")


@dataclass(frozen=True)
class CostWeights:
    """Weights of the B-spline cost terms (each term is its own (cost, grad) function)."""

    smoothness: float = _param(1.0, strict=False, doc="∫|jerk|² dt")
    clearance: float = _param(200.0, strict=False, doc="Σ max(0, d_safe - d)²")
    velocity: float = _param(100.0, strict=False, doc="Σ max(0, |v|² - v_max²)²")
    acceleration: float = _param(100.0, strict=False, doc="Σ max(0, |a|² - a_max²)²")
    curvature: float = _param(50.0, strict=False, doc="Σ max(0, κ² - κ_max²)², ground only")
    yaw_rate: float = _param(50.0, strict=False, doc="Σ max(0, (κ v)² - ω_max²)², ground only")
    terrain: float = _param(2000.0, strict=False, doc="Σ (z - h(x, y) - ride_height)², ground z fit")
    waypoint: float = _param(20.0, strict=False, doc="Σ |p(t_k) - w_k|², soft references")
    flight_height: float = _param(300.0, strict=False, doc="Σ max(0, h + h_min - z)², air only")


@dataclass(frozen=True)
class StoppingCriteria:
    """When the planner's L-BFGS stops (planning.optimizer): the gradient tolerance or the
    iteration limit."""

    max_iterations: int = _param(50, doc="L-BFGS iterations per optimisation round")
    gradient_tolerance: float = _param(1e-4, doc="projected-gradient max-norm to stop at")
    relative_cost_tolerance: float = _param(
        1e-5, doc="not used since issue 23 (a relative-decrease stop hinged on the last bit); still read"
    )
    memory: int = _param(10, doc="L-BFGS history pairs")


@dataclass(frozen=True)
class FallbackRound:
    """The second, more conservative optimisation round of a piece.

    It runs only when the first round's curve fails a hard check (a collision, or κ > κ_max on
    the ground); when it fails too, the guide path is split at a corner where the robot stops
    and turns in place. Stronger clearance and curvature weights trade smoothness for margin.
    """

    clearance_factor: float = _param(
        10.0, minimum=1.0, strict=False, doc="× weights.clearance in the second round"
    )
    curvature_factor: float = _param(
        20.0, minimum=1.0, strict=False, doc="× weights.curvature in the second round"
    )
    iterations_factor: int = _param(
        4, minimum=1, strict=False, doc="× stopping.max_iterations in the second round"
    )


@dataclass(frozen=True)
class TerrainOptions:
    """How the terrain is read from the measured cloud (see :mod:`tadreamer.planning.terrain`).

    The defaults suit a robot-mounted depth sensor or a dense scan at 0.1 m cells; sparse
    airborne LiDAR wants a larger ``noise``, ``max_object_width`` (buildings) and ``max_gap``.
    """

    noise: float = _param(
        0.01,
        strict=False,
        doc="m, σ of measured heights; points within max_step + 2σ of the ground are ground",
    )
    filter_slope_deg: float = _param(
        45.0, doc="deg, steepest terrain the ground filter keeps as ground (not the robot's limit)"
    )
    max_object_width: float = _param(6.0, doc="m, widest object (box, building) the ground filter removes")
    fit_radius: float = _param(
        0.0, strict=False, doc="m, finest plane-fit scale (Gaussian σ = half of it); 0 = the robot radius"
    )
    max_gap: float = _param(
        2.0, doc="m, largest plane-fit σ used to fill holes; cells needing more are unknown"
    )
    min_support: float = _param(6.0, doc="points a local plane fit needs (Gaussian-weighted count)")


@dataclass(frozen=True)
class PlannerOptions:
    """How the planner works (not what the robot is)."""

    resolution: float = _param(0.1, doc="m, terrain cell and ESDF voxel edge")
    margin: float = _param(1.0, strict=False, doc="m of free map kept around the cloud and waypoints")
    esdf_max_distance: float = _param(0.6, doc="m, distances beyond this are clamped (truncated EDT)")
    safety_margin: float = _param(0.1, strict=False, doc="m beyond the radius the optimiser keeps clear")
    sample_dt: float = _param(0.05, doc="s between exported samples")
    knot_interval: float = _param(0.25, doc="s between B-spline knots before re-allocation")
    cost_samples_per_knot: int = _param(3, doc="evaluation points per knot interval in the costs")
    nominal_speed_fraction: float = _param(0.7, doc="initial time allocation at this fraction of v_max")
    air_search_resolution: float = _param(0.2, doc="m, voxel edge of the 3-D search grid")
    max_reallocations: int = _param(1, strict=False, doc="re-optimisations after a time stretch")
    moving_speed: float = _param(0.05, doc="m/s; slower counts as stopped (yaw held, no slip check)")
    curvature_margin: float = _param(
        0.95,
        maximum=1.0,
        doc="the curvature cost penalises κ above this fraction of κ_max; the hard check allows "
        "the full κ_max, the gap absorbs what happens between the cost's sample points",
    )
    yaw_rate_margin: float = _param(
        0.95,
        maximum=1.0,
        doc="the ground yaw-rate cost penalises κ·v above this fraction of ground.max_yaw_rate "
        "(time re-allocation enforces the full limit)",
    )
    unknown: str = _choice(
        "free",
        UNKNOWN_POLICIES,
        doc="space no sensor ray crossed: 'free' (default: imagined routes lead behind what the "
        "sensor saw, e.g. over a barrier; every leg through it is reported) or 'occupied' (fly "
        "only through observed free space; needs the sensor viewpoints). Either way no flight "
        "passes above a surface seen from below through unobserved space",
    )
    corridor: float = _param(
        15.0, doc="m; the map covers the cloud only within this distance of the waypoints' legs"
    )
    max_voxels: int = _param(
        60_000_000, doc="largest 3-D map (voxels, about 8 bytes each) built before failing with a message"
    )
    waypoint_height_tolerance: float = _param(
        1.0,
        strict=False,
        doc="m; a ground waypoint farther than this above or below the map's ground is an error "
        "(a ceiling or roof taken for ground, or a wrong waypoint); 0 = no check",
    )
    imagined_margin: float = _param(
        0.2, strict=False, doc="m of extra clearance from obstacles known only from the imagined cloud"
    )
    imagined_confidence: float = _param(
        0.5, maximum=1.0, doc="confidence factor (<= 1) of terrain known only from the imagined cloud"
    )
    terrain: TerrainOptions = field(default_factory=TerrainOptions)
    weights: CostWeights = field(default_factory=CostWeights)
    stopping: StoppingCriteria = field(default_factory=StoppingCriteria)
    fallback: FallbackRound = field(default_factory=FallbackRound)


@dataclass(frozen=True)
class RobotConfig:
    """A terrestrial-aerial bimodal robot and the planner settings used for it."""

    radius: float = _param(0.3, doc="m, body radius used for every clearance check")
    ride_height: float = _param(0.2, doc="m, body centre above the terrain while rolling")
    body_height: float = _param(0.3, doc="m, vertical extent of the body (ground band field)")
    ground: GroundLimits = field(default_factory=GroundLimits)
    air: AirLimits = field(default_factory=AirLimits)
    takeoff: TakeoffConfig = field(default_factory=TakeoffConfig)
    landing: LandingConfig = field(default_factory=LandingConfig)
    power: PowerModel = field(default_factory=PowerModel)
    planner: PlannerOptions = field(default_factory=PlannerOptions)

    def __post_init__(self) -> None:
        _check_bounds(self, "")

    @property
    def takeoff_height(self) -> float:
        """Climb height above the terrain (m) of the vertical take-off."""
        return self.takeoff.height if self.takeoff.height > 0 else self.air.min_flight_height

    def to_dict(self) -> dict[str, Any]:
        """Every parameter, nested like the TOML file (saved in the trajectory JSON)."""
        return dataclasses.asdict(self)


def _check_bounds(obj: Any, prefix: str) -> None:
    """Every field of ``obj`` (nested records too) within its metadata's range and choices."""
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        key = f"{prefix}{f.name}"
        if dataclasses.is_dataclass(value):
            _check_bounds(value, f"{key}.")
        else:
            check_range(key, value, f.metadata)


def robot_config_from_dict(
    data: dict[str, Any], source: str | None = "robot config", prefix: str = ""
) -> RobotConfig:
    """Build a RobotConfig from nested dicts (TOML tables) through the shared schema
    (:func:`tadreamer.schema.parse_record`); errors are one :class:`SettingError` naming ``source``
    (the file; None: the caller adds it) and the dotted key under ``prefix`` (``plan.robot`` in a
    run config)."""
    try:
        return parse_record(RobotConfig, data, prefix)
    except SettingError as exc:
        raise exc.at(source) from None


def load_robot_config(path: str | Path | None) -> RobotConfig:
    """Read a robot TOML file (None → defaults). Errors name the file and the key."""
    if path is None:
        return RobotConfig()
    p = Path(path)
    data = read_toml(p, "file", lambda path, problem: ConfigError(f"{path}: {problem}"))
    return robot_config_from_dict(data, str(p))


def airborne_lidar_robot() -> RobotConfig:
    """Settings for sparse airborne LiDAR (about 0.1–1 point/m², e.g. the ISPRS filter-test
    samples, recentred from UTM): 1 m cells, a 0.5 m-radius outdoor robot, a ground filter for
    buildings up to 40 m wide and 10 cm height noise, plane fits from 4 points, holes filled up
    to σ = 8 m. Such data cannot resolve centimetre steps, so roughness is judged at 0.5 m RMS
    about the local plane and steps at 0.2 m; the map keeps 60 m around the legs (detours round
    buildings)."""
    return RobotConfig(
        radius=0.5,
        ride_height=0.3,
        body_height=0.5,
        ground=GroundLimits(
            max_speed=2.0, max_acceleration=1.0, max_curvature=0.5, max_step=0.2, max_roughness=0.5
        ),
        planner=PlannerOptions(
            resolution=1.0,
            margin=2.0,
            corridor=60.0,
            esdf_max_distance=3.0,
            air_search_resolution=2.0,
            terrain=TerrainOptions(noise=0.1, max_object_width=40.0, max_gap=8.0, min_support=4.0),
        ),
    )
