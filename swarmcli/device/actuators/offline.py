"""Actuators without a rig: ``null`` drops the currents (a dry run), ``log:FILE`` writes the
lines a rig would get to a file (one JSON line each, flushed as it goes, the zero last)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import IO

import numpy as np

from swarmcli.device.actuators import wire
from swarmcli.device.actuators.base import Actuator
from swarmcli.errors import DeviceLostError, ParameterError
from swarmcli.fileio import check_new_output


class NullActuator(Actuator):
    """Drops everything; counts the lines."""

    def transmit(self, t_s: float, seq: int, currents_A: np.ndarray, final: bool) -> None:
        pass

    def describe(self) -> str:
        return f"null: {len(self.coils)} coils, currents dropped (a dry run)"


def open_null(args: str, coils: Sequence[str]) -> NullActuator:
    if args:
        raise ParameterError(f"actuator null:{args!r}: null takes no arguments; allowed: null")
    return NullActuator(coils)


class LogActuator(Actuator):
    """The lines of ``tcp:`` written to a new file, no acknowledgement."""

    def __init__(self, coils: Sequence[str], path: Path):
        super().__init__(coils)
        self.path = path
        try:
            self._file: IO[bytes] | None = open(path, "xb")  # noqa: SIM115 - closed by release
        except OSError as e:
            raise ParameterError(f"actuator log:{path}: cannot create it: {e.strerror or e}"
                                 ) from None

    def transmit(self, t_s: float, seq: int, currents_A: np.ndarray, final: bool) -> None:
        if self._file is None:
            raise DeviceLostError(f"actuator log:{self.path} is closed")
        try:
            self._file.write(wire.currents_line(t_s, seq, currents_A))
            self._file.flush()
        except OSError as e:
            raise DeviceLostError(f"cannot write actuator log:{self.path}: "
                                  f"{e.strerror or e}") from None

    def release(self) -> None:
        file, self._file = self._file, None
        if file is not None:
            try:
                file.close()
            except OSError:  # noqa: S110 - the lines were flushed one by one already
                pass

    def describe(self) -> str:
        return f"log:{self.path}: {len(self.coils)} coils, the lines written to the file"


def open_log(args: str, coils: Sequence[str]) -> LogActuator:
    if not args:
        raise ParameterError("actuator log: no file; allowed: log:FILE, a new file, e.g. "
                             "log:currents.jsonl")
    path = Path(args)
    check_new_output(path, "actuator log", kind="a file", example="currents.jsonl")
    return LogActuator(coils, path)
