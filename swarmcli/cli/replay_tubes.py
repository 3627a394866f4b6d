"""``swarm replay`` of a 3-D session's log (version 4) on a terminal: the three-plane view.

The frames are drawn by ``view.planes`` as ``swarm steer --network tree5-3d`` draws them
live (top x-y, front x-z and, from 120 columns, side y-z projections of the lumen's outline,
the chains and the gradient, and the depth gauge), on the terminal's alternate screen, with
three header lines: the trial and its counts with the player's state, the gradient the engine
applied (the recorded one, clipped to the limit as the engine clipped it) with the frame's
time and the last event, and the keys. The pacing, keys, window, loop and follow are those of
2-D replay (``replay.player.Player``).
"""

from __future__ import annotations

import contextlib
import math
import shutil
import sys
import time
from typing import Any, TextIO

import numpy as np

HEADER_ROWS = 3


class TubesScreen:
    """Draws a player state's frame of a 3-D log in place (network and planes built once a
    terminal size)."""

    def __init__(self, reader, out: TextIO, size: tuple[int, int] | None = None):
        from swarmcli.core.network.tubes import parse_tubes

        self.reader, self.out, self.size = reader, out, size
        self.network = parse_tubes(str(reader.attrs["network"]),
                                   source=str(reader.attrs["network_source"]))
        p = reader.parameters
        self.limit = float(p.get("gradient-limit", math.inf))  # mT/m
        self._statics: Any = None
        self._for: tuple[int, int] | None = None

    def header(self, ps, f, g) -> list[str]:
        """The lines above the planes for frame ``f`` (``g``: its applied gradient)."""
        from swarmcli.device.replay_keys import KEYS_HELP
        from swarmcli.replay.player import event_message

        r, net = self.reader, self.network
        counts = np.bincount(f.status.astype(np.int64).clip(0), minlength=2 + len(net.outlets))
        goal = 2 + net.outlets.index(r.goal)
        span = next((s for s in r.spans() if s.trial == f.trial), None)
        t0 = span.start_time_s if span is not None else 0.0
        gx, gy, gz = g
        # the player's state first: a narrow terminal cuts the end of a line
        return [f"{ps.label}  {net.name} trial {f.trial}  t {f.time_s - t0:6.2f} s  goal "
                f"{r.goal} {counts[goal]}  inside {counts[0]}  inlet {counts[1]}",
                f"g ({gx:+.0f}, {gy:+.0f}, {gz:+.0f}) mT/m  {f.time_s:7.2f} s  frame {f.index}"
                f"  {event_message(r, ps)}",
                KEYS_HELP]

    def show(self, ps) -> None:
        from swarmcli.replay.player import applied_gradient
        from swarmcli.session.live3d import CLEAR_EOL, HOME
        from swarmcli.view import planes

        cols, rows = self.size or shutil.get_terminal_size((80, 24))
        if self._for != (cols, rows):
            self._statics = planes.PlaneStatics(self.network,
                                                planes.layout(cols, rows, HEADER_ROWS))
            self._for = (cols, rows)
            self.out.write("\x1b[2J")
        f = self.reader.frame(ps.index)
        g = applied_gradient(f.gradient_mT_per_m, self.limit)
        lines = planes.render(self._statics, f.positions_m, f.status, g, self.limit,
                              self.header(ps, f, g), cols)
        self.out.write(HOME + (CLEAR_EOL + "\n").join(lines) + CLEAR_EOL)
        self.out.flush()


def play_tubes(reader, *, out: TextIO | None = None, size: tuple[int, int] | None = None,
               speed: float = 1.0, start_at: float | None = None, until: float | None = None,
               loop: bool = False, start_paused: bool = False, follow: bool = False):
    """Play a 3-D log in the three-plane view; keys from stdin when it is a terminal."""
    from swarmcli.device.replay_keys import TerminalKeys
    from swarmcli.replay.player import LogSource, Player
    from swarmcli.session.live3d import ENTER, LEAVE

    out = out or sys.stdout
    screen = TubesScreen(reader, out, size)
    with contextlib.ExitStack() as stack:
        keys = None
        if sys.stdin.isatty():
            keys = stack.enter_context(TerminalKeys(sys.stdin.fileno()))
        out.write(ENTER)
        out.flush()
        stack.callback(lambda: (out.write(LEAVE), out.flush()))
        player = Player(LogSource(reader), screen.show,
                        keys=keys.poll if keys else (lambda: []),
                        sleep=keys.wait if keys else time.sleep,
                        speed=speed, start_at=start_at, until=until, loop=loop,
                        start_paused=start_paused, follow=follow, hold_at_end=keys is not None)
        return player.run()
