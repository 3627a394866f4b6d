"""The ``swarm sensitivity`` command: which assumption of the model changes the success.

Only typer is imported at the top; the sweep package is imported when the command runs.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Any

import typer

from swarmcli.cli.options import (
    Config,
    reports_errors,
    trial_options,
    with_physics_options,
    with_trial_options,
)
from swarmcli.cli.sweep import (
    OUT,
    Controller,
    Dask,
    Force,
    Scheduler,
    Workers,
    check_study,
    default_out,
    run_study,
)
from swarmcli.errors import ParameterError

STUDY = "Study"


def _say(line: str) -> None:
    typer.echo(f"sensitivity: {line}", err=True)


@reports_errors
@with_physics_options
# the operating points (--at) set the flow, start and the rest; these trial options stay
@with_trial_options("network", "goal", "particles", "duration", "flow_model")
def sensitivity(
    at: Annotated[list[str] | None, typer.Option(
        "--at", help="an operating point: fig7 or fig8 (every point of the paper's study), or "
        "KEY=VALUE,... (start=clump,flow=0.06); repeatable [default: fig7 and fig8]",
        rich_help_panel=STUDY, show_default=False, metavar="SITE")] = None,
    assumption: Annotated[list[str] | None, typer.Option(
        "--assumption", help="the assumptions to change, one at a time (comma-separated, "
        "repeatable): friction, floor-friction, mobility, dt, grid-spacing, mesh-size, "
        "chain-length, magnetization-law, brownian, pulse [default: all]",
        rich_help_panel=STUDY, show_default=False, metavar="NAMES")] = None,
    morris: Annotated[int, typer.Option(
        "--morris", min=0, help="also Morris screening (SALib) with this many trajectories "
        "over friction, floor-friction, dt, chain-length, pulse-amplitude, brownian (0: none)",
        rich_help_panel=STUDY)] = 0,
    levels: Annotated[int | None, typer.Option(
        "--levels", min=2, help="levels of the Morris grid (even; with --morris) "
        "[default: 4]", rich_help_panel=STUDY, show_default=False)] = None,
    trials: Annotated[int | None, typer.Option(
        "--trials", min=1, help="trials per point, the same seeds at every point of a site "
        "[default: 10]", rich_help_panel=STUDY, show_default=False)] = None,
    controller: Controller = None,
    seed: Annotated[int | None, typer.Option(
        "--seed", min=0, help="seed of the study [default: 0]", rich_help_panel=STUDY,
        show_default=False)] = None,
    out: Annotated[str | None, typer.Option(  # str: Path("") would be "."
        "--out", metavar="<path>", help="output folder; a rerun into it resumes [default: "
        "sensitivity/<date>-<time>/]", rich_help_panel=OUT, show_default=False)] = None,
    force: Force = False,
    as_json: Annotated[bool, typer.Option(
        "--json", help="Print sensitivity.json on stdout at the end.", rich_help_panel=OUT)
    ] = False,
    workers: Workers = None,
    scheduler: Scheduler = None,
    dask: Dask = None,
    trial_values: dict[str, Any] | None = None,  # with_trial_options
    config: Config = None,
    physics: dict[str, Any] | None = None,  # with_physics_options
) -> None:
    """Change one assumption of the model at a time and see what it does to success.

    At every site (operating point) the autopilot runs --trials trials of the baseline (the
    paper's model, or the settings given) and of each assumption's documented variants
    (README, Which assumption matters), all on the same seeds; sensitivity.json holds the
    change in success per assumption against the baseline, and `swarm report --kind
    sensitivity` draws it as a tornado chart. Runs as a sweep: workers, Dask, resume.
    """
    from swarmcli.sweep.executor import choose
    from swarmcli.sweep.sensitivity import FILE, analyse, make_sensitivity_plan, table

    if levels is not None and not morris:
        raise ParameterError(f"--levels {levels} sets the Morris grid; allowed: with --morris "
                             "N (2 or more trajectories), or leave --levels out")
    options = trial_options(locals())
    plan = make_sensitivity_plan(options, config, at=at, assumptions=assumption, morris=morris,
                                 levels=4 if levels is None else levels, trials=trials,
                                 controller=controller, seed=seed)
    backend = choose(workers, scheduler, dask)
    folder = Path(out) if out else default_out(None, root="sensitivity")
    check_study(plan, folder if out != "" else out, force)
    for line in plan.skipped:  # what a 3-D study leaves out (sweep.sensitivity.FLAT_ONLY)
        _say(line)
    sites = len({d["site"] for d in plan.design})
    _say(f"{sites} site(s) x {len(plan.points) // sites} points x {plan.trials} trials = "
         f"{plan.total_trials} trials of autopilot {plan.controller} into {folder}")
    result = run_study(plan, folder, force, backend, "sensitivity study", _say)
    study = analyse(plan, result.rows)
    path = Path(folder) / FILE
    from swarmcli.fileio import write_atomic

    write_atomic(path, json.dumps(study, indent=1, allow_nan=False) + "\n")
    _say(f"{result.ran} trials run in {result.elapsed_s:.1f} s; the changes in {path}; "
         f"draw them with: swarm report {folder} --kind sensitivity -o tornado.png")
    if as_json:
        typer.echo(json.dumps(study, allow_nan=False))
    else:
        typer.echo(table(study))
