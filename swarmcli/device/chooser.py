"""Which input a session uses: ``choose_input`` (when --input is not given), ``make_input``.

Without ``--input`` a live session takes a connected Falcon, else the keyboard on a terminal,
else no input, and says why; ``make_input`` builds the input an ``--input`` spec names.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from swarmcli.device.inputs import Input, WithKeyCommands
from swarmcli.errors import InputSpecError, SwarmError

LIVE_KINDS = ("falcon, mock, keyboard, none, constant:GX,GY (mT/m), script:FILE, "
              "autopilot[:NAME]")


def _falcons_found(find: Callable[[], list] | None) -> tuple[int, str]:
    """How many Falcons are connected, and what happened when none is: (count, reason)."""
    if find is None:
        from swarmcli.device.falcon.transport import find_falcons
        find = find_falcons
    try:
        found = len(find())
    except SwarmError as e:  # no libusb, a bad SWARM_USB_BACKEND: no Falcon, and why
        return 0, f"no Falcon ({str(e).partition(';')[0]})"
    return found, "no Falcon found"


def choose_input(spec: str | None, stdin_is_terminal: bool,
                 find: Callable[[], list] | None = None) -> tuple[str, str]:
    """The input spec to use and why: ``spec`` (--input) if given, else a Falcon if one is
    connected, else the keyboard on a terminal, else none. ``find`` lists the Falcons."""
    if spec is not None:
        return spec, "as asked"
    count, none_why = _falcons_found(find)
    if count:
        return "falcon", (f"no --input given; {count} Falcon{'s' * (count > 1)} connected"
                          f"{', using the first' if count > 1 else ''}")
    if stdin_is_terminal:
        return "keyboard", f"no --input given, {none_why}; stdin is a terminal"
    return "none", f"no --input given, {none_why}; stdin is not a terminal"


def make_input(spec: str, limit_T_per_m: float, haptics: Any = None, *,
               keys_on_terminal: bool = False) -> Input:
    """The live input of an ``--input`` spec: a Falcon (real or the mock), the keyboard, or a
    scripted input. ``haptics``: ``falcon.input.HapticSettings``; ``keys_on_terminal``: a
    Falcon also takes the keyboard's commands (stdin is a terminal)."""
    kind, sep, _ = spec.partition(":")
    if kind in ("falcon", "mock"):
        if sep:
            raise InputSpecError(f"--input {spec!r}: {kind} takes no argument (choose the "
                                 f"device with --falcon); allowed: {LIVE_KINDS}")
        from swarmcli.device.falcon.input import FalconInput, HapticSettings, MockFalconInput

        haptics = haptics or HapticSettings()
        cls = MockFalconInput if kind == "mock" else FalconInput
        falcon = cls(limit_T_per_m, haptics)
        if not keys_on_terminal:
            return falcon
        from swarmcli.device.keyboard import KeyboardInput

        return WithKeyCommands(falcon, KeyboardInput(limit_T_per_m))
    if spec == "keyboard":
        from swarmcli.device.keyboard import KeyboardInput

        return KeyboardInput(limit_T_per_m)
    if kind == "keyboard":
        raise InputSpecError(f"--input {spec!r}: keyboard takes no argument; allowed: "
                             f"{LIVE_KINDS}")
    from swarmcli.device.scripted import parse_input

    return parse_input(spec, allowed=LIVE_KINDS, limit_T_per_m=limit_T_per_m)
