"""`tadreamer demo`: the whole pipeline on a simulated scenario with the sim backends (no key, GPU or
network). Everything it writes is labelled simulated."""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Annotated

import typer

from tadreamer.cli.common import err_console, handle_errors
from tadreamer.experiments.demo import DEFAULT_SCENARIO

_SUMMARY = "The whole pipeline on a simulated scenario with the sim backends (offline; labelled simulated)."
_HELP = "\n\n".join(
    [
        _SUMMARY,
        "Renders the scenario's observation (`tadreamer sim render`, a 96×72 camera), then runs "
        "`tadreamer run` on it with the sim VLM (a scripted judge reading ground-truth labels), sim "
        "videos (Table I failure rates), sim reconstruction and the scenario's robot. Prints a summary "
        "table, the ground-truth verdict (goal reached, collision-free against the exact scene, modes "
        "as expected: the terms of `tadreamer bench pipeline`) and the report's path. "
        f"Default scenario: {DEFAULT_SCENARIO} (a barrier to fly over; its "
        "first round is rejected and corrected).",
        "Running it again on the same OUT resumes that run: every stage whose inputs are unchanged is "
        "skipped.",
        "--loop closed runs the closed loop instead (`tadreamer mission` in the scenario's simulated "
        "world from the seed: execute, observe, re-calibrate, replan as the map grows) into "
        "runs/demo-SCENARIO-closed: OUT/mission/ and a report with the mission section and the "
        "ground-truth verdict; it runs again from the start each time. The default stays the paper's "
        "one-shot pipeline (--loop open) until the closed loop reaches every scenario's goal "
        "(docs/benchmarks.md).",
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
        typer.Option("--out", "-o", metavar="DIR", help="Run folder. Default: runs/demo-SCENARIO."),
    ] = None,
    seed: Annotated[
        int, typer.Option("--seed", metavar="S", min=0, help="Seed (imagine and sensor noise).")
    ] = 0,
    rerun: Annotated[
        bool, typer.Option("--rerun", help="Also write OUT/run.rrd for the Rerun viewer (extra \\[viz]).")
    ] = False,
    loop: Annotated[
        str,
        typer.Option(
            "--loop",
            metavar="closed|open",
            help="'open': the paper's one-shot pipeline (`tadreamer run`); 'closed': the closed-loop "
            "mission (`tadreamer mission`).",
        ),
    ] = "open",
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress on stderr.")] = False,
    show_config: Annotated[
        bool, typer.Option("--show-config", help="Print the effective config on stderr (it is in run.json).")
    ] = False,
) -> None:
    from tadreamer.cli.run import execute, print_summary
    from tadreamer.experiments.demo import demo_config, write_demo_observation
    from tadreamer.sim.scenarios import get_scenario
    from tadreamer.sim.workers import warm_up

    name = get_scenario(scenario).name  # unknown names list the valid ones
    if loop not in ("closed", "open"):
        from tadreamer.errors import ConfigError

        raise ConfigError(f"--loop must be closed or open, got {loop!r}")
    if loop == "closed":
        from tadreamer.cli.demo_closed import closed_demo

        if rerun:
            from tadreamer.errors import ConfigError

            raise ConfigError("--rerun writes the one-shot pipeline's Rerun file: use it with --loop open")

        target = out if out is not None else Path("runs") / f"demo-{name}-closed"
        closed_demo(name, target, seed=seed, quiet=quiet, show_config=show_config)
        return
    target = out if out is not None else Path("runs") / f"demo-{name}"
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
