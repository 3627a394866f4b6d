"""Vessel centre lines from a picture: threshold, skeleton, distance transform (scikit-image).

The vessels are the bright pixels (or the dark ones) after a threshold (Otsu's by default);
specks apart from the largest connected region and small holes in it are ignored. The
skeleton gives the centre lines, twice the distance to the nearest background pixel along it
the widths. Skeleton pixels with three or more neighbours are junctions (touching ones merged
into one node), each moved to where its legs' straight centre lines cross (``_crossing``);
terminal branches shorter than ``min_branch`` (default 1.5 local widths) are spurs of the
thinning and are pruned; free ends are extended along the vessel to its tip (the skeleton
stops about half a width short of it). Pixel (row r, column c) has its centre at
x = (c + 0.5) s, y = (H - r - 0.5) s mm: the origin at the bottom-left corner, y up.
"""

from __future__ import annotations

import math
from pathlib import Path as FilePath

import numpy as np

from swarmcli.errors import ParameterError
from swarmcli.importers.graph import CentreLines, Path

MAX_PIXELS = 40_000_000  # a picture (or a drawing's raster) of at most this many pixels
STRAIGHT_PX = 1.0  # a leg's first piece is straight if within this of its fitted line
NEIGHBOURS = [(-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1)]


def _too_large(path: str | FilePath, h: int, w: int) -> ParameterError:
    return ParameterError(f"image {path}: {w} x {h} pixels; allowed: at most {MAX_PIXELS:,} "
                          "pixels (a smaller or scaled-down picture)")


def _check_size(path: str | FilePath) -> None:
    """Refuse a picture of more than MAX_PIXELS from its header, before it is decoded (a
    decompression bomb: a small file of a huge picture). Pillow reads the header only; one
    it cannot open is left to the reader."""
    from PIL import Image

    limit, Image.MAX_IMAGE_PIXELS = Image.MAX_IMAGE_PIXELS, None  # we check the size here
    try:
        with Image.open(str(path)) as picture:
            w, h = picture.size
    except Exception:  # noqa: BLE001 - not a picture Pillow knows: imread says why
        return
    finally:
        Image.MAX_IMAGE_PIXELS = limit
    if w * h > MAX_PIXELS:
        raise _too_large(path, h, w)


def read_gray(path: str | FilePath) -> tuple[np.ndarray, float]:
    """The picture as grey levels (float) and its full-scale value (255 for 8-bit, 1 for float).

    Refused with one line: more than MAX_PIXELS pixels, or a pixel that is NaN or infinite."""
    from PIL import Image
    from skimage import io

    _check_size(path)
    try:
        image = io.imread(str(path))
    except (OSError, ValueError, SyntaxError, Image.DecompressionBombError) as e:
        raise ParameterError(f"image {path}: cannot be read as a picture ({e})") from None
    if image.size > MAX_PIXELS * (1 if image.ndim < 3 else image.shape[-1]):
        raise _too_large(path, *image.shape[:2])
    full = float(np.iinfo(image.dtype).max) if image.dtype.kind in "ui" else 1.0
    image = image.astype(np.float64)
    bad = int(np.count_nonzero(~np.isfinite(image)))
    if bad:
        raise ParameterError(f"image {path}: {bad} of its {image.size} values are NaN or "
                             "infinite; allowed: a picture of finite grey levels")
    if image.ndim == 3:
        if image.shape[2] == 4:  # transparent pixels count as black
            image = image[..., :3] * (image[..., 3:] / full)
        image = image[..., :3] @ np.array([0.2125, 0.7154, 0.0721]) if image.shape[2] >= 3 \
            else image[..., 0]
    if image.ndim != 2 or min(image.shape) < 3:
        raise ParameterError(f"image {path}: shape {image.shape}; allowed: a 2-D picture of at "
                             "least 3 x 3 pixels")
    return image, full


def vessel_mask(image: np.ndarray, full: float, threshold: float | None = None,
                dark: bool = False) -> tuple[np.ndarray, float]:
    """The vessel pixels and the threshold used (in the image's units). ``threshold`` in 0..1
    is a fraction of full scale, above 1 a grey level (0..255 for 8-bit pictures)."""
    from skimage.filters import threshold_otsu

    if threshold is None:
        if float(image.max()) - float(image.min()) <= 1e-12 * max(full, 1.0):
            raise ParameterError("the image is one flat grey: no vessel pixels to find")
        level = float(threshold_otsu(image))
    else:
        if not (math.isfinite(threshold) and 0 <= threshold <= full):
            raise ParameterError(f"--threshold {threshold:g}; allowed: 0 to 1 (a fraction of "
                                 f"full scale) or a grey level up to {full:g}")
        level = threshold * full if threshold <= 1 else threshold
    mask = image < level if dark else image > level
    return mask, level


def clean_mask(mask: np.ndarray) -> tuple[np.ndarray, list[str]]:
    """The largest 8-connected region with its small holes filled; notes on what was dropped."""
    from scipy import ndimage

    labels, count = ndimage.label(mask, structure=np.ones((3, 3)))
    if count == 0:
        raise ParameterError("no vessel pixels after the threshold; allowed: a picture with "
                             "vessels brighter than the background (or darker, with --dark)")
    if mask.all():
        raise ParameterError("every pixel is a vessel pixel after the threshold; try --dark "
                             "or --threshold")
    sizes = np.bincount(labels.ravel())[1:]
    keep = labels == int(np.argmax(sizes)) + 1
    notes = []
    if count > 1:
        notes.append(f"ignored {count - 1} speck(s) apart from the vessels "
                     f"({int(sizes.sum() - sizes.max())} pixels)")
    holes = ndimage.binary_fill_holes(keep) & ~keep
    hole_labels, n_holes = ndimage.label(holes)
    if n_holes:  # holes a few pixels across are noise; larger ones are loops of the network
        hole_sizes = np.bincount(hole_labels.ravel())[1:]
        small = np.flatnonzero(hole_sizes <= 16) + 1
        keep |= np.isin(hole_labels, small)
    return keep, notes


def _neighbours(on: set, p: tuple[int, int]) -> list[tuple[int, int]]:
    return [(p[0] + dr, p[1] + dc) for dr, dc in NEIGHBOURS if (p[0] + dr, p[1] + dc) in on]


def skeleton_graph(skeleton: np.ndarray) -> tuple[list[np.ndarray], list[tuple[int, int, list]]]:
    """Nodes (each an array of its pixels) and edges (node, node, pixel path between them)."""
    on = set(zip(*np.nonzero(skeleton), strict=True))
    on = {(int(r), int(c)) for r, c in on}
    special = {p for p in on if len(_neighbours(on, p)) != 2}
    node_of: dict[tuple[int, int], int] = {}
    nodes: list[np.ndarray] = []
    for p in special:  # touching special pixels are one node
        if p in node_of:
            continue
        group, todo = [p], [p]
        node_of[p] = len(nodes)
        while todo:
            for q in _neighbours(on, todo.pop()):
                if q in special and q not in node_of:
                    node_of[q] = len(nodes)
                    group.append(q)
                    todo.append(q)
        nodes.append(np.array(group, dtype=float))
    edges: list[tuple[int, int, list]] = []
    visited: set = set()
    direct: set = set()

    def walk(start_node: int, first: tuple[int, int], prev: tuple[int, int]) -> None:
        path, cur = [prev], first
        while cur not in node_of:  # cur has exactly two neighbours: where it came from, next
            visited.add(cur)
            path.append(cur)
            cur = next(q for q in _neighbours(on, cur) if q != path[-2])
        path.append(cur)
        if node_of[cur] != start_node or len(path) > 4:  # not a knot of pixel noise
            edges.append((start_node, node_of[cur], path))

    def rings_left() -> list[tuple[int, int]]:
        return [p for p in on if p not in node_of and p not in visited]

    while True:
        for p, k in list(node_of.items()):
            for q in _neighbours(on, p):
                if q in node_of:
                    pair = frozenset((k, node_of[q]))
                    if node_of[q] != k and pair not in direct:
                        direct.add(pair)
                        edges.append((k, node_of[q], [p, q]))
                elif q not in visited:
                    walk(k, q, p)
        left = rings_left()
        if not left:
            break
        p = left[0]  # a ring without a junction: one of its pixels becomes a node
        node_of[p] = len(nodes)
        nodes.append(np.array([p], dtype=float))
    return nodes, edges


def _merge_chains(nodes: list, edges: list) -> list:
    """Join edges through nodes where exactly two meet (left by pruning, or pixel noise)."""
    while True:
        degree: dict[int, list[int]] = {}
        for i, (a, b, _) in enumerate(edges):
            degree.setdefault(a, []).append(i)
            degree.setdefault(b, []).append(i)
        k = next((n for n, es in degree.items() if len(es) == 2 and es[0] != es[1]), None)
        if k is None:
            return edges
        i, j = degree[k]
        a, b, pi = edges[i]
        c, d, pj = edges[j]
        pi = pi if b == k else pi[::-1]
        pj = pj if c == k else pj[::-1]
        first, last = (a if b == k else b), (d if c == k else c)
        edges = [e for n, e in enumerate(edges) if n not in (i, j)]
        edges.append((first, last, pi + pj[1:]))


def _length(pixels: list) -> float:
    p = np.asarray(pixels, dtype=float)
    return float(np.sum(np.hypot(*np.diff(p, axis=0).T)))


def prune(nodes: list, edges: list, radius: np.ndarray, min_branch_px: float | None) -> list:
    """Remove terminal branches shorter than min_branch (default 1.5 widths at their junction)
    until none is left; never the last branch."""
    while True:
        edges = _merge_chains(nodes, edges)
        degree: dict[int, int] = {}
        for a, b, _ in edges:
            degree[a] = degree.get(a, 0) + 1
            degree[b] = degree.get(b, 0) + 1
        spurs = []
        for i, (a, b, pixels) in enumerate(edges):
            ends = [n for n in (a, b) if degree[n] == 1]
            if len(ends) != 1 or a == b:
                continue
            junction = pixels[-1] if degree[a] == 1 else pixels[0]
            limit = min_branch_px if min_branch_px is not None else 3.0 * radius[junction]
            if _length(pixels) < limit:
                spurs.append((_length(pixels), i))
        if not spurs or len(edges) <= 1:
            return edges
        edges = [e for n, e in enumerate(edges) if n != min(spurs)[1]]


def _cut_tip(pixels: list, radius: np.ndarray) -> list:
    """The path without its last 1.5 widths: there the skeleton bends towards a corner of
    the vessel's end (an oblique cut by the image border bends it furthest)."""
    tip = pixels[-1]
    for k in range(len(pixels) - 1, 1, -1):
        if math.dist(pixels[k], tip) >= 3 * radius[tuple(pixels[k])]:
            return pixels[:k + 1]
    return pixels[:2] if len(pixels) > 2 else pixels


def _extend(pixels: list, mask: np.ndarray, radius: np.ndarray) -> np.ndarray:
    """The end point of a free end moved along the vessel to its tip (float row, column).

    The direction is the line fitted through the last stretch of the skeleton (about two
    widths, not the last pixel's step), and the walk starts from the skeleton's end projected
    onto it: a slanted skeleton's end pixel lies up to a pixel beside the centre line. The tip
    is the last point of that line whose nearest pixel is a vessel pixel (to a twentieth of
    a pixel): on average the vessel's edge, across the pixel grid, at any slant."""
    p = np.asarray(pixels, dtype=float)
    tip = p[-1]
    reach = max(2.0, 4 * radius[tuple(pixels[-1])])
    stretch = p[np.hypot(*(p - tip).T) <= reach]
    if len(stretch) >= 3:
        mid = stretch.mean(axis=0)
        d = np.linalg.svd(stretch - mid, full_matrices=False)[2][0]
        if (tip - stretch[0]) @ d < 0:
            d = -d
        tip = mid + ((tip - mid) @ d) * d
    else:
        d = tip - p[0]
        if np.hypot(*d) < 1e-9:
            return tip
        d = d / np.hypot(*d)
    h, w = mask.shape
    step = 0.05
    x = tip.copy()
    for _ in range(int(4 * reach / step) + 100):
        y = x + step * d
        r, c = int(round(y[0])), int(round(y[1]))
        if not (0 <= r < h and 0 <= c < w and mask[r, c]):
            break
        x = y
    x = x + 0.5 * step * d
    return _to_border(np.clip(x, -0.5, [h - 0.5, w - 0.5]), mask, radius[tuple(pixels[-1])])


def _to_border(tip: np.ndarray, mask: np.ndarray, r: float) -> np.ndarray:
    """The end of a vessel that runs on to the image's border: where the middle of its cut
    by the border lies (for a straight vessel, where its centre line meets the border, at any
    slant), if the tip lies within a width (2 r) of that side; other tips as they are. (The
    walk along the last straight stretch stops short of the border at a curved vessel's end,
    which leaves the vessel through its side.) The middle is that of the vessel's run of pixels
    in each of the lines (rows or columns) next to the border, fitted by a straight line out to
    the border: one line's run is up to a pixel off at a slant."""
    h, w = mask.shape
    # the four sides: distance to the tip, the line of pixels at depth k, its (row, column)
    # at depth k and position t along it, the tip's position along it
    sides = ((tip[0] + 0.5, lambda k: mask[k, :], lambda k, t: (k, t), tip[1], h),
             (h - 0.5 - tip[0], lambda k: mask[h - 1 - k, :], lambda k, t: (h - 1 - k, t),
              tip[1], h),
             (tip[1] + 0.5, lambda k: mask[:, k], lambda k, t: (t, k), tip[0], w),
             (w - 0.5 - tip[1], lambda k: mask[:, w - 1 - k], lambda k, t: (t, w - 1 - k),
              tip[0], w))
    gap, line_at, rc_at, along, lines = min(sides, key=lambda side: side[0])
    if gap > 2 * r:
        return tip
    depth = min(max(2, int(round(r))), lines)
    middles = []
    for k in range(depth):
        runs = np.flatnonzero(np.diff(np.concatenate([[0], line_at(k).astype(np.int8), [0]])))
        near = [(a + b - 1) / 2 for a, b in zip(runs[::2], runs[1::2], strict=True)
                if a - 2 * r <= along <= b - 1 + 2 * r]
        if not near:
            break
        along = min(near, key=lambda m: abs(m - along))
        middles.append((k, along))
    if not middles:
        return tip  # a dead end near the border, not a vessel that runs on to it
    if len(middles) == 1:
        return np.array(rc_at(-0.5, middles[0][1]), dtype=float)
    k, m = np.array(middles, dtype=float).T
    slope, at = np.polyfit(k, m, 1)
    return np.array(rc_at(-0.5, at - 0.5 * slope), dtype=float)


def _clamp_ends(widths: np.ndarray, arc: np.ndarray, radii: tuple[float, float]) -> None:
    """Widths near a node read the inscribed circle of the junction (too wide) or of the
    tip (too narrow): use the first width beyond that circle instead."""
    for end, r in enumerate(radii):
        s = arc if end == 0 else arc[-1] - arc
        inside = s < r
        outside = np.flatnonzero(~inside)
        if len(outside) and inside.any():
            widths[inside] = widths[outside[0] if end == 0 else outside[-1]]


def _smooth(rc: np.ndarray, half: int = 2) -> np.ndarray:
    """Pixel steps averaged over 2 half + 1 samples (fewer near the ends, which stay put):
    the staircase of a slanted skeleton is not a bend of the vessel."""
    n = len(rc)
    if n < 3:
        return rc
    c = np.concatenate([np.zeros((1, 2)), np.cumsum(rc, axis=0)])
    i = np.arange(n)
    k = np.minimum(np.minimum(i, n - 1 - i), half)
    return (c[i + k + 1] - c[i - k]) / (2 * k + 1)[:, None]


def _radius(distance: np.ndarray, rc: np.ndarray) -> float:
    """The distance to the nearest wall (px) at the pixel of a float (row, column)."""
    h, w = distance.shape
    r, c = (int(min(max(round(v), 0), m - 1)) for v, m in zip(rc, (h, w), strict=True))
    return float(distance[r, c])


def _straighten(rc: np.ndarray, end: int, d: np.ndarray, first: np.ndarray) -> None:
    """Samples of a leg between its (moved) junction node ``rc[end]`` and the start ``first``
    of its straight piece, where the skeleton bends towards where its branches met, moved
    onto the straight line from the node along ``d`` (their widths are kept)."""
    seq = rc if end == 0 else rc[::-1]  # a view: the leg from the node outwards
    node = seq[0].copy()
    stop = (first - node) @ d
    t = (seq[1:] - node) @ d
    bent = np.flatnonzero(np.cumsum(t >= stop) == 0)  # up to the first sample at ``first``
    if len(bent):
        along = np.maximum.accumulate(t[bent])
        seq[1 + bent] = node + along[:, None] * d


def _crossing(n: int, edges: list, tracks: list, node: np.ndarray, mask: np.ndarray,
              distance: np.ndarray) -> tuple[np.ndarray, dict]:
    """A junction where its vessels' centre lines cross, and for each leg (edge, end) its
    direction away from it and where its straight piece starts (float row, column).

    The skeleton's branches meet where the inscribed circle touches all the walls, which in a
    narrow Y lies well downstream of the crossing of the drawn centre lines (0.4 mm for two
    1 mm vessels at 60 degrees). Each leg's first straight piece (from one to three widths
    from the skeleton's node, clear of the junction's bend and of a free end's tip) gives a
    line, unless it strays more than STRAIGHT_PX from it (a leg that curves at once); the
    node moves to the point nearest to those lines (least squares), if there are two or more
    that are not parallel and that point lies inside the vessels, within two widths of the
    skeleton's node. Otherwise the node stays, and no leg's direction is returned."""
    legs: dict[tuple[int, int], tuple[np.ndarray, np.ndarray]] = {}
    lines = []
    for e, (a, b, _) in enumerate(edges):
        for i, m in ((0, a), (-1, b)):
            if m != n:
                continue
            rc, wid = tracks[e]
            seq = rc if i == 0 else rc[::-1]
            w = float(np.median(wid))
            s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(seq, axis=0).T))])
            pick = (s >= w) & (s <= 3 * w) & (s <= s[-1] - w)
            if pick.sum() < 3:
                continue
            pts = seq[pick]
            mid = pts.mean(axis=0)
            d = np.linalg.svd(pts - mid, full_matrices=False)[2][0]
            if (pts[-1] - pts[0]) @ d < 0:
                d = -d
            off = np.abs((pts - mid) @ np.array([-d[1], d[0]]))
            if off.max() > STRAIGHT_PX:  # a leg that curves off at once gives no line
                continue
            legs[(e, i)] = (d, pts[0])
            lines.append((mid, d, w))
    if len(lines) < 2:
        return node, {}
    a_mat, rhs = np.zeros((2, 2)), np.zeros(2)
    for mid, d, _ in lines:
        q = np.eye(2) - np.outer(d, d)
        a_mat += q
        rhs += q @ mid
    if np.linalg.cond(a_mat) > 1e6:  # the legs are parallel: no crossing to find
        return node, {}
    x = np.linalg.solve(a_mat, rhs)
    h, w = mask.shape
    r, c = int(round(x[0])), int(round(x[1]))
    reach = 2 * max(width for _, _, width in lines)
    if not (0 <= r < h and 0 <= c < w and mask[r, c]) or math.dist(x, node) > reach:
        return node, {}
    return x, legs


def lines_from_mask(mask: np.ndarray, mm_per_px: float, min_branch_mm: float | None = None,
                    origin_mm: tuple[float, float] = (0.0, 0.0)) -> CentreLines:
    """The centre lines of the vessel pixels of ``mask`` (row 0 at the top)."""
    from scipy import ndimage
    from skimage.morphology import skeletonize

    h, w = mask.shape
    # widths at the border: the vessel runs on beyond it (edge pixels repeated), so the border
    # is not a wall for the distance transform
    pad = int(min(max(h, w), 4 + 2 * ndimage.distance_transform_edt(mask).max()))
    padded = np.pad(mask, pad, mode="edge")
    distance = ndimage.distance_transform_edt(padded)[pad:pad + h, pad:pad + w]
    # the centre pixel of a strip W pixels wide is (W + 1) / 2 from the first background
    # pixel for odd W, W / 2 for even W: 2 d - 0.5 is within half a pixel of W either way
    width_px = np.maximum(2.0 * distance - 0.5, 1.0)
    skeleton = skeletonize(mask)
    if not skeleton.any():
        raise ParameterError("the vessels have no centre line (too thin?)")
    nodes, edges = skeleton_graph(skeleton)
    min_px = None if min_branch_mm is None else min_branch_mm / mm_per_px
    edges = prune(nodes, edges, distance, min_px)
    degree: dict[int, int] = {}
    for a, b, _ in edges:
        degree[a] = degree.get(a, 0) + 1
        degree[b] = degree.get(b, 0) + 1
    used = sorted(degree)
    index = {n: i for i, n in enumerate(used)}
    centre = {n: nodes[n].mean(axis=0) for n in used}
    for i, (a, b, pixels) in enumerate(edges):  # free ends move to the tip of their vessel
        for n, first in ((a, True), (b, False)):
            if degree[n] == 1 and a != b:
                seq = _cut_tip(pixels[::-1] if first else pixels, distance)
                centre[n] = _extend(seq, mask, distance)
                pixels = seq[::-1] if first else seq
        edges[i] = (a, b, pixels)

    def to_mm(rc: np.ndarray) -> np.ndarray:
        rc = np.atleast_2d(rc)
        return np.stack([origin_mm[0] + (rc[:, 1] + 0.5) * mm_per_px,
                         origin_mm[1] + (h - rc[:, 0] - 0.5) * mm_per_px], axis=1)

    tracks = []  # per edge: smoothed centre line (float row, column) and widths (px)
    for a, b, pixels in edges:
        rc = _smooth(np.asarray(pixels, dtype=float))
        rc[0], rc[-1] = centre[a], centre[b]
        tracks.append((rc, width_px[tuple(np.asarray(pixels).T)].astype(float)))
    ways: dict[int, dict] = {}  # node -> (edge, end) -> (direction, straight from)
    for n in used:
        if degree[n] > 2:
            centre[n], ways[n] = _crossing(n, edges, tracks, centre[n], mask, distance)
    paths = []
    for e, (a, b, _) in enumerate(edges):
        rc, wid = tracks[e]
        rc = rc.copy()
        rc[0], rc[-1] = centre[a], centre[b]
        near = np.zeros(len(rc), dtype=bool)  # inside a junction's circle the skeleton bends:
        rho = {}
        for n, i in ((a, 0), (b, -1)):  # its legs run straight from the node instead
            if degree[n] > 1:
                rho[i] = _radius(distance, rc[i])
                near |= np.hypot(*(rc - rc[i]).T) < rho[i]
                way = ways.get(n, {}).get((e, i))
                if way is not None:
                    _straighten(rc, i, *way)
                    near |= (rc - rc[i]) @ way[0] < rho[i]  # behind the node, seen along it
        near[[0, -1]] = False
        if len(rc) - near.sum() >= 2:
            rc, wid = rc[~near], wid[~near]
        arc = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(rc, axis=0).T))])
        tip = 0.6 * float(np.median(wid))
        radii = (rho.get(0, tip), rho.get(-1, tip))
        _clamp_ends(wid, arc, radii)
        paths.append(Path(index[a], index[b], to_mm(rc), wid * mm_per_px))
    frame = (origin_mm[0], origin_mm[1], origin_mm[0] + w * mm_per_px,
             origin_mm[1] + h * mm_per_px)
    return CentreLines([tuple(to_mm(centre[n])[0]) for n in used], paths, frame,
                       border_mm=2.0 * mm_per_px)


def _check_scale(shape: tuple[int, ...], mm_per_px: float, what: str, value: float) -> None:
    """The picture's larger side, at this scale, as long as a network may be: from the
    narrowest vessel a network may have to its largest extent (schemas/network-v1.md). A scale
    beyond that made the import run for ever (1e-300) or overflow (1e308)."""
    from swarmcli.core.network.vessels import MAX_COORD_MM, WIDTH_RANGE_MM

    side = max(shape[:2])
    lo, hi = WIDTH_RANGE_MM[0], MAX_COORD_MM
    if not lo <= side * mm_per_px <= hi:
        unit = "um per pixel" if what == "--scale" else "mm"
        per = 1000.0 if what == "--scale" else float(shape[1])  # mm per pixel -> the value
        raise ParameterError(
            f"{what} {value:g} makes the picture's {side} pixels {side * mm_per_px:g} mm; "
            f"allowed: {lo / side * per:.3g} to {hi / side * per:.3g} {unit} (the picture "
            f"{lo:g} to {hi:g} mm across)")


def lines_from_image(path: str | FilePath, *, scale_um: float | None, width_mm: float | None,
                     threshold: float | None = None, dark: bool = False,
                     min_branch_mm: float | None = None
                     ) -> tuple[CentreLines, np.ndarray, float]:
    """The centre lines of a picture, its vessel mask and its scale (mm per pixel)."""
    if (scale_um is None) == (width_mm is None):
        raise ParameterError("give the picture's scale: --scale UM_PER_PIXEL or --width-mm MM "
                             "(the whole image's width), one of the two")
    for value, what in ((scale_um, "--scale"), (width_mm, "--width-mm")):
        if value is not None and not (math.isfinite(value) and value > 0):
            raise ParameterError(f"{what} {value:g}; allowed: a number above 0")
    image, full = read_gray(path)
    mm_per_px = scale_um / 1000 if scale_um is not None else width_mm / image.shape[1]
    _check_scale(image.shape, mm_per_px, "--scale" if scale_um is not None else "--width-mm",
                 scale_um if scale_um is not None else width_mm)
    mask, _ = vessel_mask(image, full, threshold, dark)
    mask, notes = clean_mask(mask)
    lines = lines_from_mask(mask, mm_per_px, min_branch_mm)
    lines.notes[:0] = notes
    return lines, mask, mm_per_px
