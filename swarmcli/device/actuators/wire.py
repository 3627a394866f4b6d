"""The wire format of ``tcp:`` and ``log:`` (schemas/actuator-tcp-v1.md): one JSON line of
currents per call, one JSON line of acknowledgement back. Pure: bytes in, values out."""

from __future__ import annotations

import json
from collections.abc import Iterable

MAX_LINE_BYTES = 65_536  # an answer longer than this is no acknowledgement: the peer is wrong


def currents_line(t_s: float, seq: int, currents_A: Iterable[float]) -> bytes:
    """``{"t": .., "seq": .., "currents_A": [..]}`` and a newline, in UTF-8. Floats are
    written as Python's repr, so the rig reads back exactly the values sent."""
    doc = {"t": float(t_s), "seq": int(seq), "currents_A": [float(c) for c in currents_A]}
    return (json.dumps(doc, allow_nan=False) + "\n").encode()


class AnswerError(ValueError):
    """A line from the rig that is not an acknowledgement (the message says what it is).
    ``in_step``: the rig answered in lines of JSON (a refusal, a wrong seq), so that the
    stream can still be trusted; False for a line that is not JSON."""

    def __init__(self, message: str, in_step: bool = True):
        super().__init__(message)
        self.in_step = in_step


def parse_answer(line: bytes) -> int:
    """The seq that an answer ``{"ack": SEQ}`` acknowledges. A refusal ``{"error": TEXT}``
    and anything else raise AnswerError with one line saying what came."""
    shown = line[:80].decode("utf-8", "replace").strip()
    try:
        doc = json.loads(line)
    except (ValueError, UnicodeDecodeError):
        raise AnswerError(f"{shown!r} is not JSON", in_step=False) from None
    if isinstance(doc, dict) and "error" in doc:
        raise AnswerError(f"the rig refused: {' '.join(str(doc['error']).split())[:200]}")
    seq = doc.get("ack") if isinstance(doc, dict) else None
    if isinstance(seq, bool) or not isinstance(seq, int):
        raise AnswerError(f"{shown!r} is not an acknowledgement {{\"ack\": SEQ}}")
    return seq
