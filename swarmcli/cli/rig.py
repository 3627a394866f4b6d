"""``swarm rig``: what a rig's coils can do: show, field, currents, check (schemas/rig-v1.md)."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Annotated, Any

import typer

from swarmcli.cli.options import reports_errors
from swarmcli.errors import ParameterError, RigError

rig_app = typer.Typer(
    name="rig",
    help="Rig calibrations: coils, field and gradient per ampere, currents for a request.",
    no_args_is_help=True,
    rich_markup_mode=None,
)

CAL_ARGUMENT = typer.Argument(
    help="calibration: a folder of field maps (.txt), a map, an MPEM model (.yaml), a swarm "
    "rig file (.toml), or ideal, minimag-maps, minimag-mpem", show_default=False)
JSON_OPTION = typer.Option("--json", help="Print exactly one JSON object on stdout.")
MAX_CURRENT_OPTION = typer.Option(
    "--max-current", help="amplifier limit per coil, in A", show_default=True)
EXTRAPOLATE_OPTION = typer.Option(
    "--allow-extrapolation", help="a multipole model outside its calibrated workspace")
PAPER_FIELD_T = 3e-3  # Table 1: the field the paper's chains are magnetised in
PAPER_GRADIENT = (1.0, 0.0, 0.0, 0.0, 0.0)  # T/m: 1000 mT/m pulling along x, as the paper's
MAX_POINTS = 10_000
MAX_MM = 1e6  # a point a kilometre away is a typo, not a question


def _floats(text: str, count: int, option: str, unit: str, example: str) -> list[float]:
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        values = []
    if len(values) != count or not all(math.isfinite(v) for v in values):
        raise ParameterError(f"{option} {text[:60]!r}: allowed: {count} finite numbers in "
                             f"{unit}, separated by commas, e.g. {example}")
    return values


def _points(text: str) -> list[list[float]]:
    parts = [p for p in text.split(";") if p.strip()]
    if not parts or len(parts) > MAX_POINTS:
        raise ParameterError(f"--at {text[:60]!r}: allowed: 1 to {MAX_POINTS} points X,Y,Z in "
                             "mm separated by ';', e.g. 0,0,0;1.5,0,0")
    points = [_floats(p, 3, "--at", "mm", "0,0,0;1.5,0,0") for p in parts]
    if any(abs(v) > MAX_MM for p in points for v in p):
        raise ParameterError(f"--at {text[:60]!r}: allowed: coordinates within +-{MAX_MM:g} mm")
    return points


def _load(cal: str):
    from swarmcli.importers.rig import read_calibration

    return read_calibration(cal)


def _coil_rig(calibration, command: str):
    from swarmcli.core.field.rig import IdealRig

    if isinstance(calibration.rig, IdealRig):
        raise RigError(f"the ideal rig {calibration.source} has no coils: {command} needs a "
                       "calibration of coils (field maps or an MPEM model)")
    return calibration.rig


def _check_inside(rig, points_m, allow: bool) -> None:
    import numpy as np

    outside = ~rig.inside(np.asarray(points_m))
    if not outside.any():
        return
    first = np.asarray(points_m)[int(np.argmax(outside))] * 1e3
    box = ", ".join(f"{lo * 1e3:g}..{hi * 1e3:g}" for lo, hi in rig.workspace)
    at = ", ".join(f"{v:g}" for v in first)
    if rig.extrapolates and allow:
        return
    hint = ("; --allow-extrapolation uses the model beyond it" if rig.extrapolates else
            "; measured maps are not extrapolated")
    raise RigError(f"point ({at}) mm is outside the calibrated workspace ({box} mm){hint}")


def _print(doc: dict, as_json: bool, text: str) -> None:
    if as_json:
        typer.echo(json.dumps(doc, allow_nan=False))
    else:
        typer.echo(text)


def _mT(v) -> list[float]:
    return [float(x) * 1e3 for x in v]


@rig_app.command()
@reports_errors
def show(
    cal: Annotated[str, CAL_ARGUMENT],
    max_current: Annotated[float, MAX_CURRENT_OPTION] = 10.0,
    plot: Annotated[Path | None, typer.Option(
        "--plot", help="maps of |B| and of the pulling gradient |(b.grad)B| over the plane "
        "z = --z under the currents for the paper's request at the centre (.png, .svg, .pdf)",
        show_default=False)] = None,
    z: Annotated[float, typer.Option("--z", help="the plane of --plot, in mm")] = 0.0,
    as_json: Annotated[bool, JSON_OPTION] = False,
    force: Annotated[bool, typer.Option("--force", help="Replace the --plot file if it exists.")
                     ] = False,
) -> None:
    """Coils, workspace, field and gradient per ampere at the centre, the actuation matrix's
    condition number and the largest gradient reachable along each axis.

    The reach: the largest pulling gradient (b.grad)B along +-x, +-y, +-z with the paper's
    3 mT along the same axis, each current within --max-current.
    """
    if not (0 < max_current <= 1000):
        raise ParameterError(f"--max-current {max_current:g}: allowed: above 0 and at most "
                             "1000 A")
    calibration = _load(cal)
    if plot is not None:
        from swarmcli.plots.validate import check_figure_output

        check_figure_output(plot, force, calibration.files)
        box = getattr(calibration.rig, "workspace", None)
        if box is not None and not (math.isfinite(z) and box[2, 0] <= z * 1e-3 <= box[2, 1]):
            raise ParameterError(f"--z {z:g}: allowed: a plane within the calibrated "
                                 f"workspace, {box[2, 0] * 1e3:g} to {box[2, 1] * 1e3:g} mm")
    from swarmcli.core.field.rig import IdealRig

    rig = calibration.rig
    if isinstance(rig, IdealRig):
        if plot is not None:
            raise RigError(f"the ideal rig {calibration.source} is the same everywhere: --plot "
                           "needs a calibration of coils")
        doc = {"rig": rig.name, "source": calibration.source, "form": "ideal",
               "sha256": calibration.sha256, "coils": [], "B_mT": _mT(rig.field_T),
               "gradient_mT_per_m": [_mT(r) for r in rig.gradient_T_per_m]}
        g = doc["gradient_mT_per_m"]
        _print(doc, as_json, f"rig {rig.name} ({calibration.source}): the ideal rig, the "
               "paper's assumption: one field and one gradient everywhere\n"
               f"  B {_vec(doc['B_mT'])} mT; gradient {_mat(g)} mT/m")
        return
    doc = _show(calibration, max_current, z)
    if plot is not None:
        from swarmcli.plots.rig import plot_rig

        plot_rig(plot, rig, doc["paper_request"]["currents_A"], z * 1e-3,
                 f"{rig.name}: the paper's request at the centre")
        typer.echo(f"swarm: wrote {plot}", err=True)
    _print(doc, as_json, _show_text(doc))


def _show(calibration, max_current: float, z_mm: float) -> dict[str, Any]:
    import numpy as np

    from swarmcli.core.field.actuation import currents_for, largest_gradient

    rig = calibration.rig
    centre = rig.centre
    b, g = rig.per_amp(centre[None, :])
    paper = currents_for(rig, centre, np.array([PAPER_FIELD_T, 0, 0]), np.array(PAPER_GRADIENT),
                         max_current)
    reach = {}
    for i, axis in enumerate("xyz"):
        for sign in (1, -1):
            d = np.zeros(3)
            d[i] = sign
            s = largest_gradient(rig, centre, d, PAPER_FIELD_T, max_current)
            reach[f"{'+' if sign > 0 else '-'}{axis}"] = None if s is None else s * 1e3
    coils = []
    for k, name in enumerate(rig.coils):
        gk = g[0, :, :, k]
        coils.append({"name": name, "B_mT_per_A": _mT(b[0, :, k]),
                      "gradient_mT_per_m_per_A": [_mT(r) for r in gk]})
    return {
        "rig": rig.name, "source": calibration.source, "form": calibration.form,
        "sha256": calibration.sha256, "files": len(calibration.files),
        "workspace_mm": [[lo * 1e3, hi * 1e3] for lo, hi in rig.workspace],
        "grid": ([len(a) for a in rig.axes] if calibration.form == "maps" else None),
        "extrapolates": rig.extrapolates, "centre_mm": _mT(centre),
        "coils": coils, "condition_number": paper.condition_number,
        "max_current_A": max_current,
        "paper_request": _allocation_doc(paper),
        "reach_mT_per_m": reach,
    }


def _allocation_doc(a) -> dict[str, Any]:
    return {"at_mm": _mT(a.point_m), "currents_A": [float(c) for c in a.currents_A],
            "B_mT": _mT(a.field_T),
            "gradient_mT_per_m": [_mT(r) for r in a.gradient_T_per_m],
            "requested_B_mT": _mT(a.requested_field_T),
            "requested_gradient_mT_per_m": [_mT(r) for r in a.requested_gradient_T_per_m],
            "feasible": a.feasible, "field_error": a.field_error,
            "gradient_error": a.gradient_error, "saturated": a.saturated,
            "max_current_A": a.max_current_A, "condition_number": a.condition_number}


def _vec(v, fmt: str = "{:+.3f}") -> str:
    return "(" + ", ".join(fmt.format(x) for x in v) + ")"


def _mat(rows, fmt: str = "{:+.1f}") -> str:
    return "[" + "; ".join(" ".join(fmt.format(x) for x in r) for r in rows) + "]"


def _show_text(doc: dict) -> str:
    box = " x ".join(f"{lo:g}..{hi:g}" for lo, hi in doc["workspace_mm"])
    what = {"maps": f"field maps on {' x '.join(map(str, doc['grid']))} nodes" if doc["grid"]
            else "field maps", "mpem": "a multipole model (point dipoles)"}[doc["form"]]
    lines = [f"rig {doc['rig']} ({doc['source']}): {what}, {len(doc['coils'])} coils; "
             f"workspace {box} mm" + ("" if not doc["extrapolates"] else
                                      " (the model extrapolates beyond it)"),
             f"at the centre {_vec(doc['centre_mm'], '{:g}')} mm, per ampere of each coil:",
             f"  {'coil':<12} {'Bx':>7} {'By':>7} {'Bz':>7}  mT/A   {'|G|':>6} mT/m/A"]
    for c in doc["coils"]:
        size = math.sqrt(sum(x * x for r in c["gradient_mT_per_m_per_A"] for x in r))
        bx, by, bz = c["B_mT_per_A"]
        lines.append(f"  {c['name']:<12} {bx:>7.3f} {by:>7.3f} {bz:>7.3f}         {size:>6.1f}")
    p = doc["paper_request"]
    top = max(abs(c) for c in p["currents_A"])
    state = ("met" if p["feasible"] else
             f"NOT met within {doc['max_current_A']:g} A (field off by "
             f"{100 * p['field_error']:.1f} %, gradient by {100 * p['gradient_error']:.1f} %)")
    lines += [
        f"actuation matrix at the centre: condition number {doc['condition_number']:.1f} "
        "(rows in units of the request: 3 mT, 1000 mT/m)",
        f"the paper's request at the centre (B 3 mT along x, 1000 mT/m pulling along x): "
        f"{state}; largest current {top:.2f} A",
        "  currents " + ", ".join(f"{c:+.2f}" for c in p["currents_A"]) + " A",
        f"largest pulling gradient with 3 mT along the same axis, currents within "
        f"{doc['max_current_A']:g} A:",
        "  " + ", ".join(f"{k} {'out of reach' if v is None else f'{v:.0f} mT/m'}"
                         for k, v in doc["reach_mT_per_m"].items()),
    ]
    return "\n".join(lines)


@rig_app.command()
@reports_errors
def field(
    cal: Annotated[str, CAL_ARGUMENT],
    at: Annotated[str, typer.Option(
        "--at", help="points X,Y,Z in mm, separated by ';'", show_default=False)] = "0,0,0",
    currents: Annotated[str | None, typer.Option(
        "--currents", help="one current per coil in A, separated by commas (not for the "
        "ideal rig)", show_default=False)] = None,
    allow_extrapolation: Annotated[bool, EXTRAPOLATE_OPTION] = False,
    as_json: Annotated[bool, JSON_OPTION] = False,
) -> None:
    """The field (mT) and its gradient G_ij = dB_i/dx_j (mT/m) at points under currents."""
    import numpy as np

    from swarmcli.core.field.rig import IdealRig

    points = np.array(_points(at)) * 1e-3
    calibration = _load(cal)
    rig = calibration.rig
    if isinstance(rig, IdealRig):
        if currents is not None:
            raise ParameterError(f"--currents {currents!r}: the ideal rig {calibration.source} "
                                 "has no coils; allowed: leave --currents out")
        b = np.tile(rig.field_T, (len(points), 1))
        g = np.tile(rig.gradient_T_per_m, (len(points), 1, 1))
    else:
        if currents is None:
            raise ParameterError(f"--currents is needed: {len(rig.coils)} currents in A, one "
                                 f"per coil ({', '.join(rig.coils)})")
        values = _currents(currents, len(rig.coils))
        _check_inside(rig, points, allow_extrapolation)
        b, g = rig.field(points, np.array(values))
    out = [{"at_mm": _mT(p), "B_mT": _mT(bi), "gradient_mT_per_m": [_mT(r) for r in gi]}
           for p, bi, gi in zip(points, b, g, strict=True)]
    text = "\n".join(f"at {_vec(o['at_mm'], '{:g}')} mm: B {_vec(o['B_mT'])} mT "
                     f"(|B| {math.hypot(*o['B_mT']):.3f}); gradient "
                     f"{_mat(o['gradient_mT_per_m'])} mT/m" for o in out)
    _print({"rig": rig.name, "points": out}, as_json, text)


def _currents(text: str, count: int) -> list[float]:
    values = _floats(text, count, "--currents", "A (one per coil)", ",".join(["1"] * count))
    if max(abs(v) for v in values) > 1e4:
        raise ParameterError(f"--currents {text[:60]!r}: allowed: currents of at most 10000 A")
    return values


@rig_app.command()
@reports_errors
def currents(
    cal: Annotated[str, CAL_ARGUMENT],
    field_mT: Annotated[str, typer.Option(
        "--field", help="the field BX,BY,BZ in mT", show_default=False)],
    gradient: Annotated[str, typer.Option(
        "--gradient", help="the gradient's five components GXX,GXY,GXZ,GYY,GYZ in mT/m "
        "(GZZ = -(GXX + GYY))", show_default=False)],
    at: Annotated[str, typer.Option("--at", help="the point X,Y,Z in mm")] = "0,0,0",
    max_current: Annotated[float, MAX_CURRENT_OPTION] = 10.0,
    allow_extrapolation: Annotated[bool, EXTRAPOLATE_OPTION] = False,
    as_json: Annotated[bool, JSON_OPTION] = False,
) -> None:
    """The currents that realise a field and gradient at a point, by bounded least squares.

    Exit 0 when the request is met (to 0.1 %), 1 when the current limit leaves it out of reach
    (the currents then come as close as they can, and the shortfall is printed).
    """
    import numpy as np

    from swarmcli.core.field.actuation import currents_for

    b = np.array(_floats(field_mT, 3, "--field", "mT", "3,0,0")) * 1e-3
    g5 = np.array(_floats(gradient, 5, "--gradient", "mT/m", "1000,0,0,0,0")) * 1e-3
    point = np.array(_floats(at, 3, "--at", "mm", "0,0,0")) * 1e-3
    if not (0 < max_current <= 1000):
        raise ParameterError(f"--max-current {max_current:g}: allowed: above 0 and at most "
                             "1000 A")
    if np.abs(b).max() > 10 or np.abs(g5).max() > 1e3:
        raise ParameterError("--field and --gradient: allowed: fields up to 10000 mT and "
                             "gradients up to 1e6 mT/m")
    calibration = _load(cal)
    rig = _coil_rig(calibration, "swarm rig currents")
    _check_inside(rig, point[None, :], allow_extrapolation)
    a = currents_for(rig, point, b, g5, max_current)
    doc = {"rig": rig.name, "coils": rig.coils, **_allocation_doc(a)}
    _print(doc, as_json, _currents_text(doc))
    if not a.feasible:
        raise typer.Exit(1)


def _currents_text(doc: dict) -> str:
    lines = [f"at {_vec(doc['at_mm'], '{:g}')} mm, currents within {doc['max_current_A']:g} A:"]
    for name, c in zip(doc["coils"], doc["currents_A"], strict=True):
        mark = "  (at the limit)" if abs(c) >= doc["max_current_A"] * (1 - 1e-6) else ""
        lines.append(f"  {name:<12} {c:+8.3f} A{mark}")
    lines.append(f"realised: B {_vec(doc['B_mT'])} mT; gradient "
                 f"{_mat(doc['gradient_mT_per_m'])} mT/m")
    if doc["feasible"]:
        lines.append(f"the request is met (largest current "
                     f"{max(abs(c) for c in doc['currents_A']):.2f} A)")
    else:
        lines.append(f"infeasible within {doc['max_current_A']:g} A: the field falls short by "
                     f"{100 * doc['field_error']:.1f} % and the gradient by "
                     f"{100 * doc['gradient_error']:.1f} % of the request")
    return "\n".join(lines)


@rig_app.command()
@reports_errors
def check(
    cal: Annotated[str, CAL_ARGUMENT],
    as_json: Annotated[bool, JSON_OPTION] = False,
) -> None:
    """Check a calibration: format, grid and units (a file that fails them is one line and
    exit 2), points that jump from their neighbours, and how far the measured gradient is
    from curl- and divergence-free. Exit 0 when clean, 1 with one line per problem."""
    calibration = _load(cal)
    problems, notes = problems_of(calibration)
    doc = {"rig": calibration.rig.name, "source": calibration.source, "ok": not problems,
           "problems": problems, "notes": notes}
    text = "\n".join([*problems, *notes,
                      f"{calibration.source}: " + ("clean" if not problems else
                                                   f"{len(problems)} problems")])
    _print(doc, as_json, text)
    if problems:
        raise typer.Exit(1)


MAX_LINES_PER_COIL = 12  # jumps listed per coil; the rest counted


def problems_of(calibration) -> tuple[list[str], list[str]]:
    """One line per problem of a calibration that loaded, and lines of notes (the measured
    gradient's distance from free space)."""
    import numpy as np

    from swarmcli.core.field import checks
    from swarmcli.core.field.rig import IdealRig

    rig = calibration.rig
    problems: list[str] = []
    notes: list[str] = []
    files = [_shown_file(calibration, f) for f in calibration.files]
    if isinstance(rig, IdealRig):  # its five components make a free-space gradient
        notes.append(f"{calibration.source}: the ideal rig, nothing measured to check")
        return problems, notes
    if calibration.form == "maps":
        found = checks.jumps(rig)
        for coil in sorted({j.coil for j in found}):
            mine = [j for j in found if j.coil == coil]
            for j in mine[:MAX_LINES_PER_COIL]:
                problems.append(
                    f"{files[coil]}: the point at {_vec(j.at_m * 1e3, '{:g}')} mm "
                    f"jumps from its neighbours: {j.miss_T_per_A * 1e3:.3f} mT/A off what "
                    f"they predict, {j.miss_T_per_A / j.step_T_per_A:.1f}x the map's typical "
                    f"step ({j.step_T_per_A * 1e3:.3f} mT/A)")
            if len(mine) > MAX_LINES_PER_COIL:
                problems.append(f"{files[coil]}: and {len(mine) - MAX_LINES_PER_COIL}"
                                " more points that jump")
        for f in checks.free_space(rig):
            line = (f"{rig.coils[f.coil]}: the measured gradient's divergence is "
                    f"{100 * f.divergence_median:.2f} % of |G| (median; 95th percentile "
                    f"{100 * f.divergence_p95:.2f} %), its curl {100 * f.curl_median:.2f} % "
                    f"({100 * f.curl_p95:.2f} %)")
            (notes if f.ok else problems).append(line)
    else:
        inside = rig.inside(np.concatenate([s.positions for s in rig.coil_sources]))
        if inside.any():
            problems.append(f"{calibration.source}: {int(inside.sum())} sources lie inside "
                            "the workspace, where the field of a point source is singular")
        notes.append(f"{calibration.source}: a model of point dipoles, free of curl and "
                     "divergence by construction")
    return problems, notes


def _shown_file(calibration, path: str) -> str:
    """A calibration's file as the user named it: a built-in's by its name."""
    from swarmcli.importers.rig import BUILT_IN

    if calibration.source in BUILT_IN:
        return f"{calibration.source}/{Path(path).name}"
    return path
