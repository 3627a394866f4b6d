"""A drawing's vessels, centre lines or filled outlines (rasterised, then the picture's way)."""

from __future__ import annotations

import math

import numpy as np

from swarmcli.errors import ParameterError
from swarmcli.importers.graph import CentreLines
from swarmcli.importers.image import MAX_PIXELS
from swarmcli.importers.vector import lines_from_polylines


def rasterise(outlines: list[np.ndarray], pixel_mm: float
              ) -> tuple[np.ndarray, tuple[float, float]]:
    """The mask of the outlines (even-odd: an outline inside another is a hole), row 0 at the
    top, and its origin (mm): the outlines' bounding box, so that their ends lie on its border."""
    from skimage.draw import polygon

    xy = np.concatenate(outlines)
    x0, y0 = xy.min(axis=0)
    x1, y1 = xy.max(axis=0)
    w, h = math.ceil((x1 - x0) / pixel_mm), math.ceil((y1 - y0) / pixel_mm)
    if w * h > MAX_PIXELS:
        raise ParameterError(f"--pixel-um {pixel_mm * 1000:g}: the outlines would need {w} x "
                             f"{h} pixels; allowed: at most {MAX_PIXELS:,} (a larger --pixel-um)")
    mask = np.zeros((h, w), dtype=bool)
    for ring in outlines:
        cols = (ring[:, 0] - x0) / pixel_mm - 0.5
        rows = h - (ring[:, 1] - y0) / pixel_mm - 0.5
        rr, cc = polygon(rows, cols, shape=mask.shape)
        mask[rr, cc] ^= True
    return mask, (float(x0), float(y0))


def lines_from_drawing(lines: list, outlines: list, frame, pixel_um: float | None
                       ) -> tuple[CentreLines, object]:
    """Centre lines from stroked polylines, or from filled outlines through a raster; returns
    (centre lines, (mask, extent) or None)."""
    from swarmcli.importers.image import clean_mask, lines_from_mask

    if lines:
        xy = np.concatenate([p for p, _ in lines])
        box = (*xy.min(axis=0), *xy.max(axis=0))
        notes = [f"ignored {len(outlines)} filled outline(s) beside the centre lines"] \
            if outlines else []
        return lines_from_polylines(lines, frame or box, notes=notes), None
    if pixel_um is not None and not (math.isfinite(pixel_um) and pixel_um > 0):
        raise ParameterError(f"--pixel-um {pixel_um:g}; allowed: a number above 0")
    pixel_mm = (pixel_um or 10.0) / 1000
    mask, origin = rasterise(outlines, pixel_mm)
    mask, notes = clean_mask(mask)
    centre = lines_from_mask(mask, pixel_mm, origin_mm=origin)
    centre.notes[:0] = [f"rasterised {len(outlines)} filled outline(s) at "
                        f"{pixel_mm * 1000:g} um per pixel", *notes]
    h, w = mask.shape
    extent = (origin[0], origin[0] + w * pixel_mm, origin[1], origin[1] + h * pixel_mm)
    return centre, (mask, extent)
