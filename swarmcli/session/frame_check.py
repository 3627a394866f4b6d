"""How a re-run compares with its recording: the checks of ``swarm replay --verify``.

``TrialCheck`` and ``VerifyResult`` (what ``verify.verify_log`` returns, for 2-D and 3-D logs
alike), ``compare_frame`` (one frame's positions, rounded to the stored micrometres, statuses
and time against the log's), and what a log says of its trials' seeds and gradients.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from swarmcli.errors import LogFileError

SEED_IN_TEXT = re.compile(r"\bseed (\d+)\b")


@dataclass
class TrialCheck:
    """How one trial's re-run compares with its recording."""

    trial: int
    seed: int
    frames: int
    max_diff_m: float = 0.0
    at_frame: int = -1  # where the largest difference is (-1: none)
    at_time_s: float = math.nan
    at_chain: int = -1
    status_mismatches: int = 0  # frames whose statuses differ
    first_status_frame: int = -1
    time_mismatches: int = 0  # frames whose recorded time is not the re-run's

    @property
    def ok(self) -> bool:
        return self.max_diff_m == 0 and self.status_mismatches == 0 and self.time_mismatches == 0

    def to_dict(self) -> dict:
        d = dict(self.__dict__)
        d["at_time_s"] = None if math.isnan(self.at_time_s) else self.at_time_s
        d["ok"] = self.ok
        return d


@dataclass
class VerifyResult:
    path: Path
    flow: str  # where the flow field came from
    software_version: str  # of the log
    trials: list[TrialCheck] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return all(t.ok for t in self.trials)

    @property
    def worst(self) -> TrialCheck | None:
        return max(self.trials, key=lambda t: t.max_diff_m, default=None)

    @property
    def max_diff_m(self) -> float:
        return max((t.max_diff_m for t in self.trials), default=0.0)

    def to_dict(self) -> dict:
        return {"log": str(self.path), "ok": self.ok, "max_diff_m": self.max_diff_m,
                "flow": self.flow, "software_version": self.software_version,
                "trials": [t.to_dict() for t in self.trials]}

    def text(self) -> str:
        lines = [f"verify {self.path}: re-ran {len(self.trials)} trial"
                 f"{'s' * (len(self.trials) != 1)} (recorded by swarm {self.software_version}; "
                 f"flow field {self.flow})"]
        for t in self.trials:
            line = (f"  trial {t.trial} (seed {t.seed}, {t.frames} frames): largest position "
                    f"difference {t.max_diff_m:.6g} m")
            if t.max_diff_m > 0:
                line += (f" ({t.max_diff_m * 1e6:.0f} um) at frame {t.at_frame} "
                         f"(t = {t.at_time_s:.3f} s), chain {t.at_chain}")
            if t.status_mismatches:
                line += (f"; statuses differ in {t.status_mismatches} frames, first at frame "
                         f"{t.first_status_frame}")
            if t.time_mismatches:
                line += f"; {t.time_mismatches} frame times differ"
            lines.append(line)
        w = self.worst
        if self.ok:
            lines.append("OK: the re-run reproduces the recording exactly (difference 0 m)")
        elif w is not None and w.max_diff_m > 0:
            lines.append(f"FAILED: largest position difference {w.max_diff_m:.6g} m in trial "
                         f"{w.trial}, frame {w.at_frame} (t = {w.at_time_s:.3f} s), chain "
                         f"{w.at_chain}")
        else:
            lines.append("FAILED: the re-run's statuses or times differ from the recording")
        return "\n".join(lines)


def _seeds(r, base: int) -> dict[int, int]:
    """The seed each trial-start event names ('trial 2: ..., seed 7, ...'), by trial."""
    out: dict[int, int] = {}
    for e in r.events():
        if e.kind != "trial-start":
            continue
        m = re.match(r"trial (\d+)\b", e.text)
        s = SEED_IN_TEXT.search(e.text)
        if m and s:
            out[int(m[1])] = int(s[1])
    return out


def _times_1000(g: float) -> float:
    return g * 1e3


def _gradient_T_per_m(recorded_mT: np.ndarray,
                      logged: Callable[[float], float] = _times_1000) -> tuple[float, ...]:
    """The gradient (T/m) whose value in mT/m was recorded: of the doubles next to x / 1000,
    the one that gives back exactly the recorded number through ``logged``, the sum the loop
    did when it logged it (2-D: ``g * 1000``; 3-D, session.tubes3d: ``g / 1e-3``)."""
    out = []
    for v in (float(x) for x in recorded_mT):
        g = v / 1e3
        if logged(g) != v:
            for c in (np.nextafter(g, -np.inf), np.nextafter(g, np.inf)):
                if logged(float(c)) == v:
                    g = float(c)
                    break
        out.append(g)
    return tuple(out)


def _compare(check: TrialCheck, i: int, sim, block: dict, k: int, t0: float, offset, dtype,
             encoded: np.ndarray, sample: np.ndarray | None = None) -> None:
    from swarmcli.replay import format as fmt

    positions, status = sim.positions, sim.status
    if sample is not None:  # the sample's chains; statuses also compared by their counts
        positions, status = positions[sample], status[sample]
    fmt.encode_positions(positions, offset, dtype, encoded)
    recorded = block["positions"][k]
    diff = np.abs(encoded.astype(np.int64) - recorded.astype(np.int64)).max(axis=1)
    j = int(np.argmax(diff)) if diff.size else 0
    d = float(diff[j]) * fmt.POSITION_SCALE_M if diff.size else 0.0
    t = float(block["time"][k])
    if d > check.max_diff_m:
        chain = j if sample is None else int(sample[j])
        check.max_diff_m, check.at_frame, check.at_time_s, check.at_chain = d, i, t, chain
    same = np.array_equal(status, block["status"][k])
    if sample is not None:
        codes = block["counts"].shape[1]
        counts = np.bincount(sim.status.astype(np.intp).clip(0), minlength=codes)[:codes]
        same = same and np.array_equal(counts, block["counts"][k])
    if not same:
        check.status_mismatches += 1
        if check.first_status_frame < 0:
            check.first_status_frame = i
    if abs(t - (t0 + sim.time_s)) > 1e-9:
        check.time_mismatches += 1


def refuse_thinned(r, period_s: float) -> None:
    """A log that keeps every K-th frame (``swarm sweep --log-every K``) lacks the gradients
    of the steps between (an autopilot's change every step): refused, not failed."""
    times = r.times
    for span in r.spans():
        gaps = np.diff(times[span.first_frame:span.end])
        if gaps.size and gaps.max() > 1.5 * period_s:
            raise LogFileError(
                f"log {r.path}: trial {span.trial} keeps frames up to "
                f"{gaps.max() / period_s:.0f} major steps apart (swarm sweep --log-every), "
                "so the gradients between them are not recorded and it cannot be re-run; "
                "allowed: a log of every major step (--log-every 1)")


def logged_setup(r, parse: Callable[..., Any], what: str) -> tuple[Any, Any]:
    """A logged session's parameters and network (``parse``: ``vessels.parse_network`` or
    ``tubes.parse_tubes``; ``what`` names it in errors), the network checked by its hash."""
    from swarmcli.core.model.params import Params
    from swarmcli.errors import SwarmError

    values = {k: v for k, v in r.parameters.items() if v is not None}
    try:
        params = Params.from_user(values)
    except SwarmError as e:
        raise LogFileError(f"log {r.path}: its parameters cannot be used again ({e})") from None
    try:
        network = parse(str(r.attrs["network"]), source=str(r.attrs["network_source"]))
    except SwarmError as e:
        raise LogFileError(f"log {r.path}: its {what} cannot be rebuilt ({e})") from None
    recorded = str(r.attrs.get("network_sha256", ""))
    if recorded and network.content_hash != recorded:
        raise LogFileError(f"log {r.path}: its network text does not match its recorded "
                           "network_sha256")
    if params.particles != r.particles:
        raise LogFileError(f"log {r.path}: parameters say {params.particles} particles, the "
                           f"log holds {r.particles}")
    return params, network
