"""The raster of a network (core.grid.raster): its fields against the exact geometry, its
containment test against shapely, its cell kinds."""

from __future__ import annotations

import numpy as np
import pytest
import shapely

from swarmcli.core.kernels import region


@pytest.mark.parametrize("name", ["tree5", "straight", "y"])
def test_raster_fields_match_the_exact_geometry(name, rasters):
    r = rasters(name)
    net = r.network
    xs, ys = np.meshgrid(r.grid.xs(), r.grid.ys())
    pts = shapely.points(xs, ys)
    dist = shapely.distance(pts, net.polygon.boundary)
    off_wall = dist > 1e-12
    assert (r.inside[off_wall] == shapely.contains(net.polygon, pts)[off_wall]).all()
    near = np.abs(r.sdf) < r.band * 0.99
    assert np.abs(np.abs(r.sdf[near]) - dist[near]).max() < 1e-15
    # Normals are unit vectors pointing into the vessel: stepping back from a node by its
    # signed distance along its normal lands on the wall.
    n = r.normal[near]
    assert np.allclose(np.hypot(n[:, 0], n[:, 1]), 1.0)
    foot = shapely.points(xs[near] - r.sdf[near] * n[:, 0], ys[near] - r.sdf[near] * n[:, 1])
    assert shapely.distance(foot, net.polygon.boundary).max() < 1e-12
    # Cap labels mark nodes just beyond each cap, outside the region.
    for c, cap in enumerate(net.caps):
        mask = r.cap_label == c
        assert mask.sum() > 100 and not r.inside[mask].any()
        beyond = (xs[mask] - cap.a[0]) * cap.outward[0] + (ys[mask] - cap.a[1]) * cap.outward[1]
        assert (beyond >= -1e-12).all() and beyond.max() <= cap.width / 2 + 1e-12


@pytest.mark.parametrize("name", ["tree5", "straight", "y"])
def test_exact_containment_agrees_with_shapely(name, rasters):
    r = rasters(name)
    net = r.network
    rng = np.random.default_rng(3)
    minx, miny, maxx, maxy = net.polygon.bounds
    far = np.column_stack([rng.uniform(minx - 1e-4, maxx + 1e-4, 100_000),
                           rng.uniform(miny - 1e-4, maxy + 1e-4, 100_000)])
    # Points within a few micrometres of the walls and corners, where it matters most.
    ring = np.concatenate([np.asarray(g.coords) for g in
                           (net.polygon.exterior, *net.polygon.interiors)])
    walls = shapely.line_interpolate_point(net.polygon.exterior,
                                           rng.uniform(0, 1, 50_000), normalized=True)
    wall_xy = shapely.get_coordinates(walls)
    near = np.concatenate([wall_xy, ring]) + rng.normal(0, 3e-6, (len(wall_xy) + len(ring), 2))
    for pts in (far, near):
        ours = r.contains(pts)
        theirs = shapely.contains_xy(net.polygon, pts[:, 0], pts[:, 1])
        on_wall = shapely.distance(shapely.points(pts), net.polygon.boundary) < 1e-15
        assert (ours == theirs)[~on_wall].all()


def test_cell_kinds_are_consistent(rasters):
    r = rasters("tree5")
    assert set(np.unique(r.cell_kind)) == {region.CELL_INSIDE, region.CELL_WALL,
                                           region.CELL_CORNER, region.CELL_OUTSIDE}
    inside_cells = r.cell_kind == region.CELL_INSIDE
    corners = np.stack([r.inside[:-1, :-1], r.inside[:-1, 1:], r.inside[1:, :-1],
                        r.inside[1:, 1:]])
    assert corners[:, inside_cells].all()
    assert not corners[:, r.cell_kind == region.CELL_OUTSIDE].any()
    wall = r.cell_line[r.cell_kind == region.CELL_WALL]
    assert (wall >= 1).all() and (r.cell_line[inside_cells] == 0).all()
    assert np.allclose(np.hypot(r.lines[wall, 0], r.lines[wall, 1]), 1.0)
    assert (r.cell_line[r.cell_kind == region.CELL_CORNER] == -1).all()
    assert (r.cell_corner[r.cell_kind == region.CELL_CORNER] >= 0).all()
