"""``swarm rig ping``: a lab's link to its rig tested without a trial (registered on
``rig.rig_app``; the actuators are in swarmcli/device/actuators)."""

from __future__ import annotations

import json
import math
from typing import Annotated

import typer

from swarmcli.cli.options import reports_errors
from swarmcli.cli.rig import rig_app
from swarmcli.errors import ParameterError

MAX_COILS = 64
MAX_AMPERES = 1000.0  # as --max-current of swarm rig: a larger number is a typo


def _currents(text: str | None, coils: int) -> list[float]:
    if text is None:
        return [0.0] * coils
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        values = []
    if len(values) != coils or not all(math.isfinite(v) and abs(v) <= MAX_AMPERES
                                       for v in values):
        raise ParameterError(f"--currents {text!r}: allowed: {coils} numbers in A (one per "
                             f"coil of --coils), each within +-{MAX_AMPERES:g}, separated by "
                             "commas, e.g. " + ",".join(["0.5"] * min(coils, 3)))
    return values


@rig_app.command("ping")
@reports_errors
def ping(
    actuator: Annotated[str, typer.Option(
        "--actuator", help="where the currents go: tcp:HOST:PORT[?timeout=S&connect_timeout=S]"
        ", null, log:FILE, or a plugin's NAME[:ARGS]", show_default=False)],
    coils: Annotated[int, typer.Option("--coils", help="the number of coils",
                                       show_default=False)],
    seconds: Annotated[float, typer.Option("--seconds", help="how long to send")] = 2.0,
    currents: Annotated[str | None, typer.Option(
        "--currents", help="I1,..,In: the currents to send, in A [default: zeros]",
        show_default=False)] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print exactly one JSON object on "
                                          "stdout.")] = False,
) -> None:
    """Send currents at 20 Hz for --seconds, each line acknowledged by the rig, and report
    the round trips (median, p99); zero currents go out last, whatever happens."""
    if not 1 <= coils <= MAX_COILS:
        raise ParameterError(f"--coils {coils}: allowed: 1 to {MAX_COILS}")
    values = _currents(currents, coils)
    from swarmcli.device.actuators.ping import check_seconds

    check_seconds(seconds)
    import numpy as np

    from swarmcli.device.actuators import open_actuator
    from swarmcli.device.actuators.ping import DEFAULT_RATE_HZ
    from swarmcli.device.actuators.ping import ping as run_ping

    names = [f"coil_{i}" for i in range(coils)]
    link = open_actuator(actuator, names)
    with link:
        typer.echo(f"swarm: {link.describe()}", err=True)
        result = run_ping(link, np.array(values), seconds)
    doc = result.summary()
    doc.update(actuator=actuator, coils=coils, currents_A=values,
               zero_last={"seq": result.lines, "sent": link.zeroed})
    if as_json:
        typer.echo(json.dumps(doc, allow_nan=False))
        return
    rtt = doc["round_trip_ms"]
    trips = ("no acknowledgements (this actuator gets none)" if rtt is None else
             f"{doc['acknowledged']} acknowledged; round trip median {rtt['median']:.3f} ms, "
             f"p99 {rtt['p99']:.3f} ms, max {rtt['max']:.3f} ms")
    typer.echo(f"sent {doc['lines']} lines at {DEFAULT_RATE_HZ:g} Hz in {doc['seconds']:.2f} s "
               f"({doc['rate_hz']:.2f} Hz): {trips}")
    acked = ", acknowledged" if rtt is not None else ""
    typer.echo(f"zero currents sent last (seq {result.lines}{acked})")
