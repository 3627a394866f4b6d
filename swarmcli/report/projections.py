"""Where the chains of 3-D sessions were: the density panel of version-4 logs, in three planes.

A 3-D session (schemas/log-v4.md) has no single plane to bin its chains in, so its density
is three: top (x-y), front (x-z) and side (y-z), each the share of the chain-frames (active
chains, every frame) in each 0.1 mm bin of that projection, the bins that overlap the
projected lumen (``TubeNetwork.projection``) shown, with each trial's centroid track (the
mean position of its active chains, frame by frame) drawn over it. ``panels.density`` hands
3-D logs here; the drawing is ``plots.report``'s.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from swarmcli.core.network.tubes import PLANE_TITLES, PLANES
from swarmcli.errors import ParameterError
from swarmcli.report import stats

VIEWS = tuple(PLANE_TITLES.items())  # (plane, title): top, front, side
AXES = "xyz"


def is_3d_log(path: Path) -> bool:
    """Whether a session log is a 3-D one (format version 4)."""
    from swarmcli.replay.reader import LogReader

    with LogReader(path) as r:
        return r.dims == 3


def one_network(r, path: Path, first: Path, parse, seen: dict):
    """The network of a density's logs (``seen``: state kept between them): parsed (``parse``:
    ``vessels.parse_network`` or ``tubes.parse_tubes``) from the first log, every other one
    checked to be of the same dimensions and network (its recorded SHA-256)."""
    digest = str(r.attrs.get("network_sha256", ""))
    if not seen:
        seen.update(dims=r.dims, digest=digest, network=parse(
            str(r.attrs["network"]), str(r.attrs.get("network_source", path))))
    elif r.dims != seen["dims"]:
        raise ParameterError(f"{path} is a {r.dims}-D session and {first} a {seen['dims']}-D "
                             "one; allowed for a density: logs of one network")
    elif digest != seen["digest"]:
        raise ParameterError(f"{path} is on another network than {first}; allowed for a "
                             "density: logs of one network")
    return seen["network"]


def projections(logs: list[Path], bin_mm: float) -> tuple[str, list[dict], dict, dict]:
    """The ``projections`` panel of 3-D session logs of one network: its title, table rows,
    drawing data and extra numbers (``panels.Panel``'s fields)."""
    from swarmcli.core.network.tubes import parse_tubes
    from swarmcli.replay import format as fmt_
    from swarmcli.replay.reader import LogReader

    seen: dict = {}
    points, tracks, frames = [], [], 0
    for path in logs:
        with LogReader(path) as r:
            network = one_network(r, path, logs[0], parse_tubes, seen)
            by_trial: dict[int, list[np.ndarray]] = {}
            for _, b in r.blocks(names=("positions", "status", "trial")):
                xyz = fmt_.decode_positions(b["positions"], r.offset_um)
                active = b["status"] == 0
                points.append(xyz[active])
                frames += len(b["status"])
                n = active.sum(axis=1)
                centre = np.full((len(n), 3), np.nan)
                some = n > 0
                centre[some] = ((xyz * active[..., None]).sum(axis=1)[some]
                                / n[some, None])
                for k in np.unique(b["trial"]):
                    by_trial.setdefault(int(k), []).append(centre[b["trial"] == k])
            label = str(r.attrs.get("participant", "")) or path.stem
            for k, parts in sorted(by_trial.items()):
                tracks.append({"label": f"{label} trial {k}",
                               "centroid_mm": np.concatenate(parts) * 1e3})
    assert network is not None
    xyz = np.concatenate(points) * 1e3 if points else np.zeros((0, 3))
    lo, hi = (network.bounds_m() * 1e3).T
    edges = [np.arange(math.floor(lo[i] / bin_mm) - 1, math.ceil(hi[i] / bin_mm) + 2) * bin_mm
             for i in range(3)]
    planes, rows = {}, []
    for plane, title in VIEWS:
        planes[plane] = _plane(network, plane, title, xyz, edges, bin_mm, rows)
    total = len(xyz)
    return (f"where the chains were ({network.name}, 3-D)", rows,
            {"network": network, "planes": planes, "tracks": tracks},
            {"bin_mm": bin_mm, "chain_frames": int(total), "frames": frames,
             "logs": [str(p) for p in logs]})


def _plane(network, plane: str, title: str, xyz: np.ndarray, edges: list[np.ndarray],
           bin_mm: float, rows: list[dict]) -> dict:
    """One projection's histogram, the bins over the projected lumen, and its table rows."""
    import shapely

    a, b = PLANES[plane]
    ex, ey = edges[a], edges[b]
    counts = stats.density(xyz[:, [a, b]], ex, ey)
    cx, cy = np.meshgrid((ex[:-1] + ex[1:]) / 2e3, (ey[:-1] + ey[1:]) / 2e3)
    h = bin_mm / 2e3
    inside = shapely.intersects(network.projection(plane),
                                shapely.box(cx - h, cy - h, cx + h, cy + h))
    total = counts.sum()
    share = counts * 100.0 / total if total > 0 else counts
    iy, ix = np.nonzero(inside & (counts > 0))
    na, nb = AXES[a], AXES[b]
    rows += [{"plane": plane, "u_axis": na, "v_axis": nb,
              "u_mm": round(float(cx[j, i]) * 1e3, 6), "v_mm": round(float(cy[j, i]) * 1e3, 6),
              "count": int(counts[j, i]), "share_percent": float(share[j, i])}
             for j, i in zip(iy, ix, strict=True)]
    return {"title": title, "axes": (a, b), "labels": (f"{na} (mm)", f"{nb} (mm)"),
            "edges_u_mm": ex, "edges_v_mm": ey, "share": share, "inside": inside}
