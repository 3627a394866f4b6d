"""An experiment log opened and kept open: its raw layout for ``swarm check``, its masks a frame
at a time for ``swarm replay`` (``schemas/log-v2.md``).

``replay/experiment.py`` reads a log whole (decoded attributes and arrays); a check must also
see what a damaged file holds in place of the spec's parts (a missing group, a (n, 3)
centroid, masks without their region), and a replay of a long video must not hold every mask
in memory. A chunk that cannot be read is a ``LogFileError`` naming the part.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from swarmcli.errors import LogFileError


@dataclass(frozen=True)
class Layout:
    """What an HDF5 dataset is, without reading it."""

    dtype: np.dtype
    shape: tuple[int, ...]
    chunks: tuple[int, ...] | None
    attrs: dict[str, Any]


def _plain(value: Any) -> Any:
    if isinstance(value, bytes):
        try:
            return value.decode()
        except UnicodeDecodeError:
            return value
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    return value


def json_value(value: Any) -> Any:
    """A JSON attribute decoded, or None where it is not a JSON text."""
    if not isinstance(value, str):
        return None
    try:
        return json.loads(value)
    except ValueError:
        return None


class ExperimentFile:
    """An experiment log open for reading (a context manager); nothing is read until asked."""

    def __init__(self, path: str | Path):
        import h5py

        self.path = Path(path)
        try:
            self._h5 = h5py.File(self.path, "r")
        except OSError as e:
            raise LogFileError(f"{self.path}: not a readable HDF5 file ({e})") from None
        try:
            self.attrs = {k: _plain(v) for k, v in self._h5.attrs.items()}
        except (OSError, KeyError, RuntimeError, ValueError) as e:
            self._h5.close()
            raise LogFileError(f"{self.path}: its root attributes cannot be read ({e})") from None

    def __enter__(self) -> ExperimentFile:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        self._h5.close()

    def _node(self, name: str):
        try:
            return self._h5.get(name)
        except (OSError, KeyError, RuntimeError, ValueError) as e:
            raise LogFileError(f"{self.path}: /{name} cannot be opened ({e})") from None

    def group(self, name: str) -> list[str] | None:
        """The member names of group /name, or None where there is no such group."""
        import h5py

        node = self._node(name)
        return sorted(node.keys()) if isinstance(node, h5py.Group) else None

    def layout(self, name: str) -> Layout | None:
        """The dataset at /name, or None where there is none (or it is not a dataset)."""
        import h5py

        node = self._node(name)
        if not isinstance(node, h5py.Dataset):
            return None
        return Layout(node.dtype, tuple(node.shape), node.chunks,
                      {k: _plain(v) for k, v in node.attrs.items()})

    def read(self, name: str, rows: slice | int = slice(None)) -> np.ndarray:
        """Rows of the dataset at /name (all by default)."""
        node = self._node(name)
        if node is None:
            raise LogFileError(f"{self.path}: has no /{name}")
        try:
            return np.asarray(node[rows])
        except (OSError, RuntimeError, ValueError) as e:
            raise LogFileError(f"{self.path}: /{name} cannot be read ({e})") from None

    @property
    def has_masks(self) -> bool:
        return self.layout("masks") is not None

    def mask(self, index: int) -> np.ndarray:
        """Frame ``index``'s mask (h, w) of the region ``mask_region``."""
        return self.read("masks", index)

    @property
    def mask_region(self) -> tuple[int, int, int, int] | None:
        """(x0, y0, x1, y1) of the frame the masks cover, or None where not stored right."""
        lay = self.layout("masks")
        region = None if lay is None else lay.attrs.get("region")
        if (isinstance(region, list) and len(region) == 4
                and all(isinstance(v, int) for v in region)):
            return (region[0], region[1], region[2], region[3])
        return None
