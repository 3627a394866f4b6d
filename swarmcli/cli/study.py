"""``swarm study``: human studies from a protocol file: init, run, status, export."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

from swarmcli.cli.options import reports_errors, solve_progress, warn
from swarmcli.errors import ParameterError

study_app = typer.Typer(
    name="study",
    help="Human studies: a protocol, each participant's counterbalanced sequence (resumable), "
    "status and one table of every trial.",
    no_args_is_help=True,
    rich_markup_mode=None,
)

STUDY_ARGUMENT = typer.Argument(
    help="the study folder (made by swarm study init) or its protocol.toml", show_default=False)
JSON_OPTION = typer.Option("--json", help="Print exactly one JSON object on stdout.")


def _say(line: str) -> None:
    typer.echo(line, err=True)


@study_app.command("init")
@reports_errors
def init(
    name: Annotated[Path, typer.Argument(help="the study folder to make (NAME/protocol.toml)",
                                         show_default=False)],
    force: Annotated[bool, typer.Option(
        "--force", help="Replace NAME/protocol.toml if it exists (never a study that has "
        "run).")] = False,
) -> None:
    """Write NAME/protocol.toml: a commented template of every key of a protocol."""
    try:
        _init(name, force)
    except OSError as e:  # a name too long, a folder not ours to look in
        raise ParameterError(f"NAME {name}: cannot make the study ({e.strerror or e})"
                             ) from None


def _init(name: Path, force: bool) -> None:
    from swarmcli.fileio import check_new_output, write_atomic
    from swarmcli.study.records import STUDY_FILE
    from swarmcli.study.template import template

    if name.exists() and not name.is_dir():
        raise ParameterError(f"NAME {name} is a file; allowed: a new folder for the study")
    if (name / STUDY_FILE).exists():
        raise ParameterError(f"NAME {name} is a study that has run (it holds {STUDY_FILE}); "
                             "allowed: a new folder (edit its protocol and run it with "
                             "--new-version)")
    path = name / "protocol.toml"
    if not name.parent.is_dir():
        raise ParameterError(f"NAME {name}: folder {name.parent} does not exist; allowed: a "
                             "new folder in an existing one")
    name.mkdir(exist_ok=True)
    check_new_output(path, "NAME", kind="a protocol file", force=force)
    write_atomic(path, template(name.resolve().name))
    typer.echo(f"swarm: wrote {path}; edit it, then: swarm study run {name} --participant P01",
               err=True)


@study_app.command("run")
@reports_errors
def run(
    study: Annotated[Path, STUDY_ARGUMENT],
    participant: Annotated[str, typer.Option(
        "--participant", help="the participant's pseudonym, e.g. P01 (not a name or an "
        "e-mail address)", show_default=False)],
    headless: Annotated[bool, typer.Option(
        "--headless", help="Run the trials as fast as the machine allows, without the view, "
        "the questionnaires answered by a simulated participant (dry runs, tests).")] = False,
    input: Annotated[str | None, typer.Option(
        "--input", help="override the protocol's input (as swarm steer --input) [default: "
        "the protocol's; with --headless a person's device is played by the simulated "
        "operator, drawn per participant]", show_default=False)] = None,
    real_time: Annotated[bool, typer.Option(
        "--real-time", help="Pace headless trials at real time, as the live loop does.")
    ] = False,
    new_version: Annotated[bool, typer.Option(
        "--new-version", help="The protocol has changed since the study ran: run it as the "
        "study's next version (each row records its version).")] = False,
    allow_id: Annotated[bool, typer.Option(
        "--allow-id", help="Accept a participant ID that looks like a name or an e-mail "
        "address.")] = False,
    no_cache: Annotated[bool, typer.Option(
        "--no-cache", help="solve the flow again; neither read nor write the flow cache")
    ] = False,
    lsl: Annotated[bool, typer.Option(
        "--lsl", help="Send event markers (session, block, trial, questionnaire, rest) on a "
        "Lab Streaming Layer outlet, stamped with its clock (needs pylsl).")] = False,
    as_json: Annotated[bool, JSON_OPTION] = False,
) -> None:
    """Run a participant's sequence: practice, blocks, questionnaires and rests, one log per
    trial in STUDY/participants/ID/; run again to resume after an interruption."""
    from swarmcli.signals import Terminated, terminate_on_signals
    from swarmcli.study.runner import ParticipantRun, headless_trials, live_trials

    if real_time and not headless:
        raise ParameterError("--real-time is for --headless runs; live trials always run in "
                             "real time")
    if lsl:
        from swarmcli.study.markers import lsl_available

        lsl_available()  # before anything is checked or written
    flow = {"use_cache": not no_cache, "progress": solve_progress(), "warn": warn}
    runner = (headless_trials(real_time, **flow) if headless else live_trials(_say, **flow))
    job = ParticipantRun(study, participant, headless=headless, input_spec=input,
                         new_version=new_version, allow_id=allow_id, run_trial=runner,
                         say=_say)
    if lsl:
        from swarmcli.study.markers import lsl_outlet

        job.markers = lsl_outlet(job.protocol.name, job.participant)
    try:
        with terminate_on_signals():
            report = job.run()
    except (KeyboardInterrupt, Terminated) as e:
        _say(f"swarm: study run of {participant} stopped; run the same command again to go "
             "on (the trial in progress is repeated)")
        if isinstance(e, Terminated):
            raise typer.Exit(e.exit_code) from None
        raise
    done = len(report.rows)
    summary = {"participant": report.participant, "session": report.session,
               "trials_run": done, "planned": report.planned, "finished": report.finished,
               "repeated": report.repeated, "folder": str(report.folder),
               "table": str(report.folder / "trials.csv")}
    if as_json:
        typer.echo(json.dumps(summary))
        return
    typer.echo(f"participant {report.participant}, session {report.session}: {done} "
               f"trial{'s' * (done != 1)} run"
               + (f" (repeated after an interruption: {report.repeated})"
                  if report.repeated else "")
               + ("; every planned trial is done" if report.finished else "; more to do"))
    for row in report.rows:
        typer.echo(f"  {row['order']:>3} block {row['block']} {row['condition']:<12} "
                   f"{'practice' if row['practice'] == '1' else 'rep ' + row['repetition']:<9}"
                   f" {float(row['success_percent']):5.1f}%  {row['log']}")
    typer.echo(f"table: {summary['table']}")


@study_app.command("status")
@reports_errors
def status(
    study: Annotated[Path, STUDY_ARGUMENT],
    as_json: Annotated[bool, JSON_OPTION] = False,
) -> None:
    """Who has done what, how long it took and what is left."""
    from swarmcli.study.status import status_lines, study_status

    result = study_status(study)
    if as_json:
        typer.echo(json.dumps(result))
        return
    typer.echo("\n".join(status_lines(result)))


@study_app.command("export")
@reports_errors
def export(
    study: Annotated[Path, STUDY_ARGUMENT],
    out: Annotated[Path | None, typer.Option(
        "--out", help="folder for trials.csv, trials.parquet (with pyarrow) and "
        "data-dictionary.json [default: STUDY/export]", show_default=False)] = None,
    force: Annotated[bool, typer.Option("--force", help="Replace the files if they exist.")
                     ] = False,
    as_json: Annotated[bool, JSON_OPTION] = False,
) -> None:
    """One tidy table of every participant's trials (CSV, and Parquet if pyarrow is
    installed) with a JSON data dictionary of its columns."""
    from swarmcli.study.status import export_study

    result = export_study(study, out, force, say=_say)
    if as_json:
        typer.echo(json.dumps(result))
        return
    typer.echo(f"{result['rows']} trials of {result['participants']} participants, "
               f"{result['columns']} columns:")
    for path in result["files"]:
        typer.echo(f"  {path}")
