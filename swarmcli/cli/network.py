"""``swarm network``: show and check network files, and make them from a picture or a drawing.

``show`` and ``check`` are here; ``from-image``, ``from-svg`` and ``from-dxf`` are in
``network_import.py``, which registers them on ``network_app``.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Annotated

import typer

from swarmcli.cli.options import reports_errors
from swarmcli.errors import EXIT_FAILURE, ParameterError

network_app = typer.Typer(
    name="network",
    help="Vessel networks: show and check network files; make them from an image, SVG or DXF.",
    no_args_is_help=True,
    rich_markup_mode=None,
)

NET_ARGUMENT = typer.Argument(help="tree5, straight, y or a network file (JSON)",
                              show_default=False)
JSON_OPTION = typer.Option("--json", help="Print exactly one JSON object on stdout.")
# check --grid-spacing: up to 10 mm (a trial allows at most 100 um; a check may ask more)
MAX_CHECK_SPACING_UM = 10_000.0


@network_app.command()
@reports_errors
def show(
    net: Annotated[str, NET_ARGUMENT],
    plot: Annotated[Path | None, typer.Option(
        "--plot", help="draw the outline with its labels to this file (.png, .svg or .pdf)",
        show_default=False)] = None,
    as_json: Annotated[bool, JSON_OPTION] = False,
    force: Annotated[bool, typer.Option("--force", help="Replace the --plot file if it exists.")
                     ] = False,
) -> None:
    """Nodes, vessels, inlet, outlets, goal, start regions, the narrowest vessel and the step
    and grid it allows, loops and dead ends; of a 3-D network (tree5-3d, version 2) its box,
    narrowest lumen and tortuosity, and --plot in three projections."""
    from swarmcli.core.network.info import summary
    from swarmcli.core.network.tubes import TubeNetwork, load_any

    if plot is not None:
        from swarmcli.plots.validate import check_figure_output

        check_figure_output(plot, force, (net,))
    network = load_any(net)
    if isinstance(network, TubeNetwork):
        show_3d(network, plot, as_json)
        return
    info = summary(network)
    if plot is not None:
        from swarmcli.plots.network import plot_network

        plot_network(plot, network, info)
        typer.echo(f"swarm: wrote {plot}", err=True)
    typer.echo(json.dumps(info, allow_nan=False) if as_json else "\n".join(_show_lines(info)))


def show_3d_lines(info: dict) -> list[str]:
    box = " x ".join(f"{lo:.4g}..{hi:.4g}" for lo, hi in info["bounding_box_mm"])
    n, t = info["narrowest_lumen"], info["tortuosity"]
    lines = [f"network {info['network']} ({info['source']}): 3-D, {len(info['nodes_mm'])} "
             f"nodes, {len(info['vessels'])} vessels, {info['centre_line_length_mm']:.4g} mm "
             "of centre line"]
    if info["description"]:
        lines.append(f"  {info['description']}")
    lines += [f"bounding box (x, y, z): {box} mm",
              f"inlet: {info['inlet']}; outlets: {', '.join(info['outlets'])}; goal: "
              f"{info['goal']}",
              f"narrowest lumen: vessel {n['index']} ({n['from']}-{n['to']}), {n['diameter_mm']:g}"
              " mm across",
              f"tortuosity (centre line / chord): largest {t['largest']:.4g} (vessel "
              f"{t['index']}), mean {t['mean']:.4g}",
              "projected area (mm^2): " + ", ".join(f"{p} {a:.4g}" for p, a in
                                                    info["projected_area_mm2"].items())]
    return lines


def show_3d(network, plot: Path | None, as_json: bool) -> None:
    from swarmcli.core.network.tubes import summary

    info = summary(network)
    if plot is not None:
        from swarmcli.plots.network3d import plot_projections

        plot_projections(plot, network, info)
        typer.echo(f"swarm: wrote {plot}", err=True)
    typer.echo(json.dumps(info, allow_nan=False) if as_json else "\n".join(show_3d_lines(info)))


def _xy(p) -> str:
    return f"({p[0]:g}, {p[1]:g})"


def _width(v: dict) -> str:
    """A vessel's width, or both ends' (from-to) where it tapers."""
    a, b = v["width_from_mm"], v["width_to_mm"]
    return f"{a:.4g}" if a == b else f"{a:.4g}-{b:.4g}"


def _show_lines(info: dict) -> list[str]:
    vessels = info["vessels"]
    lines = [f"network {info['network']} ({info['source']}): {len(info['nodes_mm'])} nodes, "
             f"{len(vessels)} vessels, {info['centre_line_length_mm']:.4g} mm of centre line, "
             f"{info['area_mm2']:.4g} mm^2"]
    if info["description"]:
        lines.append(f"  {info['description']}")
    role = {info["inlet"]: "inlet", **{o: "outlet" for o in info["outlets"]},
            **{d: "dead end" for d in info["dead_ends"]}}
    role[info["goal"]] = "outlet, goal"
    width = max(len(n) for n in info["nodes_mm"])
    lines.append("nodes (mm):")
    lines += [f"  {n:<{width}}  {_xy(p):<20} {role.get(n, '')}".rstrip()
              for n, p in info["nodes_mm"].items()]
    lines.append("vessels:")
    lines.append(f"  {'#':>4}  {'from':<{width}}  {'to':<{width}}  {'length mm':>9}  "
                 f"{'width mm':>8}")
    lines += [f"  {v['index']:>4}  {v['from']:<{width}}  {v['to']:<{width}}  "
              f"{v['length_mm']:9.4g}  {_width(v):>8}" for v in vessels]
    lines.append(f"inlet: {info['inlet']}")
    lines.append(f"outlets: {', '.join(info['outlets'])}")
    lines.append(f"goal: {info['goal']}")
    regions = [f"{k} {r['size_mm']:g} mm square at {_xy(r['center_mm'])} mm"
               + (f", turned {r['angle_deg']:g} deg" if r["angle_deg"] else "")
               for k, r in info["start_regions"].items()]
    lines.append(f"start regions: {'; '.join(regions)}")
    if info["starts"]:
        lines.append("starts: " + "; ".join(
            f"{k} = " + " + ".join(f"{100 * s:g}% {r}" for r, s in mix.items())
            for k, mix in info["starts"].items()))
    n = info["narrowest_vessel"]
    alike = info["vessels_as_narrow"]
    lines.append(f"narrowest vessel: {n['index']} ({n['from']}-{n['to']}), {n['width_mm']:g} mm"
                 + (f" ({alike} of {len(vessels)} vessels as narrow)" if alike > 1 else ""))
    lines.append(f"largest minor step it allows: {info['max_minor_step_mm']:g} mm "
                 "(a quarter of the narrowest vessel)")
    lines.append(f"grid spacing it needs: at most {info['max_grid_spacing_um']:g} um "
                 f"({info['min_cells_across']} cells across the narrowest vessel)")
    loops = info["loops"]
    lines.append(f"loops: {info['loop_count']}" + "".join(
        f"\n  {' - '.join([*c, c[0]])}" for c in loops) if loops else "loops: none")
    lines.append(f"dead ends: {', '.join(info['dead_ends']) or 'none'}")
    return lines


@network_app.command()
@reports_errors
def check(
    file: Annotated[str, typer.Argument(
        help="network file (JSON) to check, or a shipped name (tree5, straight, y)",
        show_default=False)],
    grid_spacing: Annotated[float | None, typer.Option(
        "--grid-spacing", help="check vessel widths against this grid spacing in um "
        "[default: 20 um]", show_default=False)] = None,
) -> None:
    """Validate a network file (schemas/network-v1.md and the geometry rules): every problem
    on its own line, exit 1 if there is any."""
    from swarmcli.core.network.info import check_network, summary

    if grid_spacing is not None and not 0 < grid_spacing <= MAX_CHECK_SPACING_UM:
        raise ParameterError(f"--grid-spacing {grid_spacing:g}: allowed: a spacing > 0 and <= "
                             f"{MAX_CHECK_SPACING_UM:g} um")
    spacing_m = (grid_spacing if grid_spacing is not None else 20.0) * 1e-6
    text, problems = _read(file)
    network = None
    if text is not None and _is_3d(text):
        _check_3d(file, text)
        return
    if text is not None:
        result = check_network(text, _source(file), spacing_m)
        problems, network = result.problems, result.network
    for p in problems:
        typer.echo(f"{file}: {p}")
    if problems:
        typer.echo(f"{file}: {len(problems)} problem{'s' * (len(problems) != 1)}; "
                   "see schemas/network-v1.md")
        raise typer.Exit(EXIT_FAILURE)
    assert network is not None
    info = summary(network)
    n = info["narrowest_vessel"]
    typer.echo(f"{file}: valid: network {info['network']}, {len(info['nodes_mm'])} nodes, "
               f"{len(info['vessels'])} vessels, {len(info['outlets'])} outlets, narrowest "
               f"{n['width_mm']:g} mm ({n['from']}-{n['to']}), step at most "
               f"{info['max_minor_step_mm']:g} mm, grid spacing at most "
               f"{info['max_grid_spacing_um']:g} um, {info['loop_count']} loops, "
               f"{len(info['dead_ends'])} dead ends")


def _is_3d(text: str) -> bool:
    """Whether the text is a version-2 (3-D) network file, by its version alone."""
    try:
        doc = json.loads(text)
    except (ValueError, RecursionError):
        return False
    return isinstance(doc, dict) and doc.get("version") == 2


def _check_3d(file: str, text: str) -> None:
    from swarmcli.core.network.tubes import parse_tubes, summary
    from swarmcli.errors import NetworkError

    try:
        network = parse_tubes(text, _source(file))
    except NetworkError as e:
        typer.echo(f"{file}: {str(e).removeprefix(f'network file {file}: ')}")
        typer.echo(f"{file}: 1 problem; see schemas/network-v2.md")
        raise typer.Exit(EXIT_FAILURE) from None
    info = summary(network)
    n = info["narrowest_lumen"]
    typer.echo(f"{file}: valid: 3-D network {info['network']}, {len(info['nodes_mm'])} nodes, "
               f"{len(info['vessels'])} vessels, {len(info['outlets'])} outlets, narrowest "
               f"lumen {n['diameter_mm']:g} mm ({n['from']}-{n['to']}), largest tortuosity "
               f"{info['tortuosity']['largest']:.4g}")


def _source(file: str) -> str:
    from swarmcli.core.network.tubes import BUILTIN_3D
    from swarmcli.core.network.vessels import BUILTIN

    return f"builtin:{file}" if file in (*BUILTIN, *BUILTIN_3D) else file  # as load_any does


def _read(file: str) -> tuple[str | None, list[str]]:
    """The file's text, or the one problem that it cannot be read."""
    from importlib import resources

    from swarmcli.core.network.tubes import BUILTIN_3D
    from swarmcli.core.network.vessels import BUILTIN

    if file in (*BUILTIN, *BUILTIN_3D):
        return resources.files("swarmcli.networks").joinpath(f"{file}.json").read_text(), []
    try:
        if os.path.exists(file) and not os.path.isfile(file):  # a FIFO would wait for a writer
            return None, ["is not a regular file (a folder, a FIFO, a device?)"]
        return Path(file).read_text(encoding="utf-8-sig"), []
    except FileNotFoundError:
        return None, ["no such file"]
    except (OSError, UnicodeDecodeError) as e:
        return None, [f"cannot be read ({getattr(e, 'strerror', None) or e})"]
