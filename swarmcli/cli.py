"""The ``swarm`` command line: thin commands that parse, call the library and map errors.

Only typer and the standard library are imported at the top, so that ``swarm --help`` stays
fast; each command imports what it needs when it runs.
"""

from __future__ import annotations

import functools
import json
import math
import sys
from pathlib import Path
from typing import Annotated, Any

import typer

from swarmcli import __version__
from swarmcli.errors import EXIT_BAD_INPUT, EXIT_INTERRUPTED, SwarmError

app = typer.Typer(
    name="swarm",
    help="Steer a simulated magnetic microswarm through a vascular network.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
    rich_markup_mode=None,  # help texts hold "[default: ...]", which is not markup
)
_state = {"debug": False}

PHYSICS = "Physics"
TRIAL = "Trial"


def _version(value: bool) -> None:
    if value:
        typer.echo(f"swarm {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: Annotated[bool, typer.Option("--version", callback=_version, is_eager=True,
                                          help="Print the version and exit.")] = False,
    debug: Annotated[bool, typer.Option("--debug", help="Show tracebacks of errors.")] = False,
) -> None:
    _state["debug"] = debug


def reports_errors(command):
    """Print a SwarmError as one line on stderr and exit with its code (traceback: --debug)."""

    @functools.wraps(command)
    def wrapper(*args, **kwargs):
        try:
            return command(*args, **kwargs)
        except SwarmError as e:
            if _state["debug"]:
                raise
            typer.echo(f"swarm: error: {e}", err=True)
            raise typer.Exit(e.exit_code) from None
        except KeyboardInterrupt:
            typer.echo("swarm: interrupted", err=True)
            raise typer.Exit(EXIT_INTERRUPTED) from None

    return wrapper


def _default(key: str) -> str:
    from swarmcli.core.params import SPEC_BY_KEY, Params

    spec = SPEC_BY_KEY[key]
    value = Params().to_user()[key]
    unit = f" {spec.unit}" if spec.unit else ""
    return f"{spec.help} [default: {value:g}{unit}]"


def _opt(key: str, panel: str = TRIAL, **kw: Any):
    return typer.Option(f"--{key}", help=_default(key), rich_help_panel=panel,
                        show_default=False, **kw)


@app.command(rich_help_panel="Live")
@reports_errors
def steer(
    headless: Annotated[bool, typer.Option(
        "--headless", help="Run one trial as fast as the machine allows, without a view.")
    ] = False,
    input: Annotated[str | None, typer.Option(
        "--input", help="none | constant:GX,GY (mT/m) | script:FILE (CSV t_s,gx_mT_per_m,"
        "gy_mT_per_m) [default: none]", show_default=False)] = None,
    network: Annotated[str | None, typer.Option(
        "--network", help="tree5, straight, y or a network file (JSON) [default: tree5]",
        rich_help_panel=TRIAL, show_default=False)] = None,
    goal: Annotated[str | None, typer.Option(
        "--goal", help="goal outlet [default: the network's]", rich_help_panel=TRIAL,
        show_default=False)] = None,
    start: Annotated[str | None, typer.Option(
        "--start", help="start configuration or region of the network, e.g. clump, split "
        "[default: clump]", rich_help_panel=TRIAL, show_default=False)] = None,
    particles: Annotated[int | None, _opt("particles")] = None,
    seed: Annotated[int | None, _opt("seed")] = None,
    flow: Annotated[float | None, _opt("flow")] = None,
    field: Annotated[float | None, _opt("field")] = None,
    gradient_limit: Annotated[float | None, _opt("gradient-limit")] = None,
    duration: Annotated[float | None, _opt("duration")] = None,
    friction: Annotated[float | None, _opt("friction")] = None,
    flow_model: Annotated[str | None, typer.Option(
        "--flow-model", help="poiseuille | uniform | zero: analytic flow field "
        "[default: poiseuille]", rich_help_panel=PHYSICS, show_default=False)] = None,
    particle_diameter: Annotated[float | None, _opt("particle-diameter", PHYSICS)] = None,
    particle_density: Annotated[float | None, _opt("particle-density", PHYSICS)] = None,
    chain_length: Annotated[int | None, _opt("chain-length", PHYSICS)] = None,
    viscosity: Annotated[float | None, _opt("viscosity", PHYSICS)] = None,
    fluid_density: Annotated[float | None, _opt("fluid-density", PHYSICS)] = None,
    magnetization: Annotated[float | None, typer.Option(
        "--magnetization", help="override M_m (emu/g) [default: eq. 5 from the field]",
        rich_help_panel=PHYSICS, show_default=False)] = None,
    drag_diameter: Annotated[str | None, typer.Option(
        "--drag-diameter", help="particle (eq. 6 as written) | equivalent (D_eq) "
        "[default: particle]", rich_help_panel=PHYSICS, show_default=False)] = None,
    dt: Annotated[float | None, _opt("dt", PHYSICS)] = None,
    minor_steps: Annotated[int | None, _opt("minor-steps", PHYSICS)] = None,
    grid_spacing: Annotated[float | None, _opt("grid-spacing", PHYSICS)] = None,
    config: Annotated[Path | None, typer.Option(
        "--config", help="TOML file with the same keys as these options (options win)",
        show_default=False)] = None,
    as_json: Annotated[bool, typer.Option(
        "--json", help="Print exactly one JSON object with the outcome on stdout.")] = False,
) -> None:
    """Steer the swarm through a network: one trial, from an input, with its outcome."""
    from swarmcli.device.scripted import parse_input
    from swarmcli.settings import resolve

    options = dict(network=network, goal=goal, start=start, input=input, particles=particles,
                   seed=seed, flow=flow, field=field, gradient_limit=gradient_limit,
                   duration=duration, friction=friction, flow_model=flow_model,
                   particle_diameter=particle_diameter, particle_density=particle_density,
                   chain_length=chain_length, viscosity=viscosity, fluid_density=fluid_density,
                   magnetization=magnetization, drag_diameter=drag_diameter, dt=dt,
                   minor_steps=minor_steps, grid_spacing=grid_spacing)
    settings = resolve(options, config)
    if not headless:
        typer.echo("swarm: error: the live view is not available yet; run with --headless",
                   err=True)
        raise typer.Exit(EXIT_BAD_INPUT)
    source = parse_input(settings.input)
    limit_mT = settings.params.gradient_limit_T_per_m * 1e3
    if source.peak_T_per_m * 1e3 > limit_mT * (1 + 1e-9):
        typer.echo(f"swarm: warning: the input asks for up to {source.peak_T_per_m * 1e3:g} "
                   f"mT/m, more than gradient-limit = {limit_mT:g} mT/m; it is clipped to "
                   "the limit", err=True)
    _run_headless(settings, source, as_json)


def _run_headless(settings, source, as_json: bool) -> None:
    from swarmcli.headless import run_headless

    progress = _Progress(settings.params.duration_s) if sys.stderr.isatty() else None
    result = run_headless(settings, source, on_step=progress)
    if progress is not None:
        progress.close()
    outcome = result.outcome
    report = outcome.to_dict()
    report.update(
        input=settings.input,
        flow_m_per_s=settings.params.flow_m_per_s,
        flow_model=settings.flow_model,
        field_mT=settings.params.to_user()["field"],
        gradient_limit_mT_per_m=settings.params.to_user()["gradient-limit"],
        major_steps=result.major_steps,
        clipped_steps=result.clipped_steps,
        wall_s=result.wall_s,
        setup_s=result.setup_s,
    )
    if as_json:
        typer.echo(json.dumps(report, allow_nan=False))
        return
    typer.echo(_summary(report))


def _summary(r: dict) -> str:
    speed = r["duration_s"] / r["wall_s"] if r["wall_s"] > 0 else math.inf
    pace = f"{speed:.0f}" if speed >= 100 else f"{speed:.3g}"
    lines = [
        f"{r['network']}: {r['particles']} particles from {r['start']}, goal {r['goal']}, "
        f"seed {r['seed']}",
        f"input {r['input']}, flow {r['flow_m_per_s']:g} m/s ({r['flow_model']}), field "
        f"{r['field_mT']:g} mT, limit {r['gradient_limit_mT_per_m']:g} mT/m",
        f"simulated {r['duration_s']:.2f} s in {r['wall_s']:.2f} s ({pace}x real time)",
        f"success: {r['success_percent']:.1f}% through {r['goal']}",
    ]
    for name, count in r["outlets"].items():
        t = r["exit_time_s"][name]
        when = "" if t is None else (f"  (first {t['first']:.2f} s, mean {t['mean']:.2f} s, "
                                     f"last {t['last']:.2f} s)")
        mark = " <- goal" if name == r["goal"] else ""
        lines.append(f"  {name:>8}: {count:>8}{when}{mark}")
    lines.append(f"  {'inlet':>8}: {r['inlet']:>8}")
    lines.append(f"  {'inside':>8}: {r['in_network']:>8}  (still in the network)")
    return "\n".join(lines)


class _Progress:
    """A one-line progress display on stderr for headless trials (only on a terminal)."""

    def __init__(self, duration_s: float):
        import time

        self._clock = time.monotonic
        self._duration = duration_s
        self._last = 0.0

    def __call__(self, sim) -> None:
        now = self._clock()
        if now - self._last < 0.25:
            return
        self._last = now
        sys.stderr.write(f"\rsimulated {sim.time_s:7.2f} / {self._duration:g} s, "
                         f"{sim.active} particles in the network ")
        sys.stderr.flush()

    def close(self) -> None:
        if self._last:
            sys.stderr.write("\r\033[K")
            sys.stderr.flush()


def main(argv: list[str] | None = None) -> None:
    """Console entry point: like ``app()``, but usage errors take one line, not a panel."""
    from typer.exceptions import TyperException

    args = list(sys.argv[1:] if argv is None else argv)
    try:
        code = app(args=args, prog_name="swarm", standalone_mode=False)
    except TyperException as e:  # click's usage errors: bad option, bad value, no command
        if type(e).__name__ == "NoArgsIsHelpError":  # the help has been printed already
            sys.exit(0)
        message = e.format_message()
        value = _value_of(args, getattr(getattr(e, "param", None), "opts", ()))
        if value is not None and repr(value) not in message:
            message = f"{message} (got {value!r})"
        typer.echo(f"swarm: error: {message}", err=True)
        sys.exit(getattr(e, "exit_code", EXIT_BAD_INPUT))
    except typer.Abort:
        typer.echo("swarm: aborted", err=True)
        sys.exit(1)
    sys.exit(code if isinstance(code, int) else 0)


def _value_of(args: list[str], opts) -> str | None:
    """The value given to an option on the command line, for error messages."""
    for i, arg in enumerate(args):
        for opt in opts or ():
            if arg == opt and i + 1 < len(args):
                return args[i + 1]
            if arg.startswith(opt + "="):
                return arg[len(opt) + 1:]
    return None
