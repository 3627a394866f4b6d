"""The study's screens between trials, on the participant's terminal: instructions, the rest
screen with its countdown, NASA-TLX and Likert items; and the simulated participant's answers
for headless runs.

Plain text and escape codes (rich stays in the view). Keys come through the keyboard's own
terminal source and decoder (``device.key_source``, ``device.keyboard.KeyDecoder``): arrows
or a/d move a slider, Enter or space confirm, up goes back a scale; Ctrl-C interrupts.
"""

from __future__ import annotations

import itertools
import sys
import time
import zlib
from collections.abc import Callable
from typing import TextIO

import numpy as np

from swarmcli.device.key_source import KeySource, key_source, unavailable
from swarmcli.device.keyboard import KeyDecoder
from swarmcli.study.protocol import LikertItem
from swarmcli.study.records import TLX_SCALES

# NASA-TLX (Hart & Staveland 1988): six subscales, 0-100 in steps of 5
TLX = {
    "mental": ("Mental Demand", "How mentally demanding was the task?", "Very low",
               "Very high"),
    "physical": ("Physical Demand", "How physically demanding was the task?", "Very low",
                 "Very high"),
    "temporal": ("Temporal Demand", "How hurried or rushed was the pace of the task?",
                 "Very low", "Very high"),
    "performance": ("Performance", "How successful were you in accomplishing what you were "
                    "asked to do?", "Perfect", "Failure"),
    "effort": ("Effort", "How hard did you have to work to accomplish your level of "
               "performance?", "Very low", "Very high"),
    "frustration": ("Frustration", "How insecure, discouraged, irritated, stressed and "
                    "annoyed were you?", "Very low", "Very high"),
}
TLX_STEP = 5
CLEAR_LINE = "\r\033[K"
ANSWER_STREAM = 0x544C58  # the simulated answers' own random stream


class Terminal:
    """The participant's keys (cbreak mode while open) and the text shown to them."""

    def __init__(self, fd: int | None = None, out: TextIO | None = None,
                 clock: Callable[[], float] = time.monotonic):
        self.fd = sys.stdin.fileno() if fd is None else fd
        self.out = sys.stdout if out is None else out
        self.clock = clock
        self._decoder = KeyDecoder()
        self._keys: list[str] = []
        self._source: KeySource | None = None

    def __enter__(self) -> Terminal:
        import os

        if not os.isatty(self.fd):
            raise unavailable("for the study's screens needs a terminal (standard input is "
                              "not one)")
        self._source = key_source(self.fd).__enter__()
        return self

    def __exit__(self, *exc: object) -> None:
        if self._source is not None:
            if exc[0] is None:  # keys typed after the last answer must not reach the trial
                self.drain()
            self._source.__exit__(*exc)
            self._source = None

    def write(self, text: str) -> None:
        self.out.write(text)
        self.out.flush()

    def key(self, timeout_s: float | None = None) -> str | None:
        """The next key's name (left, right, up, down, toggle for space or Enter, quit, ...),
        or None when ``timeout_s`` passes first."""
        end = None if timeout_s is None else self.clock() + timeout_s
        while not self._keys:
            left = 0.1 if end is None else max(0.0, end - self.clock())
            assert self._source is not None
            if self._source.wait(min(left, 0.1)):  # looks at least once, even at 0 s
                data = self._source.read()
                if data is None:  # the terminal is gone
                    raise EOFError("the terminal closed")
                self._keys += self._decoder.feed(data.replace(b"\r", b" ").replace(b"\n", b" "))
            elif left <= 0:
                return None
        return self._keys.pop(0)

    def drain(self) -> None:
        """Forget the keys typed so far (during a countdown)."""
        while self.key(0.0) is not None:
            pass

    def wait_for_space(self, prompt: str) -> None:
        self.write(prompt)
        while self.key() != "toggle":
            pass
        self.write("\n")


def instructions(term: Terminal, text: str) -> None:
    term.write("\n" + text.strip() + "\n\n")
    term.wait_for_space("Press space to begin.")


def rest(term: Terminal, seconds: float, done: int, total: int,
         sleep: Callable[[float], None] = time.sleep) -> None:
    """The rest screen between blocks: a countdown, then space to go on."""
    term.write(f"\nRest. {done} of {total} blocks done.\n")
    end = term.clock() + seconds
    while (left := end - term.clock()) > 0:
        term.write(f"{CLEAR_LINE}The next block starts in {int(left + 0.999)} s ")
        sleep(min(1.0, left))
        term.drain()
    term.write(f"{CLEAR_LINE}Rest over. ")
    term.wait_for_space("Press space to go on.")


def nasa_tlx(term: Terminal, weights: bool = False) -> dict[str, float]:
    """The six ratings (0-100 in steps of 5): left/right move, Enter confirms, up goes back;
    with ``weights`` also the 15 pairwise comparisons. Returns the tlx_ columns."""
    term.write("\nNASA Task Load Index: rate the block you have just done.\n"
               "Left/right arrows move the mark by 5, Enter confirms, up goes back.\n")
    ratings = dict.fromkeys(TLX_SCALES, 50)
    k = 0
    while k < len(TLX_SCALES):
        scale = TLX_SCALES[k]
        title, question, low, high = TLX[scale]
        term.write(f"\n[{k + 1}/6] {title}: {question}\n")
        while True:
            term.write(CLEAR_LINE + _slider(ratings[scale], low, high))
            key = term.key()
            if key in ("left", "right"):
                step = TLX_STEP if key == "right" else -TLX_STEP
                ratings[scale] = min(100, max(0, ratings[scale] + step))
            elif key == "toggle":
                term.write("\n")
                k += 1
                break
            elif key == "up" and k > 0:
                term.write("\n")
                k -= 1
                break
    out: dict[str, float] = {f"tlx_{s}": float(v) for s, v in ratings.items()}
    out["tlx_raw"] = float(np.mean(list(ratings.values())))
    if weights:
        wins = dict.fromkeys(TLX_SCALES, 0)
        pairs = list(itertools.combinations(TLX_SCALES, 2))
        term.write("\nWhich of the two contributed more to the workload of the block? "
                   "Left or right arrow.\n")
        for n, (a, b) in enumerate(pairs, 1):
            term.write(f"[{n}/15] <- {TLX[a][0]}   or   {TLX[b][0]} -> ")
            while (key := term.key()) not in ("left", "right"):
                pass
            wins[a if key == "left" else b] += 1
            term.write(f"{TLX[a if key == 'left' else b][0]}\n")
        out.update({f"tlx_weight_{s}": float(w) for s, w in wins.items()})
        out["tlx_weighted"] = sum(ratings[s] * wins[s] for s in TLX_SCALES) / len(pairs)
    return out


def _slider(value: int, low: str, high: str) -> str:
    ticks = 100 // TLX_STEP
    mark = value // TLX_STEP
    bar = "".join("#" if i == mark else ("|" if i in (0, ticks // 2, ticks) else "-")
                  for i in range(ticks + 1))
    return f"{low:>9} [{bar}] {high:<9} = {value:3d} "


def likert(term: Terminal, items: tuple[LikertItem, ...]) -> dict[str, float]:
    """Each item on its points (1 .. points): left/right move, Enter confirms."""
    out: dict[str, float] = {}
    term.write("\nHow much do you agree? Left/right arrows choose, Enter confirms.\n")
    for item in items:
        value = (item.points + 1) // 2
        term.write(f"\n{item.text}\n")
        while True:
            dots = " ".join(f"[{i}]" if i == value else f" {i} "
                            for i in range(1, item.points + 1))
            term.write(f"{CLEAR_LINE}{item.anchors[0]}  {dots}  {item.anchors[1]} ")
            key = term.key()
            if key == "left":
                value = max(1, value - 1)
            elif key == "right":
                value = min(item.points, value + 1)
            elif key == "toggle":
                term.write("\n")
                break
        out[f"likert_{item.id}"] = float(value)
    return out


def simulated_answers(seed: int, participant: str, block: int, questionnaires: tuple[str, ...],
                      weights: bool, items: tuple[LikertItem, ...]) -> dict[str, float]:
    """A simulated participant's answers (headless runs): drawn from the study's seed, the
    participant and the block, so a dry run is repeatable."""
    rng = np.random.default_rng([int(seed), ANSWER_STREAM, zlib.crc32(participant.encode()),
                                 int(block)])
    out: dict[str, float] = {}
    if "nasa-tlx" in questionnaires:
        ratings = {s: float(TLX_STEP * rng.integers(0, 100 // TLX_STEP + 1))
                   for s in TLX_SCALES}
        out.update({f"tlx_{s}": v for s, v in ratings.items()})
        out["tlx_raw"] = float(np.mean(list(ratings.values())))
        if weights:
            wins = dict.fromkeys(TLX_SCALES, 0)
            for a, b in itertools.combinations(TLX_SCALES, 2):
                wins[a if rng.random() < 0.5 else b] += 1
            out.update({f"tlx_weight_{s}": float(w) for s, w in wins.items()})
            out["tlx_weighted"] = sum(ratings[s] * wins[s] for s in TLX_SCALES) / 15
    if "likert" in questionnaires:
        out.update({f"likert_{i.id}": float(rng.integers(1, i.points + 1)) for i in items})
    return out
