"""``tcp:HOST:PORT[?timeout=S&connect_timeout=S]``: currents to a rig over TCP, in lock step.

Each ``send`` writes one JSON line (``wire.currents_line``) and waits for the rig's
``{"ack": SEQ}`` of that line, at most ``timeout`` seconds (0.2 by default): the major loop
learns within one step that the rig stopped listening, and its round trip (well under a
millisecond on a lab's network) is the only time a step spends here. Nagle's algorithm is off
(a line goes out at once, not with the next one). Acknowledgements of earlier lines that come
late are skipped. A missed acknowledgement, a connection the rig closed or reset, a refused
connection and an answer that is no acknowledgement each raise ``DeviceLostError`` with one
line. The final zero of ``close`` has its own seq and waits for its own acknowledgement; when
the connection was lost, ``close`` connects once more to send it, so that a rig that only
dropped the connection still gets its zero. A rig must zero its coils itself when the
connection ends or no line comes for a while (schemas/actuator-tcp-v1.md).
"""

from __future__ import annotations

import math
import socket
import time
from collections.abc import Callable, Sequence

import numpy as np

from swarmcli.device.actuators import wire
from swarmcli.device.actuators.base import Actuator
from swarmcli.errors import DeviceLostError, ParameterError

USAGE = "tcp:HOST:PORT[?timeout=S&connect_timeout=S], e.g. tcp:192.168.1.20:5555?timeout=0.5"
DEFAULT_TIMEOUT_S = 0.2  # the wait for each acknowledgement
DEFAULT_CONNECT_TIMEOUT_S = 2.0
MAX_TIMEOUT_S = 60.0
OPTIONS = ("timeout", "connect_timeout")


def parse_tcp(args: str) -> tuple[str, int, float, float]:
    """(host, port, timeout_s, connect_timeout_s) of the ARGS of ``tcp:ARGS``; a bad one is
    a ParameterError of one line naming it and what is allowed."""
    where, _, query = args.partition("?")
    host, colon, port_text = where.rpartition(":")
    if host.startswith("[") and host.endswith("]"):  # an IPv6 address: tcp:[::1]:5555
        host = host[1:-1]
    if not colon or not host or any(c.isspace() for c in host):
        raise ParameterError(f"actuator tcp:{args!r}: no HOST:PORT; allowed: {USAGE}")
    try:
        port = int(port_text)
    except ValueError:
        port = -1
    if not (1 <= port <= 65535) or not port_text.isdigit():
        raise ParameterError(f"actuator tcp:{args!r}: port {port_text!r}; allowed: 1 to 65535")
    values = {"timeout": DEFAULT_TIMEOUT_S, "connect_timeout": DEFAULT_CONNECT_TIMEOUT_S}
    for item in query.split("&") if query else ():
        key, eq, text = item.partition("=")
        if key not in OPTIONS or not eq:
            raise ParameterError(f"actuator tcp:{args!r}: option {item!r}; allowed: "
                                 f"{', '.join(o + '=SECONDS' for o in OPTIONS)}")
        try:
            value = float(text)
        except ValueError:
            value = math.nan
        if not (0 < value <= MAX_TIMEOUT_S):
            raise ParameterError(f"actuator tcp:{args!r}: {key}={text!r}; allowed: above 0 "
                                 f"and at most {MAX_TIMEOUT_S:g} seconds")
        values[key] = value
    return host, port, values["timeout"], values["connect_timeout"]


class TcpActuator(Actuator):
    """A rig over TCP (see the module docstring). Opening connects (``connect``)."""

    def __init__(self, coils: Sequence[str], host: str, port: int, *,
                 timeout_s: float = DEFAULT_TIMEOUT_S,
                 connect_timeout_s: float = DEFAULT_CONNECT_TIMEOUT_S,
                 clock: Callable[[], float] = time.perf_counter):
        super().__init__(coils)
        self.host, self.port = host, port
        self.timeout_s, self.connect_timeout_s = timeout_s, connect_timeout_s
        self.clock = clock
        self._sock: socket.socket | None = None
        self._buffer = bytearray()
        self.connects = 0

    @property
    def where(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"tcp:{host}:{self.port}"

    def describe(self) -> str:
        return (f"{self.where}: {len(self.coils)} coils, each line acknowledged within "
                f"{self.timeout_s:g} s")

    def connect(self) -> TcpActuator:
        """Open the connection (Nagle off); DeviceLostError with one line when it fails."""
        self._drop()
        try:
            sock = socket.create_connection((self.host, self.port), self.connect_timeout_s)
        except TimeoutError:
            raise DeviceLostError(f"cannot connect to the rig at {self.where}: no answer "
                                  f"within {self.connect_timeout_s:g} s (connect_timeout=)"
                                  ) from None
        except OSError as e:
            raise DeviceLostError(f"cannot connect to the rig at {self.where}: "
                                  f"{e.strerror or e}") from None
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._sock = sock
        self._buffer.clear()
        self.connects += 1
        return self

    def _drop(self) -> None:
        sock, self._sock = self._sock, None
        if sock is not None:
            try:
                sock.close()
            except OSError:  # noqa: S110 - closing a socket the peer reset: nothing to do
                pass

    def release(self) -> None:
        self._drop()

    def transmit(self, t_s: float, seq: int, currents_A: np.ndarray, final: bool) -> None:
        if self._sock is None:
            if not final:
                raise DeviceLostError(f"the rig at {self.where} is not connected")
            self.connect()  # the connection was lost: once more, for the zero
        sock = self._sock
        assert sock is not None  # connect() set it or raised
        line = wire.currents_line(t_s, seq, currents_A)
        start = self.clock()
        try:
            sock.sendall(line)
            self._await(seq, start)
        except DeviceLostError:
            raise
        except OSError as e:  # reset, broken pipe, unreachable
            self._drop()
            raise DeviceLostError(f"lost the connection to the rig at {self.where} at seq "
                                  f"{seq}: {e.strerror or e}") from None
        self.round_trip_s = self.clock() - start

    def _await(self, seq: int, start: float) -> None:
        """Read answers until the one that acknowledges ``seq``; skip late ones of earlier
        lines."""
        assert self._sock is not None
        deadline = start + self.timeout_s
        while True:
            end = self._buffer.find(b"\n")
            if end >= 0:
                line = bytes(self._buffer[:end])
                del self._buffer[:end + 1]
                if not line.strip():
                    continue
                try:
                    acked = wire.parse_answer(line)
                except wire.AnswerError as e:
                    if not e.in_step:
                        self._drop()  # out of step: the zero goes out on a new connection
                    raise DeviceLostError(f"the rig at {self.where} answered seq {seq} "
                                          f"wrongly: {e}") from None
                if acked == seq:
                    return
                if acked > seq:
                    raise DeviceLostError(f"the rig at {self.where} acknowledged seq {acked}, "
                                          f"which was never sent (the last was {seq})")
                continue  # a late acknowledgement of an earlier line
            if len(self._buffer) > wire.MAX_LINE_BYTES:
                self._drop()
                raise DeviceLostError(f"the rig at {self.where} sent more than "
                                      f"{wire.MAX_LINE_BYTES} bytes without a line end")
            left = deadline - self.clock()
            if left <= 0:
                raise DeviceLostError(self._missed(seq))
            self._sock.settimeout(left)
            try:
                data = self._sock.recv(4096)
            except TimeoutError:
                raise DeviceLostError(self._missed(seq)) from None
            if not data:
                self._drop()
                raise DeviceLostError(f"the rig at {self.where} closed the connection before "
                                      f"acknowledging seq {seq}")
            self._buffer += data

    def _missed(self, seq: int) -> str:
        return (f"the rig at {self.where} did not acknowledge seq {seq} within "
                f"{self.timeout_s:g} s (?timeout=S sets the wait)")


def open_tcp(args: str, coils: Sequence[str]) -> TcpActuator:
    """The ``tcp`` factory: parse, then connect."""
    host, port, timeout_s, connect_timeout_s = parse_tcp(args)
    return TcpActuator(coils, host, port, timeout_s=timeout_s,
                       connect_timeout_s=connect_timeout_s).connect()
