"""Version-4 session logs (schemas/log-v4.md): a session in a 3-D network.

A version-4 log is version 1 with positions (N, 3) and gradients (3,) per frame, and its
positions' ``offset_um`` of three integers. ``structure.frame_defects`` knows the 2-D layout
only; ``frame_defects`` here judges the two datasets that differ in 3-D by the version-4
layout, and ``LogReader`` takes its answer in place of the 2-D one for those two.
"""

from __future__ import annotations

import numpy as np

from swarmcli.replay import format as fmt
from swarmcli.replay import structure

DIMS = 3
AXES = ("x", "y", "z")


def dims_of(version: int) -> int:
    """Position components of a session log of this format version."""
    return DIMS if version == fmt.TUBES_VERSION else 2


def frame_defects(h5, particles: int | None) -> list[structure.Defect]:
    """The defects of /frames/positions and /frames/gradient in a version-4 log."""
    out = []
    group = h5["frames"]
    pos = group["positions"]
    pos_dtype = getattr(getattr(pos, "dtype", None), "name", "")
    specs = {s.name: s for s in fmt.frame_fields(
        pos_dtype if pos_dtype in fmt.POSITION_MISSING else "int16", DIMS)}
    for name in ("positions", "gradient"):
        spec, ds = specs[name], group[name]
        kinds = "f" if np.dtype(spec.dtype).kind == "f" else "iu"
        where = f"/frames/{name}"
        if not structure._is_dataset(ds):
            out.append(structure.Defect("frames", name, f"{where} is not a dataset"))
        elif ds.dtype.kind not in kinds or ds.dtype.names is not None:
            out.append(structure.Defect("frames", name, f"{where} is {ds.dtype}, not "
                                        f"{'float' if kinds == 'f' else 'integer'} values"))
        elif ds.ndim != 1 + len(spec.shape) or ds.shape[-1] != DIMS or (
                name == "positions" and particles is not None and ds.shape[1] != particles):
            want = f"(frames, {particles or 'N'}, 3)" if name == "positions" else "(frames, 3)"
            out.append(structure.Defect("frames", name, f"{where} has shape {ds.shape}, not "
                                        f"{want} (a version-4 log)"))
    if not out:
        if pos_dtype not in fmt.POSITION_MISSING:
            out.append(structure.Defect("frames", "positions", f"/frames/positions is "
                                        f"{pos_dtype}, not int16 or int32"))
        else:
            try:
                offset = np.asarray(pos.attrs["offset_um"])
                ok = offset.shape == (DIMS,) and offset.dtype.kind in "iu"
            except (KeyError, OSError, TypeError, ValueError):
                ok = False
            if not ok:
                out.append(structure.Defect("frames", "positions", "/frames/positions has no "
                                            "offset_um attribute of 3 integers"))
    return out


def v4_defects(h5, defects: list, particles) -> list:
    """A version-4 log's defects: the 2-D checks' less those of positions and gradient, and
    the version-4 checks of those two."""
    n = particles if isinstance(particles, int) and particles >= 1 else None
    keep = [d for d in defects if not (d.part == "frames" and d.name in ("positions",
                                                                        "gradient"))]
    try:
        return keep + frame_defects(h5, n)
    except (KeyError, OSError, RuntimeError, TypeError):
        return defects
