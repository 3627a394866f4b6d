"""The log commands: ``swarm info``, ``check``, ``recover`` and ``export`` of a session log (and
of an experiment log, ``schemas/log-v2.md``: ``recover`` says why it does not apply)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

from swarmcli.cli.options import reports_errors
from swarmcli.errors import ParameterError

LOG_ARG = typer.Argument(help="session log (HDF5, schemas/log-v1.md) or experiment log "
                         "(swarm track, schemas/log-v2.md)", show_default=False)


@reports_errors
def info(
    log: Annotated[Path, LOG_ARG],
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False,
) -> None:
    """What a session log holds: duration, frames, network, parameters, outcome, clean close
    (of an experiment log: the video, the tracking and the motion)."""
    from swarmcli.replay import experiment
    from swarmcli.replay.info import describe, json_safe, text

    if experiment.is_experiment(log):
        d = experiment.describe(log)
        typer.echo(json.dumps(json_safe(d), allow_nan=False) if as_json
                   else experiment.text(d))
        return
    d = describe(log)
    typer.echo(json.dumps(json_safe(d), allow_nan=False) if as_json else text(d))


@reports_errors
def check(
    log: Annotated[Path, LOG_ARG],
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False,
) -> None:
    """Validate a session log against its spec, read-only: exit 0 valid and closed, 1 invalid
    or not closed cleanly, 2 unreadable (an experiment log: also its video's SHA-256, where
    the video is found next to the log or at its recorded path)."""
    from swarmcli.errors import EXIT_FAILURE
    from swarmcli.replay import experiment
    from swarmcli.replay.check import check_log
    from swarmcli.replay.experiment_check import check_experiment

    result = check_experiment(log) if experiment.is_experiment(log) else check_log(log)
    typer.echo(json.dumps(result.to_dict()) if as_json else result.text())
    if not result.ok:
        raise typer.Exit(EXIT_FAILURE)


@reports_errors
def recover(
    log: Annotated[Path, LOG_ARG],
    output: Annotated[Path, typer.Option(
        "-o", "--output", help="the repaired copy to write (a new file)", show_default=False)],
) -> None:
    """Write a repaired copy of a damaged or unclosed log (never in place); say what was
    dropped and what was rebuilt. Exit 1 if damaged data (unreadable, or breaking the spec)
    had to be dropped."""
    from swarmcli.errors import EXIT_FAILURE
    from swarmcli.replay import experiment
    from swarmcli.replay.check import check_log
    from swarmcli.replay.recover import recover_log

    if experiment.is_experiment(log):
        raise ParameterError(f"{log} is an experiment log: swarm track writes it whole or not "
                             f"at all, so there is nothing to recover; swarm check {log} "
                             "validates it, and swarm track rebuilds it from its video")
    report = recover_log(log, output)
    typer.echo(report.text())
    result = check_log(output)
    typer.echo(f"{output}: checks clean" if result.ok else result.text())
    if report.partial or not result.ok:
        raise typer.Exit(EXIT_FAILURE)


@reports_errors
def export(
    log: Annotated[Path, LOG_ARG],
    kind: Annotated[str, typer.Option(
        "--format", help="csv: a folder of CSV files (positions, inputs, exits, events) and "
        "meta.json | npz: one numpy archive")] = "csv",
    output: Annotated[Path | None, typer.Option(
        "-o", "--output", help="folder (csv) or file (npz) [default: next to the log]",
        show_default=False)] = None,
    every: Annotated[int, typer.Option("--every", help="keep every k-th frame", min=1)] = 1,
    force: Annotated[bool, typer.Option(
        "--force", help="Overwrite existing output (never the log itself, nor an HDF5 "
        "file).")] = False,
    video: Annotated[Path | None, typer.Option(
        "--video", help="write an animation instead: FILE.mp4 (needs ffmpeg) or FILE.gif "
        "(pillow) with the outline, particles, goal, input arrow and time", show_default=False,
        metavar="FILE")] = None,
    fps: Annotated[float, typer.Option("--fps", help="video frames per second (20: real "
                                       "time at --every 1)")] = 20.0,
    width: Annotated[int, typer.Option("--width", help="video width in pixels")] = 640,
) -> None:
    """Export positions, inputs, exits and events for MATLAB, pandas or numpy, or a video."""
    if video is not None:
        from swarmcli.plots.video import write_video

        if output is not None:
            raise ParameterError("--video and --output exclude each other: the video is the "
                                 "output")
        result = write_video(log, video, fps=fps, every=every, width=width, force=force)
        typer.echo(f"exported {log} -> {result.path}: {result.frames} frames, "
                   f"{result.size[0]}x{result.size[1]} px, {result.fps:g} fps "
                   f"({result.writer})")
        return
    from swarmcli.replay.export import export_log

    out, names = export_log(log, kind, output, every=every, force=force)
    typer.echo(f"exported {log} -> {out}: {', '.join(names)}")

