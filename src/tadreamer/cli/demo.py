"""`tadreamer demo`: a mission on a simulated scenario with the sim backends (no key, GPU or
network): the closed loop by default, the paper's one-shot pipeline with ``--loop open``.
Everything it writes is labelled simulated."""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Annotated

import typer

from tadreamer.cli.common import err_console, handle_errors
from tadreamer.experiments.demo import DEFAULT_SCENARIO

_SUMMARY = (
    "A closed-loop mission on a simulated scenario with the sim backends (offline; labelled simulated)."
)
_HELP = "\n\n".join(
    [
        _SUMMARY,
        "By default the closed loop (`tadreamer mission` in the scenario's simulated world from the "
        "seed): the robot imagines its route from the first frame (the sim imagination model), then "
        "executes part of the plan, observes (ToF cloud, frame, odometry), grows the measured map, "
        "re-calibrates and replans, and re-imagines when the route is blocked or to refine the goal. "
        "Writes OUT/observation/, OUT/mission/ (iter-K/ per iteration, executed.json, truth.json, "
        "summary.json) and OUT/report.html with the mission section; runs again from the start each "
        "time. Prints the loop's outcome, the report's path and the ground-truth verdict (goal "
        "reached within 0.5 m, collision-free against the exact scene, modes as expected: the terms "
        "of `tadreamer bench mission`). A mission that misses its goal still ends with its verdict "
        "(MISSED) and exit 0, as the one-shot demo does; `tadreamer mission` exits 1 on it. "
        f"Default scenario: {DEFAULT_SCENARIO} (a barrier to fly over).",
        "--loop open runs the paper's one-shot pipeline instead (`tadreamer run` on the scenario's "
        "rendered observation: sim VLM, five sim videos per round with Table I's failure rates, sim "
        "reconstruction, one plan) into runs/demo-SCENARIO-open, with a summary table; running it "
        "again on the same OUT resumes it (unchanged stages are skipped).",
    ]
)


def register(app: typer.Typer) -> None:
    """Add ``demo`` to ``app``."""
    app.command("demo", help=_HELP, short_help=_SUMMARY)(demo_command)


@handle_errors
def demo_command(
    scenario: Annotated[
        str, typer.Option("--scenario", metavar="NAME", help="Scenario (`tadreamer sim list`).")
    ] = DEFAULT_SCENARIO,
    out: Annotated[
        Path | None,
        typer.Option(
            "--out",
            "-o",
            metavar="DIR",
            help="Run folder. Default: runs/demo-SCENARIO (--loop open: runs/demo-SCENARIO-open).",
        ),
    ] = None,
    seed: Annotated[
        int, typer.Option("--seed", metavar="S", min=0, help="Seed (imagine and sensor noise).")
    ] = 0,
    rerun: Annotated[
        bool,
        typer.Option("--rerun", help="--loop open: also write OUT/run.rrd for the Rerun viewer (\\[viz])."),
    ] = False,
    loop: Annotated[
        str,
        typer.Option(
            "--loop",
            metavar="closed|open",
            help="'closed' (the default): the closed-loop mission (`tadreamer mission`); 'open': the "
            "paper's one-shot pipeline (`tadreamer run`).",
        ),
    ] = "closed",
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress on stderr.")] = False,
    show_config: Annotated[
        bool,
        typer.Option(
            "--show-config",
            help="Print the effective config on stderr: the loop's \\[mission] settings (also in "
            "mission/summary.json); --loop open: the run config (also in run.json).",
        ),
    ] = False,
) -> None:
    from tadreamer.errors import ConfigError
    from tadreamer.sim.scenarios import get_scenario

    name = get_scenario(scenario).name  # unknown names list the valid ones
    if loop not in ("closed", "open"):
        raise ConfigError(f"--loop must be closed or open, got {loop!r}")
    if loop == "closed":
        if rerun:
            raise ConfigError("--rerun writes the one-shot pipeline's Rerun file: use it with --loop open")
        from tadreamer.cli.demo_closed import closed_demo

        target = out if out is not None else Path("runs") / f"demo-{name}"
        closed_demo(name, target, seed=seed, quiet=quiet, show_config=show_config)
        return
    target = out if out is not None else Path("runs") / f"demo-{name}-open"
    open_demo(name, target, seed, rerun=rerun, quiet=quiet, show_config=show_config)


def open_demo(name: str, target: Path, seed: int, *, rerun: bool, quiet: bool, show_config: bool) -> None:
    """The paper's one-shot pipeline (`tadreamer run`) on ``name``'s rendered observation into
    ``target``, resumed when ``target`` holds its run; the summary table and the verdict."""
    from tadreamer.cli.run import execute, print_summary
    from tadreamer.experiments.demo import demo_config, write_demo_observation
    from tadreamer.sim.workers import warm_up

    resume = (target / "run.json").is_file()
    if resume and not quiet:
        err_console.print(f"{target} holds a demo run: resuming it (unchanged stages are skipped)")
    warm_up()  # the render workers start while the observation is simulated
    with tempfile.TemporaryDirectory(prefix="tadreamer-demo-") as tmp:
        source = Path(tmp) / "observation"
        write_demo_observation(name, source, seed=seed)
        config = demo_config(name, source, target, seed=seed, **({"report.rerun": True} if rerun else {}))
        result = execute(config, resume=resume, quiet=quiet, show_config=show_config)
    print_summary(result)
