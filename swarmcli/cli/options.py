"""Pieces every command module of the CLI shares: error reporting and parameter options."""

from __future__ import annotations

import functools
import inspect
import os
import sys
import time
from pathlib import Path
from typing import Annotated, Any

import typer

from swarmcli.errors import EXIT_INTERRUPTED, ParameterError, SwarmError

STATE = {"debug": False}

PHYSICS = "Physics"
TRIAL = "Trial"


def reports_errors(command):
    """Print a SwarmError as one line on stderr and exit with its code (traceback: --debug)."""

    @functools.wraps(command)
    def wrapper(*args, **kwargs):
        try:
            check_text(command, kwargs)
            return command(*args, **kwargs)
        except SwarmError as e:
            if STATE["debug"]:
                raise
            typer.echo(f"swarm: error: {e}", err=True)
            raise typer.Exit(e.exit_code) from None
        except KeyboardInterrupt:
            typer.echo("swarm: interrupted", err=True)
            raise typer.Exit(EXIT_INTERRUPTED) from None

    return wrapper


def _has_surrogates(text: str) -> bool:
    """Holds a lone surrogate: bytes that are not UTF-8, as Python decodes an argument."""
    try:
        text.encode("utf-8")
    except UnicodeEncodeError:
        return True
    return False


def _option_name(command, name: str) -> str:
    """How the command line spells the parameter ``name`` of ``command`` (--participant)."""
    try:
        param = inspect.signature(command, eval_str=True).parameters[name]
    except (KeyError, NameError, TypeError, ValueError):
        return "--" + name.replace("_", "-")
    for info in getattr(param.annotation, "__metadata__", ()):
        decls = [d for d in getattr(info, "param_decls", None) or () if d.startswith("--")]
        if decls:
            return decls[0].split("/")[0]
        if isinstance(info, typer.models.ArgumentInfo):
            return info.metavar or name.upper()
    return "--" + name.replace("_", "-")


def check_text(command, values: dict[str, Any]) -> None:
    """Every text argument (str, or a list of them) is UTF-8: one that holds bytes that are
    not (a lone surrogate, e.g. from $'\\xff') is refused here, naming its option, before
    it reaches a log (HDF5 stores UTF-8) or a message. Paths (pathlib) may hold any bytes."""
    for name, value in values.items():
        texts = value if isinstance(value, list | tuple) else (value,)
        bad = next((t for t in texts if isinstance(t, str) and _has_surrogates(t)), None)
        if bad is not None:
            shown = os.fsencode(bad) if len(bad) <= 60 else os.fsencode(bad[:60]) + b"..."
            raise ParameterError(f"{_option_name(command, name)} {shown!r} is not UTF-8 text; "
                                 "allowed: text in UTF-8 (letters, digits, any Unicode)")


def _default(key: str) -> str:
    from swarmcli.core.model.params import SPEC_BY_KEY, Params

    spec = SPEC_BY_KEY[key]
    value = Params().to_user()[key]
    unit = f" {spec.unit}" if spec.unit else ""
    return f"{spec.help} [default: {value:g}{unit}]"


def param_option(key: str, panel: str = TRIAL, **kw: Any):
    return typer.Option(f"--{key}", help=_default(key), rich_help_panel=panel,
                        show_default=False, **kw)




FLOW_MODEL_OPTION = typer.Option(
    "--flow-model", help="navier-stokes | stokes (FEM solve, cached) | poiseuille | uniform | "
    "zero (analytic) [default: navier-stokes]", rich_help_panel=PHYSICS, show_default=False)
FLOW_FIELD_OPTION = typer.Option(
    "--flow-field", help="use this flow-field file (from swarm flow solve/import/export) "
    "instead of a solve; its network unless --network is given", rich_help_panel=PHYSICS,
    show_default=False)
NO_CACHE_OPTION = typer.Option(
    "--no-cache", help="solve the flow again; neither read nor write the flow cache",
    rich_help_panel=PHYSICS)


LOG_SAMPLE_OPTION = typer.Option(
    "--log-sample", help="large swarms: chains whose positions the log keeps (a fixed random "
    "sample; every chain's exits, counts and density are kept)", rich_help_panel="Session log")
LOG_THRESHOLD_OPTION = typer.Option(
    "--log-threshold", help="log a sample of the positions above this many chains",
    rich_help_panel="Session log")
LOG_FULL_OPTION = typer.Option(
    "--log-full", help="Keep every chain's positions in the log, however many.",
    rich_help_panel="Session log")


def check_log_scale(sample: int, threshold: int) -> None:
    """The large-swarm log options (schemas/log-v1.md, Large swarms), checked."""
    from swarmcli.errors import ParameterError

    if sample < 1:
        raise ParameterError(f"--log-sample {sample}; allowed: a number of chains >= 1")
    if threshold < 0:
        raise ParameterError(f"--log-threshold {threshold}; allowed: a number of chains >= 0")


# The trial options of swarm steer, shared by every command that runs trials (steer, sweep,
# warmup, sensitivity): one definition each, added to a command by with_trial_options;
# ``trial_options`` collects their values for ``settings.resolve``.
Network = Annotated[str | None, typer.Option(
    "--network", help="tree5, straight, y or a network file (JSON) [default: tree5]",
    rich_help_panel=TRIAL, show_default=False)]
Goal = Annotated[str | None, typer.Option(
    "--goal", help="goal outlet [default: the network's]", rich_help_panel=TRIAL,
    show_default=False)]
Start = Annotated[str | None, typer.Option(
    "--start", help="start configuration or region of the network, e.g. clump, split "
    "[default: clump]", rich_help_panel=TRIAL, show_default=False)]
StartFrom = Annotated[str | None, typer.Option(
    "--start-from", help="seed the chains from an experiment log (swarm track) at video time "
    "T s: EXP.h5[@T] [default T: the log's start_s]; the tracked mask's pixels, or the "
    "centroid and spread ellipse without masks, in the network's lumen (instead of --start)",
    rich_help_panel=TRIAL, show_default=False, metavar="EXP.h5[@T]")]
Particles = Annotated[int | None, param_option("particles")]
Flow = Annotated[float | None, param_option("flow")]
Field = Annotated[float | None, param_option("field")]
GradientLimit = Annotated[float | None, param_option("gradient-limit")]
Duration = Annotated[float | None, param_option("duration")]
Friction = Annotated[float | None, param_option("friction")]
FlowModel = Annotated[str | None, FLOW_MODEL_OPTION]
ParticleDiameter = Annotated[float | None, param_option("particle-diameter", PHYSICS)]
ParticleDensity = Annotated[float | None, param_option("particle-density", PHYSICS)]
ChainLength = Annotated[int | None, param_option("chain-length", PHYSICS)]
Viscosity = Annotated[float | None, param_option("viscosity", PHYSICS)]
FluidDensity = Annotated[float | None, param_option("fluid-density", PHYSICS)]
Magnetization = Annotated[float | None, typer.Option(
    "--magnetization", help="override M_m (emu/g) [default: eq. 5 from the field]",
    rich_help_panel=PHYSICS, show_default=False)]
DragDiameter = Annotated[str | None, typer.Option(
    "--drag-diameter", help="particle (eq. 6 as written) | equivalent (D_eq) "
    "[default: particle]", rich_help_panel=PHYSICS, show_default=False)]
Mobility = Annotated[str | None, typer.Option(
    "--mobility", help="force and drag of a chain: paper (eqs. 2-6) | paper-volume | sphere | "
    "rod | aggregate (README, Physics options) [default: paper]", rich_help_panel=PHYSICS,
    show_default=False)]
MagnetizationLaw = Annotated[str | None, typer.Option(
    "--magnetization-law", help="M_m against B: eq5 (the paper) | frohlich-kennelly | langevin "
    "(saturating at --saturation, meeting eq. 5 at 3 mT) [default: eq5]",
    rich_help_panel=PHYSICS, show_default=False)]
Saturation = Annotated[float | None, param_option("saturation", PHYSICS)]
FloorFriction = Annotated[float | None, param_option("floor-friction", PHYSICS)]
AggregateDiameter = Annotated[float | None, param_option("aggregate-diameter", PHYSICS)]
AggregateFraction = Annotated[float | None, param_option("aggregate-fraction", PHYSICS)]
FieldAngle = Annotated[float | None, typer.Option(
    "--field-angle", help="direction of B in the plane, deg from +x: the axis of a chain of "
    "--mobility rod [default: along the gradient]", rich_help_panel=PHYSICS,
    show_default=False)]
ChainTable = Annotated[Path | None, typer.Option(
    "--chain-table", help="n against B: a CSV file of rows B_mT,n (linear between them, "
    "constant beyond) [default: --chain-length at every field]", rich_help_panel=PHYSICS,
    show_default=False, metavar="FILE.csv")]
Brownian = Annotated[bool | None, typer.Option(
    "--brownian/--no-brownian", help="Brownian motion of the chains at --temperature, from "
    "the --mobility's drag (README, Physics options) [default: off]",
    rich_help_panel=PHYSICS, show_default=False)]
Temperature = Annotated[float | None, param_option("temperature", PHYSICS)]
Pulse = Annotated[str | None, typer.Option(
    "--pulse", help="pulsatile inflow FREQ_HZ:AMPLITUDE, e.g. 1.2:0.5: the inlet speed "
    "v_f (1 + A sin 2 pi f t) [default: steady]", rich_help_panel=PHYSICS, show_default=False,
    metavar="F:A")]
Dt = Annotated[float | None, param_option("dt", PHYSICS)]
MinorSteps = Annotated[int | None, param_option("minor-steps", PHYSICS)]
GridSpacing = Annotated[float | None, param_option("grid-spacing", PHYSICS)]
MeshSize = Annotated[float | None, param_option("mesh-size", PHYSICS)]
FlowFieldPath = Annotated[Path | None, FLOW_FIELD_OPTION]
# the commands that run trials declare these two themselves (they read them by name)
Config = Annotated[Path | None, typer.Option(
    "--config", help="TOML file with the keys of swarm steer's options (options win)",
    show_default=False)]
Backend = Annotated[str, typer.Option(
    "--backend", help="where the minor loop runs: cpu | cuda (an NVIDIA GPU; pip install "
    "'swarmcli[gpu]')", rich_help_panel=PHYSICS)]

RIG = "Rig (steering through coils)"
RigSpec = Annotated[str | None, typer.Option(
    "--rig", help="steer through a rig's coils: a calibration (a folder of field maps, an MPEM "
    ".yaml, a swarm rig .toml) or minimag-maps | minimag-mpem | ideal [default: ideal, the "
    "paper's one field and gradient]", rich_help_panel=RIG, show_default=False)]
MaxCurrent = Annotated[float | None, typer.Option(
    "--max-current", help="each coil's amplifier limit, A [default: 10]", rich_help_panel=RIG,
    show_default=False)]
CoilTau = Annotated[float | None, typer.Option(
    "--coil-tau", help="the coils' first-order lag, s [default: 0, none]", rich_help_panel=RIG,
    show_default=False)]
RigTarget = Annotated[str | None, typer.Option(
    "--rig-target", help="where each request is met: centre (of the workspace) | swarm (its "
    "centroid, as closed-loop systems do) [default: centre]", rich_help_panel=RIG,
    show_default=False)]
AllowExtrapolation = Annotated[bool, typer.Option(
    "--allow-extrapolation", help="let a network leave the calibrated volume of a multipole "
    "model (MPEM), which extrapolates; field maps never do", rich_help_panel=RIG)]

Actuator = Annotated[str | None, typer.Option(
    "--actuator", help="send each major step's coil currents to a real rig: tcp:HOST:PORT | "
    "log:FILE | null | a plugin's NAME[:ARGS]; zero currents last on every way out (needs "
    "--rig)", rich_help_panel=RIG, show_default=False)]

TRIAL_OPTIONS: dict[str, Any] = {
    "network": Network, "goal": Goal, "start": Start, "particles": Particles, "flow": Flow,
    "field": Field, "gradient_limit": GradientLimit, "duration": Duration,
    "friction": Friction, "flow_model": FlowModel, "particle_diameter": ParticleDiameter,
    "particle_density": ParticleDensity, "chain_length": ChainLength, "viscosity": Viscosity,
    "fluid_density": FluidDensity, "magnetization": Magnetization,
    "drag_diameter": DragDiameter, "dt": Dt, "minor_steps": MinorSteps,
    "grid_spacing": GridSpacing, "mesh_size": MeshSize, "flow_field": FlowFieldPath}


# The physics options (README, Physics options): added to a command by with_physics_options.
PHYSICS_OPTIONS: dict[str, Any] = {
    "mobility": Mobility, "magnetization_law": MagnetizationLaw, "saturation": Saturation,
    "floor_friction": FloorFriction, "aggregate_diameter": AggregateDiameter,
    "aggregate_fraction": AggregateFraction, "field_angle": FieldAngle,
    "chain_table": ChainTable, "brownian": Brownian, "temperature": Temperature,
    "pulse": Pulse}


def _with_options(command, options: dict[str, Any], keyword: str):
    """The command with ``options`` (name -> Annotated type; default None) among its
    parameters, where its parameter ``keyword`` stands (so in --help's order); it gets their
    values as that keyword (name -> value, None: not given)."""
    own = inspect.signature(command, eval_str=True)
    params = list(own.parameters.values())
    at = [p.name for p in params].index(keyword)
    added = [inspect.Parameter(name, params[at].kind, default=None, annotation=annotation)
             for name, annotation in options.items()]
    params[at:at + 1] = added

    @functools.wraps(command)
    def wrapper(*args, **kwargs):
        values = {name: kwargs.pop(name, None) for name in options}
        return command(*args, **{keyword: values}, **kwargs)

    wrapper.__signature__ = own.replace(parameters=params)  # type: ignore[attr-defined]
    wrapper.__annotations__ = {p.name: p.annotation for p in params}
    return wrapper


def with_physics_options(command):
    """The command with the physics options (PHYSICS_OPTIONS) in the place of its parameter
    ``physics``, which gets their values (name -> value, None: not given) for
    ``trial_options`` to take from its ``locals()``."""
    return _with_options(command, PHYSICS_OPTIONS, "physics")


def with_trial_options(*names: str):
    """A decorator: the command with the trial options (TRIAL_OPTIONS; only ``names`` where
    given) in the place of its parameter ``trial_values``, which gets their values (name ->
    value, None: not given) for ``trial_options`` to take from its ``locals()``."""
    chosen = {name: TRIAL_OPTIONS[name] for name in names or TRIAL_OPTIONS}
    return lambda command: _with_options(command, chosen, "trial_values")


def trial_options(values: dict[str, Any]) -> dict[str, Any]:
    """The trial options among a command's arguments (``locals()``, with its
    ``trial_values`` and ``physics``), as ``resolve`` takes them (None: not given; a trial
    option the command lacks is not given)."""
    out: dict[str, Any] = dict.fromkeys(TRIAL_OPTIONS)
    out.update(values.get("trial_values") or {})
    out.update(values.get("physics") or {})
    for key in ("flow_field", "chain_table"):
        if out.get(key) is not None:
            out[key] = str(out[key])
    if out.get("brownian") is not None:
        out["brownian"] = "on" if out["brownian"] else "off"
    pulse = out.pop("pulse", None)
    if pulse is not None:
        out["pulse_frequency"], out["pulse_amplitude"] = parse_pulse(pulse)
    return out


def parse_pulse(text: str) -> tuple[float, float]:
    """--pulse FREQ_HZ:AMPLITUDE as (f, A); ParameterError (one line) naming the value."""
    parts = str(text).split(":")
    try:
        if len(parts) != 2:
            raise ValueError
        return float(parts[0]), float(parts[1])
    except ValueError:
        raise ParameterError(f"--pulse {text!r} is not FREQ_HZ:AMPLITUDE; allowed: two numbers "
                             "such as 1.2:0.5 (0 < f <= 50 Hz, 0 <= A <= 1)") from None


def warn(message: str) -> None:
    typer.echo(f"swarm: warning: {message}", err=True)


def solve_progress(always: bool = False):
    """Progress lines of a flow solve on stderr, each with the seconds since the start.

    Shown on a terminal (or always); a solve that comes from the cache says nothing more.
    """
    if not (always or sys.stderr.isatty()):
        return None
    t0 = time.perf_counter()

    def say(message: str) -> None:
        typer.echo(f"flow: {time.perf_counter() - t0:6.2f} s  {message}", err=True)

    return say
