"""``swarm network from-swc`` and ``from-csv``: 3-D networks (version 2) from centre-line
graphs (registered on ``network.network_app``)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from swarmcli.cli.network import network_app
from swarmcli.cli.network_import import Force, Name, Output, _check_outputs
from swarmcli.cli.options import reports_errors

Units = Annotated[str, typer.Option(
    "--units", help="the file's unit of coordinates and radii: um, mm or m")]


def _write(doc: dict, output: Path, source: Path) -> None:
    from swarmcli.cli.network import show_3d_lines
    from swarmcli.core.network.tubes import parse_tubes, summary
    from swarmcli.fileio import write_atomic
    from swarmcli.importers.centrelines import write

    text = write(doc, str(source))
    info = summary(parse_tubes(text, str(output)))
    write_atomic(output, text, f"network file {output}")
    for line in show_3d_lines(info):
        typer.echo(line)
    typer.echo(f"wrote {output}")


@network_app.command("from-swc")
@reports_errors
def from_swc(
    swc: Annotated[Path, typer.Argument(help="SWC file: id type x y z radius parent per line",
                                        show_default=False)],
    output: Output,
    units: Units = "um",
    name: Name = None,
    force: Force = False,
) -> None:
    """A 3-D network from an SWC tree: the root is the inlet, the ends are the outlets."""
    from swarmcli.importers.centrelines import read_swc, read_text, swc_network

    _check_outputs(output, None, force, swc)
    points = read_swc(read_text(swc), str(swc), units)
    doc = swc_network(points, name or output.stem, f"from {swc.name} (SWC, {units})")
    _write(doc, output, swc)


@network_app.command("from-vtp")
@reports_errors
def from_vtp(
    vtp: Annotated[Path, typer.Argument(
        help="VMTK centre lines (.vtp: polylines with MaximumInscribedSphereRadius), one "
        "line per vessel", show_default=False)],
    output: Output,
    inlet: Annotated[str, typer.Option(
        "--inlet", help="auto (the first line's first point) or X,Y,Z in mm: the end nearest "
        "it")] = "auto",
    units: Annotated[str, typer.Option(
        "--units", help="the file's unit of coordinates and radii: um, mm or m")] = "mm",
    name: Name = None,
    force: Force = False,
) -> None:
    """A 3-D network from VMTK centre lines, through vtk (pip install 'swarmcli[centrelines]')."""
    from swarmcli.importers.centrelines import read_vtp

    _check_outputs(output, None, force, vtp)
    doc = read_vtp(vtp, units, inlet, name or output.stem,
                   f"from {vtp.name} (VMTK centre lines, {units})")
    _write(doc, output, vtp)


@network_app.command("from-csv")
@reports_errors
def from_csv(
    nodes: Annotated[Path, typer.Argument(help="node table (CSV): x, y, z or pos_x, pos_y, "
                                          "pos_z, optionally id", show_default=False)],
    edges: Annotated[Path, typer.Option(
        "--edges", help="edge table (CSV): node1, node2, radius (or avgRadiusAvg)",
        show_default=False)],
    inlet: Annotated[str, typer.Option("--inlet", help="the inlet node's id (it ends one edge)",
                                       show_default=False)],
    output: Output,
    units: Units = "um",
    name: Name = None,
    force: Force = False,
) -> None:
    """A 3-D network from node and edge tables (VesselGraph style): straight tubes between
    the nodes; every node other than the inlet that ends one edge is an outlet."""
    from swarmcli.fileio import refuse_input_as_output
    from swarmcli.importers.centrelines import read_text, table_network

    _check_outputs(output, None, force, nodes)
    refuse_input_as_output(output, (edges,), "--output")
    doc = table_network(read_text(nodes), read_text(edges), str(nodes), str(edges), inlet,
                        name or output.stem, units,
                        f"from {nodes.name} and {edges.name} (node and edge tables, {units})")
    _write(doc, output, nodes)
