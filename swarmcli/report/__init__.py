"""Reports: sweep folders and session logs read into one table of trials, grouped and plotted.

``collect`` reads the inputs (no matplotlib), ``stats`` aggregates in numpy, ``panels`` turns
the table into the numbers of each figure, ``tables`` writes those numbers (CSV or JSON);
the figures themselves are drawn by ``swarmcli.plots.report``.
"""

from __future__ import annotations

from pathlib import Path


def make_report(paths: list[str | Path], kind: str | None = None, x: str | None = None,
                group: str | None = None, by: str | None = None, paper: str | None = None):
    """Read the inputs and compute the panels of one figure (``panels.Report``)."""
    from swarmcli.report.collect import collect, input_kind
    from swarmcli.report.panels import build, resolve_kind

    kind = resolve_kind(kind, input_kind(paths), by)
    if kind == "sensitivity":
        from swarmcli.report.panels import sensitivity

        return sensitivity(paths)
    table = collect(paths, exit_times=kind == "time-to-goal")
    return build(table, kind, x=x, group=group, paper=paper)
