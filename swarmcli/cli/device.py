"""``swarm device``: list the connected Falcons, probe one live, validate and load firmware.

Every command finds the device through ``SWARM_USB_BACKEND=module:callable`` when it is set
(any pyusb backend, such as the fake Falcon ``swarmcli.device.falcon.fake:get_backend``), else
through pyusb's libusb backend.
"""

from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path
from typing import Annotated

import typer

from swarmcli.cli.options import reports_errors, warn

device_app = typer.Typer(
    name="device", help="The Novint Falcon: list, probe (homing, grip, buttons, loop rate), "
    "load firmware.", no_args_is_help=True, rich_markup_mode=None)

JSON_OPTION = typer.Option("--json", help="Print one JSON object.")
FALCON_OPTION = typer.Option("--falcon", help="which Falcon: INDEX (0, 1, ...) or SERIAL "
                             "[default: the first]", show_default=False)
FIRMWARE_OPTION = typer.Option("--firmware", help="firmware image to load if none runs "
                               "[default: $SWARM_FALCON_FIRMWARE]", show_default=False)


@device_app.command("list")
@reports_errors
def list_devices(as_json: Annotated[bool, JSON_OPTION] = False) -> None:
    """The Falcons found on USB, and whether their firmware is running."""
    from swarmcli.device.falcon.driver import Falcon
    from swarmcli.device.falcon.transport import find_falcons
    from swarmcli.errors import DeviceError

    rows = []
    for info in find_falcons():
        row = {"index": info.index, "serial": info.serial, "bus": info.bus,
               "address": info.address, "product": info.product, "firmware": None,
               "error": None}
        try:
            with Falcon.open(index=info.index) as falcon:
                row["firmware"] = "running" if falcon.firmware_running() else "not running"
        except DeviceError as e:  # permission denied, busy: listed, with the reason
            row["error"] = str(e)
        rows.append(row)
    if as_json:
        typer.echo(json.dumps({"falcons": rows}))
        return
    if not rows:
        typer.echo("no Novint Falcon found (USB 0403:cb48)")
        return
    for r in rows:
        place = f"bus {r['bus']} address {r['address']}" if r["bus"] is not None else "USB"
        serial = f", serial {r['serial']}" if r["serial"] else ""
        state = f"firmware {r['firmware']}" if r["error"] is None else r["error"]
        typer.echo(f"Falcon {r['index']}: {r['product'] or 'Falcon'}, {place}{serial}; {state}")


def _buttons(bits: int) -> str:
    return "".join(c if bits & b else "-" for b, c in ((8, "-"), (4, "o"), (2, "^"), (1, "+")))


def probe_line(s) -> str:
    """One line of the live probe: homing, grip position (mm), buttons, force, loop rate."""
    x, y, z = (v * 1e3 if math.isfinite(v) else math.nan for v in s.position_m)
    force = math.sqrt(sum(f * f for f in s.force_N))
    homed = "homed" if s.homed else "NOT homed"
    why = f" ({s.why_zero})" if s.why_zero and s.why_zero != "haptics off" else ""
    return (f"{homed:>9} | x {x:+6.1f} y {y:+6.1f} z {z:6.1f} mm | buttons "
            f"{_buttons(s.buttons)} | force {force:4.2f} N{why} | {s.loop_hz:6.0f} Hz")


@device_app.command()
@reports_errors
def probe(
    seconds: Annotated[float, typer.Option(
        "--seconds", help="how long to watch the grip", min=0.1, max=3600)] = 5.0,
    falcon: Annotated[str | None, FALCON_OPTION] = None,
    firmware: Annotated[Path | None, FIRMWARE_OPTION] = None,
    haptics: Annotated[str, typer.Option(
        "--haptics", help="spring | off (the default: the grip moves freely)")] = "off",
    max_force: Annotated[float, typer.Option(
        "--max-force", help="the spring's force at the workspace edge, N (at most 9)")] = 4.0,
    as_json: Annotated[bool, JSON_OPTION] = False,
) -> None:
    """Run the haptic loop for a while: homing state, grip position, buttons, loop rate.

    Until the Falcon is homed its LEDs are red: move the grip all the way out, then push it
    straight all the way in; they turn green.
    """
    from swarmcli.device.falcon.haptics import HapticLoop
    from swarmcli.device.falcon.input import HapticSettings, ensure_firmware, open_falcon
    from swarmcli.errors import ParameterError

    if haptics == "guide":
        raise ParameterError("--haptics guide needs a running trial (swarm steer); allowed "
                             "here: spring, off")
    settings = HapticSettings(haptics, max_force, None if firmware is None else str(firmware),
                              falcon)
    live = sys.stderr.isatty() and not as_json
    with open_falcon(settings) as dev:
        state_of_firmware = ensure_firmware(dev, settings)
        if not as_json:
            typer.echo(f"{dev.info.where}: firmware {state_of_firmware}", err=True)
        with HapticLoop(dev, mode=settings.mode, max_force_N=settings.max_force_N) as loop:
            t_end = time.monotonic() + seconds
            next_line = 0.0
            while True:
                loop.heartbeat()  # this loop is the "major loop": forces stop if it hangs
                loop.check()
                now = time.monotonic()
                if now >= t_end:
                    break
                if not as_json and now >= next_line:
                    line = probe_line(loop.state())
                    if live:
                        sys.stderr.write("\r\033[K" + line)
                        sys.stderr.flush()
                    else:
                        typer.echo(line, err=True)
                    next_line = now + (0.1 if live else 1.0)
                time.sleep(min(0.05, max(0.0, t_end - now)))
            state = loop.state()
        if live:
            sys.stderr.write("\n")
    if as_json:
        out = {"falcon": dev.info.where, "serial": dev.info.serial, "index": dev.info.index,
               "firmware": state_of_firmware, "seconds": seconds, **state.to_dict()}
        typer.echo(json.dumps(out, allow_nan=False))
        return
    typer.echo(probe_line(state))
    if not state.homed:
        typer.echo(f"not homed: {state.homing_message.partition(': ')[2]}")


@device_app.command("firmware")
@reports_errors
def firmware_cmd(
    path: Annotated[Path, typer.Argument(help="firmware image (a TI C28x boot table, e.g. "
                                              "nvent_firmware.bin)", show_default=False)],
    falcon: Annotated[str | None, FALCON_OPTION] = None,
    check: Annotated[bool, typer.Option(
        "--check", help="Only validate the image; do not load it.")] = False,
) -> None:
    """Validate a firmware image and load it into the Falcon (reloading a running one)."""
    from swarmcli.device.falcon.firmware import load_image
    from swarmcli.device.falcon.input import HapticSettings, open_falcon

    image = load_image(path)
    typer.echo(f"{path}: valid boot table; {image.describe()}")
    for w in image.warnings:
        warn(f"firmware {path}: {w}")
    if check:
        return
    with open_falcon(HapticSettings(mode="off", falcon=falcon)) as dev:
        dev.load_firmware(image)
        running = dev.firmware_running()
        where = dev.info.where
    if not running:
        from swarmcli.errors import FirmwareLoadError

        raise FirmwareLoadError(f"{where}: the firmware was loaded but does not answer")
    typer.echo(f"{where}: firmware loaded and running")
