"""The replay player's keys: terminal bytes to player commands, and a terminal to read them from.

Space/p pause, ``.`` one frame while paused, left/right seek, +/- or up/down speed, ``[``/``]``
previous/next event or trial start, r from the start, q quit; the steering and marker keys of
``swarm steer`` mean nothing here. The escape sequences are decoded by the steering keyboard's
decoder.
"""

from __future__ import annotations

import time
from contextlib import ExitStack

from swarmcli.device.key_source import KeySource, key_source
from swarmcli.device.keyboard import KeyDecoder

KEYS_HELP = ("space pause  . step  ←/→ 1 s  +/- speed  [/] event  r restart  q quit")
_NAMES = {"toggle": "pause", "pause": "pause", "more": "faster", "up": "faster",
          "less": "slower", "down": "slower", "right": "forward", "left": "back",
          "reset": "restart", "quit": "quit"}
_EXTRA = {ord("."): "step", ord(">"): "step", ord("["): "previous", ord("]"): "next"}
_IGNORED = frozenset(b"wasdWASDmM")  # steering and marker keys of swarm steer: no meaning here


class ReplayKeys:
    """Terminal bytes -> player commands, on the steering keyboard's escape-sequence decoder."""

    def __init__(self) -> None:
        self._decoder = KeyDecoder()

    def feed(self, data: bytes) -> list[str]:
        out: list[str] = []
        for b in data:
            if not self._decoder.pending and b in _EXTRA:
                out.append(_EXTRA[b])
            elif not self._decoder.pending and b in _IGNORED:
                continue
            else:
                out += [_NAMES[k] for k in self._decoder.feed(bytes([b])) if k in _NAMES]
        return out

    def flush(self) -> None:
        self._decoder.flush()


class TerminalKeys:
    """Keys from a terminal in cbreak mode (or a Windows console); ``wait`` is the player's
    sleep (it returns early when a key comes) and ``poll`` its key input. A context manager."""

    def __init__(self, fd: int):
        self.fd = fd
        self.keys = ReplayKeys()
        self._stack: ExitStack | None = None
        self._source: KeySource | None = None
        self._closed = False

    def __enter__(self) -> TerminalKeys:
        with ExitStack() as stack:
            self._source = stack.enter_context(key_source(self.fd))
            self._stack = stack.pop_all()
        return self

    def __exit__(self, *exc: object) -> None:
        stack, self._stack = self._stack, None
        if stack is not None:
            stack.close()

    def wait(self, timeout_s: float) -> None:
        if not self._closed and self._source is not None:
            self._source.wait(max(timeout_s, 0.0))
        else:
            time.sleep(max(timeout_s, 0.0))

    def poll(self) -> list[str]:
        if self._closed or self._source is None:
            return ["quit"]
        out: list[str] = []
        while self._source.wait(0.0):
            data = self._source.read()
            if data is None:  # the terminal is gone
                self._closed = True
                return [*out, "quit"]
            out += self.keys.feed(data)
        if not out:
            self.keys.flush()  # a lone ESC with nothing after it is not a key
        return out
