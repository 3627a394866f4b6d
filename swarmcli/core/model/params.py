"""Physical and numerical parameters of the model (paper Table 1, eqs. 3-5), validated once.

Inside ``swarmcli.core`` every quantity is SI. Users speak the paper's units (mT, mT/m, nm, ms,
um); the table ``SPECS`` says, for each parameter, its user-facing key (the CLI option and config
key), its unit, the factor to SI and the allowed range, so that conversion and error messages use
the same source of truth.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import Any

from swarmcli.errors import ParameterError

MU0 = 4e-7 * math.pi  # N/A^2, vacuum permeability (Table 1); grad B = mu0 grad H, see design.md 3
MAX_GRADIENT_T_PER_M = 1.0  # 1000 mT/m: the largest gradient the paper's simulator allows
MAX_MAJOR_STEPS = 10_000_000  # a trial of more major steps is a mistake, not an experiment


@dataclass(frozen=True)
class ParamSpec:
    """How one parameter is named, converted and bounded at the user-facing edge."""

    key: str  # CLI option without dashes, also the config-file key
    attr: str  # attribute of Params (SI)
    unit: str  # unit the user writes
    to_si: float  # SI value = user value * to_si
    lo: float
    hi: float
    lo_open: bool = False  # True: lo itself is not allowed
    integer: bool = False
    help: str = ""

    def allowed(self) -> str:
        lo_op = "<" if self.lo_open else "<="
        unit = f" {self.unit}" if self.unit else ""
        return f"{_fmt(self.lo)} {lo_op} {self.key} <= {_fmt(self.hi)}{unit}"


def _fmt(x: float) -> str:
    if isinstance(x, int) or (float(x).is_integer() and abs(x) < 1e15):
        return str(int(x))
    return f"{x:g}"


SPECS: tuple[ParamSpec, ...] = (
    ParamSpec("field", "field_T", "mT", 1e-3, 0.0, 100.0, lo_open=True,
              help="magnetic field B (Table 1: 3 mT); sets the magnetization by eq. 5"),
    ParamSpec("gradient-limit", "gradient_limit_T_per_m", "mT/m", 1e-3, 0.0,
              MAX_GRADIENT_T_PER_M * 1e3,
              lo_open=True, help="largest gradient an input may command (Table 3: 500 mT/m)"),
    ParamSpec("flow", "flow_m_per_s", "m/s", 1.0, 0.0, 0.2,
              help="inlet centre-line flow speed (Table 1: 0.005 m/s)"),
    ParamSpec("particles", "particles", "", 1, 1, 100_000_000, integer=True,
              help="number of particle chains N (Table 1: 500)"),
    ParamSpec("duration", "duration_s", "s", 1.0, 0.0, 86_400.0, lo_open=True,
              help="trial time limit; particles still inside then count as 'in network'"),
    ParamSpec("friction", "friction", "", 1.0, 0.0, 10.0,
              help="Coulomb wall friction coefficient (nominal 0.3: colloids on silica)"),
    ParamSpec("particle-diameter", "particle_diameter_m", "nm", 1e-9, 0.0, 10_000.0,
              lo_open=True, help="particle diameter d (Table 1: 75 nm)"),
    ParamSpec("particle-density", "particle_density_kg_m3", "kg/m^3", 1.0, 0.0, 25_000.0,
              lo_open=True, help="particle density rho (Table 1: 4800 kg/m^3)"),
    ParamSpec("chain-length", "chain_length", "particles", 1, 1, 10_000_000, integer=True,
              help="particles per chain n (Table 1: 12000)"),
    ParamSpec("viscosity", "viscosity_Pa_s", "Pa*s", 1.0, 0.0, 10.0, lo_open=True,
              help="fluid dynamic viscosity eta (Table 1: 0.001 Pa*s)"),
    ParamSpec("fluid-density", "fluid_density_kg_m3", "kg/m^3", 1.0, 0.0, 25_000.0,
              lo_open=True, help="fluid density (water at 293.15 K: 998 kg/m^3)"),
    ParamSpec("magnetization", "magnetization_A_m2_per_kg", "emu/g", 1.0, 0.0, 500.0,
              lo_open=True, help="override M_m; default: eq. 5 from the field"),
    ParamSpec("dt", "dt_s", "ms", 1e-3, 0.01, 50.0,
              help="minor-loop time step (paper: 2 ms)"),
    ParamSpec("minor-steps", "minor_steps", "", 1, 1, 1000, integer=True,
              help="minor steps per major step (paper: 25)"),
    ParamSpec("grid-spacing", "grid_spacing_m", "um", 1e-6, 2.0, 100.0,
              help="spacing of the simulation grid"),
    ParamSpec("mesh-size", "mesh_size_m", "mm", 1e-3, 0.0, 100.0, lo_open=True,
              help="largest triangle edge of the FEM mesh of the flow solve, in vessels 1 mm "
                   "wide or wider (narrower ones: in proportion to their width)"),
    ParamSpec("seed", "seed", "", 1, 0, 2**63 - 1, integer=True,
              help="seed of the start positions"),
    # physics options (README, Physics options); their defaults are the paper's model
    ParamSpec("floor-friction", "floor_friction", "", 1.0, 0.0, 10.0,
              help="Coulomb friction of chains settled on the channel floor against their "
                   "submerged weight (0: none, the paper)"),
    ParamSpec("aggregate-diameter", "aggregate_diameter_m", "um", 1e-6, 0.0, 1000.0,
              lo_open=True, help="diameter of a cluster for --mobility aggregate"),
    ParamSpec("aggregate-fraction", "aggregate_fraction", "", 1.0, 0.0, 1.0, lo_open=True,
              help="magnetic volume fraction of a cluster for --mobility aggregate"),
    ParamSpec("field-angle", "field_angle_deg", "deg", 1.0, -360.0, 360.0,
              help="direction of B in the plane (the rod's axis) for --mobility rod"),
    ParamSpec("saturation", "saturation_A_m2_per_kg", "emu/g", 1.0, 0.0, 500.0, lo_open=True,
              help="saturation magnetization Ms of --magnetization-law (bulk magnetite: 92)"),
    ParamSpec("temperature", "temperature_K", "K", 1.0, 0.0, 1000.0, lo_open=True,
              help="temperature of the Brownian motion of --brownian (293.15 K: the water "
                   "whose viscosity and density are the defaults)"),
    ParamSpec("pulse-frequency", "pulse_frequency_Hz", "Hz", 1.0, 0.0, 50.0,
              help="frequency f of a pulsatile inflow v_f (1 + A sin 2 pi f t) (1.2 Hz: a "
                   "resting heart)"),
    ParamSpec("pulse-amplitude", "pulse_amplitude", "", 1.0, 0.0, 1.0,
              help="amplitude A of a pulsatile inflow v_f (1 + A sin 2 pi f t) (0: steady)"),
)
SPEC_BY_KEY = {s.key: s for s in SPECS}
SPEC_BY_ATTR = {s.attr: s for s in SPECS}
DRAG_DIAMETERS = ("particle", "equivalent")
# How a chain's magnetic force and drag are modelled (README, Physics options)
MOBILITIES = ("paper", "paper-volume", "sphere", "rod", "aggregate")
MAGNETIZATION_LAWS = ("eq5", "frohlich-kennelly", "langevin")
SWITCHES = ("off", "on")
# the parameters that are words: user key -> (Params attribute, allowed values)
TEXT_PARAMS = {"drag-diameter": ("drag_diameter", DRAG_DIAMETERS),
               "mobility": ("mobility", MOBILITIES),
               "magnetization-law": ("magnetization_law", MAGNETIZATION_LAWS),
               "brownian": ("brownian", SWITCHES)}
TEXT_ATTRS = tuple(attr for attr, _ in TEXT_PARAMS.values())
# the physics options (README, Physics options), by user key
PHYSICS_KEYS = ("mobility", "magnetization-law", "saturation", "floor-friction",
                "aggregate-diameter", "aggregate-fraction", "field-angle", "chain-table",
                "brownian", "temperature", "pulse-frequency", "pulse-amplitude")
# parameters whose default is None (no value: see their help)
OPTIONAL_ATTRS = ("magnetization_A_m2_per_kg", "field_angle_deg")
GRAVITY_M_S2 = 9.80665
BOLTZMANN_J_PER_K = 1.380649e-23  # exact (SI 2019)
ANCHOR_FIELD_T = 3e-3  # Table 1's field, where the saturating laws meet eq. 5
ROD_MIN_CHAIN = 10  # Broersma's long-rod drag needs ln(2 n) well above its end corrections


@dataclass(frozen=True)
class Params:
    """Every parameter of one trial, in SI. Construct with keywords; validated on creation."""

    field_T: float = 3e-3
    gradient_limit_T_per_m: float = 0.5
    flow_m_per_s: float = 0.005
    particles: int = 500
    duration_s: float = 60.0
    # Default 0.3: the paper applies wall friction but gives no value; 0.3 is the sliding
    # friction measured for colloidal spheres on silica (README, The model).
    friction: float = 0.3
    particle_diameter_m: float = 75e-9
    particle_density_kg_m3: float = 4800.0
    chain_length: int = 12_000
    viscosity_Pa_s: float = 1e-3
    fluid_density_kg_m3: float = 998.0
    magnetization_A_m2_per_kg: float | None = None  # None: eq. 5 from field_T
    dt_s: float = 2e-3
    minor_steps: int = 25
    grid_spacing_m: float = 20e-6
    mesh_size_m: float = 1e-4  # see fem.DEFAULT_MESH_SIZE_M
    seed: int = 0
    drag_diameter: str = "particle"  # eq. 6 uses d; "equivalent" uses D_eq instead
    mobility: str = "paper"  # MOBILITIES
    magnetization_law: str = "eq5"  # MAGNETIZATION_LAWS
    floor_friction: float = 0.0
    aggregate_diameter_m: float = 10e-6
    aggregate_fraction: float = 0.3
    field_angle_deg: float | None = None  # None: B along the gradient
    saturation_A_m2_per_kg: float = 92.0  # bulk magnetite (README, Physics options)
    # n against B: ((B mT, n), ...) ascending in B, linear between, constant beyond; () none
    chain_table: tuple[tuple[float, float], ...] = ()
    brownian: str = "off"  # "on": Brownian motion at temperature_K (engine.brownian_kicks)
    temperature_K: float = 293.15
    pulse_frequency_Hz: float = 1.2  # inlet speed v_f (1 + A sin 2 pi f t) (engine.Pulse);
    pulse_amplitude: float = 0.0  # A = 0: a steady inflow, the paper's
    derived: DerivedQuantities = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        for f in fields(self):
            if f.name in ("derived", "chain_table") or f.name in TEXT_ATTRS:
                continue
            value = getattr(self, f.name)
            if f.name in OPTIONAL_ATTRS and value is None:
                continue
            spec = SPEC_BY_ATTR[f.name]
            object.__setattr__(self, f.name, _validated(spec, value, si=True))
        steps = self.duration_s / (self.dt_s * self.minor_steps)
        if steps > MAX_MAJOR_STEPS:
            raise ParameterError(
                f"duration = {self.duration_s:g} s at dt = {self.dt_s * 1e3:g} ms x minor-steps = "
                f"{self.minor_steps} is {steps:.3g} major steps; allowed: at most "
                f"{MAX_MAJOR_STEPS:.0e} (shorten the trial or lengthen dt)"
            )
        for key, (attr, allowed) in TEXT_PARAMS.items():
            if getattr(self, attr) not in allowed:
                raise ParameterError(f"{key} = {getattr(self, attr)!r} is not allowed; "
                                     f"allowed: {', '.join(allowed)}")
        if self.drag_diameter != "particle" and self.mobility not in ("paper", "paper-volume"):
            raise ParameterError(f"drag-diameter = {self.drag_diameter!r} applies to --mobility "
                                 f"paper and paper-volume only, not {self.mobility!r}")
        object.__setattr__(self, "chain_table", check_chain_table(self.chain_table))
        if self.pulse_amplitude > 0.0 and self.pulse_frequency_Hz == 0.0:
            raise ParameterError(f"pulse-amplitude = {_clean(self.pulse_amplitude):g} with "
                                 "pulse-frequency = 0 Hz; allowed: a frequency above 0 Hz with "
                                 "an amplitude above 0 (--pulse FREQ_HZ:AMPLITUDE)")
        if self.mobility == "rod" and self.chain_length_at_field < ROD_MIN_CHAIN:
            raise ParameterError(f"chain-length = {self.chain_length_at_field:g} for --mobility "
                                 f"rod; allowed: at least {ROD_MIN_CHAIN} (a slender rod)")
        if self.magnetization_law != "eq5":
            anchor = magnetization_eq5(ANCHOR_FIELD_T)
            if self.saturation_A_m2_per_kg <= anchor:
                raise ParameterError(
                    f"saturation = {_clean(self.saturation_A_m2_per_kg):g} emu/g; allowed: "
                    f"above {anchor:.4g} emu/g, eq. 5 at 3 mT, where the law meets it")
        object.__setattr__(self, "derived", DerivedQuantities.of(self))

    @property
    def chain_length_at_field(self) -> float:
        """n at this field: the chain table's (linear in B between its rows, its first or
        last n beyond them), or chain-length without one."""
        return chain_length_at(self.chain_table, self.field_T * 1e3, self.chain_length)

    @property
    def major_period_s(self) -> float:
        """Simulated time of one major step (25 x 2 ms = 50 ms by default)."""
        return self.dt_s * self.minor_steps

    @classmethod
    def from_user(cls, values: dict[str, Any]) -> Params:
        """Build from user-facing keys and units (``{"field": 3, "gradient-limit": 500}``)."""
        kwargs: dict[str, Any] = {}
        for key, value in values.items():
            if key in TEXT_PARAMS:
                kwargs[TEXT_PARAMS[key][0]] = value
                continue
            if key == "chain-table":
                kwargs["chain_table"] = () if value is None else value
                continue
            spec = SPEC_BY_KEY.get(key)
            if spec is None:
                allowed = ", ".join(sorted([*SPEC_BY_KEY, *TEXT_PARAMS, "chain-table"]))
                raise ParameterError(f"unknown parameter {key!r}; known: {allowed}")
            user = _validated(spec, value, si=False)
            kwargs[spec.attr] = user if spec.integer else to_si(float(user), spec.to_si)
        return cls(**kwargs)

    def to_user(self) -> dict[str, Any]:
        """Every parameter under its user-facing key and in the user's units."""
        out: dict[str, Any] = {}
        for spec in SPECS:
            value = getattr(self, spec.attr)
            if value is None:
                out[spec.key] = None
            elif spec.integer:
                out[spec.key] = int(value)
            else:
                out[spec.key] = _clean(value / spec.to_si)
        for key, (attr, _) in TEXT_PARAMS.items():
            out[key] = getattr(self, attr)
        out["chain-table"] = [list(row) for row in self.chain_table] or None
        return out


def physics_changes(p: Params) -> dict[str, Any]:
    """The physics options (PHYSICS_KEYS) of p that differ from the paper's model, in user
    keys and units; the options that only matter with another (temperature without
    brownian, a rod's field-angle, an aggregate's size) only with it."""
    mine, paper = p.to_user(), Params().to_user()
    out = {k: mine[k] for k in PHYSICS_KEYS
           if mine[k] != paper[k] or (k == "pulse-frequency" and p.pulse_amplitude > 0)}
    needs = {"temperature": p.brownian == "on", "field-angle": p.mobility == "rod",
             "aggregate-diameter": p.mobility == "aggregate",
             "aggregate-fraction": p.mobility == "aggregate",
             "saturation": p.magnetization_law != "eq5",
             "pulse-frequency": p.pulse_amplitude > 0}
    return {k: v for k, v in out.items() if needs.get(k, True)}


def to_si(user: float, factor: float) -> float:
    """user * factor, correctly rounded where the factor is 1 / 10^k (mT, um, nm, ...): 20 um
    gives 2e-05 exactly, as the literal does (20 * 1e-6 gives 1.9999999999999998e-05, another
    grid), so a parameter given in user units, or read back from a log, equals its default."""
    inverse = round(1.0 / factor)
    if inverse > 1 and abs(1.0 / factor - inverse) <= 1e-9 * inverse:
        return user / inverse
    return user * factor


def _clean(x: float) -> float:
    """Undo binary noise of unit conversion (0.003 / 1e-3 -> 3.0), to 12 significant digits."""
    return float(f"{x:.12g}")


def _validated(spec: ParamSpec, value: Any, si: bool) -> Any:
    """Return value as int or float if it is finite and inside spec's range, else raise.

    ``si`` says whether value is in SI (Params fields) or in the user's units (from_user); the
    range is checked, and the message written, in the user's units either way.
    """
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ParameterError(
            f"{spec.key} = {value!r} is not a number; allowed: {spec.allowed()}"
        )
    if spec.integer:
        if isinstance(value, float) and not (math.isfinite(value) and value.is_integer()):
            raise ParameterError(
                f"{spec.key} = {value!r} is not a whole number; allowed: {spec.allowed()}"
            )
        value = int(value)
    elif not math.isfinite(value):
        raise ParameterError(f"{spec.key} = {value!r} is not finite; allowed: {spec.allowed()}")
    user = value / spec.to_si if (si and not spec.integer) else value
    lo_ok = user > spec.lo if spec.lo_open else user >= spec.lo
    # A relative slack of 1e-12 keeps SI round trips (0.2 m/s, 1000 mT/m) inside the range.
    hi_ok = user <= spec.hi if spec.integer else user <= spec.hi * (1 + 1e-12)
    if not (lo_ok and hi_ok):
        shown = str(int(user)) if spec.integer else f"{_clean(user):g}"
        unit = f" {spec.unit}" if spec.unit else ""
        raise ParameterError(
            f"{spec.key} = {shown}{unit} is out of range; allowed: {spec.allowed()}"
        )
    return value


@dataclass(frozen=True)
class DerivedQuantities:
    """Quantities that follow from Params by the paper's equations (SI), or by the physics
    options (README, Physics options): the force on a chain per unit gradient and its drag."""

    equivalent_diameter_m: float  # eq. 3: D_eq = d (3 n)^(1/3)
    equivalent_volume_m3: float  # eq. 4: V_eq = 4/3 pi (D_eq / 2)^3
    magnetization_A_m2_per_kg: float  # eq. 5: M_m = 1 + 19 (10 B[mT])^0.16, the law or override
    drag_coefficient_N_s_per_m: float  # eq. 6: 3 pi eta d (or D_eq); a rod's: along its axis
    force_per_gradient_N_per_T_per_m: float  # eq. 2: V M_m rho, times grad B in T/m
    drift_per_gradient_m_per_s_per_T_per_m: float  # magnetic drift speed per unit gradient
    # the chain's magnetic volume (V_eq for the paper), and the drag across a rod's axis
    volume_m3: float = 0.0
    drag_across_N_s_per_m: float = 0.0
    floor_force_N: float = 0.0  # floor friction x submerged weight: the force it takes to slide
    axis: tuple[float, float] | None = None  # a rod's axis when B has a fixed direction
    # Brownian motion (--brownian; 0: off): Stokes-Einstein k T / drag, along and across a
    # rod's axis (the same for the other models)
    diffusivity_m2_per_s: float = 0.0
    diffusivity_across_m2_per_s: float = 0.0

    @classmethod
    def of(cls, p: Params) -> DerivedQuantities:
        d_eq = p.particle_diameter_m * (3.0 * p.chain_length_at_field) ** (1.0 / 3.0)
        v_eq = 4.0 / 3.0 * math.pi * (d_eq / 2.0) ** 3
        if p.magnetization_A_m2_per_kg is not None:
            m_m = p.magnetization_A_m2_per_kg
        elif p.magnetization_law == "eq5":
            m_m = magnetization_eq5(p.field_T)
        else:
            m_m = saturating_magnetization(p.magnetization_law, p.field_T,
                                           p.saturation_A_m2_per_kg)
        volume, gamma, across = _mobility(p, d_eq, v_eq)
        # eq. 2 with mu0 grad H = grad B: no further factor of mu0 (design.md 3).
        f_per_g = volume * m_m * p.particle_density_kg_m3
        weight = (p.particle_density_kg_m3 - p.fluid_density_kg_m3) * GRAVITY_M_S2 * volume
        axis = None
        if p.mobility == "rod" and p.field_angle_deg is not None:
            a = math.radians(p.field_angle_deg)
            axis = (math.cos(a), math.sin(a))
        kt = BOLTZMANN_J_PER_K * p.temperature_K if p.brownian == "on" else 0.0
        return cls(d_eq, v_eq, m_m, gamma, f_per_g, f_per_g / gamma, volume, across,
                   p.floor_friction * max(weight, 0.0), axis, kt / gamma, kt / across)

    def drift_speed_m_per_s(self, gradient_T_per_m: float) -> float:
        """Magnetic drift speed in still fluid for a gradient magnitude (T/m); the largest
        over the gradient's directions (along a rod), without floor friction."""
        return self.drift_per_gradient_m_per_s_per_T_per_m * gradient_T_per_m

    @property
    def plain(self) -> bool:
        """The drift is the mobility times the gradient (no floor friction, no fixed axis)."""
        return self.floor_force_N == 0.0 and self.axis is None

    def drift(self, gx: float, gy: float) -> tuple[float, float]:
        """The magnetic drift (m/s) under a gradient (T/m): the mobility times the gradient,
        unless floor friction or a rod's fixed axis change it: a force no larger than
        floor_force_N moves nothing; a larger one is reduced by it, along itself (kinetic
        friction); a rod moves along and across its axis with its two drags."""
        if self.plain:
            k = self.drift_per_gradient_m_per_s_per_T_per_m
            return k * gx, k * gy
        fx = self.force_per_gradient_N_per_T_per_m * gx
        fy = self.force_per_gradient_N_per_T_per_m * gy
        if self.floor_force_N > 0.0:
            size = math.hypot(fx, fy)
            if size <= self.floor_force_N:
                return 0.0, 0.0
            fx, fy = fx * (1.0 - self.floor_force_N / size), fy * (1.0 - self.floor_force_N / size)
        if self.axis is None:
            return fx / self.drag_coefficient_N_s_per_m, fy / self.drag_coefficient_N_s_per_m
        tx, ty = self.axis
        along = fx * tx + fy * ty
        px, py = along * tx, along * ty
        return (px / self.drag_coefficient_N_s_per_m + (fx - px) / self.drag_across_N_s_per_m,
                py / self.drag_coefficient_N_s_per_m + (fy - py) / self.drag_across_N_s_per_m)

    def threshold_gradient_T_per_m(self) -> float:
        """The smallest gradient that moves a chain on the floor (0 without floor friction)."""
        return self.floor_force_N / self.force_per_gradient_N_per_T_per_m


def check_chain_table(rows: Any) -> tuple[tuple[float, float], ...]:
    """A chain table as ((B mT, n), ...): at least two rows, B rising within (0, 100] mT, n
    within 1 .. 10^7; ParameterError naming the first bad row."""
    if rows in ((), None):
        return ()
    try:
        table = tuple((float(b), float(n)) for b, n in rows)
    except (TypeError, ValueError):
        raise ParameterError(f"chain-table = {rows!r}; allowed: rows of (B mT, n)") from None
    if len(table) < 2:
        raise ParameterError(f"chain-table has {len(table)} row(s); allowed: at least 2")
    for k, (b, n) in enumerate(table):
        if not (math.isfinite(b) and 0 < b <= 100 and (k == 0 or b > table[k - 1][0])):
            raise ParameterError(f"chain-table row {k + 1}: B = {b:g} mT; allowed: rising, "
                                 "within 0 < B <= 100 mT")
        if not (math.isfinite(n) and 1 <= n <= 10_000_000):
            raise ParameterError(f"chain-table row {k + 1}: n = {n:g}; allowed: 1 <= n <= 1e7")
    return table


def chain_length_at(table: tuple[tuple[float, float], ...], field_mT: float,
                    constant: float) -> float:
    """n at a field from a chain table (``Params.chain_length_at_field``)."""
    if not table:
        return constant
    bs, ns = [b for b, _ in table], [n for _, n in table]
    if field_mT <= bs[0]:
        return ns[0]
    for (b0, n0), (b1, n1) in zip(table, table[1:], strict=False):
        if field_mT <= b1:
            return n0 + (n1 - n0) * (field_mT - b0) / (b1 - b0)
    return ns[-1]


def _mobility(p: Params, d_eq: float, v_eq: float) -> tuple[float, float, float]:
    """The chain's magnetic volume (m^3) and its drag (N s/m) along and across its axis."""
    eta, d, n = p.viscosity_Pa_s, p.particle_diameter_m, p.chain_length_at_field
    if p.mobility == "aggregate":
        dia = p.aggregate_diameter_m
        drag = 3.0 * math.pi * eta * dia
        return p.aggregate_fraction * math.pi / 6.0 * dia**3, drag, drag
    # the chain's true volume: a cylinder of diameter d and length n d (eq. 3 takes twice it)
    true_volume = math.pi / 4.0 * d**3 * n
    if p.mobility == "rod":  # Broersma (1960, 1981): slender-body drag with end corrections
        sigma = math.log(2.0 * n)
        along = 0.807 + 0.15 / sigma + 13.5 / sigma**2 - 37.0 / sigma**3 + 22.0 / sigma**4
        across = -0.193 + 0.15 / sigma + 8.1 / sigma**2 - 18.0 / sigma**3 + 9.0 / sigma**4
        length = n * d
        return (true_volume, 2.0 * math.pi * eta * length / (sigma - along),
                4.0 * math.pi * eta * length / (sigma - across))
    if p.mobility == "sphere":  # the equal-volume sphere, with its own Stokes drag
        drag = 3.0 * math.pi * eta * d * (1.5 * n) ** (1.0 / 3.0)
        return true_volume, drag, drag
    volume = v_eq if p.mobility == "paper" else true_volume
    eq_diameter = d_eq if p.mobility == "paper" else d * (1.5 * n) ** (1.0 / 3.0)
    drag = 3.0 * math.pi * eta * (d if p.drag_diameter == "particle" else eq_diameter)
    return volume, drag, drag


def saturating_magnetization(law: str, field_T: float, saturation: float) -> float:
    """M_m (emu/g) of a saturating law with saturation Ms that meets eq. 5 at 3 mT (its
    initial susceptibility set so): Frohlich-Kennelly M = Ms x / (1 + x), x proportional to B;
    Langevin M = Ms L(xi), L(xi) = coth xi - 1/xi, xi proportional to B."""
    ratio = magnetization_eq5(ANCHOR_FIELD_T) / saturation  # M / Ms at the anchor, below 1
    scale = field_T / ANCHOR_FIELD_T
    if law == "frohlich-kennelly":
        x = scale * ratio / (1.0 - ratio)
        return saturation * x / (1.0 + x)
    return saturation * _langevin(scale * _inverse_langevin(ratio))


def initial_susceptibility(law: str, saturation: float, density_kg_m3: float) -> float:
    """The law's initial volume susceptibility dM/dH at H = 0 (SI), as set by the anchor."""
    ratio = magnetization_eq5(ANCHOR_FIELD_T) / saturation
    h_anchor = ANCHOR_FIELD_T / MU0
    slope = ratio / (1.0 - ratio) if law == "frohlich-kennelly" else _inverse_langevin(ratio) / 3
    return saturation * density_kg_m3 * slope / h_anchor


def _langevin(xi: float) -> float:
    if abs(xi) < 1e-4:
        return xi / 3.0 - xi**3 / 45.0
    return 1.0 / math.tanh(xi) - 1.0 / xi


def _inverse_langevin(y: float) -> float:
    """xi with L(xi) = y, 0 < y < 1, by bisection (L rises from 0 to 1)."""
    lo, hi = 0.0, 1.0
    while _langevin(hi) < y:
        hi *= 2.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if _langevin(mid) < y:
            lo = mid
        else:
            hi = mid
        if hi - lo <= 1e-15 * hi:
            break
    return 0.5 * (lo + hi)


def magnetization_eq5(field_T: float) -> float:
    """Low-field magnetization (eq. 5) in emu/g = A m^2/kg; the paper's formula takes B in mT."""
    return 1.0 + 19.0 * (10.0 * field_T * 1e3) ** 0.16
