"""The ``swarm validate`` command: the paper's Figure 6 check (time to travel 1 mm).

Only typer is imported at the top; the engine, scipy and matplotlib when the command runs.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Annotated, Any

import typer

from swarmcli.cli.options import (
    PHYSICS,
    param_option,
    parse_pulse,
    reports_errors,
    with_physics_options,
)

OUT = "Outputs"
PHYSICS_KEYS = ("particles", "seed", "duration", "chain-length", "particle-diameter",
                "particle-density", "viscosity", "magnetization", "dt", "minor-steps",
                "grid-spacing", "friction")
PER_POINT = ("field", "gradient-limit", "flow")  # set by each point (flow: zero)


@reports_errors
@with_physics_options
def validate(
    fields: Annotated[str, typer.Option(
        "--fields", help="magnetic fields B, mT: a,b,c or lo:hi:step")] = "2,3",
    gradients: Annotated[str, typer.Option(
        "--gradients", help="gradients, mT/m: a,b,c or lo:hi:step (inclusive)")
    ] = "100:1000:100",
    distance: Annotated[float, typer.Option(
        "--distance", help="distance the swarm's centre of mass travels, mm")] = 1.0,
    experiment: Annotated[Path | None, typer.Option(
        "--experiment", help="measured times: CSV with columns field_mT,gradient_mT_per_m,"
        "seconds and optionally sd (seconds empty or nan: the particles did not move)",
        show_default=False)] = None,
    experiments: Annotated[Path | None, typer.Option(
        "--experiments", help="tracked videos: the tidy table of swarm track TABLE.csv -o DIR "
        "(DIR/tracks.csv) or DIR itself; per field and gradient the mean and SD over the "
        "repeats", show_default=False, metavar="TABLE")] = None,
    measure: Annotated[str, typer.Option(
        "--measure", help="which tracked time per mm --experiments takes: paper (centres of "
        "mass of the start and end frames) | fit (the line fit of distance against time)")
    ] = "paper",
    fit: Annotated[str | None, typer.Option(
        "--fit", help="calibrate one parameter to the experiment(s) by least squares on the log "
        "of the times: chain-length | particle-diameter | particle-density | viscosity | "
        "magnetization | saturation | floor-friction | aggregate-diameter | aggregate-fraction",
        show_default=False, metavar="PARAM")] = None,
    dims: Annotated[int, typer.Option(
        "--dims", help="2: the paper's plane (a channel in the 2-D engine) | 3: a straight "
        "tube as wide across in the 3-D engine, gravity along -z, the distance measured in "
        "the top (x-y) projection as a camera above sees it")] = 2,
    as_json: Annotated[bool, typer.Option(
        "--json", help="Print exactly one JSON object on stdout.", rich_help_panel=OUT)
    ] = False,
    table: Annotated[Path | None, typer.Option(
        "--table", help="write the table as CSV", rich_help_panel=OUT, show_default=False,
        metavar="FILE.csv")] = None,
    plot: Annotated[Path | None, typer.Option(
        "--plot", help="write the figure (PNG, SVG or PDF by extension)", rich_help_panel=OUT,
        show_default=False, metavar="FILE")] = None,
    particles: Annotated[int | None, param_option("particles", PHYSICS)] = None,
    seed: Annotated[int | None, param_option("seed", PHYSICS)] = None,
    duration: Annotated[float | None, typer.Option(
        "--duration", help="longest simulated time per point, s; a point whose swarm has not "
        "travelled the distance by then is an error [default: 60]", rich_help_panel=PHYSICS,
        show_default=False)] = None,
    chain_length: Annotated[int | None, param_option("chain-length", PHYSICS)] = None,
    particle_diameter: Annotated[float | None, param_option("particle-diameter", PHYSICS)] = None,
    particle_density: Annotated[float | None, param_option("particle-density", PHYSICS)] = None,
    viscosity: Annotated[float | None, param_option("viscosity", PHYSICS)] = None,
    magnetization: Annotated[float | None, typer.Option(
        "--magnetization", help="override M_m (emu/g) for every field [default: eq. 5 from "
        "the field]", rich_help_panel=PHYSICS, show_default=False)] = None,
    drag_diameter: Annotated[str | None, typer.Option(
        "--drag-diameter", help="particle (eq. 6 as written) | equivalent (D_eq) "
        "[default: particle]", rich_help_panel=PHYSICS, show_default=False)] = None,
    dt: Annotated[float | None, param_option("dt", PHYSICS)] = None,
    minor_steps: Annotated[int | None, param_option("minor-steps", PHYSICS)] = None,
    grid_spacing: Annotated[float | None, param_option("grid-spacing", PHYSICS)] = None,
    friction: Annotated[float | None, typer.Option(
        "--friction", help="--dims 3: Coulomb friction of the tube's wall, where the sinking "
        "swarm meets it [default: 0.3]", rich_help_panel=PHYSICS, show_default=False)] = None,
    force: Annotated[bool, typer.Option(
        "--force", help="Replace the --table and --plot files if they exist.",
        rich_help_panel=OUT)] = False,
    physics: dict[str, Any] | None = None,  # with_physics_options
) -> None:
    """The paper's Figure 6 check: time to travel 1 mm in free space, engine and formula.

    The engine runs each field and gradient in a straight channel 6 mm wide with zero flow,
    the chains starting in a 0.8 mm square; the time at which their centre of mass has moved
    the distance is set beside distance / drift speed. With --experiment, each measured
    point's deviation |sim - exp| / exp and the means per field, beside the paper's; with
    --experiments the same from the lab's tracked videos, averaged over repeats.
    """
    from swarmcli.core.model.params import Params
    from swarmcli.errors import ParameterError
    from swarmcli.plots.validate import check_figure_output
    from swarmcli.report import fig6 as v
    from swarmcli.session.settings import params_part

    values = dict(zip(PHYSICS_KEYS, (particles, seed, duration, chain_length, particle_diameter,
                                     particle_density, viscosity, magnetization, dt,
                                     minor_steps, grid_spacing, friction), strict=True))
    given = {k: x for k, x in values.items() if x is not None}
    if drag_diameter is not None:
        given["drag-diameter"] = drag_diameter
    phys = dict(physics or {})
    if phys.get("pulse") is not None:  # as a trial takes it: FREQ_HZ:AMPLITUDE, checked
        phys["pulse_frequency"], phys["pulse_amplitude"] = parse_pulse(phys.pop("pulse"))
    given.update((k.replace("_", "-"), str(x) if k == "chain_table" else x)
                 for k, x in phys.items() if x is not None)
    base = Params.from_user(params_part(given))
    bs = v.parse_values(fields, "fields", 0.0, 100.0)
    gs = v.parse_values(gradients, "gradients", 0.0, 1000.0)
    if not (math.isfinite(distance) and 0 < distance <= 3.0):
        raise ParameterError(f"--distance {distance:g} mm; allowed: > 0 and <= 3 mm (the "
                             "free-space channel)")
    if experiment is not None and experiments is not None:
        raise ParameterError("--experiment and --experiments given together; allowed: one of "
                             "them (a table of times, or the tracked videos)")
    if measure != "paper" and experiments is None:
        raise ParameterError(f"--measure {measure} is for --experiments (tracked videos)")
    if fit is not None and experiment is None and experiments is None:
        raise ParameterError("--fit needs --experiment FILE.csv or --experiments TABLE: the "
                             "times to fit to")
    if fit is not None and fit not in v.FIT_KEYS:
        raise ParameterError(f"--fit {fit!r} is not a parameter that can be fitted; allowed: "
                             f"{', '.join(v.FIT_KEYS)}")
    if len(bs) * len(gs) > v.MAX_POINTS:
        raise ParameterError(f"--fields {fields!r} and --gradients {gradients!r} give "
                             f"{len(bs) * len(gs):,} points; allowed: at most "
                             f"{v.MAX_POINTS:,} (each is an engine run)")
    tracked = None
    if experiments is not None:
        from swarmcli.report.tracked import read_tracked, table_path

        experiments = table_path(experiments)
        tracked = read_tracked(experiments, measure)
    inputs = (experiment, experiments, (physics or {}).get("chain_table"))
    if table is not None:
        from swarmcli.fileio import check_new_output, refuse_hdf5_as_output, refuse_input_as_output

        refuse_input_as_output(table, inputs, "--table")
        if table.suffix.lower() != ".csv":
            raise ParameterError(f"--table {table}: the table is written as CSV; give a "
                                 "file name ending in .csv")
        refuse_hdf5_as_output(table, "a table", "choose another file")
        check_new_output(table, "--table", kind="a CSV file", force=force)
    if plot is not None:
        check_figure_output(plot, force, inputs)
    measured = (v.read_experiment(experiment) if experiment is not None
                else tracked.points if tracked is not None else [])
    extra = [(m.field_mT, m.gradient_mT_per_m) for m in measured]
    space = v.free_space_of(dims, base.grid_spacing_m)
    distance_m = distance * 1e-3
    points = v.with_experiment(v.simulate(base, bs, gs, space, distance_m, extra), measured)
    result = None
    fitted_points = None
    if fit is not None:
        result = v.fit_parameter(base, fit, measured, space, distance_m)
        fitted_points = v.simulate(result.params, bs, gs, space, distance_m, extra)
    if table is not None:
        v.write_table(table, points, fitted_points)
    if plot is not None:
        from swarmcli.plots.validate import plot_validation

        title = "" if tracked is None else (
            f"time to travel {distance:g} mm: engine in free space, "
            f"{tracked.videos - tracked.failed} tracked videos (mean and SD)")
        plot_validation(plot, points, distance, title=title, fitted=fitted_points)
    report = _report(v, base, points, measured, distance, result, dims)
    if tracked is not None:
        report["experiments"] = tracked.to_dict()
    if as_json:
        typer.echo(json.dumps(report, allow_nan=False))
    else:
        typer.echo(_text(report))
    for path, what in ((table, "table"), (plot, "figure")):
        if path is not None:
            typer.echo(f"swarm: {what} written: {path}", err=True)


def _report(v, base, points, measured, distance_mm: float, fit, dims: int = 2) -> dict:
    from swarmcli.report.paper import FIG6_MEAN_DEVIATION_PERCENT

    still = [p for p in points if p.experiment_s is not None and math.isnan(p.experiment_s)]
    space: dict[str, Any] = {"dims": dims, "channel_mm": dict(v.CHANNEL_MM),
                             "flow_model": "zero", "particles": base.particles}
    if dims == 3:  # the tube, and how fast the swarm sinks in it (design.md 11)
        from swarmcli.core.engine.tubes import drift_3d

        space["sink_speed_mm_per_s"] = -float(drift_3d(base, (0.0, 0.0, 0.0))[2]) * 1e3
        space["measured_in"] = "top (x-y) projection"
    return {
        "distance_mm": distance_mm,
        "free_space": space,
        "parameters": {k: x for k, x in base.to_user().items() if k not in PER_POINT},
        "points": [p.to_dict() for p in points],
        "max_difference_percent": max((abs(p.difference_percent) for p in points
                                       if math.isfinite(p.difference_percent)), default=0.0),
        "mean_deviation_percent": v.mean_deviations(points) if measured else None,
        "paper_mean_deviation_percent": dict(FIG6_MEAN_DEVIATION_PERCENT),
        "stationary": [{"field_mT": p.field_mT, "gradient_mT_per_m": p.gradient_mT_per_m}
                       for p in still],
        "fit": None if fit is None else fit.to_dict(),
        "against_field": v.against_field(base),
    }


def _text(r: dict) -> str:
    fs = r["free_space"]
    where = (f"{fs['channel_mm']['width']:g} mm wide channel" if fs["dims"] == 2 else
             f"3-D: a tube {fs['channel_mm']['width']:g} mm across, travel seen from above, "
             f"sinking at {fs['sink_speed_mm_per_s']:.3g} mm/s")
    lines = [f"time to travel {r['distance_mm']:g} mm in free space: engine ({fs['particles']} "
             f"chains, zero flow, {where}) and formula ({r['distance_mm']:g} mm / drift "
             "speed)",
             f"{'field':>6} {'gradient':>9} {'engine':>9} {'formula':>9} {'diff':>9} "
             f"{'measured':>9} {'SD':>7} {'deviation':>9}",
             f"{'mT':>6} {'mT/m':>9} {'s':>9} {'s':>9} {'%':>9} {'s':>9} {'s':>7} {'%':>9}"]
    if r.get("experiments") is not None:  # the videos averaged per setting
        lines[1] += f" {'n':>3}"
    for p in r["points"]:
        if p["held"]:  # floor friction: neither the engine nor the formula moves them
            row = f"{p['field_mT']:>6g} {p['gradient_mT_per_m']:>9g} {'(held on the floor)':>29}"
        else:
            row = (f"{p['field_mT']:>6g} {p['gradient_mT_per_m']:>9g} {p['simulated_s']:>9.4f} "
                   f"{p['formula_s']:>9.4f} {p['difference_percent']:>+9.4f}")
        if p["stationary"]:
            row += f" {'(still)':>9}"
        elif p["experiment_s"] is not None:
            sd = "" if p["sd_s"] is None else f"{p['sd_s']:.3f}"
            row += f" {p['experiment_s']:>9.3f} {sd:>7} {p['deviation_percent']:>9.1f}"
            if p.get("repeats") is not None:
                row += f" {p['repeats']:>3}"
        lines.append(row)
    lines.append(f"engine against formula: largest difference {r['max_difference_percent']:.2g}%")
    ex = r.get("experiments")
    if ex is not None:
        failed = f", {ex['failed']} failed and left out" if ex["failed"] else ""
        lines.append(f"measured: {ex['videos'] - ex['failed']} tracked videos of {ex['table']}"
                     f"{failed}, in {len(ex['settings'])} settings: the mean and SD of "
                     f"{ex['measure']} over the n videos of each")
    paper = r["paper_mean_deviation_percent"]
    if r["mean_deviation_percent"] is not None:
        lines.append("mean deviation |engine - measured| / measured: " + _means(
            r["mean_deviation_percent"], paper))
    for s in r["stationary"]:
        lines.append(f"note: {s['field_mT']:g} mT, {s['gradient_mT_per_m']:g} mT/m: the "
                     "particles stayed stationary in the experiment; left out of the deviations")
    law = r["parameters"]["magnetization-law"]
    table = "the chain table" if r["parameters"]["chain-table"] else "chain-length"
    lines.append(f"M_m ({law}) and n ({table}) against B:")
    lines.append("  B mT  " + " ".join(f"{a['field_mT']:>7g}" for a in r["against_field"]))
    lines.append("  emu/g " + " ".join(f"{a['magnetization_emu_per_g']:>7.2f}"
                                      for a in r["against_field"]))
    lines.append("  n     " + " ".join(f"{a['chain_length']:>7.0f}" for a in r["against_field"]))
    f = r["fit"]
    if f is not None:
        unit = f" {f['unit']}" if f["unit"] else ""
        lines.append(f"fit {f['parameter']}: {f['start_value']:g} -> {f['value']:g}{unit} "
                     f"({f['evaluations']} engine runs of the measured points)")
        lines.append("  mean deviation before: " + _means(f["mean_deviation_before_percent"]))
        lines.append("  mean deviation after:  " + _means(f["mean_deviation_after_percent"]))
    return "\n".join(lines)


def _means(means: dict[str, float], paper: dict[str, float] | None = None) -> str:
    parts = []
    for key, value in means.items():
        ref = "" if paper is None or key not in paper else f" (paper {paper[key]:g}%)"
        parts.append(f"{key} {value:.1f}%{ref}")
    return ", ".join(parts)
