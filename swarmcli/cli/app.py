"""The ``swarm`` Typer app: the root options, every command in its order, the entry point.

Each command lives in its own module of this package (``swarm X`` in ``X.py``; the log
commands info, check, recover and export in ``logs.py``). Only typer and the standard library
are imported at the top, so that ``swarm --help`` stays fast; each command imports what it
needs when it runs.
"""

from __future__ import annotations

import sys
from typing import Annotated

import typer

from swarmcli._version import __version__
from swarmcli.cli import (  # noqa: F401  (they register commands)
    network_3d,
    network_import,
    rig_actuator,
    study_analysis,
)
from swarmcli.cli.compare import compare
from swarmcli.cli.device import device_app
from swarmcli.cli.flow import flow_app
from swarmcli.cli.logs import check, export, info, recover
from swarmcli.cli.network import network_app
from swarmcli.cli.options import STATE
from swarmcli.cli.replay import replay
from swarmcli.cli.report import report
from swarmcli.cli.rig import rig_app
from swarmcli.cli.sensitivity import sensitivity
from swarmcli.cli.steer import steer
from swarmcli.cli.study import study_app
from swarmcli.cli.sweep import sweep
from swarmcli.cli.track import track
from swarmcli.cli.validate import validate
from swarmcli.cli.warmup import warmup
from swarmcli.errors import EXIT_BAD_INPUT

app = typer.Typer(
    name="swarm",
    help="Steer a simulated magnetic microswarm through a vascular network.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
    rich_markup_mode=None,  # help texts hold "[default: ...]", which is not markup
)
app.add_typer(flow_app, rich_help_panel="Flow")
app.add_typer(network_app, rich_help_panel="Network")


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
    STATE["debug"] = debug


# the order of swarm --help: steer, the log commands, then the rest
app.command(rich_help_panel="Live")(steer)
for _command in (info, check, recover, export):
    app.command(rich_help_panel="Analysis")(_command)
app.command(rich_help_panel="Studies")(sweep)
app.command(rich_help_panel="Studies")(sensitivity)
app.command(rich_help_panel="Analysis")(replay)
app.command(rich_help_panel="Analysis")(report)
app.command(rich_help_panel="Analysis")(validate)
app.command(rich_help_panel="Experiments")(track)
app.command(rich_help_panel="Experiments")(compare)
app.command(rich_help_panel="Studies")(warmup)
app.add_typer(study_app, rich_help_panel="Studies")
app.add_typer(rig_app, rich_help_panel="Rig")
app.add_typer(device_app, rich_help_panel="Device")


def main(argv: list[str] | None = None) -> None:
    """Console entry point: like ``app()``, but usage errors take one line, not a panel, and
    the process ends cleanly on every way out (``_exit``)."""
    _exit(_run(argv))


def _run(argv: list[str] | None) -> int:
    """The command's exit code: 2 for a usage error, 130 for Ctrl-C and 128 + the signal for
    SIGTERM and SIGHUP wherever they come, 1 for an error that is no SwarmError (its
    traceback printed, as Python would)."""
    from typer.exceptions import TyperException

    from swarmcli.errors import EXIT_FAILURE, EXIT_INTERRUPTED
    from swarmcli.signals import Terminated

    args = list(sys.argv[1:] if argv is None else argv)
    try:
        code = app(args=args, prog_name="swarm", standalone_mode=False)
    except TyperException as e:  # click's usage errors: bad option, bad value, no command
        if type(e).__name__ == "NoArgsIsHelpError":  # the help has been printed already
            return 0
        message = e.format_message()
        value = _value_of(args, getattr(getattr(e, "param", None), "opts", ()))
        if value is not None and repr(value) not in message:
            message = f"{message} (got {value!r})"
        typer.echo(f"swarm: error: {message}", err=True)
        return getattr(e, "exit_code", EXIT_BAD_INPUT)
    except typer.Abort:
        typer.echo("swarm: aborted", err=True)
        return EXIT_FAILURE
    except SystemExit as e:
        return e.code if isinstance(e.code, int) else (0 if e.code is None else EXIT_FAILURE)
    except KeyboardInterrupt:  # outside a command's own handling (reports_errors)
        typer.echo("swarm: interrupted", err=True)
        return EXIT_INTERRUPTED
    except Terminated as e:
        typer.echo(f"swarm: terminated by {e.name}", err=True)
        return e.exit_code
    except Exception:  # a bug: its traceback, then exit 1, as Python would
        import traceback

        traceback.print_exc()
        return EXIT_FAILURE
    return code if isinstance(code, int) else 0


def _exit(code: int) -> None:
    """End the process with ``code``: at once (``warm.exit_now``) while a kernel warm-up is
    still running, since the interpreter's finalisation under a compile crashes it (see
    ``session.warm``); else as usual."""
    warm = sys.modules.get("swarmcli.session.warm")  # not imported: no warm-up was started
    if warm is not None and warm.warming():
        warm.exit_now(code)
    sys.exit(code)


def _value_of(args: list[str], opts) -> str | None:
    """The value given to an option on the command line, for error messages."""
    for i, arg in enumerate(args):
        for opt in opts or ():
            if arg == opt and i + 1 < len(args):
                return args[i + 1]
            if arg.startswith(opt + "="):
                return arg[len(opt) + 1:]
    return None
