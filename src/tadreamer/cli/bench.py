"""`tadreamer bench`: benchmarks that run inside the project (simulation, offline)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer
from rich.table import Table

from tadreamer.cli.batch import MaxParallelOption, RayAddressOption, WorkersOption, open_executor
from tadreamer.cli.common import ForceOption, QuietOption, Steps, console, handle_errors, preflight

if TYPE_CHECKING:
    from tadreamer.experiments.table2 import Table2Config, Table2Result

bench_app = typer.Typer(help="Benchmarks that run offline in the simulation suite.", no_args_is_help=True)


@bench_app.callback()
def _bench() -> None:
    """Benchmarks that run offline in the simulation suite."""


@bench_app.command("calibration")
@handle_errors
def calibration_command(
    scenarios: Annotated[
        str | None, typer.Option("--scenarios", help="Comma-separated scenario names (default: all seven).")
    ] = None,
    methods: Annotated[
        str | None,
        typer.Option(
            "--methods",
            help="Comma-separated methods (default: raw, global-median, isotropic, ours, stage1-only, "
            "stage2-only); must include ours.",
        ),
    ] = None,
    distortion: Annotated[
        str,
        typer.Option(
            "--distortion",
            help="Imagination error preset: 'default' (realistic: scale, tilt, FoV error, zoom creep, depth "
            "warp, noise, hallucinated or vanished objects; the route shares the depth's linear error), "
            "'independent' (the default with the route on the world's linear map alone, the model before "
            "issue 21), 'paper' (the default with a depth scale several times off, like the paper's raw "
            "DA3), 'linear' (only the invertible part), 'none'.",
        ),
    ] = "default",
    seed: Annotated[
        int, typer.Option("--seed", min=0, help="Seed of the whole run (distortions, sensor noise).")
    ] = 0,
    stride: Annotated[
        int, typer.Option("--stride", min=1, help="Calibrate on every STRIDE-th imagined pixel.")
    ] = 2,
    depth_from: Annotated[
        str,
        typer.Option(
            "--depth-from",
            help="Render depth from the 'fused' calibrated cloud or only its 'first-frame' points.",
        ),
    ] = "fused",
    camera_hfov: Annotated[
        bool,
        typer.Option(
            "--use-camera-hfov/--no-use-camera-hfov",
            help="Give calibration the real camera's hfov for κ (else κ from the measured cloud's coverage).",
        ),
    ] = True,
    width: Annotated[
        int,
        typer.Option("--width", min=16, max=1920, help="Camera image width (px) of the imagined video."),
    ] = 320,
    height: Annotated[
        int, typer.Option("--height", min=12, max=1440, help="Camera image height (px).")
    ] = 240,
    out_json: Annotated[
        Path | None, typer.Option("--out-json", help="Write all results as JSON here.")
    ] = None,
    out_md: Annotated[Path | None, typer.Option("--out-md", help="Write the table as Markdown here.")] = None,
    workers: WorkersOption = None,
    ray_address: RayAddressOption = None,
    max_parallel: MaxParallelOption = None,
    force: ForceOption = False,
    quiet: QuietOption = False,
) -> None:
    """The paper's Table II in simulation: MADE (m) / MARDE (%) per scenario and method, the mean
    row and the mean reduction of ours versus each other method.

    Each scenario is one task: in this process with --workers 1 (or without the \\[ray] extra), on
    a local Ray instance by default when it is installed, on a cluster with --ray-address; the
    numbers are the same wherever the tasks run."""
    from tadreamer.experiments.table2 import run_table2
    from tadreamer.sim.camera import CameraConfig
    from tadreamer.sim.imagination import ImaginationConfig

    # 1. the run's configuration from the flags (names checked against the known ones), the outputs
    preflight(files={"--out-json": out_json, "--out-md": out_md}, force=force)
    cfg = _table2_config(
        scenarios,
        methods,
        distortion,
        seed,
        stride=stride,
        depth_source=depth_from,
        use_camera_hfov=camera_hfov,
        imagination=ImaginationConfig(camera=CameraConfig(width=width, height=height)),
    )
    # 2. the benchmark, one progress line per finished step on stderr (on a terminal)
    total = len(cfg.scenarios) * (len(cfg.methods) + 1)  # a line per scenario and per method
    with (
        open_executor(workers, ray_address, max_parallel, quiet=quiet, tasks=len(cfg.scenarios)) as executor,
        Steps("Table II in simulation", total, quiet=quiet) as steps,
    ):
        result = run_table2(cfg, progress=_step_lines(steps), executor=executor)
        where = executor.describe()
    # 3. the table and the summary lines
    _print_table2(result, f"{distortion} distortion, seed {seed}", where)
    # 4. the files asked for
    _write_table2(result, out_json, out_md)


def _table2_config(
    scenarios: str | None, methods: str | None, distortion: str, seed: int, **settings: Any
) -> Table2Config:
    from tadreamer.calibration import list_methods
    from tadreamer.experiments.table2 import DEFAULT_METHODS, Table2Config, parse_list
    from tadreamer.sim.distortion import distortion_preset
    from tadreamer.sim.scenarios import list_scenarios

    return Table2Config(
        scenarios=parse_list(scenarios, list_scenarios(), "scenarios") or tuple(list_scenarios()),
        methods=parse_list(methods, list_methods(), "methods") or DEFAULT_METHODS,
        seed=seed,
        distortion=distortion_preset(distortion),
        **settings,
    )


def _print_table2(result: Table2Result, run: str, where: str) -> None:
    cfg = result.config
    table = Table(title=f"Table II in simulation — MADE (m) / MARDE (%), {run} (simulated)")
    table.add_column("scenario")
    for m in cfg.methods:
        table.add_column(m, justify="right")
    for s in cfg.scenarios:
        cells = (result.cell(s, m) for m in cfg.methods)
        table.add_row(s, *(_fmt(c.made_m, c.marde_percent) for c in cells))
    table.add_row("[bold]mean[/bold]", *(f"[bold]{_fmt(*result.mean(m))}[/bold]" for m in cfg.methods))
    console.print(table)
    for m in cfg.methods:
        if m != "ours":
            made, marde = result.reduction(m)
            console.print(
                f"ours vs {m}: mean MADE reduced by {made:.1f}%, mean MARDE by {marde:.1f}% (negative: worse)"
            )
    made, marde = result.oracle_mean()
    console.print(
        f"reference, linear oracle (ground truth, not a method): mean MADE {made:.3f} m, MARDE {marde:.2f}%"
    )
    err, dz = result.waypoint_mean("ours")
    console.print(f"ours: mean waypoint error {err:.3f} m, mean |dz| {dz:.3f} m")
    console.print(
        f"reference, route oracle (the true route's best linear map): mean waypoint error "
        f"{result.route_oracle_waypoint_mean():.3f} m; linear oracle (frame 0's depth): "
        f"{result.oracle_waypoint_mean():.3f} m"
    )
    cover = result.waypoint_coverage("ours")
    if cover.get("waypoints"):
        console.print(
            f"ours' stated bounds (uncertainty_m, 95 %): {100 * cover['covered']:.0f}% of "
            f"{cover['waypoints']} waypoints within their bound; median bound "
            f"{cover['median_bound_m']:.3f} m, median error {cover['median_error_m']:.3f} m"
        )
    console.print(f"{result.machine}; {where}; {result.seconds:.0f} s")


def _write_table2(result: Table2Result, out_json: Path | None, out_md: Path | None) -> None:
    _write_results(result.to_dict, result.to_markdown, out_json, out_md)


def _write_results(
    to_dict: Callable[[], Any], to_markdown: Callable[[], str], out_json: Path | None, out_md: Path | None
) -> None:
    """The JSON and the Markdown asked for: both written or neither."""
    import json

    from tadreamer.io.atomic import write_files_atomic

    files: dict[str | Path, str] = {}
    if out_json is not None:
        files[out_json] = json.dumps(to_dict(), indent=2, allow_nan=False) + "\n"
    if out_md is not None:
        files[out_md] = to_markdown()
    write_files_atomic(files)


def _step_lines(steps: Steps) -> Callable[[str], None]:
    """A benchmark's progress callback: each line above the bar, one step per line."""

    def say(line: str) -> None:
        steps.line(line)
        steps.advance(1)

    return say


@bench_app.command("pipeline")
@handle_errors
def pipeline_command(
    scenarios: Annotated[
        str | None, typer.Option("--scenarios", help="Comma-separated scenario names (default: all seven).")
    ] = None,
    seeds: Annotated[str, typer.Option("--seeds", help="Comma-separated seeds (default: 0,1,2).")] = "0,1,2",
    candidates: Annotated[int, typer.Option("--candidates", min=1, help="Candidates per imagine round.")] = 5,
    keep: Annotated[
        Path | None, typer.Option("--keep", help="Keep every run folder (with its report) under this folder.")
    ] = None,
    out_json: Annotated[
        Path | None, typer.Option("--out-json", help="Write all results as JSON here.")
    ] = None,
    out_md: Annotated[Path | None, typer.Option("--out-md", help="Write the table as Markdown here.")] = None,
    workers: WorkersOption = None,
    ray_address: RayAddressOption = None,
    max_parallel: MaxParallelOption = None,
    force: ForceOption = False,
    quiet: QuietOption = False,
) -> None:
    """The demo pipeline over scenarios × seeds, judged against the exact world (simulated): success
    (goal reached, collision-free, modes as expected), waypoint and goal errors, rounds, stage times.

    Each (scenario, seed) is one task, run where `bench calibration` runs its cells (--workers,
    --ray-address); on a cluster, --keep is a folder on the node each run ran on."""
    from tadreamer.errors import ConfigError
    from tadreamer.experiments.pipeline_bench import BenchOptions, run_pipeline_bench
    from tadreamer.experiments.table2 import parse_list
    from tadreamer.sim.scenarios import list_scenarios

    preflight(files={"--out-json": out_json, "--out-md": out_md}, folders={"--keep": keep}, force=force)
    names = parse_list(scenarios, list_scenarios(), "scenarios") or tuple(list_scenarios())
    try:
        seed_list = [int(s) for s in seeds.split(",") if s.strip()]
    except ValueError:
        raise ConfigError(f"--seeds must be comma-separated integers, got {seeds!r}") from None
    if not seed_list or min(seed_list) < 0:
        raise ConfigError(f"--seeds needs at least one seed >= 0, got {seeds!r}")
    options = BenchOptions(  # --keep absolute: a Ray worker need not share this working folder
        candidates=candidates, report=keep is not None, keep=None if keep is None else str(keep.absolute())
    )
    cells = len(names) * len(seed_list)
    with (
        open_executor(workers, ray_address, max_parallel, quiet=quiet, tasks=cells) as executor,
        Steps("the pipeline in simulation", cells, quiet=quiet) as steps,
    ):
        result = run_pipeline_bench(names, seed_list, options, progress=_step_lines(steps), executor=executor)
        where = executor.describe()
    table = Table(title=f"the pipeline in simulation, seeds {seed_list} (simulated)")
    for col in ("scenario", "success", "waypoint err (m)", "goal err (m)", "rounds", "seconds"):
        table.add_column(col, justify="left" if col == "scenario" else "right")
    for name in names:
        cells = [c for c in result.cells if c.scenario == name]
        err = [c.figures.get("waypoint_error_m") for c in cells if "waypoint_error_m" in c.figures]
        goal = [c.figures.get("goal_error_m") for c in cells if "goal_error_m" in c.figures]
        table.add_row(
            name,
            f"{sum(c.success for c in cells)}/{len(cells)}",
            f"{sum(err) / len(err):.3f}" if err else "n/a",
            f"{sum(goal) / len(goal):.3f}" if goal else "n/a",
            f"{sum(c.figures.get('rounds', 0) for c in cells) / len(cells):.1f}",
            f"{sum(c.seconds for c in cells) / len(cells):.1f}",
        )
    console.print(table)
    console.print(
        f"{result.machine}; {where}; load average {result.load[0]:.1f} at the start; {result.seconds:.0f} s"
    )
    _write_results(result.to_dict, result.to_markdown, out_json, out_md)


@bench_app.command("mission")
@handle_errors
def mission_command(
    scenarios: Annotated[
        str | None,
        typer.Option(
            "--scenarios",
            help="Comma-separated scenario names (default: all seven); the dynamic variants "
            "red-box-1+box and square+person (an obstacle enters the route after the start) too.",
        ),
    ] = None,
    seeds: Annotated[str, typer.Option("--seeds", help="Comma-separated seeds (default: 0,1,2).")] = "0,1,2",
    loops: Annotated[
        str, typer.Option("--loops", help="Comma-separated loops: closed (replan as the map grows), open.")
    ] = "closed,open",
    keep: Annotated[
        Path | None,
        typer.Option("--keep", help="Keep every cell's run folder under this folder (scenario-seedN-loop)."),
    ] = None,
    out_json: Annotated[Path | None, typer.Option("--out-json", help="Write all cells as JSON here.")] = None,
    out_md: Annotated[Path | None, typer.Option("--out-md", help="Write the table as Markdown here.")] = None,
    workers: WorkersOption = None,
    ray_address: RayAddressOption = None,
    max_parallel: MaxParallelOption = None,
    force: ForceOption = False,
    quiet: QuietOption = False,
) -> None:
    """Missions in simulation over scenarios × seeds × loops, judged on the robot's true path
    (success: within 0.5 m of the true route's end horizontally and vertically, no collision with
    the exact scene, the expected modes); per cell the iterations, re-calibrations and times.

    Each cell is one task, run where the other benchmarks run theirs (--workers, --ray-address)."""
    from tadreamer.errors import ConfigError
    from tadreamer.experiments.mission_bench import LOOPS, MissionBenchOptions, run_mission_bench
    from tadreamer.experiments.table2 import parse_list
    from tadreamer.sim.scenarios import list_scenarios
    from tadreamer.sim.world import DYNAMIC_VARIANTS

    preflight(files={"--out-json": out_json, "--out-md": out_md}, folders={"--keep": keep}, force=force)
    known = [*list_scenarios(), *DYNAMIC_VARIANTS]
    names = parse_list(scenarios, known, "scenarios") or tuple(list_scenarios())
    loop_list = parse_list(loops, LOOPS, "loops")
    assert loop_list is not None
    try:
        seed_list = [int(s) for s in seeds.split(",") if s.strip()]
    except ValueError:
        raise ConfigError(f"--seeds must be comma-separated integers, got {seeds!r}") from None
    if not seed_list or min(seed_list) < 0:
        raise ConfigError(f"--seeds needs at least one seed >= 0, got {seeds!r}")
    options = MissionBenchOptions(keep=None if keep is None else str(keep.absolute()))
    cells = len(names) * len(seed_list) * len(loop_list)
    with (
        open_executor(workers, ray_address, max_parallel, quiet=quiet, tasks=cells) as executor,
        Steps("missions in simulation", cells, quiet=quiet) as steps,
    ):
        result = run_mission_bench(
            names, seed_list, loop_list, options, progress=_step_lines(steps), executor=executor
        )
        where = executor.describe()
    table = Table(title=f"missions in simulation, seeds {seed_list} (simulated)")
    for col in ("scenario", "loop", "success", "collisions", "goal err (m)", "iterations", "seconds"):
        table.add_column(col, justify="left" if col in ("scenario", "loop") else "right")
    for name in names:
        for loop in loop_list:
            group = [c for c in result.cells if c["scenario"] == name and c["loop"] == loop]
            table.add_row(
                name,
                loop,
                f"{sum(c['success'] for c in group)}/{len(group)}",
                str(sum(not c["collision_free"] for c in group)),
                f"{sum(c['goal_error_m'] for c in group) / len(group):.2f}",
                f"{sum(c['iterations'] for c in group) / len(group):.1f}",
                f"{sum(c['seconds'] for c in group) / len(group):.0f}",
            )
    console.print(table)
    console.print(
        f"{result.machine}; {where}; load average {result.load[0]:.1f} at the start; {result.seconds:.0f} s"
    )
    _write_results(result.to_dict, result.to_markdown, out_json, out_md)


def _fmt(made: float, marde: float) -> str:
    if made != made or marde != marde:  # NaN: no common valid pixels
        return "n/a"
    return f"{made:.3f} / {marde:.1f}"


def register(app: typer.Typer) -> None:
    """Add the ``bench`` command group to ``app``."""
    app.add_typer(bench_app, name="bench")
