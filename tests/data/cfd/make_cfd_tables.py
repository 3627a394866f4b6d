"""Write the CFD exports of tests/data/cfd/: one flow, in the form each tool writes it.

    python tests/data/cfd/make_cfd_tables.py

Every file holds the same known flow of swarm's ``straight`` network (one vessel 10 mm long and
1 mm wide, from x = 0 to 10 mm, y = -0.5 to 0.5 mm): plane Poiseuille flow along x,
u = U (1 - (2 y / w)^2), v = 0, U = 0.005 m/s (the paper's inlet speed), w = 1 mm. The 3-D
tables are of a duct 1 mm deep (z = 0 to 1 mm) whose velocity is u = U (1 - (2 y / w)^2)
(1 - (2 (z - 0.5 mm) / 1 mm)^2): its centre plane z = 0.5 mm holds the 2-D field exactly, and
the plane z = 0.25 mm the same field times 0.75. Points lie on regular grids whose nodes are
nodes of swarm's 20 um simulation grid, so that the imported field equals the table there.

Files (tool and form; points):

- comsol-chip.txt: COMSOL 5.4 Export > Data, spreadsheet, columns aligned with spaces,
  ``@ q=4``, extra columns (mesh element, speed, pressure), NaN outside the geometry; UTF-8, LF;
  a 26 x 15 grid, 104 points NaN;
- comsol-transient.csv: COMSOL 6.1 Export > Data to .csv, three solutions ``@ t=0.25, 0.5, 1``
  (the inflow ramps up as t); cp1252 (``% Length unit,µm``), CRLF; 26 x 11;
- comsol-duct-3d.txt: COMSOL 6.2, ``% Dimension: 3``, x y z u v w in mm and µm/s; UTF-8 with a
  BOM, LF; 3 planes of 26 x 6;
- paraview-slice.csv: ParaView 5.9 Save Data of a Resample To Image over the channel and a
  margin: quoted header, ``Points:0``, ``vtkValidPointMask`` 0 in the margin; LF; 26 x 13, 52
  masked;
- paraview-line.csv: ParaView 5.11 Save Data of a Plot Over Line across the channel
  (``Points_0``, ``arc_length``): a 1-D profile; 21;
- openfoam-cloud_U.csv: OpenFOAM ``sample`` set (type cloud, axis xyz, setFormat csv) at the
  cell centres of a 2-D case 0.1 mm thick; 25 x 5;
- openfoam-lineY_U.csv: OpenFOAM ``sample`` set across the channel, axis distance: a 1-D
  profile; 11;
- openfoam-zNormal_U.raw: OpenFOAM ``surfaces`` (cutting plane z = 0.5 mm of the 3-D duct,
  surfaceFormat raw); 25 x 5;
- fluent-nodes.csv: Fluent File > Export > Solution Data, ASCII, comma delimiter, node values;
  CRLF; 26 x 6;
- fluent-nodes.txt: the same with the space delimiter (fixed width); 26 x 6.

Rerun it only to change the files; the tests read the committed ones, and check that this script
writes them byte for byte.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np

OUT = Path(__file__).parent
U = 0.005  # m/s, centre-line speed
WIDTH = 1e-3  # m
DEPTH = 1e-3  # m, of the 3-D duct


def poiseuille(y_m: np.ndarray, z_m: np.ndarray | None = None) -> np.ndarray:
    u = U * (1 - (2 * y_m / WIDTH) ** 2)
    if z_m is not None:
        u = u * (1 - (2 * (z_m - DEPTH / 2) / DEPTH) ** 2)
    return u


def grid(xs_mm, ys_mm) -> tuple[np.ndarray, np.ndarray]:
    """Points in mm, x fastest (as COMSOL and ParaView order a regular grid)."""
    x, y = np.meshgrid(np.round(xs_mm, 9), np.round(ys_mm, 9))
    return x.ravel(), y.ravel()


def java(v: float) -> str:
    """A double as Java's Double.toString writes it (COMSOL is written in Java)."""
    if math.isnan(v):
        return "NaN"
    if v == 0:
        return "0.0"
    if 1e-3 <= abs(v) < 1e7:
        text = repr(float(v))
        return text if "." in text else text + ".0"
    mantissa, exponent = np.format_float_scientific(v, unique=True, trim="0").split("e")
    return f"{mantissa}E{int(exponent)}"


def comsol_columns(cells: list[str], header: bool = False) -> str:
    """A COMSOL spreadsheet line: columns start at 0, 26, 51, 76, ... (the header after "% ")."""
    first = ("% " + cells[0]).ljust(26) if header else cells[0].ljust(26)
    return (first + "".join(c.ljust(24) + " " for c in cells[1:-1]) + cells[-1]).rstrip()


def comsol_chip() -> bytes:
    x, y = grid(np.arange(26) * 0.4, np.arange(15) * 0.1 - 0.7)
    outside = np.abs(y) > 0.5 + 1e-9
    u = np.where(outside, np.nan, poiseuille(y * 1e-3))
    v = np.where(outside, np.nan, 0.0)
    element = np.where(outside, np.nan, 1.0 + np.floor(x / 0.4) * 10 + np.floor((y + 0.5) / 0.1))
    pressure = np.where(outside, np.nan, 0.4 * (1 - x / 10))  # 8 mu U / w^2 = 40 Pa/m
    lines = ["% Model:              chip.mph",
             "% Version:            COMSOL 5.4.0.225",
             "% Date:               Mar 12 2024, 10:21",
             "% Dimension:          2",
             f"% Nodes:              {len(x)}",
             "% Expressions:        5",
             "% Description:        Mesh element, Velocity field, x component, Velocity field, "
             "y component, Velocity magnitude, Pressure",
             "% Length unit:        mm",
             comsol_columns(["x", "y", "meshelement @ q=4", "u (m/s) @ q=4", "v (m/s) @ q=4",
                             "spf.U (m/s) @ q=4", "p (Pa) @ q=4"], header=True)]
    for row in zip(x, y, element, u, v, np.hypot(u, v), pressure, strict=True):
        lines.append(comsol_columns([java(c) for c in row]))
    return ("\n".join(lines) + "\n").encode("utf-8")


def comsol_transient() -> bytes:
    x, y = grid(np.arange(26) * 400.0, np.arange(11) * 100.0 - 500)  # um
    times = (0.25, 0.5, 1)
    head = ["x", "y"] + [f"{c} (m/s) @ t={t:g}" for t in times for c in ("u", "v")]
    lines = ["% Model,puce_étude.mph",
             "% Version,COMSOL 6.1.0.252",
             '% Date,"Jan 9 2025, 14:02"',
             "% Dimension,2",
             f"% Nodes,{len(x)}",
             "% Expressions,6",
             '% Description,"Velocity field, x component,Velocity field, y component"',
             "% Length unit,µm",
             "% " + ",".join(head)]
    for xi, yi in zip(x, y, strict=True):
        cells = [java(xi), java(yi)]
        for t in times:
            cells += [java(float(t * poiseuille(yi * 1e-6))), java(0.0)]
        lines.append(",".join(cells))
    return ("\r\n".join(lines) + "\r\n").encode("cp1252")


def comsol_duct() -> bytes:
    rows = []
    for z in (0.25, 0.5, 0.75):
        x, y = grid(np.arange(26) * 0.4, np.arange(6) * 0.2 - 0.5)
        zz = np.full_like(x, z)
        u = poiseuille(y * 1e-3, zz * 1e-3) * 1e6  # um/s
        w = 1e-9 * U * 1e6 * np.sin(7 * x) * (z - 0.5)  # numerical noise, 0 in the centre
        rows += list(zip(x, y, zz, u, 0 * u, w, strict=True))
    lines = ["% Model:              duct.mph",
             "% Version:            COMSOL 6.2.0.290",
             "% Date:               Feb 3 2025, 09:47",
             "% Dimension:          3",
             f"% Nodes:              {len(rows)}",
             "% Expressions:        3",
             "% Description:        Velocity field, x component, Velocity field, y component, "
             "Velocity field, z component",
             "% Length unit:        mm",
             comsol_columns(["x", "y", "z", "u (µm/s)", "v (µm/s)", "w (µm/s)"], header=True)]
    lines += [comsol_columns([java(float(c)) for c in row]) for row in rows]
    return "\ufeff".encode() + ("\n".join(lines) + "\n").encode("utf-8")


def g(v: float, digits: int) -> str:
    """A number as C++ streams write it at a precision (ParaView: 5, OpenFOAM: 6)."""
    return f"{v:.{digits}g}" if v != 0 else "0"


def paraview_slice() -> bytes:
    x, y = grid(np.arange(26) * 0.4, np.arange(13) * 0.1 - 0.6)
    x, y = x * 1e-3, y * 1e-3
    valid = np.abs(y) <= 0.5e-3 + 1e-12
    u = np.where(valid, poiseuille(y), 0.0)
    p = np.where(valid, 0.4 * (1 - x / 0.01) / 998.0, 0.0)  # kinematic, as OpenFOAM's p
    lines = ['"p","U:0","U:1","U:2","vtkValidPointMask","Points:0","Points:1","Points:2"']
    for row in zip(p, u, valid, x, y, strict=True):
        pi, ui, ok, xi, yi = row
        lines.append(",".join([g(pi, 5), g(ui, 5), "0", "0", str(int(ok)), g(xi, 5), g(yi, 5),
                               "0"]))
    return ("\n".join(lines) + "\n").encode("utf-8")


def paraview_line() -> bytes:
    y = np.round(np.linspace(-0.5, 0.5, 21), 9) * 1e-3
    lines = ['"U_0","U_1","U_2","p","vtkValidPointMask","arc_length","Points_0","Points_1",'
             '"Points_2"']
    for yi in y:
        lines.append(",".join([g(poiseuille(yi), 5), "0", "0", g(0.2 / 998.0, 5), "1",
                               g(yi + 0.5e-3, 5), "0.005", g(yi, 5), "0"]))
    return ("\n".join(lines) + "\n").encode("utf-8")


def cell_centres() -> tuple[np.ndarray, np.ndarray]:
    return grid(np.arange(25) * 0.4 + 0.2, np.arange(5) * 0.2 - 0.4)


def openfoam_cloud() -> bytes:
    x, y = cell_centres()
    lines = ["x,y,z,U_0,U_1,U_2"]
    for xi, yi in zip(x * 1e-3, y * 1e-3, strict=True):
        lines.append(",".join([g(xi, 6), g(yi, 6), "5e-05", g(poiseuille(yi), 6), "0", "0"]))
    return ("\n".join(lines) + "\n").encode("ascii")


def openfoam_line() -> bytes:
    y = np.round(np.linspace(-0.5, 0.5, 11), 9) * 1e-3
    lines = ["distance,U_0,U_1,U_2"]
    lines += [",".join([g(yi + 0.5e-3, 6), g(poiseuille(yi), 6), "0", "0"]) for yi in y]
    return ("\n".join(lines) + "\n").encode("ascii")


def openfoam_raw() -> bytes:
    x, y = cell_centres()
    lines = [f"# U  POINT_DATA {len(x)}", "#  x  y  z  U_x  U_y  U_z"]
    for xi, yi in zip(x * 1e-3, y * 1e-3, strict=True):
        lines.append(" ".join([g(xi, 6), g(yi, 6), "0.0005", g(poiseuille(yi), 6), "0", "0"]))
    return ("\n".join(lines) + "\n").encode("ascii")


def fluent(delimiter: str, newline: str) -> bytes:
    x, y = grid(np.arange(26) * 0.4, np.arange(6) * 0.2 - 0.5)
    order = np.random.default_rng(16).permutation(len(x))  # a mesh numbers its nodes its way
    x, y = x[order] * 1e-3, y[order] * 1e-3
    p = 0.4 * (1 - x / 0.01)
    names = ["nodenumber", "x-coordinate", "y-coordinate", "pressure", "x-velocity",
             "y-velocity"]
    lines = [names[0].rjust(10) + "".join(delimiter + n.rjust(16) for n in names[1:])]
    for k, row in enumerate(zip(x, y, p, poiseuille(y), 0 * x, strict=True), start=1):
        lines.append(f"{k:10d}" + "".join(delimiter + f"{v:16.9E}" for v in row))
    return (newline.join(lines) + newline).encode("ascii")


FILES = {
    "comsol-chip.txt": comsol_chip,
    "comsol-transient.csv": comsol_transient,
    "comsol-duct-3d.txt": comsol_duct,
    "paraview-slice.csv": paraview_slice,
    "paraview-line.csv": paraview_line,
    "openfoam-cloud_U.csv": openfoam_cloud,
    "openfoam-lineY_U.csv": openfoam_line,
    "openfoam-zNormal_U.raw": openfoam_raw,
    "fluent-nodes.csv": lambda: fluent(",", "\r\n"),
    "fluent-nodes.txt": lambda: fluent(" ", "\n"),
}


def main(out: Path = OUT) -> None:
    for name, make in FILES.items():
        (out / name).write_bytes(make())


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else OUT)
