"""``swarm validate``: the paper's Figure 6 check, the time for the swarm to travel 1 mm.

The engine runs in free space, a straight channel 6 mm wide (the paper's workspace is a 6 mm
glass slide) with the ``zero`` flow model; the chains start in a 0.8 mm square far from the
walls and a uniform gradient pulls them along the channel. The time at which the centre of mass
has moved the distance (1 mm) is interpolated between major steps (exact for the constant drift
of free space) and set beside the formula's value, distance / drift speed (design.md 3). An
experiment CSV (``field_mT,gradient_mT_per_m,seconds[,sd]``), or a batch of tracked videos
(``report.tracked``), adds measured times and their deviations; ``fit_parameter`` calibrates
one model parameter to them by least squares on the log of the times.
"""

from __future__ import annotations

import csv
import io
import json
import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from swarmcli.core.engine.simulation import Simulation
from swarmcli.core.flow.field import FlowField, analytic_flow
from swarmcli.core.grid.raster import Raster, rasterise
from swarmcli.core.model.params import SPEC_BY_KEY, Params, magnetization_eq5
from swarmcli.core.network.tubes import TubeNetwork
from swarmcli.core.network.vessels import parse_network
from swarmcli.errors import ParameterError
from swarmcli.fileio import refuse_special_file, write_atomic

DISTANCE_M = 1e-3
DEFAULT_FIELDS_MT = (2.0, 3.0)
DEFAULT_GRADIENTS_MT_PER_M = tuple(float(g) for g in range(100, 1001, 100))
CHANNEL_MM = {"length": 6.0, "width": 6.0, "start": 2.0, "square": 0.8}
FIT_KEYS = ("chain-length", "particle-diameter", "particle-density", "viscosity",
            "magnetization", "saturation", "floor-friction", "aggregate-diameter",
            "aggregate-fraction")
COLUMNS = ("field_mT", "gradient_mT_per_m", "seconds")
OPEN_FLOOR = 1e-6  # a range open at 0 is bounded by this fraction of the start value in a fit


@dataclass(frozen=True)
class TravelTime:
    """One grid point: simulated and formula times (s); measured time and SD where given."""

    field_mT: float
    gradient_mT_per_m: float
    simulated_s: float
    formula_s: float
    experiment_s: float | None = None  # None: not measured; nan: the particles did not move
    sd_s: float | None = None
    repeats: int | None = None  # the measured mean's videos (tracked experiments), if known

    @property
    def held(self) -> bool:
        """Floor friction holds the chains at this point: they never travel the distance."""
        return math.isinf(self.formula_s)

    @property
    def difference_percent(self) -> float:
        """Simulated against the formula, % (0 where both say the chains are held)."""
        if self.held:
            return 0.0 if math.isinf(self.simulated_s) else math.inf
        return 100.0 * (self.simulated_s - self.formula_s) / self.formula_s

    @property
    def deviation_percent(self) -> float | None:
        """|simulated - measured| / measured, %; None without a usable measurement."""
        e = self.experiment_s
        if e is None or not math.isfinite(e):
            return None
        return 100.0 * abs(self.simulated_s - e) / e

    def to_dict(self) -> dict:
        def num(x):
            return None if x is None or not math.isfinite(x) else x

        return {"field_mT": self.field_mT, "gradient_mT_per_m": self.gradient_mT_per_m,
                "simulated_s": num(self.simulated_s), "formula_s": num(self.formula_s),
                "held": self.held, "difference_percent": num(self.difference_percent),
                "experiment_s": num(self.experiment_s), "sd_s": num(self.sd_s),
                "stationary": self.experiment_s is not None and math.isnan(self.experiment_s),
                "deviation_percent": self.deviation_percent, "repeats": self.repeats}


@dataclass(frozen=True)
class Measured:
    field_mT: float
    gradient_mT_per_m: float
    seconds: float  # nan: the particles stayed stationary
    sd: float | None
    line: int
    repeats: int | None = None  # videos averaged (swarm validate --experiments), if known


# -- free space and the measurement ---------------------------------------------------------


def free_space(spacing_m: float = 20e-6) -> tuple[Raster, FlowField]:
    """The free-space channel, rasterised, with zero flow (built once, shared by all points)."""
    c = CHANNEL_MM
    doc = {"format": "swarm-network", "version": 1, "name": "free-space",
           "description": "validation: a wide straight channel with zero flow",
           "nodes": {"in": [0, 0], "out": [c["length"], 0]},
           "vessels": [{"from": "in", "to": "out", "width": c["width"]}],
           "inlet": "in", "outlets": ["out"], "goal": "out",
           "start_regions": {"clump": {"center": [c["start"], 0], "size": c["square"]}}}
    raster = rasterise(parse_network(json.dumps(doc), "builtin:free-space"), spacing_m)
    return raster, analytic_flow(raster, "zero", 0.0)


@dataclass(frozen=True)
class FreeTube:
    """The 3-D free space (``--dims 3``): a straight tube along x as long as the channel and
    as wide across (``CHANNEL_MM``), zero flow, in the 3-D engine (``engine.tubes``), gravity
    along -z. The chains start in a cube of the square's side at the channel's start, on the
    axis; the centre of mass's travel is measured in the top (x-y) projection, as a camera
    above the slide sees it (the swarm sinks meanwhile at its Stokes speed)."""

    network: TubeNetwork


def free_tube() -> FreeTube:
    """The 3-D free space: a version-2 network of one tube (built once, shared)."""
    from swarmcli.core.network.tubes import parse_tubes

    c = CHANNEL_MM
    doc = {"format": "swarm-network", "version": 2, "units": "mm", "name": "free-tube",
           "description": "validation: a wide straight tube with zero flow",
           "nodes": {"in": [0, 0, 0], "out": [c["length"], 0, 0]},
           "vessels": [{"from": "in", "to": "out", "radius": c["width"] / 2}],
           "inlet": "in", "outlets": ["out"], "goal": "out"}
    return FreeTube(parse_tubes(json.dumps(doc), "builtin:free-tube"))


def free_space_of(dims: int, spacing_m: float = 20e-6) -> tuple[Raster, FlowField] | FreeTube:
    """The free space of ``--dims``: 2, the paper's plane (``free_space``); 3, ``free_tube``."""
    if dims not in (2, 3):
        raise ParameterError(f"--dims {dims}; allowed: 2 (the paper's plane) or 3 (a tube "
                             "in the 3-D engine)")
    return free_space(spacing_m) if dims == 2 else free_tube()


def point_params(base: Params, field_mT: float, gradient_mT_per_m: float) -> Params:
    """The base parameters at one field, with the gradient limit at the point's gradient."""
    return replace(base, field_T=field_mT * 1e-3, gradient_limit_T_per_m=gradient_mT_per_m * 1e-3,
                   flow_m_per_s=0.0)


def formula_time(params: Params, gradient_mT_per_m: float, distance_m: float = DISTANCE_M
                 ) -> float:
    """distance / magnetic drift speed (s); inf where floor friction holds the chains."""
    speed = math.hypot(*params.derived.drift(gradient_mT_per_m * 1e-3, 0.0))
    return distance_m / speed if speed > 0 else math.inf


def travel_time(params: Params, gradient_mT_per_m: float, space: tuple[Raster, FlowField],
                distance_m: float = DISTANCE_M) -> float:
    """Simulated time (s) until the swarm's centre of mass has moved distance_m along the
    gradient (along the channel; in the free tube, ``FreeTube``, in the top projection),
    interpolated between major steps; nan when it does not get there within the trial's
    duration."""
    _check_step(params, gradient_mT_per_m, distance_m)
    g = gradient_mT_per_m * 1e-3
    if isinstance(space, FreeTube):
        from swarmcli.core.engine.tubes import TubeTrial

        c = CHANNEL_MM
        rng = np.random.default_rng(params.seed)
        start = np.array([c["start"], 0.0, 0.0]) * 1e-3 + rng.uniform(
            -c["square"] / 2e3, c["square"] / 2e3, (params.particles, 3))
        sim: Simulation | TubeTrial = TubeTrial(params, space.network, positions=start)
        gradient: tuple[float, ...] = (g, 0.0, 0.0)
        where = "tube"
    else:
        raster, flow = space
        sim, gradient, where = Simulation(params, raster, flow, start="clump"), (g, 0.0), \
            "channel"
    centre = sim.positions[:, :2].mean(axis=0)  # x and y: in 3-D, as seen from above
    t_prev, d_prev = 0.0, 0.0
    for _ in range(max(1, math.ceil(params.duration_s / params.major_period_s - 1e-9))):
        sim.major_step(gradient)  # type: ignore[arg-type]
        if sim.active != params.particles:
            raise ParameterError(f"particles left the free-space {where} before the centre of "
                                 "mass had moved the distance; shorten the distance")
        d = float(np.linalg.norm(sim.positions[:, :2].mean(axis=0) - centre))
        if d >= distance_m:
            return t_prev + (distance_m - d_prev) / (d - d_prev) * (sim.time_s - t_prev)
        t_prev, d_prev = sim.time_s, d
    return math.nan


def _check_step(params: Params, gradient_mT_per_m: float, distance_m: float) -> None:
    """The swarm must not step past the channel's end in its last major step."""
    margin = (CHANNEL_MM["length"] - CHANNEL_MM["start"] - CHANNEL_MM["square"]) * 1e-3
    per_step = params.derived.drift_speed_m_per_s(gradient_mT_per_m * 1e-3) * \
        params.major_period_s
    if distance_m + per_step > margin:
        raise ParameterError(
            f"the swarm would move {per_step * 1e3:.3g} mm per major step at "
            f"{gradient_mT_per_m:g} mT/m; allowed: at most {(margin - distance_m) * 1e3:g} mm "
            "for the free-space channel (lower dt or minor-steps, or the distance)")


def simulate(base: Params, fields_mT, gradients_mT_per_m, space=None,
             distance_m: float = DISTANCE_M, extra=()) -> list[TravelTime]:
    """Every (field, gradient) of the grid and of ``extra`` (pairs), sorted, simulated."""
    space = space or free_space(base.grid_spacing_m)
    pairs = sorted({(float(b), float(g)) for b in fields_mT for g in gradients_mT_per_m}
                   | {(float(b), float(g)) for b, g in extra})
    out = []
    for b, g in pairs:
        p = point_params(base, b, g)
        t = travel_time(p, g, space, distance_m)
        formula = formula_time(p, g, distance_m)
        if math.isnan(t) and math.isinf(formula):  # held on the floor, as the formula says
            out.append(TravelTime(b, g, math.inf, formula))
            continue
        if math.isnan(t):
            raise ParameterError(
                f"at {b:g} mT and {g:g} mT/m the swarm does not travel {distance_m * 1e3:g} mm "
                f"within duration = {p.duration_s:g} s; allowed: a longer --duration")
        out.append(TravelTime(b, g, t, formula))
    return out


# -- experiment -----------------------------------------------------------------------------


def read_experiment(path: str | Path) -> list[Measured]:
    """Read an experiment CSV; any problem raises ParameterError naming file, line, problem."""
    path = Path(path)
    refuse_special_file(path, "experiment file", allowed="a CSV file")  # a FIFO would block
    try:
        text = path.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise ParameterError(f"experiment file {path} does not exist") from None
    except (OSError, UnicodeDecodeError) as e:
        raise ParameterError(f"experiment file {path}: cannot be read ({e})") from None
    rows = [(i, r) for i, r in enumerate(csv.reader(text.splitlines()), start=1)
            if any(c.strip() for c in r) and not r[0].lstrip().startswith("#")]
    if not rows:
        raise ParameterError(f"experiment file {path} is empty; expected a header "
                             f"{','.join(COLUMNS)}[,sd] and one row per point")
    head_line, head = rows[0]
    names = [c.strip().lower() for c in head]
    missing = [c for c in COLUMNS if c.lower() not in names]
    if missing:
        raise ParameterError(f"experiment file {path}, line {head_line}: missing column(s) "
                             f"{', '.join(missing)}; expected {','.join(COLUMNS)}[,sd]")
    doubled = sorted({n for n in names if n and names.count(n) > 1})
    if doubled:
        raise ParameterError(f"experiment file {path}, line {head_line}: column "
                             f"{doubled[0]!r} appears twice")
    col = {n: names.index(n.lower()) for n in (*COLUMNS, "sd") if n.lower() in names}
    out: list[Measured] = []
    seen: dict[tuple[float, float], int] = {}
    for line, r in rows[1:]:
        where = f"experiment file {path}, line {line}"
        if len(r) != len(head):
            raise ParameterError(f"{where}: {len(r)} fields; the header has {len(head)}")
        b = _number(r[col["field_mT"]], where, "field_mT", lo=0.0, hi=100.0)
        g = _number(r[col["gradient_mT_per_m"]], where, "gradient_mT_per_m", lo=0.0, hi=1000.0)
        s = _number(r[col["seconds"]], where, "seconds", lo=0.0, empty_nan=True)
        sd = _number(r[col["sd"]], where, "sd", lo=0.0, empty_nan=True, zero_ok=True) \
            if "sd" in col else math.nan
        key = (b, g)
        if key in seen:
            raise ParameterError(f"{where}: the point {b:g} mT, {g:g} mT/m is given twice "
                                 f"(first on line {seen[key]})")
        seen[key] = line
        out.append(Measured(b, g, s, None if math.isnan(sd) else sd, line))
    if not out:
        raise ParameterError(f"experiment file {path} has a header but no points")
    return out


def _number(cell: str, where: str, name: str, lo: float, hi: float = math.inf,
            empty_nan: bool = False, zero_ok: bool = False) -> float:
    text = cell.strip()
    if text == "" or text.lower() == "nan":
        if empty_nan:
            return math.nan
        raise ParameterError(f"{where}: {name} is empty; allowed: a number")
    try:
        x = float(text)
    except ValueError:
        raise ParameterError(f"{where}: {name} = {text[:40]!r} is not a number") from None
    low_ok = x >= lo if zero_ok else x > lo
    if not (math.isfinite(x) and low_ok and x <= hi):
        op = ">=" if zero_ok else ">"
        upper = "" if math.isinf(hi) else f" and <= {hi:g}"
        raise ParameterError(f"{where}: {name} = {text[:40]}; allowed: {op} {lo:g}{upper}"
                             + (" (empty: the particles did not move)" if name == "seconds"
                                else ""))
    return x


def with_experiment(points: list[TravelTime], experiment: list[Measured]) -> list[TravelTime]:
    """The points with their measured times added (every measured point must be simulated)."""
    by_key = {(m.field_mT, m.gradient_mT_per_m): m for m in experiment}
    out = []
    for p in points:
        m = by_key.get((p.field_mT, p.gradient_mT_per_m))
        out.append(p if m is None else replace(p, experiment_s=m.seconds, sd_s=m.sd,
                                               repeats=m.repeats))
    return out


def field_label(field_mT: float) -> str:
    return f"{field_mT:g} mT"


def mean_deviations(points: list[TravelTime]) -> dict[str, float]:
    """Mean deviation (%) per field ('2 mT', ...) and over all measured points ('all')."""
    groups: dict[str, list[float]] = {}
    for p in points:
        dev = p.deviation_percent
        if dev is not None:
            groups.setdefault(field_label(p.field_mT), []).append(dev)
            groups.setdefault("all", []).append(dev)
    return {k: float(np.mean(v)) for k, v in sorted(groups.items(), key=_all_last)}


def _all_last(item):
    key = item[0]
    return (key == "all", float(key.split()[0]) if key != "all" else 0.0)


# -- fit ------------------------------------------------------------------------------------


@dataclass(frozen=True)
class FitResult:
    key: str
    unit: str
    start_value: float  # user units
    value: float  # user units
    before: dict[str, float]  # mean deviations, %
    after: dict[str, float]
    points: list[TravelTime]  # the measured points, simulated with the fitted value
    evaluations: int
    params: Params  # the base parameters with the fitted value

    def to_dict(self) -> dict:
        return {"parameter": self.key, "unit": self.unit, "start_value": self.start_value,
                "value": self.value, "mean_deviation_before_percent": self.before,
                "mean_deviation_after_percent": self.after, "evaluations": self.evaluations}


def fit_parameter(base: Params, key: str, experiment: list[Measured], space=None,
                  distance_m: float = DISTANCE_M) -> FitResult:
    """Calibrate one parameter (FIT_KEYS) by least squares on log(simulated / measured time),
    bounded by its allowed range; every evaluation runs the engine."""
    from scipy.optimize import least_squares

    if key not in FIT_KEYS:
        raise ParameterError(f"--fit {key!r} is not a parameter that can be fitted; allowed: "
                             f"{', '.join(FIT_KEYS)}")
    used = [m for m in experiment if math.isfinite(m.seconds)]
    if not used:
        raise ParameterError("--fit needs at least one measured time; the experiment has none")
    spec = SPEC_BY_KEY[key]
    space = space or free_space(base.grid_spacing_m)
    if key == "magnetization" and base.magnetization_A_m2_per_kg is None:
        base = replace(base, magnetization_A_m2_per_kg=base.derived.magnetization_A_m2_per_kg)
    v0 = float(getattr(base, spec.attr))
    if not v0 > 0:
        raise ParameterError(f"--fit {key} starts from its value, {v0:g}; allowed: a start "
                             f"above 0 (give --{key})")
    lo = spec.lo * spec.to_si
    lo = max(lo, v0 * OPEN_FLOOR) if (spec.lo_open or lo <= 0) else lo
    hi = spec.hi * spec.to_si
    # x = 1 + log(value / v0): starts at 1, so that the relative diff_step is a step in log
    bounds = (1 + math.log(lo / v0), 1 + math.log(hi / v0))
    log_measured = np.log([m.seconds for m in used])
    evaluations = 0

    def params_at(x: float) -> Params:
        value = v0 * math.exp(x - 1)
        value = min(max(value, lo), hi)
        return replace(base, **{spec.attr: round(value) if spec.integer else value})

    def residuals(x: np.ndarray) -> np.ndarray:
        nonlocal evaluations
        evaluations += 1
        p = params_at(float(x[0]))
        times = [travel_time(point_params(p, m.field_mT, m.gradient_mT_per_m),
                             m.gradient_mT_per_m, space, distance_m) for m in used]
        if not all(math.isfinite(t) for t in times):
            raise ParameterError(
                f"--fit {key}: at {key} = {getattr(p, spec.attr) / spec.to_si:g} {spec.unit} "
                f"the swarm does not travel the distance within duration = "
                f"{p.duration_s:g} s; give a longer --duration")
        return np.log(times) - log_measured

    # diff_step 1e-3 in log space: a 0.1% change, which an integer parameter still resolves
    result = least_squares(residuals, x0=[1.0], bounds=bounds, diff_step=1e-3, xtol=1e-10,
                           ftol=1e-12, gtol=1e-12)
    fitted = params_at(float(result.x[0]))
    extra = [(m.field_mT, m.gradient_mT_per_m) for m in experiment]
    before_pts = with_experiment(
        simulate(base, (), (), space, distance_m, extra), experiment)
    after_pts = with_experiment(
        simulate(fitted, (), (), space, distance_m, extra), experiment)
    return FitResult(key, spec.unit, _user(v0, spec), _user(getattr(fitted, spec.attr), spec),
                     mean_deviations(before_pts), mean_deviations(after_pts), after_pts,
                     evaluations, fitted)


AGAINST_FIELD_MT = (0, 1, 2, 3, 5, 10, 15, 20)


def against_field(base: Params) -> list[dict]:
    """M_m (emu/g, the chosen law or eq. 5) and n (the chain table or chain-length) at the
    fields AGAINST_FIELD_MT, 0-20 mT (B = 0: M_m of the law at no field)."""
    out = []
    for b in AGAINST_FIELD_MT:
        p = replace(base, field_T=max(b, 1e-9) * 1e-3)
        m = p.derived.magnetization_A_m2_per_kg
        if b == 0 and base.magnetization_law == "eq5" and base.magnetization_A_m2_per_kg is None:
            m = magnetization_eq5(0.0)  # eq. 5's value at no field (1 emu/g)
        out.append({"field_mT": b, "magnetization_emu_per_g": round(m, 6),
                    "chain_length": round(p.chain_length_at_field, 3)})
    return out


def _user(value: float, spec) -> float:
    return int(value) if spec.integer else float(f"{value / spec.to_si:.6g}")


# -- outputs --------------------------------------------------------------------------------


TABLE_COLUMNS = ("field_mT", "gradient_mT_per_m", "simulated_s", "formula_s",
                 "difference_percent", "experiment_s", "sd_s", "deviation_percent")


def write_table(path: str | Path, points: list[TravelTime], fitted: list[TravelTime] | None = None
                ) -> None:
    """The points as CSV (empty cells where there is no measurement); with tracked repeats a
    column ``repeats`` (videos averaged); with a fit, the fitted model's times in a last
    column ``fitted_s``."""
    path = Path(path)
    columns = TABLE_COLUMNS + (("repeats",) if any(p.repeats is not None for p in points)
                               else ())
    rows = [columns + (("fitted_s",) if fitted is not None else ())]
    again = {(p.field_mT, p.gradient_mT_per_m): p.simulated_s for p in fitted or ()}
    for p in points:
        d = p.to_dict()
        row = ["" if d[c] is None else f"{d[c]:.6g}" for c in columns]
        if fitted is not None:
            t = again.get((p.field_mT, p.gradient_mT_per_m))
            row.append("" if t is None else f"{t:.6g}")
        rows.append(row)
    buf = io.StringIO(newline="")
    csv.writer(buf).writerows(rows)
    write_atomic(path, buf.getvalue(), f"--table {path}")


# The most values one --fields or --gradients range gives, and the most points (fields times
# gradients) one run simulates: each point is an engine run of up to --duration seconds.
MAX_VALUES = 1000
MAX_POINTS = 10_000


def parse_values(text: str, what: str, lo: float, hi: float) -> tuple[float, ...]:
    """'2,3' or 'lo:hi:step' (inclusive) into numbers within (lo, hi]; a range gives at most
    MAX_VALUES (a finer one is refused before it is built)."""
    def refuse(shown: str) -> ParameterError:
        return ParameterError(f"--{what} {text!r} gives {shown}; allowed: values > {lo:g} and "
                              f"<= {hi:g}")

    try:
        if ":" in text:
            a, b, step = (float(x) for x in text.split(":"))
            if not step > 0 or b < a:
                raise ValueError
        else:
            values = tuple(float(x) for x in text.split(","))  # an empty item is refused
    except ValueError:
        raise ParameterError(f"--{what} {text!r} is not a list a,b,c nor a range lo:hi:step "
                             "with step > 0") from None
    if ":" in text:
        bad = [v for v in (a, b) if not (math.isfinite(v) and lo < v <= hi)]
        if bad:
            raise refuse(f"{bad[0]:g}")
        count = (b - a) / step + 1
        if count > MAX_VALUES:
            shown = f"{count:,.0f}" if count < 1e15 else f"{count:.3g}"
            raise ParameterError(f"--{what} {text!r} gives {shown} values; allowed: at "
                                 f"most {MAX_VALUES:,} in a range (a coarser step)")
        n = int(math.floor((b - a) / step + 1e-9)) + 1
        values = tuple(float(f"{a + i * step:.12g}") for i in range(n))
    bad = [v for v in values if not (math.isfinite(v) and lo < v <= hi)]
    if not values or bad:
        raise refuse(f"{bad[0]:g}" if bad else "nothing")
    return tuple(sorted(set(values)))
