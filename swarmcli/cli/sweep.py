"""The ``swarm sweep`` command: a grid of trials run by an autopilot (schemas/sweep-v1.md).

Only typer is imported at the top; the sweep package is imported when the command runs.
"""

from __future__ import annotations

import datetime as dt
import json
from pathlib import Path
from typing import Annotated, Any

import typer

from swarmcli.cli.options import (
    LOG_FULL_OPTION,
    LOG_SAMPLE_OPTION,
    LOG_THRESHOLD_OPTION,
    AllowExtrapolation,
    Backend,
    CoilTau,
    Config,
    MaxCurrent,
    RigSpec,
    RigTarget,
    reports_errors,
    solve_progress,
    trial_options,
    warn,
    with_physics_options,
    with_trial_options,
)
from swarmcli.errors import EXIT_INTERRUPTED

GRID = "Grid"
RUN = "Execution"
OUT = "Outputs"


# Options that swarm sweep and swarm sensitivity share (both run a plan with run_sweep)
Force = Annotated[bool, typer.Option(
    "--force", help="Start over in an --out folder made with other settings.",
    rich_help_panel=OUT)]
Workers = Annotated[int | None, typer.Option(
    "--workers", min=1, help="worker processes (1: serially in this process) "
    "[default: one per core]", rich_help_panel=RUN, show_default=False)]
Scheduler = Annotated[str | None, typer.Option(
    "--scheduler", help="run on the Dask cluster at tcp://HOST:PORT (swarm[cluster])",
    rich_help_panel=RUN, show_default=False)]
Dask = Annotated[str | None, typer.Option(
    "--dask", help="local: start a local Dask cluster of --workers workers "
    "(swarm[cluster])", rich_help_panel=RUN, show_default=False)]
Controller = Annotated[str | None, typer.Option(
    "--controller", help="the autopilot that steers every trial: none, greedy, expert, "
    "operator[:KEY=VALUE,...] (a simulated person); in a 3-D network none or expert (the "
    "route's centre line) [default: expert]",
    rich_help_panel=GRID, show_default=False)]


def _say(line: str) -> None:
    typer.echo(f"sweep: {line}", err=True)


def default_out(preset: str | None, now: dt.datetime | None = None,
                root: str = "sweeps") -> Path:
    """``<root>/<YYYYmmdd-HHMMSS>[-<preset>]``, with -2, -3 ... if that folder exists."""
    stamp = (now or dt.datetime.now()).strftime("%Y%m%d-%H%M%S")
    base = Path(root) / (f"{stamp}-{preset}" if preset else stamp)
    path, k = base, 2
    while path.exists():
        path, k = Path(f"{base}-{k}"), k + 1
    return path


@reports_errors
@with_physics_options
@with_trial_options()
def sweep(
    vary: Annotated[list[str] | None, typer.Option(
        "--vary", help="NAME=a,b,c or NAME=lo:hi:step (inclusive), repeatable; NAME is a "
        "trial option (flow, start, gradient-limit, ...) or controller",
        rich_help_panel=GRID, show_default=False, metavar="NAME=VALUES")] = None,
    preset: Annotated[list[str] | None, typer.Option(
        "--preset", help="fig7 (flow 0.005-0.06 m/s x clump, split) | fig8 (gradient limit "
        "100-1000 mT/m at 0.02 m/s): the paper's studies, 500 chains, 10 trials",
        rich_help_panel=GRID, show_default=False, metavar="NAME")] = None,
    trials: Annotated[int | None, typer.Option(
        "--trials", min=1, help="trials per grid point [default: the preset's, else 10]",
        rich_help_panel=GRID, show_default=False)] = None,
    controller: Controller = None,
    participants: Annotated[int | None, typer.Option(
        "--participants", min=1, help="a cohort of K simulated participants (--controller "
        "operator), each with its own limits, doing --trials in order and learning over them; "
        "logged with their labels for swarm report --by participant", rich_help_panel=GRID,
        show_default=False)] = None,
    seed: Annotated[int | None, typer.Option(
        "--seed", min=0, help="seed of the sweep; trial i of a point gets a seed derived "
        "from it, the point and i (in summary.csv) [default: 0]", rich_help_panel=GRID,
        show_default=False)] = None,
    out: Annotated[str | None, typer.Option(  # str: Path("") would be "."
        "--out", metavar="<path>", help="output folder; a rerun into it resumes [default: "
        "sweeps/<date>-<time>/]", rich_help_panel=OUT, show_default=False)] = None,
    log_every: Annotated[int, typer.Option(
        "--log-every", min=1, help="keep every K-th frame (and the last) in the trial logs",
        rich_help_panel=OUT)] = 1,
    no_logs: Annotated[bool, typer.Option(
        "--no-logs", help="Write no session logs, only the summaries.",
        rich_help_panel=OUT)] = False,
    log_sample: Annotated[int, LOG_SAMPLE_OPTION] = 2000,
    log_threshold: Annotated[int, LOG_THRESHOLD_OPTION] = 20000,
    log_full: Annotated[bool, LOG_FULL_OPTION] = False,
    force: Force = False,
    as_json: Annotated[bool, typer.Option(
        "--json", help="Print summary.json on stdout at the end.", rich_help_panel=OUT)
    ] = False,
    workers: Workers = None,
    scheduler: Scheduler = None,
    dask: Dask = None,
    trial_values: dict[str, Any] | None = None,  # with_trial_options
    config: Config = None,
    backend: Backend = "cpu",
    rig: RigSpec = None,
    max_current: MaxCurrent = None,
    coil_tau: CoilTau = None,
    rig_target: RigTarget = None,
    allow_extrapolation: AllowExtrapolation = False,
    physics: dict[str, Any] | None = None,  # with_physics_options
) -> None:
    """Run a grid of headless trials with an autopilot: the paper's Figs. 7 and 8 or any study.

    Every grid point (each combination of the --vary values) runs --trials trials; each
    trial's row goes to summary.csv as it finishes, its session log to logs/, and
    summary.json holds the mean and SD of success per point. A rerun of the same command
    with the same --out resumes an interrupted sweep. Flow fields are solved (or read from
    the cache) once, before the trials start. With --backend cuda the trials of a grid point
    run as one batch, in this process. In a 3-D network (--network tree5-3d or a version-2
    file) the trials are those of swarm steer --network NET --headless, with its refusals (no
    rig or flow model, the cpu backend, the clump start, no floor friction).
    """
    from swarmcli.sweep.executor import choose, reach
    from swarmcli.sweep.plan import make_plan

    options = trial_options(locals())
    plan = make_plan(options, config, vary=vary, presets=preset, trials=trials,
                     controller=controller, seed=seed, logs=not no_logs, log_every=log_every,
                     log_scale=(log_sample, log_threshold, log_full), participants=participants)
    from swarmcli.session.coils import trial_rig

    plan = plan.with_rig(trial_rig(rig, max_current, coil_tau, rig_target, allow_extrapolation,
                                   backend))
    executor = choose(workers, scheduler, dask)
    reach(executor)  # a --scheduler where none listens: one line, before any other
    if backend != "cpu":
        _refuse_3d_backend(plan, backend)  # before the GPU is looked for: it does not matter
        plan, executor = on_backend(plan, backend, executor)
    folder = Path(out) if out else default_out(plan.preset)
    check_study(plan, folder if out != "" else out, force)
    _say(f"{len(plan.points)} grid points x {plan.trials} trials = {plan.total_trials} trials "
         f"of autopilot {plan.controller} into {folder}")
    result = run_study(plan, folder, force, executor, "sweep", _say)
    s = result.summary
    sim, wall = result.simulated_s, result.elapsed_s
    speed = (f", {sim:.0f} s simulated ({sim / wall:.0f}x real time)"
             if result.ran and wall > 0 else "")
    _say(f"{result.ran} trials run in {result.elapsed_s:.1f} s{speed}"
         + (f" ({result.skipped} done before)" if result.skipped else "")
         + f"; results in {result.folder / 'summary.csv'} and summary.json")
    if as_json:
        typer.echo(json.dumps(s, allow_nan=False))
    else:
        typer.echo(table(s, [a.key for a in plan.axes]))


def check_study(plan, folder: Path | str, force: bool) -> None:
    """Refuse bad input before the study's first line: an --out that is empty, a file or
    another study's folder, and a point whose network, goal, start, flow model or flow-field
    file is wrong (a bad input is one line, nothing before it)."""
    from swarmcli.errors import ParameterError
    from swarmcli.sweep.flows import check_names
    from swarmcli.sweep.outputs import SweepDir

    if not str(folder).strip():  # --out '' (Path would make it ".")
        raise ParameterError(f"--out {str(folder)!r} is empty; allowed: a folder (new or a "
                             "study's)")
    SweepDir.same(folder, plan.settings(), force=force)
    check_names(plan)


def run_study(plan, folder: Path, force: bool, backend, what: str, say):
    """run_sweep of the plan into folder with the command line's progress and warnings;
    Ctrl-C or a terminating signal says what is kept and exits with its code (``what``: the
    study's name in that line)."""
    from swarmcli.signals import Terminated, terminate_on_signals
    from swarmcli.sweep.progress import tracker_for
    from swarmcli.sweep.study import run_sweep

    try:
        with terminate_on_signals():
            return run_sweep(plan, folder, force=force, backend=backend,
                             tracker=tracker_for(plan), say=say, progress=solve_progress(),
                             warn=warn)
    except BaseException as e:
        _interrupted(e, Path(folder), what, Terminated)
        raise


def _interrupted(e: BaseException, folder: Path, what: str, terminated: type) -> None:
    """If e is Ctrl-C or a terminating signal (``terminated``): say what is kept and exit
    with its code; any other exception is the caller's to raise."""
    if not isinstance(e, KeyboardInterrupt | terminated):
        return
    name = "SIGINT" if isinstance(e, KeyboardInterrupt) else e.name  # type: ignore[attr-defined]
    if (folder / "summary.csv").exists():
        typer.echo(f"swarm: {what} stopped by {name}; the completed trials are kept in "
                   f"{folder}; run the same command with --out {folder} to resume", err=True)
    else:
        typer.echo(f"swarm: {what} stopped by {name} before its first trial", err=True)
    raise typer.Exit(EXIT_INTERRUPTED if isinstance(e, KeyboardInterrupt)
                     else e.exit_code) from None  # type: ignore[attr-defined]


def _refuse_3d_backend(plan, name: str) -> None:
    """A minor-loop backend other than cpu for a point in a 3-D network: its one line."""
    from dataclasses import replace

    from swarmcli.session.settings import is_3d
    from swarmcli.session.tubes3d import check_tube_trial

    for p in plan.points:
        if is_3d(p.settings):
            check_tube_trial(replace(p.settings, backend=name))


def on_backend(plan, name: str, executor):
    """The plan's trials on a minor-loop backend (checked); cuda runs them in this process,
    one grid point's trials as one batch (one GPU: worker processes would only share it)."""
    from dataclasses import replace

    from swarmcli.core.engine.backend import check_backend
    from swarmcli.errors import ParameterError
    from swarmcli.sweep.executor import Backend

    name = check_backend(name)
    if executor.kind == "dask":
        raise ParameterError(f"--backend {name} runs the trials in this process; allowed: "
                             "leave out --dask and --scheduler")
    points = tuple(replace(p, settings=replace(p.settings, backend=name)) for p in plan.points)
    return replace(plan, points=points), Backend("serial", 1)


def table(summary: dict, keys: list[str]) -> str:
    """The points of a summary as a text table: values, trials, mean and SD of success."""
    head = ["point", *keys, "trials", "success %", "SD"]
    rows = []
    for p in summary["points"]:
        m, sd = p["success_percent"]["mean"], p["success_percent"]["sd"]
        rows.append([str(p["point"]), *(_cell(p["parameters"][k]) for k in keys),
                     str(p["trials"]), "-" if m is None else f"{m:.1f}",
                     "-" if sd is None else f"{sd:.1f}"])
    widths = [max(len(r[i]) for r in [head, *rows]) for i in range(len(head))]
    return "\n".join("  ".join(c.rjust(w) for c, w in zip(r, widths, strict=True))
                     for r in [head, *rows])


def _cell(value) -> str:
    return f"{value:g}" if isinstance(value, float) else str(value)
