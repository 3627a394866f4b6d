"""Experiment logs: a tracked video as a log of kind ``experiment`` (``schemas/log-v2.md``).

The same file family as a session log (``format = "swarm-log"``), at ``format_version`` 2 with
``kind = "experiment"``: a reader of version 1 refuses it by its version, naming both. One row
per tracked video frame in ``/frames``: ``time`` (s, the video's own clock), ``centroid``
(mm, y up; NaN where nothing was detected), ``centroid_px`` (col, row), ``area`` (mm^2),
``spread`` (major and minor axis as standard deviations, mm), ``orientation`` (degrees of the
major axis from +x, counterclockwise), ``blobs``, ``detected``, ``threshold`` and ``noise``
(contrast, 0-1 of the grey range); optionally ``/masks`` (uint8, one region-sized image per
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
        for name in FRAME_FIELDS:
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


def is_experiment(path: Path) -> bool:
    """Whether an HDF5 file is an experiment log (format swarm-log, kind experiment)."""
    import h5py

    try:
        with h5py.File(path, "r") as f:
            return f.attrs.get("kind") == KIND and f.attrs.get("format") == FORMAT_NAME
    except OSError:
        return False


def read_experiment(path: str | Path, masks: bool = False) -> Experiment:
    """Read an experiment log (``masks``: the masks too, as ``frames["masks"]``)."""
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
        frames = {k: np.asarray(f["frames"][k]) for k in FRAME_FIELDS if k in f["frames"]}
        images = {k: np.asarray(v) for k, v in f["images"].items()} if "images" in f else {}
        if masks and "masks" in f:
            frames["masks"] = np.asarray(f["masks"])
        return Experiment(path, attrs, frames, images, "masks" in f)
