"""``swarm network from-image``, ``from-svg`` and ``from-dxf``: network files from a picture of
vessels or a CAD drawing of a chip (registered on ``network.network_app``)."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Annotated

import typer

from swarmcli.cli.network import network_app
from swarmcli.cli.options import reports_errors
from swarmcli.errors import ParameterError

Output = Annotated[Path, typer.Option("--output", "-o", help="the network file to write (JSON)",
                                      show_default=False)]
Inlet = Annotated[str, typer.Option(
    "--inlet", help="x,y (mm): the free end nearest to it; auto: the left-most free end")]
Outlets = Annotated[str, typer.Option(
    "--outlets", help="\"x,y;x,y\" (mm): the free ends nearest to them; auto: every other free "
    "end on the border; all: every other free end")]
Plot = Annotated[Path | None, typer.Option(
    "--plot", help="write a preview (png, svg or pdf): centre lines and nodes over the input",
    show_default=False)]
Force = Annotated[bool, typer.Option("--force", help="Replace the output file if it exists.")]
WidthTolerance = Annotated[float, typer.Option(
    "--width-tolerance", help="split a vessel where its width drifts by more than this "
    "(relative)")]
Name = Annotated[str | None, typer.Option(
    "--name", help="the network's name [default: the output file's name]", show_default=False)]


def _positive(value: float | None, what: str, zero: bool = False) -> None:
    if value is not None and not (math.isfinite(value) and (value >= 0 if zero else value > 0)):
        raise ParameterError(f"{what} {value:g}; allowed: a number {'>= 0' if zero else 'above 0'}")


def _check_ends(inlet: str, outlets: str) -> None:
    """The --inlet and --outlets values, checked before any work."""
    from swarmcli.importers.graph import parse_point_list

    if inlet.strip().lower() != "auto":
        parse_point_list(inlet, "--inlet")
    if outlets.strip().lower() not in ("auto", "all"):
        parse_point_list(outlets, "--outlets")


def _check_outputs(output: Path, plot: Path | None, force: bool, source: Path) -> None:
    """The input is a file; neither output is it (--force or not), nor an existing file
    unless --force."""
    from swarmcli.fileio import check_new_output, refuse_input_as_output

    if not source.is_file():
        raise ParameterError(f"input {source} does not exist or is not a file")
    refuse_input_as_output(output, (source,), "--output")
    if output.suffix.lower() != ".json":
        raise ParameterError(f"--output {output}: allowed: a file name ending in .json")
    check_new_output(output, "--output", kind="a network file", force=force)
    if plot is not None:
        from swarmcli.plots.validate import check_figure_output

        check_figure_output(plot, force, (source,))


def _finish(imported, output: Path, plot: Path | None, image=None, extent=None) -> None:
    """Print what was found, write the network file (whole or not at all) and the preview."""
    from swarmcli.fileio import write_atomic
    from swarmcli.importers.graph import summary_lines

    for line in summary_lines(imported.summary):
        typer.echo(line)
    doc = imported.document
    typer.echo(f"inlet {doc['inlet']}, outlets {', '.join(doc['outlets'])}, goal {doc['goal']}")
    write_atomic(output, json.dumps(doc, indent=1) + "\n", f"network file {output}")
    typer.echo(f"wrote {output}")
    if plot is not None:
        from swarmcli.plots.network_preview import plot_network_preview

        # written whole or not at all by the plot itself (plots.save_figure)
        plot_network_preview(plot, doc, image, extent, title=doc["description"])
        typer.echo(f"wrote {plot}")


@network_app.command("from-image")
@reports_errors
def from_image(
    image: Annotated[Path, typer.Argument(help="picture of the vessels (png, tif, jpg, ...)")],
    output: Output,
    scale: Annotated[float | None, typer.Option(
        "--scale", help="microns per pixel", show_default=False)] = None,
    width_mm: Annotated[float | None, typer.Option(
        "--width-mm", help="the whole image's width in mm (instead of --scale)",
        show_default=False)] = None,
    threshold: Annotated[float | None, typer.Option(
        "--threshold", help="vessel pixels are brighter than this: 0-1 (a fraction of full "
        "scale) or a grey level (0-255 for 8-bit) [default: Otsu's]", show_default=False)] = None,
    dark: Annotated[bool, typer.Option("--dark", help="Vessels are the dark pixels.")] = False,
    min_branch: Annotated[float | None, typer.Option(
        "--min-branch", help="prune terminal branches shorter than this (mm) [default: 1.5 "
        "widths at their junction]", show_default=False)] = None,
    tolerance: Annotated[float | None, typer.Option(
        "--tolerance", help="straight vessels stay within this of the centre line (mm) "
        "[default: 0.75 pixel]", show_default=False)] = None,
    width_tolerance: WidthTolerance = 0.2,
    inlet: Inlet = "auto",
    outlets: Outlets = "auto",
    name: Name = None,
    plot: Plot = None,
    force: Force = False,
) -> None:
    """A network file from a picture of vessels: threshold, skeleton, widths, junctions."""
    from swarmcli.importers import require

    require("image", "swarm network from-image")
    from swarmcli.importers.graph import to_document
    from swarmcli.importers.image import lines_from_image

    _positive(min_branch, "--min-branch", zero=True)
    _positive(tolerance, "--tolerance")
    _positive(width_tolerance, "--width-tolerance")
    _check_ends(inlet, outlets)
    _check_outputs(output, plot, force, image)
    lines, mask, mm_per_px = lines_from_image(image, scale_um=scale, width_mm=width_mm,
                                              threshold=threshold, dark=dark,
                                              min_branch_mm=min_branch)
    h, w = mask.shape
    typer.echo(f"{image.name}: {w} x {h} pixels, {mm_per_px * 1000:g} um per pixel, "
               f"{w * mm_per_px:g} x {h * mm_per_px:g} mm, {int(mask.sum())} vessel pixels")
    imported = to_document(
        lines, name=output.stem if name is None else name, inlet=inlet, outlets=outlets,
        tolerance=tolerance if tolerance is not None else 0.75 * mm_per_px,
        width_tolerance=width_tolerance,
        description=f"imported by swarm network from-image from {image.name} "
                    f"({mm_per_px * 1000:g} um per pixel, {'dark' if dark else 'bright'} "
                    "vessels)")
    _finish(imported, output, plot, mask, (0.0, w * mm_per_px, 0.0, h * mm_per_px))


Units = Annotated[str | None, typer.Option(
    "--units", help="mm | um | cm | in | px: what one unit of the drawing is [default: the "
    "file's]", show_default=False)]
Tolerance = Annotated[float, typer.Option(
    "--tolerance", help="curves are flattened into straight vessels within this (mm)")]
PixelUm = Annotated[float | None, typer.Option(
    "--pixel-um", help="filled outlines are rasterised at this pixel size (um) [default: 10]",
    show_default=False)]


def _check_drawing(kind: str, drawing: Path, output: Path, plot: Path | None, force: bool,
                   tolerance: float, pixel_um: float | None, width_tolerance: float, inlet: str,
                   outlets: str) -> None:
    """What from-svg and from-dxf check before reading the drawing: the importer's libraries,
    the numbers, the ends asked for and the files."""
    from swarmcli.importers import require

    require(kind, f"swarm network from-{kind}")
    _positive(tolerance, "--tolerance")
    _positive(pixel_um, "--pixel-um")
    _positive(width_tolerance, "--width-tolerance")
    _check_ends(inlet, outlets)
    _check_outputs(output, plot, force, drawing)


def _from_drawing(kind: str, source: Path, lines, raster, output, plot, inlet, outlets,
                  name, tolerance, width_tolerance) -> None:
    from swarmcli.importers.graph import to_document

    imported = to_document(
        lines, name=output.stem if name is None else name, inlet=inlet, outlets=outlets,
        tolerance=tolerance,
        width_tolerance=width_tolerance,
        description=f"imported by swarm network from-{kind} from {source.name}")
    image, extent = raster if raster is not None else (None, None)
    _finish(imported, output, plot, image, extent)


@network_app.command("from-svg")
@reports_errors
def from_svg(
    drawing: Annotated[Path, typer.Argument(help="SVG drawing of the vessels' centre lines "
                                                 "(stroke-width = vessel width) or outlines")],
    output: Output,
    units: Units = None,
    tolerance: Tolerance = 0.05,
    pixel_um: PixelUm = None,
    width_tolerance: WidthTolerance = 0.2,
    inlet: Inlet = "auto",
    outlets: Outlets = "auto",
    name: Name = None,
    plot: Plot = None,
    force: Force = False,
) -> None:
    """A network file from an SVG drawing: stroked centre lines, or filled channel outlines."""
    _check_drawing("svg", drawing, output, plot, force, tolerance, pixel_um, width_tolerance,
                   inlet, outlets)
    from swarmcli.importers.svg import lines_from_svg, unit_mm

    unit_mm(units, 1.0)
    lines, raster = lines_from_svg(drawing, tolerance, units, pixel_um)
    _from_drawing("svg", drawing, lines, raster, output, plot, inlet, outlets, name, tolerance,
                  width_tolerance)


@network_app.command("from-dxf")
@reports_errors
def from_dxf(
    drawing: Annotated[Path, typer.Argument(help="DXF drawing of the vessels' centre lines "
                                                 "(LINE, LWPOLYLINE, ARC) or outlines (closed "
                                                 "LWPOLYLINE without width, HATCH)")],
    output: Output,
    width: Annotated[float | None, typer.Option(
        "--width", help="the width (mm) of centre lines without one of their own (LINE, ARC, "
        "LWPOLYLINE without a constant width)", show_default=False)] = None,
    layer: Annotated[str | None, typer.Option(
        "--layer", help="only the entities on this layer [default: all]",
        show_default=False)] = None,
    units: Annotated[str | None, typer.Option(
        "--units", help="mm | um | cm | m | in: what one unit of the drawing is [default: the "
        "file's $INSUNITS]", show_default=False)] = None,
    tolerance: Tolerance = 0.05,
    pixel_um: PixelUm = None,
    width_tolerance: WidthTolerance = 0.2,
    inlet: Inlet = "auto",
    outlets: Outlets = "auto",
    name: Name = None,
    plot: Plot = None,
    force: Force = False,
) -> None:
    """A network file from a DXF drawing: centre lines, or closed channel outlines and hatches."""
    _check_drawing("dxf", drawing, output, plot, force, tolerance, pixel_um, width_tolerance,
                   inlet, outlets)
    from swarmcli.importers.dxf import lines_from_dxf, unit_mm

    _positive(width, "--width")
    unit_mm(units)
    lines, raster = lines_from_dxf(drawing, tolerance, units, width, layer, pixel_um)
    _from_drawing("dxf", drawing, lines, raster, output, plot, inlet, outlets, name, tolerance,
                  width_tolerance)
