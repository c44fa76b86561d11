"""The one-shot demo's setup, shared by ``tadreamer demo --loop open`` and ``tadreamer bench
pipeline``: a scenario's simulated observation with a small camera, and the run config that drives
the whole pipeline on it with the sim backends and the scenario's robot. Everything it makes is
labelled simulated."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from tadreamer.pipeline import RunConfig

__all__ = ["DEFAULT_SCENARIO", "DEMO_CAMERA", "demo_config", "write_demo_observation"]

DEFAULT_SCENARIO = "red-box-2"
#: The demo's small camera (imagined clips and observation): a run stays well under a minute.
DEMO_CAMERA = {"width": 96, "height": 72, "hfov_deg": 80.0, "fps": 8.0}


def write_demo_observation(scenario: str, out: Path, *, seed: int = 0) -> None:
    """The scenario's simulated observation with the demo's camera (deterministic for a seed)."""
    from tadreamer.sim.camera import CameraConfig
    from tadreamer.sim.observation import ObservationConfig, write_observation
    from tadreamer.sim.scenarios import get_scenario

    camera = CameraConfig(DEMO_CAMERA["width"], DEMO_CAMERA["height"], DEMO_CAMERA["hfov_deg"])  # type: ignore[arg-type]
    write_observation(get_scenario(scenario), out, seed=seed, config=ObservationConfig(camera=camera))


def demo_config(
    scenario: str,
    observation: Path,
    out: Path,
    *,
    seed: int = 0,
    camera: dict[str, float] | None = None,
    **overrides: object,
) -> RunConfig:
    """The demo's run config: the sim backends on ``scenario``, its robot, the small camera
    (``camera``: width, height, hfov_deg, fps of the imagined clips; default :data:`DEMO_CAMERA`);
    ``overrides`` as in :meth:`RunConfig.with_overrides`."""
    from tadreamer.imagine.config import ConfigFile, ImagineConfig
    from tadreamer.pipeline.config import ObservationSettings, PlanSettings, ReconstructSettings, RunConfig
    from tadreamer.sim.scenarios import get_scenario

    sc = get_scenario(scenario)
    r = float(sc.robot_radius)
    imagine = ConfigFile(
        None,
        ImagineConfig(seed=seed),
        sections={
            "vlm": {"backend": "sim"},
            "video": {"backend": "sim"},
            "sim": {"scenario": scenario, **(camera or DEMO_CAMERA)},
        },
    )
    config = RunConfig(
        out=out,
        observation=ObservationSettings(folder=observation),
        imagine=imagine,
        reconstruct=ReconstructSettings(backend="sim"),
        plan=PlanSettings(
            robot_table={"radius": r, "ride_height": float(sc.camera_height), "body_height": 2 * r}
        ),
    )
    return config.with_overrides(**overrides) if overrides else config
