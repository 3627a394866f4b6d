"""The ``swarm report`` command: figures (and their numbers) from sweep folders and session logs.

Only typer is imported at the top; the report package and matplotlib load when it runs.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from swarmcli.cli.options import reports_errors
from swarmcli.errors import ParameterError

FIGURE = "Figure"


@reports_errors
def report(
    paths: Annotated[list[Path], typer.Argument(
        help="sweep folders (swarm sweep --out), session logs (.h5) or experiment logs "
        "(swarm track), one kind at a time",
        show_default=False)],
    out: Annotated[Path, typer.Option(
        "--out", "-o", help="the figure to write: .png, .svg or .pdf", show_default=False)],
    kind: Annotated[str | None, typer.Option(
        "--kind", help="success (against --x, one line per --group) | outlets | density | "
        "input | time-to-goal | learning | overview | currents (a rig session's coil currents) "
        "| sensitivity (a tornado chart of swarm "
        "sensitivity) [default: success for sweeps, overview (density, outlets, input, time "
        "to goal) for logs]; experiment logs: overview (default), track, distance, area, "
        "spread", rich_help_panel=FIGURE,
        show_default=False)] = None,
    x: Annotated[str | None, typer.Option(
        "--x", help="the parameter on the x axis (flow, gradient-limit, field, ...) "
        "[default: the first one that varies]", rich_help_panel=FIGURE,
        show_default=False)] = None,
    group: Annotated[str | None, typer.Option(
        "--group", help="one line (bar, histogram) per value of this parameter (start, "
        "controller, sweep, participant, ...), or none [default: success: the other varied "
        "parameters; time-to-goal: none]", rich_help_panel=FIGURE, show_default=False)
    ] = None,
    by: Annotated[str | None, typer.Option(
        "--by", help="participant: success over trial number per participant (a learning "
        "curve), from logs of swarm steer --participant", rich_help_panel=FIGURE,
        show_default=False)] = None,
    paper: Annotated[str | None, typer.Option(
        "--paper", help="fig7 | fig8: overlay the paper's reported points (with their SDs)",
        rich_help_panel=FIGURE, show_default=False)] = None,
    table: Annotated[str | None, typer.Option(
        "--table", help="csv | json: also write the numbers behind the figure, next to it "
        "(FIG.csv / FIG.json) or to --table-out", show_default=False)] = None,
    table_out: Annotated[Path | None, typer.Option(
        "--table-out", help="where --table goes [default: the figure's path with .csv or "
        ".json]", show_default=False)] = None,
    force: Annotated[bool, typer.Option(
        "--force", help="Replace the figure and the table if they exist.")] = False,
) -> None:
    """Figures from sweeps and sessions: success against a parameter (the paper's Figs. 7
    and 8), outlet shares, trajectory density, input over time, time to goal, learning
    curves, the tornado chart of a sensitivity study; --table writes the numbers behind
    them."""
    from swarmcli.plots.report import FORMATS

    suffix = out.suffix.lower()
    if suffix not in FORMATS:
        raise ParameterError(f"--out {out}: unknown extension {out.suffix or '(none)'!r}; "
                             f"allowed: {', '.join(FORMATS)}")
    if table_out is not None and table is None:
        table = table_out.suffix.lower().lstrip(".")
    if table is not None and table not in ("csv", "json"):
        raise ParameterError(f"--table {table!r} is not known; allowed: csv, json")
    from swarmcli.fileio import same_file
    from swarmcli.report.tables import table_path

    where = None if table is None else table_path(out, table, table_out)
    if where is not None and same_file(where, out):
        raise ParameterError(f"--table-out {where} is the figure itself; allowed: "
                             "another path")
    _check_output(out, "--out", force, paths)
    if where is not None:
        _check_output(where, "--table-out", force, paths)

    from swarmcli.plots.report import draw, save
    from swarmcli.report import make_report
    from swarmcli.report.collect import EXPERIMENT, input_kind

    if input_kind(list(paths)) == EXPERIMENT:
        _experiment(list(paths), out, kind, where, table,
                    {"--x": x, "--group": group, "--by": by, "--paper": paper})
        return
    result = make_report(list(paths), kind=kind, x=x, group=group, by=by, paper=paper)
    save(draw(result), out)
    what = ", ".join(p.kind for p in result.panels)
    typer.echo(f"report: {result.kind} ({what}) of {result.trials} trials from "
               f"{len(result.sources)} input(s) -> {out}")
    _numbers(result, where, table)


def _numbers(result, where: Path | None, table: str | None) -> None:
    """The numbers drawn, to ``--table-out`` in ``--table``'s format, if asked."""
    from swarmcli.report.tables import write_table

    if where is not None:
        assert table is not None
        write_table(result, where, table)
        typer.echo(f"report: numbers -> {where}")


def _experiment(paths: list[Path], out: Path, kind: str | None, where: Path | None,
                table: str | None, session_options: dict) -> None:
    """The figure (and table) of experiment logs (``report/experiment.py``)."""
    from swarmcli.plots.experiment import draw
    from swarmcli.plots.report import save
    from swarmcli.report.experiment import experiment_report

    given = [name for name, v in session_options.items() if v is not None]
    if given:
        raise ParameterError(f"{', '.join(given)}: for sweeps and session logs; a report of "
                             "experiment logs takes --kind, --table, --table-out and --force")
    result = experiment_report(paths, kind)
    save(draw(result), out)
    frames = len(result.panels[0].rows)  # one row per frame with particles, in every panel
    typer.echo(f"report: experiment {result.kind} ({', '.join(p.kind for p in result.panels)})"
               f" of {result.trials} experiment log(s), {frames} frames with particles -> {out}")
    _numbers(result, where, table)


def _check_output(path: Path, option: str, force: bool, inputs: list[Path]) -> None:
    """Neither an input nor a file of an input sweep folder, nor any HDF5 file (--force or
    not), nor an existing file without --force."""
    from swarmcli.fileio import check_new_output, refuse_hdf5_as_output, refuse_input_as_output
    from swarmcli.report.collect import sweep_files

    refuse_input_as_output(path, inputs, option, owned=sweep_files(inputs))
    refuse_hdf5_as_output(path, "a report", "choose another file")
    check_new_output(path, option, kind="a figure file" if option == "--out" else "a table file",
                     force=force)
