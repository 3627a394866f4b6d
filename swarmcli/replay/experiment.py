"""Experiment logs: a tracked video as a log of kind ``experiment`` (``schemas/log-v2.md``).

The same file family as a session log (``format = "swarm-log"``), at ``format_version`` 2 with
``kind = "experiment"``: a reader of version 1 refuses it by its version, naming both. One row
per tracked video frame in ``/frames``: ``time`` (s, the video's own clock), ``centroid``
(mm, y up; NaN where nothing was detected), ``centroid_px`` (col, row), ``area`` (mm^2),
``spread`` (major and minor axis as standard deviations, mm), ``orientation`` (degrees of the
major axis from +x, counterclockwise), ``blobs``, ``detected``, ``threshold`` and ``noise``
(contrast, 0-1 of the grey range), and for a video registered to a network ``vessel_share``
and ``outlet_share`` (of each frame's weight, per vessel and outlet end region; the
``network`` attribute names them); optionally ``/masks`` (uint8, one region-sized image per
frame, gzip) with the region's corner as attribute; ``/images`` the background and the first
and last frames (for previews). Root attributes: the video's name, path, size, frame count,
rate, codec and SHA-256, every tracking option and the scale (JSON), and the summary (JSON).

The file is written whole under a temporary name and renamed, so a failure leaves nothing.
"""

from __future__ import annotations

import hashlib
import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from swarmcli.errors import TrackError

FORMAT_NAME = "swarm-log"
EXPERIMENT_VERSION = 2
KIND = "experiment"
FRAME_FIELDS = ("time", "centroid", "centroid_px", "area", "spread", "orientation", "blobs",
                "detected", "threshold", "noise")
# written only for a video registered to a network (swarm track --network); a log without
# them (any log before them) reads as before
SHARE_FIELDS = ("vessel_share", "outlet_share")


def sha256_of(path: Path, chunk: int = 1 << 20) -> str:
    """The SHA-256 of a file, or of a folder's frames in order (names and bytes)."""
    h = hashlib.sha256()
    files = sorted(p for p in path.iterdir() if p.is_file()) if path.is_dir() else [path]
    for f in files:
        if path.is_dir():
            h.update(f.name.encode())
        with open(f, "rb") as fh:
            while block := fh.read(chunk):
                h.update(block)
    return h.hexdigest()


def write_experiment(path: Path, frames: dict[str, np.ndarray], attrs: dict[str, Any],
                     images: dict[str, np.ndarray], masks: np.ndarray | None = None,
                     region: tuple[int, int, int, int] = (0, 0, 0, 0)) -> Path:
    """Write an experiment log at ``path`` whole (see the module); returns the path."""
    import h5py

    from swarmcli.fileio import atomic_path

    with atomic_path(Path(path), f"the experiment log {path}", error=TrackError) as tmp, \
            h5py.File(tmp, "w") as f:
        f.attrs["format"] = FORMAT_NAME
        f.attrs["format_version"] = EXPERIMENT_VERSION
        f.attrs["kind"] = KIND
        f.attrs["state"] = "closed"
        f.attrs["created"] = time.strftime("%Y-%m-%dT%H:%M:%S%z")
        for k, v in attrs.items():
            f.attrs[k] = json.dumps(v) if isinstance(v, (dict, list)) else v
        g = f.create_group("frames")
        for name in (*FRAME_FIELDS, *(k for k in SHARE_FIELDS if k in frames)):
            a = np.asarray(frames[name])
            if a.dtype == bool:
                a = a.astype(np.uint8)
            g.create_dataset(name, data=a)
        im = f.create_group("images")
        for name, a in images.items():
            if a is not None:
                im.create_dataset(name, data=np.asarray(a, np.float32), compression="gzip",
                                  compression_opts=4)
        if masks is not None:
            d = f.create_dataset("masks", data=masks, compression="gzip", compression_opts=4,
                                 shuffle=True, chunks=(1, *masks.shape[1:]))
            d.attrs["region"] = list(region)
    return Path(path)


@dataclass
class Experiment:
    """An experiment log read back: its attributes (JSON ones decoded) and arrays."""

    path: Path
    attrs: dict[str, Any]
    frames: dict[str, np.ndarray]
    images: dict[str, np.ndarray]
    has_masks: bool

    @property
    def summary(self) -> dict:
        return self.attrs.get("summary", {})

    @property
    def network(self) -> dict | None:
        """The registered network's description (name, goal, vessel and outlet names, the
        end regions), or None for a log without one."""
        return self.attrs.get("network")

    def shares(self) -> dict[str, dict[str, np.ndarray]] | None:
        """Per frame, the share (0-1) of the weight in each outlet's end region and in each
        vessel, by name (``{"outlets": {name: (n,)}, "vessels": {...}}``), or None."""
        net = self.network
        if net is None or not all(k in self.frames for k in SHARE_FIELDS):
            return None
        return {"outlets": dict(zip(net["outlets"], self.frames["outlet_share"].T,
                                    strict=True)),
                "vessels": dict(zip(net["vessels"], self.frames["vessel_share"].T,
                                    strict=True))}


def is_experiment(path: str | Path) -> bool:
    """Whether ``path`` is an experiment log (a regular HDF5 file of format swarm-log and
    kind experiment); never opens anything else (a FIFO would block)."""
    import os
    import stat

    import h5py

    from swarmcli.fileio import is_hdf5

    try:
        if not stat.S_ISREG(os.stat(path).st_mode) or not is_hdf5(path):
            return False
    except OSError:
        return False
    try:
        with h5py.File(path, "r") as f:
            return f.attrs.get("kind") == KIND and f.attrs.get("format") == FORMAT_NAME
    except (OSError, KeyError, RuntimeError, ValueError):  # a corrupt root: LogReader says so
        return False


def read_experiment(path: str | Path, masks: bool = False, images: bool = True) -> Experiment:
    """Read an experiment log (``masks``: the masks too, as ``frames["masks"]``; ``images``:
    the background and first and last frames, which ``info`` and ``export`` do not need)."""
    import h5py

    path = Path(path)
    try:
        f = h5py.File(path, "r")
    except OSError as e:
        raise TrackError(f"{path}: not an HDF5 experiment log ({e})") from None
    with f:
        if f.attrs.get("format") != FORMAT_NAME or f.attrs.get("kind") != KIND:
            raise TrackError(f"{path}: not an experiment log (format "
                             f"{f.attrs.get('format')!r}, kind {f.attrs.get('kind')!r})")
        version = int(f.attrs.get("format_version", 0))
        if version != EXPERIMENT_VERSION:
            raise TrackError(f"{path}: an experiment log of version {version}; this swarm "
                             f"reads version {EXPERIMENT_VERSION}")
        attrs: dict[str, Any] = {}
        for k, v in f.attrs.items():
            if isinstance(v, bytes):
                v = v.decode()
            if isinstance(v, str) and v[:1] in "{[":
                try:
                    v = json.loads(v)
                except ValueError:
                    pass
            attrs[k] = v.item() if isinstance(v, np.generic) else v
        frames = {k: np.asarray(f["frames"][k]) for k in (*FRAME_FIELDS, *SHARE_FIELDS)
                  if k in f["frames"]}
        stills = ({k: np.asarray(v) for k, v in f["images"].items()}
                  if images and "images" in f else {})
        if masks and "masks" in f:
            frames["masks"] = np.asarray(f["masks"])
        return Experiment(path, attrs, frames, stills, "masks" in f)


def describe(path: str | Path) -> dict:
    """What ``swarm info --json`` prints for an experiment log."""
    import os

    exp = read_experiment(path, images=False)
    a, fr = exp.attrs, exp.frames
    t = fr["time"]
    return {
        "path": str(path), "format": a["format"], "format_version": a["format_version"],
        "kind": a["kind"], "state": a["state"], "created": a.get("created"),
        "swarm_version": a.get("swarm_version"), "file_bytes": os.path.getsize(path),
        "video": {k[6:]: a[k] for k in sorted(a) if k.startswith("video_")},
        "frames": int(len(t)), "duration_s": float(t[-1] - t[0]) if len(t) else 0.0,
        "detected_frames": int(np.count_nonzero(fr["detected"])),
        "masks": exp.has_masks, "tracking": a.get("tracking"), "scale": a.get("scale"),
        "summary": exp.summary,
        **({"network": _network_info(exp)} if exp.network is not None else {}),
    }


def _network_info(exp: Experiment) -> dict:
    """``swarm info``'s network part: the registered network, the goal and the end shares."""
    net = dict(exp.network or {})
    s = exp.summary.get("shares") or {}
    return {"name": net.get("name"), "source": net.get("source"), "goal": net.get("goal"),
            "end_region": net.get("end_region"), "vessels": net.get("vessels"),
            "outlets": net.get("outlets"), "success_percent": s.get("success_percent"),
            "at_s": s.get("at_s"), "outlets_percent": s.get("outlets_percent"),
            "vessels_percent": s.get("vessels_percent"),
            "in_network_percent": s.get("in_network_percent")}


def text(d: dict) -> str:
    """``swarm info`` of an experiment log, for people."""
    s, v = d["summary"], d["video"]
    lines = [
        f"{d['path']}: {d['format']} v{d['format_version']}, experiment, "
        f"{d['file_bytes'] / 1e3:.0f} kB, written by swarm {d['swarm_version']} "
        f"({d['created']})",
        f"  video: {v.get('name')} ({v.get('kind')}{', ' + v['codec'] if v.get('codec') else ''}"
        f"), {v.get('width')}x{v.get('height')} px at {v.get('fps'):g} fps, sha256 "
        f"{str(v.get('sha256'))[:16]}...",
        f"  frames: {d['frames']} over {d['duration_s']:.2f} s, particles in "
        f"{d['detected_frames']}" + ("; masks kept" if d["masks"] else ""),
        f"  scale: {json.dumps(d['scale'])}",
        f"  tracking: {json.dumps(d['tracking'])}",
    ]
    if s:
        tpm = s.get("time_per_mm_s")
        lines.append(f"  motion: {s['distance_mm']:.3f} mm from {s['start_s']:.2f} s to "
                     f"{s['end_s']:.2f} s: " + (f"{tpm:.3f} s per mm" if tpm else "none")
                     + (f"; line fit {s['fit_time_per_mm_s']:.3f} s per mm (r^2 "
                        f"{s['fit_r2']:.4f})" if s.get("fit_time_per_mm_s") else ""))
    net = d.get("network")
    if net:
        def pct(v) -> str:
            return "-" if v is None else f"{v:.1f}%"

        lines.append(f"  network: {net['name']}, goal {net['goal']}: {pct(net['success_percent'])}"
                     f" of the particles' weight at the goal at {net['at_s'] or 0:.2f} s")
        lines.append("  outlets: " + ", ".join(f"{k} {pct(v)}" for k, v in
                                               (net["outlets_percent"] or {}).items()))
        lines.append("  vessels: " + ", ".join(f"{k} {pct(v)}" for k, v in
                                               (net["vessels_percent"] or {}).items())
                     + f"; in the network {pct(net['in_network_percent'])}")
    return "\n".join(lines)


CSV_NAME = "frames.csv"
COLUMNS = ("time_s", "centroid_x_mm", "centroid_y_mm", "area_mm2", "spread_major_mm",
           "spread_minor_mm", "orientation_deg", "blobs", "detected", "centroid_col_px",
           "centroid_row_px", "threshold", "noise")


def _columns(fr: dict[str, np.ndarray], net: dict | None = None) -> dict[str, np.ndarray]:
    """The export's columns: COLUMNS, then with a registered network each outlet's and
    vessel's share (``outlet_share_NAME``, ``vessel_share_NAME``, 0-1)."""
    cols = dict(zip(COLUMNS, (
        fr["time"], fr["centroid"][:, 0], fr["centroid"][:, 1], fr["area"], fr["spread"][:, 0],
        fr["spread"][:, 1], fr["orientation"], fr["blobs"], fr["detected"],
        fr["centroid_px"][:, 0], fr["centroid_px"][:, 1], fr["threshold"], fr["noise"]),
        strict=True))
    if net is not None and all(k in fr for k in SHARE_FIELDS):
        for kind, names in (("outlet", net["outlets"]), ("vessel", net["vessels"])):
            for k, name in enumerate(names):
                cols[f"{kind}_share_{name}"] = fr[f"{kind}_share"][:, k]
    return cols


def export_experiment(path: str | Path, kind: str, out: Path, every: int = 1
                      ) -> list[str]:
    """Write an experiment log's frames as ``out``/frames.csv and meta.json (csv) or one npz
    archive (arrays by column name, ``meta`` a JSON text); the caller checked ``out``."""
    from swarmcli.fileio import atomic_path, write_atomic

    exp = read_experiment(path, images=False)
    cols = {k: v[::every] for k, v in _columns(exp.frames, exp.network).items()}
    meta = json.dumps({"attributes": exp.attrs, "summary": exp.summary}, indent=1,
                      allow_nan=False, default=str)
    if kind == "npz":
        with atomic_path(out, error=TrackError) as tmp, open(tmp, "wb") as fh:
            np.savez_compressed(fh, **cols, meta=np.array(meta))
        return [out.name]
    out.mkdir(exist_ok=True)
    rows = [",".join(cols)]
    for i in range(len(cols["time_s"])):
        rows.append(",".join("" if v.dtype.kind == "f" and not np.isfinite(v[i])
                             else (f"{v[i]:.9g}" if v.dtype.kind == "f" else str(int(v[i])))
                             for v in cols.values()))
    write_atomic(out / CSV_NAME, "\n".join(rows) + "\n", error=TrackError)
    write_atomic(out / "meta.json", meta + "\n", error=TrackError)
    return [CSV_NAME, "meta.json"]
