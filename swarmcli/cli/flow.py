"""``swarm flow``: solve, show, import, export flow fields and clear their cache."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path
from typing import Annotated

import typer

from swarmcli.cli.options import (
    FLOW_FIELD_OPTION,
    FLOW_MODEL_OPTION,
    NO_CACHE_OPTION,
    PHYSICS,
    TRIAL,
    param_option,
    reports_errors,
    solve_progress,
    warn,
)
from swarmcli.errors import ParameterError
from swarmcli.fileio import check_new_output, refuse_input_as_output

flow_app = typer.Typer(
    name="flow",
    help="Flow fields: FEM solves (cached), summaries and plots, CSV import and export.",
    no_args_is_help=True,
    rich_markup_mode=None,
)

NETWORK_OPTION = typer.Option(
    "--network", help="tree5, straight, y or a network file (JSON) [default: tree5, or the "
    "field file's]", rich_help_panel=TRIAL, show_default=False)
CONFIG_OPTION = typer.Option("--config", help="TOML file with swarm steer's keys (options win)",
                             show_default=False)
JSON_OPTION = typer.Option("--json", help="Print exactly one JSON object on stdout.")
FORCE_OPTION = typer.Option("--force", help="Replace the output file if it exists.")
SUMMARY_KEYS = ("inlet_flux_m2_per_s", "outlet_flux_m2_per_s", "outlet_share_percent",
                "max_speed_m_per_s", "reynolds")


def _settings(network, flow, flow_model, mesh_size, viscosity, fluid_density, grid_spacing,
              flow_field, config):
    from swarmcli.session.settings import resolve

    return resolve(dict(network=network, flow=flow, flow_model=flow_model, mesh_size=mesh_size,
                        viscosity=viscosity, fluid_density=fluid_density,
                        grid_spacing=grid_spacing,
                        flow_field=None if flow_field is None else str(flow_field)), config)


def _check_output(path: Path, suffix: str, force: bool, *inputs: Path | str | None) -> None:
    """Refuse to write over an input, over an existing file without --force, or under a name
    whose suffix says another format."""
    if path.suffix.lower() != suffix:
        raise ParameterError(f"output {path}: allowed: a file name ending in {suffix}")
    refuse_input_as_output(path, inputs)
    check_new_output(path, "output", kind=f"a {suffix} file", force=force)


def _field(settings, use_cache: bool, quiet: bool):
    from swarmcli.session.setup import prepare_flow

    progress = None if quiet else solve_progress(always=True)
    raster, flow, _ = prepare_flow(settings, use_cache, progress, warn)
    return raster, flow


def flow_report(raster, flow, viscosity_Pa_s: float = 1e-3,
                density_kg_m3: float = 998.0) -> dict:
    """The summary of a field: fluxes of the grid field the kernels read, and its provenance.

    The Reynolds number is the solve's; for analytic and imported fields it is computed with
    the given fluid (the trial's --viscosity and --fluid-density).
    """
    from swarmcli.core.flow.field import flux_summary

    return _report(raster.network, raster.grid, flow, flux_summary(flow, raster),
                   viscosity_Pa_s, density_kg_m3)


def cached_report(settings, progress) -> dict | None:
    """``flow_report`` of the cached FEM field the settings name, without a raster (no numba):
    the fluxes of the grid field as ``flux_summary`` sums them, and the count of nodes inside
    the vessels that the file's info kept when the field was solved. None where this does not
    apply (a field file, an analytic model) or the cache lacks the field, cannot read it or
    its info lacks the count (files of older versions): then the full path reports, warns or
    solves as before."""
    from swarmcli.core.flow.field import flux_summary_of
    from swarmcli.core.grid.raster import grid_of
    from swarmcli.core.network.vessels import load_network
    from swarmcli.session import flowstore

    if settings.flow_field is not None:
        return None
    spec = flowstore.spec_of(settings)
    network = load_network(settings.network)
    grid = grid_of(network, settings.params.grid_spacing_m)
    flow = flowstore.cached_field(network, grid, spec)
    points = None if flow is None else flow.info.get("grid_points")
    if flow is None or type(points) is not int or points < 0:
        return None
    if progress is not None:
        progress(f"flow field from the cache: {flowstore.cache_path_of(network, grid, spec)}")
    p = settings.params
    return _report(network, grid, flow, flux_summary_of(flow, network, grid, points),
                   p.viscosity_Pa_s, p.fluid_density_kg_m3)


def _report(network, grid, flow, summary: dict, viscosity_Pa_s: float,
            density_kg_m3: float) -> dict:
    """The report of a field and its flux summary, on a network's grid."""
    from swarmcli.core.flow.fem import inlet_width_m, reynolds_number

    info = flow.info
    reynolds = info.get("reynolds")
    if reynolds is None:  # analytic and imported fields: the FEM solve's definition
        reynolds = reynolds_number(flow.inlet_speed_m_per_s, viscosity_Pa_s, density_kg_m3,
                                   inlet_width_m(network))
    report = {
        "network": network.name, "model": flow.model,
        "inlet_speed_m_per_s": flow.inlet_speed_m_per_s, **summary, "reynolds": reynolds,
        "key": info.get("key", ""), "cached": info.get("cached", False),
        "grid": {"nx": grid.nx, "ny": grid.ny, "spacing_m": grid.spacing},
    }
    for k in ("triangles", "vertices", "mesh_size_m", "newton_steps", "solve_s", "source",
              "dialect", "solution", "plane", "points", "points_used", "points_outside",
              "points_outside_fluid", "points_off_plane",
              "fem_inlet_flux_m2_per_s", "fem_outlet_flux_m2_per_s"):
        if k in info:
            report[k] = info[k]
    return report


def _print(report: dict, as_json: bool) -> None:
    if as_json:
        typer.echo(json.dumps(report, allow_nan=False))
        return
    g = report["grid"]
    mesh = (f", mesh {report['triangles']:,} triangles of at most "
            f"{report['mesh_size_m'] * 1e3:g} mm" if "triangles" in report else "")
    origin = ("from the cache" if report["cached"] else
              f"solved in {report['solve_s']:.2f} s" if "solve_s" in report else
              f"imported from {report['source']}" if "source" in report else "analytic")
    inlet = report["inlet_flux_m2_per_s"]
    out = sum(report["outlet_flux_m2_per_s"].values())
    lines = [
        f"{report['network']}: {report['model']}, inlet centre-line speed "
        f"{report['inlet_speed_m_per_s']:g} m/s, Re = {report['reynolds']:.3g}{mesh}",
        f"grid {g['nx']} x {g['ny']} nodes at {g['spacing_m'] * 1e6:g} um, "
        f"{report['grid_points']:,} inside the vessels; {origin}",
        f"max speed {report['max_speed_m_per_s']:.4g} m/s" + _points_line(report),
        "flux per unit depth (m^2/s), of the grid field:",
        f"  {'inlet':>8}: {inlet:.4e}",
    ]
    for name, q in report["outlet_flux_m2_per_s"].items():
        lines.append(f"  {name:>8}: {q:.4e}  {report['outlet_share_percent'][name]:6.2f}%")
    if inlet > 0:
        lines.append(f"  imbalance {100 * abs(inlet - out) / inlet:.3f}% of the inlet flux")
    if report.get("key"):
        lines.append(f"key {report['key']}")
    typer.echo("\n".join(lines))


def _points_line(report: dict) -> str:
    """What an import took from its table: dialect, solution, plane, points used and not."""
    if "points_used" not in report:
        return ""
    took = ", ".join(f"{k} {report[k]}" for k in ("solution", "plane") if report.get(k))
    line = (f"; {report['dialect']} table{' (' + took + ')' if took else ''}: "
            f"{report['points_used']:,} of {report['points']:,} points used, "
            f"{report['points_outside']:,} outside the network ignored")
    for key, what in (("points_outside_fluid", "outside the fluid"),
                      ("points_off_plane", "off the plane")):
        if report.get(key):
            line += f", {report[key]:,} {what}"
    return line


@flow_app.command()
@reports_errors
def solve(
    network: Annotated[str | None, NETWORK_OPTION] = None,
    flow: Annotated[float | None, param_option("flow")] = None,
    flow_model: Annotated[str | None, FLOW_MODEL_OPTION] = None,
    mesh_size: Annotated[float | None, param_option("mesh-size", PHYSICS)] = None,
    viscosity: Annotated[float | None, param_option("viscosity", PHYSICS)] = None,
    fluid_density: Annotated[float | None, param_option("fluid-density", PHYSICS)] = None,
    grid_spacing: Annotated[float | None, param_option("grid-spacing", PHYSICS)] = None,
    config: Annotated[Path | None, CONFIG_OPTION] = None,
    no_cache: Annotated[bool, NO_CACHE_OPTION] = False,
    output: Annotated[Path | None, typer.Option(
        "--output", "-o", help="also write the field to this file (.npz)",
        show_default=False)] = None,
    force: Annotated[bool, FORCE_OPTION] = False,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress lines.")] = False,
    as_json: Annotated[bool, JSON_OPTION] = False,
) -> None:
    """Solve the flow of a network (or take it from the cache) and print its summary."""
    if output is not None:
        _check_output(output, ".npz", force)
    settings = _settings(network, flow, flow_model, mesh_size, viscosity, fluid_density,
                         grid_spacing, None, config)
    raster, field = _field(settings, not no_cache, quiet)
    if output is not None:
        _write(output, "npz", raster, field, 1)
    _print(_report_of(settings, raster, field), as_json)


@flow_app.command()
@reports_errors
def show(
    flow_field: Annotated[Path | None, FLOW_FIELD_OPTION] = None,
    network: Annotated[str | None, NETWORK_OPTION] = None,
    flow: Annotated[float | None, param_option("flow")] = None,
    flow_model: Annotated[str | None, FLOW_MODEL_OPTION] = None,
    mesh_size: Annotated[float | None, param_option("mesh-size", PHYSICS)] = None,
    viscosity: Annotated[float | None, param_option("viscosity", PHYSICS)] = None,
    fluid_density: Annotated[float | None, param_option("fluid-density", PHYSICS)] = None,
    grid_spacing: Annotated[float | None, param_option("grid-spacing", PHYSICS)] = None,
    config: Annotated[Path | None, CONFIG_OPTION] = None,
    plot: Annotated[Path | None, typer.Option(
        "--plot", help="draw speed and streamlines over the vessel outline to this file "
        "(.png, .svg or .pdf)",
        show_default=False)] = None,
    as_json: Annotated[bool, JSON_OPTION] = False,
    force: Annotated[bool, typer.Option("--force", help="Replace the --plot file if it exists.")
                     ] = False,
) -> None:
    """Fluxes through the inlet and each outlet, shares, maximum speed and Reynolds number.

    Of a field file (--flow-field) or of the solve the options describe (cached, or solved);
    of a 3-D network (tree5-3d), its tubes' Hagen-Poiseuille flow by a resistance network.
    """
    tubes = _tube_network(network)
    if tubes is not None:
        _show_tubes(tubes, flow_model, flow, viscosity, fluid_density, plot, as_json)
        return
    if plot is not None:
        from swarmcli.plots.validate import check_figure_output

        check_figure_output(plot, force, (flow_field, config, network))
    settings = _settings(network, flow, flow_model, mesh_size, viscosity, fluid_density,
                         grid_spacing, flow_field, config)
    # a cached field needs no raster (nor numba) to be summed up; a plot draws on the raster
    report = None if plot is not None else cached_report(
        settings, None if as_json else solve_progress(always=True))
    if report is None:
        raster, field = _field(settings, True, as_json)
        report = _report_of(settings, raster, field)
        if plot is not None:
            from swarmcli.plots.flow import plot_flow

            plot_flow(plot, field, raster, report)
            typer.echo(f"swarm: wrote {plot}", err=True)
    _print(report, as_json)


@flow_app.command("import")
@reports_errors
def import_(
    table: Annotated[Path, typer.Argument(
        help="point table: COMSOL, ParaView, OpenFOAM or Fluent export, or CSV with columns "
        "x, y, u, v", show_default=False)],
    output: Annotated[Path, typer.Option(
        "--output", "-o", help="field file to write (.npz), for --flow-field",
        show_default=False)],
    network: Annotated[str | None, typer.Option(
        "--network", help="the network the table belongs to: tree5, straight, y or a network "
        "file [default: tree5]", show_default=False)] = None,
    grid_spacing: Annotated[float | None, param_option("grid-spacing", PHYSICS)] = None,
    length_unit: Annotated[str | None, typer.Option(
        "--length-unit", help="unit of x and y: m, cm, mm or um [default: from the header; m "
        "for OpenFOAM and Fluent]", show_default=False)] = None,
    velocity_unit: Annotated[str | None, typer.Option(
        "--velocity-unit", help="unit of u and v: m/s, cm/s, mm/s or um/s [default: from the "
        "header; m/s for OpenFOAM and Fluent]", show_default=False)] = None,
    solution: Annotated[str | None, typer.Option(
        "--solution", help="the solution to take from a table that holds several (COMSOL's "
        "'@' descriptors), e.g. 't=0.5'", show_default=False)] = None,
    plane: Annotated[str | None, typer.Option(
        "--plane", help="z=VALUE: take the points of this plane of a 3-D table (VALUE in the "
        "table's length unit)", show_default=False)] = None,
    plane_tolerance: Annotated[float | None, typer.Option(
        "--plane-tolerance", help="with --plane: take the points within this distance of the "
        "plane (the table's length unit) [default: 0.1% of the table's extent in x and y]",
        show_default=False)] = None,
    force: Annotated[bool, FORCE_OPTION] = False,
    as_json: Annotated[bool, JSON_OPTION] = False,
) -> None:
    """Resample a table of point velocities (COMSOL, ParaView, OpenFOAM, Fluent, CSV) onto the
    network's grid."""
    from swarmcli.core.grid.raster import rasterise
    from swarmcli.core.network.vessels import load_network
    from swarmcli.session import flowstore

    plane_z = _plane_of(plane, plane_tolerance)
    _check_output(output, ".npz", force, table)
    settings = _settings(network, None, None, None, None, None, grid_spacing, None, None)
    raster = rasterise(load_network(settings.network), settings.params.grid_spacing_m)
    field = flowstore.read_table(table, raster, length_unit, velocity_unit, solution, plane_z,
                                 plane_tolerance, warn)
    info = field.info
    if info.get("points_outside_fluid"):
        warn(f"{info['points_outside_fluid']:,} of {info['points']:,} points of {table} lie "
             "outside the fluid (NaN, or vtkValidPointMask 0) and are ignored")
    if info.get("points_outside"):
        warn(f"{info['points_outside']:,} of {info['points']:,} points of {table} lie outside "
             f"network {raster.network.name!r} and are ignored")
    _write(output, "npz", raster, field, 1)
    _print(_report_of(settings, raster, field), as_json)


def _plane_of(plane: str | None, tolerance: float | None) -> float | None:
    """The z of ``--plane z=VALUE`` (the table's length unit)."""
    if tolerance is not None and plane is None:
        raise ParameterError("--plane-tolerance applies with --plane z=VALUE")
    if tolerance is not None and not 0 < tolerance < math.inf:
        raise ParameterError(f"--plane-tolerance {tolerance:g}: allowed: a positive distance "
                             "(the table's length unit)")
    if plane is None:
        return None
    m = re.fullmatch(r"\s*z\s*=\s*(\S+)\s*", plane)
    try:
        z = float(m.group(1)) if m else math.nan
    except ValueError:
        z = math.nan
    if not math.isfinite(z):
        raise ParameterError(f"--plane {plane!r}: allowed: z=VALUE, a number in the table's "
                             "length unit (e.g. --plane z=0.5)")
    return z


@flow_app.command()
@reports_errors
def export(
    output: Annotated[Path, typer.Option(
        "--output", "-o", help="file to write: .csv (x, y, u, v in m and m/s) or .npz",
        show_default=False)],
    flow_field: Annotated[Path | None, FLOW_FIELD_OPTION] = None,
    network: Annotated[str | None, NETWORK_OPTION] = None,
    flow: Annotated[float | None, param_option("flow")] = None,
    flow_model: Annotated[str | None, FLOW_MODEL_OPTION] = None,
    mesh_size: Annotated[float | None, param_option("mesh-size", PHYSICS)] = None,
    viscosity: Annotated[float | None, param_option("viscosity", PHYSICS)] = None,
    fluid_density: Annotated[float | None, param_option("fluid-density", PHYSICS)] = None,
    grid_spacing: Annotated[float | None, param_option("grid-spacing", PHYSICS)] = None,
    config: Annotated[Path | None, CONFIG_OPTION] = None,
    fmt: Annotated[str | None, typer.Option(
        "--format", help="csv | npz [default: from the file name]", show_default=False)] = None,
    stride: Annotated[int, typer.Option(
        "--stride", min=1, help="CSV: every stride-th grid node in x and y")] = 1,
    force: Annotated[bool, FORCE_OPTION] = False,
) -> None:
    """Write a flow field as a CSV table (for MATLAB, pandas, COMSOL) or as a field file."""
    kind = fmt or output.suffix.lstrip(".").lower()
    if kind not in ("csv", "npz"):
        raise ParameterError(
            f"--format {kind!r}; allowed: csv, npz" if fmt else
            f"output {output}: allowed: a file name ending in .csv or .npz (or --format)")
    if kind == "npz" and stride != 1:
        raise ParameterError(f"--stride {stride} applies to CSV tables; a field file keeps "
                             "every node")
    _check_output(output, f".{kind}", force, flow_field)
    settings = _settings(network, flow, flow_model, mesh_size, viscosity, fluid_density,
                         grid_spacing, flow_field, config)
    raster, field = _field(settings, True, False)
    _write(output, kind, raster, field, stride)


def _report_of(settings, raster, field) -> dict:
    p = settings.params
    return flow_report(raster, field, p.viscosity_Pa_s, p.fluid_density_kg_m3)


def _write(path: Path, kind: str, raster, field, stride: int) -> None:
    from swarmcli.session import flowstore

    if kind == "csv":
        rows = flowstore.write_table(path, field, raster, stride)
        typer.echo(f"swarm: wrote {path}: {rows:,} points", err=True)
    else:
        size = flowstore.save_field(path, field, raster.network)
        typer.echo(f"swarm: wrote {path} ({size / 1e6:.2f} MB)", err=True)


@flow_app.command("clear-cache")
@reports_errors
def clear_cache() -> None:
    """Remove every cached flow field."""
    from swarmcli.session import flowstore

    files, size = flowstore.clear_cache()
    typer.echo(f"removed {files} cached flow field{'s' * (files != 1)} ({size / 1e6:.1f} MB) "
               f"from {flowstore.cache_dir() / 'flow'}")


def _tube_network(network: str | None):
    """The 3-D network ``--network`` names, or None (a 2-D one, or none given)."""
    from swarmcli.core.network.tubes import load_any, names_3d

    return load_any(network) if network is not None and names_3d(network) else None


def _show_tubes(net, flow_model: str | None, flow: float | None, viscosity: float | None,
                fluid_density: float | None, plot: Path | None, as_json: bool) -> None:
    """``flow show`` of a 3-D network: per vessel and outlet, the resistance network's flow."""
    from swarmcli.core.flow.tube_network import solve_tubes
    from swarmcli.core.model.params import Params

    if flow_model not in (None, "poiseuille"):
        raise ParameterError(f"--flow-model {flow_model}: a 3-D network's flow is its tubes' "
                             "Hagen-Poiseuille flow (a resistance network); allowed: poiseuille")
    if plot is not None:
        raise ParameterError("--plot: not for a 3-D network yet; swarm network show --plot "
                             "draws its three projections")
    defaults = Params()
    speed = defaults.flow_m_per_s if flow is None else flow
    mu = defaults.viscosity_Pa_s if viscosity is None else viscosity
    rho = defaults.fluid_density_kg_m3 if fluid_density is None else fluid_density
    for name, value in (("--flow", speed), ("--viscosity", mu), ("--fluid-density", rho)):
        if not (math.isfinite(value) and value > 0):
            raise ParameterError(f"{name} {value:g}: allowed: a number above 0")
    f = solve_tubes(net, speed, mu, rho)
    vessels = [{"index": t.index, "from": t.start, "to": t.end,
                "flow_m3_per_s": float(f.flow_m3_per_s[t.index]),
                "mean_speed_m_per_s": float(f.mean_speed_m_per_s[t.index]),
                "peak_speed_m_per_s": float(f.peak_speed_m_per_s[t.index]),
                "reynolds": float(f.reynolds[t.index])} for t in net.tubes]
    report = {"network": net.name, "model": "poiseuille-tubes", "dimensions": 3,
              "inlet_speed_m_per_s": speed, "inlet_flow_m3_per_s": f.inflow_m3_per_s,
              "outlet_flow_m3_per_s": f.outlet_flow_m3_per_s,
              "outlet_share_percent": f.outlet_share_percent,
              "max_speed_m_per_s": float(abs(f.peak_speed_m_per_s).max()),
              "reynolds": float(f.reynolds.max()),
              "junction_imbalance_m3_per_s": f.imbalance_m3_per_s, "vessels": vessels}
    if as_json:
        typer.echo(json.dumps(report, allow_nan=False))
        return
    shares = ", ".join(f"{k} {v:.2f}%" for k, v in report["outlet_share_percent"].items())
    lines = [f"flow of {net.name} (3-D): Hagen-Poiseuille in each tube, a resistance network "
             f"for the graph; inlet centre-line speed {speed:g} m/s",
             f"inflow {f.inflow_m3_per_s * 1e9:.6g} mm^3/s; outlets: {shares}",
             f"largest speed {report['max_speed_m_per_s']:.4g} m/s (on an axis), Reynolds "
             f"number up to {report['reynolds']:.3g}; mass conserved at every junction to "
             f"{f.imbalance_m3_per_s:.1e} m^3/s",
             f"  {'#':>3}  {'vessel':<12} {'flow mm^3/s':>12} {'mean m/s':>10} {'peak m/s':>10}"]
    lines += [f"  {v['index']:>3}  {v['from'] + '-' + v['to']:<12} "
              f"{v['flow_m3_per_s'] * 1e9:12.5g} {v['mean_speed_m_per_s']:10.4g} "
              f"{v['peak_speed_m_per_s']:10.4g}" for v in vessels]
    typer.echo("\n".join(lines))
