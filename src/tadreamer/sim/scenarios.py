"""The seven built-in scenarios, mirroring the paper's real-world experiments (Sec. IV).

Each :class:`Scenario` has a ground-truth world, the robot's start pose ``T_world_start`` (a
level body pose; its camera centre is the ``start`` origin), an instruction, the expected mode
sequence and a ground-truth route (``Waypoints`` in ``world``: camera-centre positions on the
5 s video timeline). Paper roles: *slope*, *grassland* — ground traversability (stay on the
ground); *kfc*, *notice* — target-dependent terminal mode (end airborne / land); *red-box-1*,
*square* — ground detours; *red-box-2* — a barrier that must be flown over.

Scenarios are built on first use and cached (terrain heightfields take a moment to sample).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from tadreamer.errors import ValidationError
from tadreamer.frames import FloatArray, invert_transform, transform_points, wrap_angle, yaw_from_rotation
from tadreamer.io.waypoints import waypoints_to_dict
from tadreamer.sim.camera import body_pose
from tadreamer.sim.route import Keypoint, build_route, timeline_from_route
from tadreamer.sim.scene import (
    Box,
    Cylinder,
    Label,
    Lighting,
    Plane,
    Primitive,
    Scene,
    Terrain,
    box_on_ground,
    post,
    sign_board,
    stairs,
    wall,
)
from tadreamer.sim.texture import value_noise
from tadreamer.types import Mode, ModeTimeline, Waypoints

__all__ = ["CAMERA_HEIGHT", "ROBOT_RADIUS", "Scenario", "get_scenario", "list_scenarios", "mode_sequence"]

#: Camera-centre height above the ground of the robot standing still (m).
CAMERA_HEIGHT = 0.25
#: Radius (m) of the sphere around the camera centre that the robot's body fits in.
ROBOT_RADIUS = 0.2
#: Video timeline of an imagined clip (s), as the paper's generated videos.
ROUTE_DURATION_S = 5.0

AIR, GROUND = Mode.AIR, Mode.GROUND
OUTDOOR = Lighting(fog_distance=70.0)
INDOOR = Lighting(sun_direction=(0.25, 0.15, 1.0), sun=0.45, ambient=0.55)


def mode_sequence(modes: tuple[Mode, ...] | list[Mode]) -> tuple[Mode, ...]:
    """Run-length compressed modes: (ground, ground, air, air, ground) → (ground, air, ground)."""
    out: list[Mode] = []
    for m in modes:
        if not out or out[-1] is not m:
            out.append(m)
    return tuple(out)


@dataclass(frozen=True, eq=False)
class Scenario:
    """One ground-truth task. ``route`` is in ``world``; ``route_in_start`` re-expresses it."""

    name: str
    title: str
    instruction: str
    description: str
    scene: Scene
    T_world_start: FloatArray
    expected_modes: tuple[Mode, ...]
    route: Waypoints
    target: str
    camera_height: float = CAMERA_HEIGHT
    robot_radius: float = ROBOT_RADIUS

    @property
    def indoor(self) -> bool:
        return self.scene.indoor

    @property
    def timeline(self) -> ModeTimeline:
        return timeline_from_route(self.route)

    @property
    def route_in_start(self) -> Waypoints:
        T_start_world = invert_transform(self.T_world_start)
        yaw0 = yaw_from_rotation(self.T_world_start[:3, :3])
        yaws = self.route.yaws
        return self.route.with_positions(
            transform_points(T_start_world, self.route.positions), frame="start", yaws=wrap_angle(yaws - yaw0)
        )

    def to_dict(self) -> dict[str, Any]:
        """The scenario.json ground truth (everything simulated says so: ``source: sim``)."""
        return {
            "source": "sim",
            "name": self.name,
            "title": self.title,
            "instruction": self.instruction,
            "description": self.description,
            "indoor": self.indoor,
            "T_world_start": np.round(self.T_world_start, 12).tolist(),
            "expected_modes": [m.value for m in self.expected_modes],
            "timeline": self.timeline.to_dict(),
            "route": waypoints_to_dict(self.route),
            "route_start": waypoints_to_dict(self.route_in_start),
            "target": self.target,
            "camera_height": self.camera_height,
            "robot_radius": self.robot_radius,
            "labels": {lab.name.lower(): int(lab) for lab in Label},
            "primitives": [
                {"name": p.name, "type": type(p).__name__, "label": p.label.name.lower()}
                for p in self.scene.primitives
            ],
        }


# --------------------------------------------------------------------------- building blocks


def _noise_field(x: FloatArray, y: FloatArray, amplitude: float, cell: float, salt: int) -> FloatArray:
    """Zero-mean smooth noise in [−amplitude, amplitude] over a grid (grass-like unevenness)."""
    pts = np.stack([x.ravel(), y.ravel(), np.zeros(x.size)], axis=1)
    return ((value_noise(pts, cell, salt) - 0.5) * 2.0 * amplitude).reshape(x.shape)


def _tree(name: str, xy: tuple[float, float], ground_z: float, height: float = 3.2) -> list[Primitive]:
    return [
        Cylinder(
            name=f"{name}/trunk",
            center_xy=xy,
            radius=0.14,
            z0=ground_z,
            z1=ground_z + height * 0.7,
            color=(0.35, 0.24, 0.14),
            texture="wood",
        ),
        Cylinder(
            name=f"{name}/crown",
            center_xy=xy,
            radius=1.1,
            z0=ground_z + height * 0.55,
            z1=ground_z + height * 1.15,
            color=(0.16, 0.42, 0.12),
            texture="grass",
        ),
    ]


def _room(
    name: str,
    x0: float,
    x1: float,
    y0: float,
    y1: float,
    height: float,
    wall_color: tuple[float, float, float],
) -> list[Primitive]:
    """Floor, ceiling and four walls (wall centre lines on the given bounds)."""
    style = {"texture": "noise", "color": wall_color}
    return [
        Plane(name=f"{name}/floor", height=0.0, color=(0.7, 0.66, 0.58), texture="checker"),
        Plane(
            name=f"{name}/ceiling",
            height=height,
            facing_up=False,
            label=Label.OBSTACLE,
            color=(0.9, 0.9, 0.88),
            texture="plain",
        ),
        wall(f"{name}/wall-far", (x1, y0), (x1, y1), height, **style),
        wall(f"{name}/wall-back", (x0, y0), (x0, y1), height, **style),
        wall(f"{name}/wall-left", (x0, y1), (x1, y1), height, **style),
        wall(f"{name}/wall-right", (x0, y0), (x1, y0), height, **style),
    ]


def _terrain_z(terrain: Terrain, x: float, y: float) -> float:
    return float(terrain.top_height(np.array([x]), np.array([y]))[0])


def _start_pose(scene: Scene, x: float, y: float, yaw: float) -> FloatArray:
    z = float(scene.ground_height(np.array([x]), np.array([y]))[0]) + CAMERA_HEIGHT
    return body_pose((x, y, z), yaw)


def _heading_frame(x0: float, y0: float, yaw: float) -> Callable[[float, float], tuple[float, float]]:
    """Map (forward, left) offsets from a start pose to world (x, y)."""
    c, s = math.cos(yaw), math.sin(yaw)
    return lambda f, lft: (x0 + c * f - s * lft, y0 + s * f + c * lft)


def _scenario(
    name: str,
    title: str,
    instruction: str,
    description: str,
    scene: Scene,
    start: tuple[float, float, float],
    keypoints: list[Keypoint],
    expected: tuple[Mode, ...],
    target: str,
) -> Scenario:
    first = keypoints[0]
    keypoints = [Keypoint(first.x, first.y, first.mode, first.altitude, start[2]), *keypoints[1:]]
    route = build_route(scene, keypoints, ROUTE_DURATION_S, CAMERA_HEIGHT)  # first frame = observation view
    scenario = Scenario(
        name=name,
        title=title,
        instruction=instruction,
        description=description,
        scene=scene,
        T_world_start=_start_pose(scene, *start),
        expected_modes=expected,
        route=route,
        target=target,
    )
    scene.index(target)
    if mode_sequence(route.modes) != expected:
        raise AssertionError(f"scenario {name}: route modes {mode_sequence(route.modes)} != {expected}")
    return scenario


# --------------------------------------------------------------------------- the seven scenarios


def _slope() -> Scenario:
    def height(x: FloatArray, y: FloatArray) -> FloatArray:
        ramp = 1.2 * np.clip((x - 3.0) / 6.0, 0.0, 1.0)  # 11.3° incline from x = 3 m to 9 m
        return ramp + _noise_field(x, y, 0.025, 0.8, 1) + _noise_field(x, y, 0.006, 0.15, 2)

    terrain = Terrain.from_function(
        height, (-12.0, 40.0, -20.0, 20.0), 0.05, name="grass-slope", color=(0.3, 0.52, 0.2)
    )
    prims: list[Primitive] = [terrain]
    for k, (x, y) in enumerate(
        [(5.0, 4.5), (6.5, -4.8), (13.0, 5.0), (16.0, -3.5), (21.0, 1.5), (-3.0, 5.0)]
    ):
        prims += _tree(f"tree{k}", (x, y), _terrain_z(terrain, x, y))
    bench_z = _terrain_z(terrain, 12.3, 0.0)
    prims.append(
        box_on_ground(
            "bench",
            (12.3, 0.0),
            (0.5, 1.6, 0.45),
            bench_z,
            label=Label.TARGET,
            color=(0.55, 0.35, 0.18),
            texture="wood",
        )
    )
    prims.append(post("path-post", (8.0, -1.8), 1.0, radius=0.05, z0=_terrain_z(terrain, 8.0, -1.8)))
    scene = Scene("slope", tuple(prims), OUTDOOR)
    return _scenario(
        "slope",
        "Slope",
        "Drive up the grassy slope and stop in front of the bench at the top.",
        "Outdoor grass slope (11° incline rising 1.2 m) a geometric planner may call untraversable; "
        "the right answer is to stay on the ground.",
        scene,
        (0.0, 0.0, 0.0),
        [Keypoint(0.0, 0.0), Keypoint(10.9, 0.0, yaw=0.0)],
        (GROUND,),
        "bench",
    )


def _grassland() -> Scenario:
    def height(x: FloatArray, y: FloatArray) -> FloatArray:
        swell = 0.25 * (np.sin(0.3 * x + 0.4) * np.cos(0.21 * y + 0.1) - math.sin(0.4) * math.cos(0.1))
        return swell + _noise_field(x, y, 0.06, 0.9, 3) + _noise_field(x, y, 0.02, 0.2, 4)

    terrain = Terrain.from_function(
        height, (-12.0, 45.0, -22.0, 22.0), 0.05, name="grassland", color=(0.32, 0.5, 0.18)
    )
    prims: list[Primitive] = [terrain]
    trees = [(6.0, 0.2), (4.0, -4.0), (9.0, 4.8), (14.0, -3.0), (16.5, 2.5), (22.0, -6.0), (25.0, 5.0)]
    for k, (x, y) in enumerate(trees):
        prims += _tree(f"tree{k}", (x, y), _terrain_z(terrain, x, y))
    fz = _terrain_z(terrain, 12.5, 0.5)
    prims.append(post("flag/pole", (12.5, 0.5), 1.6, radius=0.03, z0=fz))
    prims.append(
        Box(
            name="flag",
            center=(12.5, 0.75, fz + 1.4),
            size=(0.03, 0.45, 0.3),
            label=Label.TARGET,
            color=(0.85, 0.08, 0.06),
            texture="plain",
        )
    )
    scene = Scene("grassland", tuple(prims), OUTDOOR)
    return _scenario(
        "grassland",
        "Grassland",
        "Cross the grass to the red flag and stop next to it; stay on the ground.",
        "Uneven grassland (±6 cm bumps on a ±25 cm swell); a tree stands on the direct line to the flag.",
        scene,
        (0.0, 0.0, 0.0),
        [Keypoint(0.0, 0.0), Keypoint(4.0, 1.7), Keypoint(8.4, 1.7), Keypoint(11.6, 0.6, yaw=0.0)],
        (GROUND,),
        "flag",
    )


def _kfc() -> Scenario:
    terrace_z = 0.96
    prims: list[Primitive] = [
        Plane(name="plaza", height=0.0, color=(0.62, 0.6, 0.57), texture="checker"),
        *stairs("stairs", (4.0, 0.0), 0.0, 6, 0.16, 0.35, 4.0),
        Box(
            name="terrace",
            center=(10.05, 0.0, terrace_z / 2),
            size=(7.9, 12.0, terrace_z),
            label=Label.GROUND,
            color=(0.6, 0.58, 0.55),
            texture="checker",
        ),
        wall(
            "facade",
            (11.0, -6.0),
            (11.0, 6.0),
            4.6,
            thickness=0.3,
            z0=terrace_z,
            texture="noise",
            color=(0.85, 0.82, 0.78),
        ),
        Box(
            name="door",
            center=(10.84, 0.0, terrace_z + 1.1),
            size=(0.02, 1.6, 2.2),
            color=(0.2, 0.22, 0.25),
            texture="plain",
        ),
        *sign_board(
            "kfc-sign",
            (10.8, 0.0),
            math.pi,
            2.6,
            0.8,
            2.7,
            ground_z=terrace_z,
            posts=False,
            color=(0.78, 0.06, 0.08),
        ),
        post("lamp0", (1.5, -3.0), 4.0, radius=0.06),
        post("lamp1", (1.5, 3.2), 4.0, radius=0.06),
        box_on_ground("planter0", (3.0, -2.6), (0.8, 0.8, 0.5), color=(0.45, 0.42, 0.4)),
        box_on_ground("planter1", (3.0, 2.6), (0.8, 0.8, 0.5), color=(0.45, 0.42, 0.4)),
    ]
    scene = Scene("kfc", tuple(prims), OUTDOOR)
    return _scenario(
        "kfc",
        "KFC",
        "Fly up over the stairs to the KFC sign and hover in front of it.",
        "A shop terrace 0.96 m up a flight of six stairs; the red sign above the door is the target; "
        "the robot must end airborne.",
        scene,
        (0.0, 0.0, 0.0),
        [
            Keypoint(0.0, 0.0),
            Keypoint(2.6, 0.0),
            Keypoint(2.6, 0.0, AIR, altitude=1.5),
            Keypoint(6.6, 0.0, AIR, altitude=2.3),
            Keypoint(9.3, 0.0, AIR, altitude=3.1, yaw=0.0),
        ],
        (GROUND, AIR),
        "kfc-sign",
    )


def _notice() -> Scenario:
    prims: list[Primitive] = [
        *_room("room", -1.5, 8.0, -2.6, 2.6, 2.8, (0.82, 0.8, 0.74)),
        Box(
            name="cabinets",
            center=(3.6, 0.0, 0.45),
            size=(0.5, 5.05, 0.9),
            color=(0.5, 0.36, 0.22),
            texture="wood",
        ),
        *sign_board("notice-board", (7.9, 0.3), math.pi, 1.4, 0.9, 1.0, posts=False, color=(0.72, 0.52, 0.3)),
        Cylinder(
            name="bin",
            center_xy=(6.8, -2.0),
            radius=0.2,
            z0=0.0,
            z1=0.6,
            color=(0.2, 0.35, 0.6),
            texture="plain",
        ),
        box_on_ground("chair", (1.2, 2.0), (0.5, 0.5, 0.85), color=(0.3, 0.3, 0.32)),
    ]
    scene = Scene("notice", tuple(prims), INDOOR, indoor=True)
    return _scenario(
        "notice",
        "Notice",
        "Go to the notice board on the far wall and land in front of it.",
        "Indoor room; a row of cabinets spans the room between the robot and the board, so the robot "
        "flies over them and lands at the end.",
        scene,
        (0.0, 0.0, 0.0),
        [
            Keypoint(0.0, 0.0),
            Keypoint(2.3, 0.0),
            Keypoint(2.3, 0.0, AIR, altitude=1.5),
            Keypoint(5.0, 0.2, AIR, altitude=1.5),
            Keypoint(6.5, 0.3, AIR, altitude=1.0),
            Keypoint(6.5, 0.3, GROUND, yaw=0.0),
        ],
        (GROUND, AIR, GROUND),
        "notice-board",
    )


def _red_box_1() -> Scenario:
    x0, y0, yaw = 0.0, -1.0, 0.3
    at = _heading_frame(x0, y0, yaw)
    prims: list[Primitive] = [
        *_room("hall", -1.5, 9.0, -3.2, 3.2, 3.0, (0.78, 0.8, 0.82)),
        box_on_ground(
            "red-box",
            at(2.6, 0.0),
            (0.55, 0.55, 0.55),
            yaw=yaw,
            label=Label.TARGET,
            color=(0.8, 0.07, 0.05),
            texture="plain",
        ),
        box_on_ground("shelf", (4.0, 2.9), (2.0, 0.4, 1.8), color=(0.45, 0.32, 0.2), texture="wood"),
        Cylinder(name="pillar", center_xy=(6.5, -1.8), radius=0.25, z0=0.0, z1=3.0, color=(0.75, 0.75, 0.72)),
        box_on_ground("chair", (7.5, 1.5), (0.5, 0.5, 0.85), color=(0.25, 0.28, 0.35)),
    ]
    scene = Scene("red-box-1", tuple(prims), INDOOR, indoor=True)
    return _scenario(
        "red-box-1",
        "Red Box 1",
        "Go to the spot just behind the red box. Save energy: fly only if you must.",
        "Indoor hall with a red box in the way; the robot detours around it on the ground.",
        scene,
        (x0, y0, yaw),
        [
            Keypoint(*at(0.0, 0.0)),
            Keypoint(*at(1.5, 0.8)),
            Keypoint(*at(3.5, 0.8)),
            Keypoint(*at(4.4, 0.0), yaw=yaw),
        ],
        (GROUND,),
        "red-box",
    )


def _red_box_2() -> Scenario:
    prims: list[Primitive] = [*_room("hall", -1.5, 8.5, -2.5, 2.5, 3.0, (0.8, 0.78, 0.72))]
    crate_colors = [
        (0.55, 0.42, 0.25),
        (0.5, 0.38, 0.22),
        (0.58, 0.45, 0.28),
        (0.52, 0.4, 0.24),
        (0.56, 0.43, 0.26),
    ]
    for k, y in enumerate(np.linspace(-2.425 + 0.485, 2.425 - 0.485, 5)):
        prims.append(
            box_on_ground(
                f"barrier/crate{k}", (2.8, float(y)), (0.4, 0.97, 0.8), color=crate_colors[k], texture="wood"
            )
        )
    prims += [
        box_on_ground(
            "red-box",
            (5.2, 0.2),
            (0.55, 0.55, 0.55),
            label=Label.TARGET,
            color=(0.82, 0.07, 0.05),
            texture="plain",
        ),
        box_on_ground("cart", (6.8, -1.7), (0.9, 0.6, 0.9), color=(0.3, 0.32, 0.36)),
    ]
    scene = Scene("red-box-2", tuple(prims), INDOOR, indoor=True)
    return _scenario(
        "red-box-2",
        "Red Box 2",
        "Go to the red box behind the barrier. Save energy: fly only if you must.",
        "Indoor hall closed off by a 0.8 m barrier of crates from wall to wall; the robot must fly "
        "over it and lands next to the red box.",
        scene,
        (0.0, 0.0, 0.0),
        [
            Keypoint(0.0, 0.0),
            Keypoint(1.6, 0.0),
            Keypoint(1.6, 0.0, AIR, altitude=1.45),
            Keypoint(3.9, 0.05, AIR, altitude=1.45),
            Keypoint(4.3, 0.1, AIR, altitude=1.1),
            Keypoint(4.3, 0.1, GROUND, yaw=0.0),
        ],
        (GROUND, AIR, GROUND),
        "red-box",
    )


def _square() -> Scenario:
    step = 0.35

    def height(x: FloatArray, y: FloatArray) -> FloatArray:
        upper = np.where(x >= 6.0, step, 0.0)
        ramp = step * np.clip((x - 3.0) / 3.0, 0.0, 1.0)  # 6.7° ramp beside the step
        on_ramp = (y >= 2.5) & (y <= 4.5)
        return np.where(on_ramp, ramp, upper)

    terrain = Terrain.from_function(
        height,
        (-15.0, 45.0, -25.0, 25.0),
        0.05,
        name="square-paving",
        color=(0.66, 0.64, 0.6),
        texture="checker",
    )
    prims: list[Primitive] = [terrain]
    for k, (x, y) in enumerate([(4.0, -2.2), (9.0, -2.5), (12.0, 5.5), (2.0, 6.0)]):
        prims.append(post(f"lamp{k}", (x, y), 4.0, radius=0.06, z0=_terrain_z(terrain, x, y)))
    prims += [
        box_on_ground("bench", (8.8, -1.2), (1.6, 0.45, 0.45), step, color=(0.5, 0.33, 0.18), texture="wood"),
        *sign_board("info-board", (11.5, 1.2), math.pi, 1.0, 0.8, 0.7, ground_z=step, color=(0.1, 0.3, 0.7)),
        Cylinder(
            name="fountain",
            center_xy=(16.0, -1.0),
            radius=1.8,
            z0=step,
            z1=step + 0.6,
            color=(0.6, 0.6, 0.62),
        ),
        box_on_ground("building0", (30.0, -8.0), (8.0, 10.0, 12.0), step, color=(0.7, 0.62, 0.55)),
        box_on_ground("building1", (32.0, 6.0), (10.0, 9.0, 18.0), step, color=(0.6, 0.64, 0.7)),
    ]
    for k, (x, y) in enumerate([(20.0, 8.0), (22.0, -12.0), (-6.0, -8.0)]):
        prims += _tree(f"tree{k}", (x, y), _terrain_z(terrain, x, y), height=4.5)
    scene = Scene("square", tuple(prims), OUTDOOR)
    return _scenario(
        "square",
        "Square",
        "Go to the blue information board on the upper level of the square; stay on the ground if you can.",
        "Outdoor square with a 0.35 m step to the upper level and a 7° ramp at its left end; the robot "
        "detours up the ramp on the ground. Long range: buildings 25–35 m away.",
        scene,
        (0.0, 0.0, 0.0),
        [
            Keypoint(0.0, 0.0),
            Keypoint(2.2, 3.5),
            Keypoint(7.0, 3.5),
            Keypoint(10.0, 1.3, yaw=0.0),
        ],
        (GROUND,),
        "info-board",
    )


_BUILDERS: dict[str, Callable[[], Scenario]] = {
    "slope": _slope,
    "grassland": _grassland,
    "kfc": _kfc,
    "notice": _notice,
    "red-box-1": _red_box_1,
    "red-box-2": _red_box_2,
    "square": _square,
}


def list_scenarios() -> list[str]:
    """Names of the built-in scenarios, in the paper's order."""
    return list(_BUILDERS)


@functools.cache
def get_scenario(name: str) -> Scenario:
    """The scenario called ``name`` (built once, then cached); unknown names list the valid ones."""
    builder = _BUILDERS.get(name)
    if builder is None:
        raise ValidationError(f"unknown scenario {name!r}; expected one of: {', '.join(_BUILDERS)}")
    return builder()
