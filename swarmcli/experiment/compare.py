"""An experiment beside a session (``swarm compare``): the centroid's distance travelled, the
time per mm (start to end, as the paper measures it, and a line fit), the spread ellipse's
axes and the distance between the two centroids, over time from their common start.

The experiment's centroid and spread are the tracker's (``replay.experiment``); a session's
are computed here from its logged positions (``replay.reader``; a subsampled log: its sample):
the mean of the chains still in the network (status 0) and the square roots of their
covariance's eigenvalues (standard deviations, as the tracker gives them). The common start is
the session's start time in the video when it was seeded from this very experiment log
(``swarm steer --start-from``, the same SHA-256), else the experiment's ``start_s`` (where the
motion began); the session's trial starts at its own time 0. The comparison runs until the
earlier of the two ends (the experiment's ``end_s``, the session's last frame with a chain in
the network). Both are in mm of one frame: an unregistered experiment log is compared only
with a session whose network shares its frame (``session.settings.check_shared_frame``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from swarmcli.errors import ParameterError


@dataclass
class Series:
    """One side of a comparison: times from the common start and what was seen then."""

    path: Path
    kind: str  # experiment | session
    time_s: np.ndarray  # (n,) from the common start
    centroid_mm: np.ndarray  # (n, 2); NaN where nothing was seen
    spread_mm: np.ndarray  # (n, 2) major and minor axis, standard deviations

    @property
    def distance_mm(self) -> np.ndarray:
        """The centroid's distance from where it was at the common start."""
        return np.hypot(*(self.centroid_mm - self.centroid_mm[0]).T)

    def until(self, end_s: float) -> Series:
        keep = self.time_s <= end_s + 1e-9
        return Series(self.path, self.kind, self.time_s[keep], self.centroid_mm[keep],
                      self.spread_mm[keep])

    def measures(self) -> dict:
        """The paper's measure (start and end centroids) and the line fit over the series."""
        ok = np.isfinite(self.centroid_mm).all(axis=1)
        t, d = self.time_s[ok], self.distance_mm[ok]
        distance = float(d[-1]) if len(d) else 0.0
        duration = float(t[-1] - t[0]) if len(t) else 0.0
        out: dict = {"kind": self.kind, "file": self.path.name, "frames": int(len(t)),
                     "duration_s": duration, "distance_mm": distance,
                     "time_per_mm_s": duration / distance if distance > 0 else None,
                     "fit_speed_mm_s": None, "fit_time_per_mm_s": None, "fit_r2": None,
                     "spread_start_mm": _pair(self.spread_mm[ok][0]) if len(t) else None,
                     "spread_end_mm": _pair(self.spread_mm[ok][-1]) if len(t) else None}
        if len(t) >= 3 and np.ptp(t) > 0:
            slope, icpt = np.polyfit(t, d, 1)
            ss = float(np.sum((d - d.mean()) ** 2))
            r2 = 1.0 - float(np.sum((d - (slope * t + icpt)) ** 2)) / ss if ss > 0 else 0.0
            out.update(fit_speed_mm_s=float(slope), fit_r2=r2,
                       fit_time_per_mm_s=float(1.0 / slope) if slope > 0 else None)
        return out


def _pair(v) -> list[float] | None:
    return None if not np.isfinite(v).all() else [float(v[0]), float(v[1])]


def _kind(path: Path) -> str:
    from swarmcli.fileio import is_hdf5, refuse_special_file
    from swarmcli.replay.experiment import is_experiment

    if not path.exists():
        raise ParameterError(f"{path}: no such file; allowed: an experiment log (swarm track) "
                             "or a session log (swarm steer)")
    if path.is_dir():
        raise ParameterError(f"{path} is a folder; allowed: an experiment log (swarm track) or "
                             "a session log (swarm steer)")
    refuse_special_file(path, allowed="an experiment or session log")
    if not is_hdf5(path):
        raise ParameterError(f"{path}: not an HDF5 log; allowed: an experiment log (swarm "
                             "track) or a session log (swarm steer)")
    return "experiment" if is_experiment(path) else "session"


def order(a: Path, b: Path) -> tuple[Path, Path]:
    """(experiment, session) from two logs given in either order; refuses two of a kind."""
    kinds = (_kind(a), _kind(b))
    if kinds == ("experiment", "experiment"):
        raise ParameterError(f"{a} and {b} are both experiment logs; allowed: one experiment "
                             "log and one session log")
    if kinds == ("session", "session"):
        raise ParameterError(f"{a} and {b} are both session logs (or neither is an experiment "
                             "log); allowed: one experiment log and one session log")
    return (a, b) if kinds[0] == "experiment" else (b, a)


def session_series(path: Path, trial: int = 1) -> tuple[Series, str, object]:
    """A session trial's centroid and spread per frame (times from the trial's start), its
    start's name and its network. A 3-D session (a version-4 log) is seen as a camera above
    the slide sees it: its chains' x and y (the top projection)."""
    from swarmcli.core.network.tubes import parse_tubes
    from swarmcli.core.network.vessels import parse_network
    from swarmcli.replay import format as fmt
    from swarmcli.replay.reader import LogReader

    with LogReader(path) as r:
        try:
            frames = r.trial_frames(trial)
        except IndexError as e:
            raise ParameterError(f"--trial {trial}: {e}") from None
        n = len(frames)
        if n == 0:
            raise ParameterError(f"{path}: trial {trial} has no frames")
        t = np.empty(n)
        c = np.full((n, 2), np.nan)
        s = np.full((n, 2), np.nan)
        for i0, b in r.blocks(frames.start, frames.stop, names=("time", "positions", "status")):
            for k in range(len(b["time"])):
                j = i0 + k - frames.start
                t[j] = b["time"][k]
                xy = fmt.decode_positions(b["positions"][k], r.offset_um)[b["status"][k] == 0,
                                                                         :2]
                if len(xy):
                    c[j] = xy.mean(axis=0) * 1e3
                if len(xy) >= 2:
                    vals = np.linalg.eigvalsh(np.cov(xy.T) * 1e6)
                    s[j] = np.sqrt(np.maximum(vals[::-1], 0.0))
        start = str(r.attrs.get("start", ""))
        parse = parse_tubes if r.dims == 3 else parse_network
        network = parse(str(r.attrs["network"]), str(r.attrs["network_source"]))
    return Series(path, "session", t - t[0], c, s), start, network


def experiment_series(path: Path, start_label: str = "") -> tuple[Series, float, dict]:
    """The experiment's centroid and spread from the common start (see the module), the
    start's video time and the log's attributes."""
    from swarmcli.replay.experiment import read_experiment, sha256_of

    exp = read_experiment(path, images=False)
    fr = exp.frames
    times = np.asarray(fr["time"], float)
    t0 = float(exp.summary.get("start_s", times[0]))
    if start_label.startswith("experiment:"):
        from swarmcli.experiment.seed import LABEL

        m = LABEL.match(start_label)
        if m is not None and m["sha"] == sha256_of(path):
            t0 = float(m["t"])
    end = float(exp.summary.get("end_s", times[-1]))
    k0 = int(np.argmin(np.abs(times - t0)))
    keep = slice(k0, int(np.searchsorted(times, end + 1e-9)))
    centroid = np.where(np.asarray(fr["detected"], bool)[:, None], fr["centroid"], np.nan)
    return (Series(path, "experiment", times[keep] - times[k0], centroid[keep],
                   np.asarray(fr["spread"], float)[keep]), float(times[k0]), exp.attrs)


def compare(a: Path, b: Path, trial: int = 1) -> dict:
    """The comparison of an experiment log and a session log (either order): measures per
    side, the gap between the centroids, and every series (JSON-ready)."""
    from swarmcli.session.settings import check_shared_frame

    exp_path, ses_path = order(Path(a), Path(b))
    ses, label, network = session_series(ses_path, trial)
    exp, t0, attrs = experiment_series(exp_path, label)
    scale = attrs.get("scale") or {}
    if scale.get("kind", "scale") == "scale":
        check_shared_frame(f"swarm compare {exp_path} {ses_path}", float(scale["mm_per_px"]),
                           network)
    end = min(float(exp.time_s[-1]), _last_seen(ses))
    if not end > 0:
        raise ParameterError(f"{exp_path} and {ses_path} share no time after their common "
                             "start; allowed: logs that both go on after it")
    exp = exp.until(end)
    # the session's centroid at the experiment's frame times (linear between its frames)
    gx = np.interp(exp.time_s, ses.time_s, ses.centroid_mm[:, 0], right=np.nan)
    gy = np.interp(exp.time_s, ses.time_s, ses.centroid_mm[:, 1], right=np.nan)
    gap = np.hypot(exp.centroid_mm[:, 0] - gx, exp.centroid_mm[:, 1] - gy)
    ses = ses.until(end)
    seen = np.isfinite(gap)
    return {
        "experiment": exp.measures(), "session": {**ses.measures(), "trial": trial,
                                                  "start": label},
        "start_video_s": t0, "window_s": end,
        "gap_mm": {"start": _num(gap[seen][0]) if seen.any() else None,
                   "end": _num(gap[seen][-1]) if seen.any() else None,
                   "mean": _num(gap[seen].mean()) if seen.any() else None,
                   "max": _num(gap[seen].max()) if seen.any() else None},
        "series": {"experiment": _series(exp), "session": _series(ses),
                   "gap_mm": [_num(v) for v in gap]},
    }


def _last_seen(s: Series) -> float:
    ok = np.flatnonzero(np.isfinite(s.centroid_mm).all(axis=1))
    return float(s.time_s[ok[-1]]) if len(ok) else 0.0


def _num(v) -> float | None:
    v = float(v)
    return v if math.isfinite(v) else None


def _series(s: Series) -> dict:
    return {"time_s": [float(v) for v in s.time_s],
            "centroid_mm": [[_num(x), _num(y)] for x, y in s.centroid_mm],
            "distance_mm": [_num(v) for v in s.distance_mm],
            "spread_mm": [[_num(a), _num(b)] for a, b in s.spread_mm]}


def text(d: dict) -> str:
    """The comparison for people: the measures side by side, then the series at ten times."""
    e, s = d["experiment"], d["session"]

    def f(v, spec=".3f"):
        return "-" if v is None else format(v, spec)

    def ax(v):
        return "-" if v is None else f"{v[0]:.3f} x {v[1]:.3f}"

    rows = [("frames", str(e["frames"]), str(s["frames"])),
            ("distance (mm)", f(e["distance_mm"]), f(s["distance_mm"])),
            ("time per mm, start to end (s)", f(e["time_per_mm_s"]), f(s["time_per_mm_s"])),
            ("time per mm, line fit (s)", f(e["fit_time_per_mm_s"]), f(s["fit_time_per_mm_s"])),
            ("line fit r^2", f(e["fit_r2"], ".4f"), f(s["fit_r2"], ".4f")),
            ("spread at start (mm, SD)", ax(e["spread_start_mm"]), ax(s["spread_start_mm"])),
            ("spread at end (mm, SD)", ax(e["spread_end_mm"]), ax(s["spread_end_mm"]))]
    g = d["gap_mm"]
    lines = [f"experiment {e['file']} against session {s['file']} (trial {s['trial']}), from "
             f"{d['start_video_s']:.3f} s of the video, over {d['window_s']:.3f} s",
             f"  {'':30} {'experiment':>15} {'session':>15}"]
    lines += [f"  {name:30} {a:>15} {b:>15}" for name, a, b in rows]
    lines.append(f"  centroids apart (mm): {f(g['start'])} at the start, {f(g['end'])} at the "
                 f"end, mean {f(g['mean'])}, largest {f(g['max'])}")
    se, ss = d["series"]["experiment"], d["series"]["session"]
    lines.append(f"  {'t (s)':>7} {'distance exp':>13} {'distance sim':>13} {'spread exp':>15} "
                 f"{'spread sim':>15} {'apart':>7}")
    times = np.asarray(se["time_s"])
    for k in np.unique(np.linspace(0, len(times) - 1, min(10, len(times))).round().astype(int)):
        t = float(times[k])
        j = int(np.argmin(np.abs(np.asarray(ss["time_s"]) - t)))
        lines.append(f"  {t:7.3f} {f(se['distance_mm'][k]):>13} {f(ss['distance_mm'][j]):>13} "
                     f"{_axes(se['spread_mm'][k]):>15} {_axes(ss['spread_mm'][j]):>15} "
                     f"{f(d['series']['gap_mm'][k]):>7}")
    return "\n".join(lines)


def _axes(v) -> str:
    return "-" if None in v else f"{v[0]:.3f} x {v[1]:.3f}"
