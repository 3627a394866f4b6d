"""``swarm compare EXP.h5 SESSION.h5``: an experiment and a simulated session side by side.

Only typer is imported at the top; the logs' readers and matplotlib when the command runs.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

from swarmcli.cli.options import reports_errors


@reports_errors
def compare(
    first: Annotated[Path, typer.Argument(
        help="an experiment log (swarm track) or a session log (swarm steer)",
        metavar="EXP.h5", show_default=False)],
    second: Annotated[Path, typer.Argument(
        help="the other: a session log or an experiment log", metavar="SESSION.h5",
        show_default=False)],
    output: Annotated[Path | None, typer.Option(
        "-o", "--output", help="write the figure (PNG, SVG or PDF by extension)",
        show_default=False, metavar="FIG.png")] = None,
    trial: Annotated[int, typer.Option("--trial", min=1, help="the session's trial")] = 1,
    as_json: Annotated[bool, typer.Option(
        "--json", help="Print exactly one JSON object (measures and series) on stdout.")
    ] = False,
    force: Annotated[bool, typer.Option(
        "--force", help="Replace the figure if it exists.")] = False,
) -> None:
    """Compare a tracked video with a session: centroid distance over time, time per mm
    (start to end, as the paper, and a line fit), spread, and how far apart the centroids
    are, from their common start."""
    from swarmcli.experiment.compare import compare as compared
    from swarmcli.experiment.compare import text
    from swarmcli.fileio import check_new_output, refuse_input_as_output

    if output is not None:
        refuse_input_as_output(output, (first, second), "-o")
        check_new_output(output, "-o", kind="a figure file", example="compare.png",
                         force=force)
    result = compared(first, second, trial)
    if output is not None:
        from swarmcli.plots.compare import compare_figure

        compare_figure(result, output)
    if as_json:
        typer.echo(json.dumps(result, allow_nan=False))
        return
    typer.echo(text(result))
    if output is not None:
        typer.echo(f"figure written: {output}")
