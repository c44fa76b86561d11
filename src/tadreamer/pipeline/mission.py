"""The mission's imaginer from a run config: the ``[imagine]`` and ``[reconstruct]`` backends, as
``tadreamer run`` reads and builds them (the backend registry), behind the mission loop's
``Imaginer`` (:class:`~tadreamer.mission.imagine_stage.StageImaginer`).

``tadreamer mission --config`` and ``tadreamer ros --config`` call :func:`stage_imaginer`; a file
without an ``[imagine]`` table gives None (they then use the simulator's own imaginer). The sim
backends need a scenario: ``[imagine.sim] scenario``, else the mission's ``[mission.sim]`` one.
"""

from __future__ import annotations

from pathlib import Path

from tadreamer.backends.registry import is_simulated
from tadreamer.imagine.config import ConfigFile, imagine_from_table
from tadreamer.io.tomlfile import read_toml
from tadreamer.mission.imagine_stage import StageImaginer
from tadreamer.pipeline.backends import Backends, choose_backends
from tadreamer.pipeline.config import ReconstructSettings, RunConfig, RunSettings
from tadreamer.schema import SettingError, parse_record

__all__ = ["has_imagine_table", "stage_imaginer"]


def has_imagine_table(path: str | Path) -> bool:
    """Whether the run config at ``path`` names its imagine backends (an ``[imagine]`` table)."""
    return "imagine" in read_toml(Path(path), "config file")


def stage_imaginer(
    path: str | Path,
    *,
    scenario: str | None = None,
    out: Path | None = None,
    camera_hfov: float | None = None,
) -> StageImaginer | None:
    """The imaginer of the run config at ``path`` (None without an ``[imagine]`` table), its
    backends checked whole and built now (a key variable unset, an unknown backend or option is
    one error naming the file and the key). ``scenario`` fills ``[imagine.sim] scenario`` when
    the sim video backend is named without one; ``out`` is where each round's ``imagine-K/``
    goes (None: a temporary folder); ``camera_hfov`` the robot camera's hfov (rad) when known."""
    p = Path(path)
    data = read_toml(p, "config file")
    if "imagine" not in data:
        return None
    try:
        imagine = imagine_from_table(data["imagine"], p)
        run = parse_record(RunSettings, data.get("run", {}), "run", p.parent)
        reconstruct = parse_record(ReconstructSettings, data.get("reconstruct", {}), "reconstruct", p.parent)
    except SettingError as exc:
        raise exc.at(p) from None
    video = imagine.section("video").get("backend")
    sim = dict(imagine.section("sim"))
    if (
        scenario is not None
        and "scenario" not in sim
        and isinstance(video, str)
        and is_simulated("video", video)
    ):
        sections = {**{k: dict(v) for k, v in imagine.sections.items()}, "sim": {"scenario": scenario, **sim}}
        imagine = ConfigFile(imagine.path, imagine.config, imagine.prompts, sections)
    config = RunConfig(cache=run.cache, imagine=imagine, reconstruct=reconstruct, source=p).check()
    choice = choose_backends(config)
    backends = Backends(config, choice)
    return StageImaginer(
        backends.vlm,
        backends.video,
        backends.recon,
        config=imagine.config,
        prompts=imagine.prompts,
        interval_s=reconstruct.interval_s,
        out=out,
        camera_hfov=camera_hfov,
        simulated=choice.simulated,
    )
