"""Point tables as CFD tools write them (COMSOL, ParaView, OpenFOAM, Fluent), read into columns.

``read_text_table`` finds the header, splits it the way its tool aligns it, gives every column
a role (a coordinate ``x y z``, a velocity component ``u v w``, ParaView's validity ``mask``, or
none: ignored) and parses the numbers of the columns with a role. Which points and which
solution make the flow field is decided in ``flow_import``. The dialects:

- COMSOL (Export > Data, spreadsheet): a ``%`` block (``% Model:``, ``% Version:``, ...,
  ``% Length unit:``; ``% Key,value`` in .csv exports), then the ``%`` header line, its columns
  aligned with runs of spaces (or commas), each ``name (unit) @ descriptor``;
- ParaView (Save Data, CSV): a quoted header, ``"Points:0"`` (``Points_0`` since 5.10) and a
  vector array ``"U:0"`` (or ``velocity``), ``"vtkValidPointMask"``;
- OpenFOAM (``sample``/``postProcess`` sets as csv, surfaces as raw): ``x,y,z,U_0,U_1,U_2``, or
  ``#  x  y  z  U_x  U_y  U_z``;
- Fluent (File > Export > Solution Data, ASCII): ``nodenumber, x-coordinate, y-coordinate,
  x-velocity, y-velocity``, comma or fixed-width;
- plain: ``x, y, u, v`` (also ``ux``/``uy``, ``u_x``/``u_y``, ``vx``/``vy``).
"""

from __future__ import annotations

import csv
import re
from dataclasses import dataclass, field

import numpy as np

from swarmcli.errors import FlowFieldError

COORDINATES = {"x": "x", "y": "y", "z": "z", "x-coordinate": "x", "y-coordinate": "y",
               "z-coordinate": "z"}
COMPONENTS = {"u": "u", "v": "v", "w": "w", "ux": "u", "uy": "v", "uz": "w", "u_x": "u",
              "u_y": "v", "u_z": "w", "vx": "u", "vy": "v", "vz": "w", "x-velocity": "u",
              "y-velocity": "v", "z-velocity": "w"}
# ParaView and OpenFOAM write a vector as NAME:0..2 or NAME_0..2 (NAME_x..z): the point
# coordinates, and the velocity array, the first of these names the table holds.
POINT_ARRAYS = ("points", "coordinates")
VELOCITY_ARRAYS = ("u", "velocity", "vel", "umean")
VECTOR = re.compile(r"(.+?)[:_]([0-2xyz])")
AXES = {"0": 0, "1": 1, "2": 2, "x": 0, "y": 1, "z": 2}
MASK = "vtkvalidpointmask"
COMSOL_KEYS = ("model", "version", "date", "dimension", "nodes", "elements", "expressions",
               "description", "length unit", "table")
META = re.compile(rf"({'|'.join(COMSOL_KEYS)})\s*[:,]\s*(.*)", re.IGNORECASE)
# COMSOL's sectionwise and grid formats: "% Coordinates", "% Elements (triangles)", "% Grid", ...
OTHER_COMSOL = re.compile(r"coordinates|grid|data|(elements|data) \(.*\)", re.IGNORECASE)
NUMBER = r"[-+]?(?:(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?|nan|inf(?:inity)?)"
NUMBERS = re.compile(NUMBER, re.IGNORECASE)
CELL = re.compile(r"(?P<name>.*?)\s*(?:[(\[](?P<unit>[^)\]]*)[)\]])?\s*(?:@\s*(?P<sol>.*))?")


@dataclass(frozen=True)
class Column:
    """One column of a table's header: its name as written, unit, ``@`` descriptor and role."""

    name: str
    unit: str | None = None
    solution: str | None = None  # COMSOL's "@ t=0.5": which solution the column holds
    role: str | None = None  # x y z u v w mask, or None: ignored


@dataclass
class Table:
    """A table's columns and the numbers of those with a role (NaN where the tool wrote NaN)."""

    source: str
    dialect: str  # comsol, paraview, openfoam, fluent or plain
    columns: list[Column]
    header_line: int
    lines: np.ndarray  # (rows,) int: the line of each data row
    values: dict[int, np.ndarray] = field(default_factory=dict)  # column index -> (rows,)
    meta: dict[str, str] = field(default_factory=dict)  # COMSOL's % block, keys lower case

    def header_text(self) -> str:
        return ", ".join(c.name for c in self.columns)


def read_text_table(text: str, source: str) -> Table:
    """The columns of a point table and the numbers of its coordinate and velocity columns."""
    meta: dict[str, str] = {}
    header: tuple[str, int, str] | None = None  # text, line, the comment mark before it
    rows: list[str] = []
    lines: list[int] = []
    for number, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line or (rows and line[0] in "%#"):
            continue
        if rows:
            rows.append(line)
            lines.append(number)
        elif line[0] in "%#":
            body = line[1:].strip()
            m = META.fullmatch(body) if line[0] == "%" else None
            if m:
                meta[m.group(1).lower()] = _unquote(m.group(2))
            elif line[0] == "%" and OTHER_COMSOL.fullmatch(body):
                raise FlowFieldError(
                    f"{source} line {number}: a COMSOL sectionwise or grid export ('% {body}');"
                    " allowed: the spreadsheet format (Export > Data, Data format: Spreadsheet)")
            elif _roles_named(body):
                header = (body, number, line[0])
        elif _numbers_only(line) or (header is not None and not _roles_named(line)):
            rows.append(line)
            lines.append(number)
        elif _roles_named(line):
            header = (line, number, "")
    if header is None:
        raise FlowFieldError(f"{source}: no header line naming the columns x, y, u, v")
    if not rows:
        raise FlowFieldError(f"{source}: no data rows after the header")
    sep = _separator(rows[0])
    names = _split_header(header[0], sep, len(_split_row(rows[0], sep, 0)))
    columns = _with_roles([_column(n) for n in names])
    dialect = _dialect(columns, meta, header[2])
    table = Table(source, dialect, columns, header[1], np.asarray(lines), meta=meta)
    _parse_numbers(table, rows, sep)
    return table


def _unquote(value: str) -> str:
    value = value.strip()
    return value[1:-1] if len(value) > 1 and value[0] == value[-1] == '"' else value


def _numbers_only(line: str) -> bool:
    """Whether a line is a row of numbers (NaN and infinity included), whatever separates them."""
    cells = [c for c in re.split(r"[,;\s]+", line) if c]
    return bool(cells) and all(NUMBERS.fullmatch(c) for c in cells)


def _separator(row: str) -> str | None:
    for sep in (",", ";", "\t"):
        if sep in row:
            return sep
    return None  # whitespace


def _split_row(row: str, sep: str | None, width: int) -> list[str]:
    if sep is None:
        cells = row.split()
        if len(cells) < width:  # fixed width: Fortran numbers that touch (Fluent)
            touching = NUMBERS.findall(row)
            if len(touching) == width:
                return touching
        return cells
    cells = next(csv.reader([row], delimiter=sep)) if '"' in row else row.split(sep)
    cells = [c.strip() for c in cells]
    return cells[:-1] if cells and cells[-1] == "" else cells


def _split_header(body: str, sep: str | None, width: int) -> list[str]:
    """The column names of a header line, split as its tool writes it."""
    if sep is not None:
        return _split_row(body, sep, width)
    # COMSOL aligns its columns with runs of spaces, names that hold single spaces included
    # ("u (m/s) @ t=0.5"); a plain header may use single spaces between short names.
    aligned = [c for c in re.split(r"\s{2,}|\t", body) if c]
    if len(aligned) == width:
        return aligned
    return _tokens(body)


def _tokens(body: str) -> list[str]:
    """Columns of a header separated by single spaces: a "(unit)" or "@ descriptor" after a
    name belongs to it."""
    out: list[str] = []
    words = body.split()
    i = 0
    while i < len(words):
        word = words[i]
        if out and word[0] in "([":
            while word[-1] not in ")]" and i + 1 < len(words):
                i += 1
                word += " " + words[i]
            out[-1] += " " + word
        elif out and word[0] == "@":
            if word == "@" and i + 1 < len(words):
                i += 1
                word += " " + words[i]
            while word.endswith(",") and i + 1 < len(words):
                i += 1
                word += " " + words[i]
            out[-1] += " " + word
        else:
            out.append(word)
        i += 1
    return out


def _column(text: str) -> Column:
    m = CELL.fullmatch(text.strip())
    assert m is not None  # every part of the pattern is optional
    unit = (m.group("unit") or "").strip().replace("μ", "µ")  # Greek mu: the micro sign
    solution = " ".join((m.group("sol") or "").split())
    return Column(m.group("name") or text.strip(), unit or None, solution or None)


def _role(name: str) -> tuple[str | None, str | None]:
    """(role, vector array) of a column name."""
    key = name.strip().lower()
    if key in COORDINATES:
        return COORDINATES[key], None
    if key in COMPONENTS:
        return COMPONENTS[key], None
    if key == MASK:
        return "mask", None
    m = VECTOR.fullmatch(key)
    if m and (m.group(1) in POINT_ARRAYS or m.group(1) in VELOCITY_ARRAYS):
        axis = AXES[m.group(2)]
        kind = "xyz" if m.group(1) in POINT_ARRAYS else "uvw"
        return kind[axis], m.group(1)
    return None, None


def _roles_named(line: str) -> bool:
    """Whether a line names columns (a header): some column has a role, not every cell is a
    number."""
    sep = _separator(line)
    cells = _split_row(line, sep, 0) if sep else _tokens(line)
    columns = [_column(c) for c in cells]
    return any(_role(c.name)[0] not in (None, "mask") for c in columns) and not all(
        NUMBERS.fullmatch(c) for c in cells)


def _with_roles(columns: list[Column]) -> list[Column]:
    roles = [_role(c.name) for c in columns]
    arrays = {a for _, a in roles if a in VELOCITY_ARRAYS}
    velocity = next((a for a in VELOCITY_ARRAYS if a in arrays), None)
    out = []
    for c, (role, array) in zip(columns, roles, strict=True):
        if array in VELOCITY_ARRAYS and array != velocity:
            role = None  # another vector array (UMean beside U): ignored
        out.append(Column(c.name, c.unit, c.solution, role))
    return out


def _dialect(columns: list[Column], meta: dict[str, str], mark: str) -> str:
    names = [c.name.lower() for c in columns]
    vectors = {m.group(1) for n in names if (m := VECTOR.fullmatch(n))}
    if vectors & set(POINT_ARRAYS):
        return "paraview"
    if any(n.endswith(("-coordinate", "-velocity")) for n in names):
        return "fluent"
    if "z" in names and any(VECTOR.fullmatch(n) and c.role in ("u", "v", "w")
                            for n, c in zip(names, columns, strict=True)):
        return "openfoam"  # x, y, z and U_0 (csv) or U_x (raw)
    if meta or mark == "%":
        return "comsol"
    return "plain"


def _parse_numbers(table: Table, rows: list[str], sep: str | None) -> None:
    """Split every row and parse the columns with a role; errors name the line and column."""
    width = len(table.columns)
    used = [i for i, c in enumerate(table.columns) if c.role is not None]
    cells_of = []
    for r, row in enumerate(rows):
        cells = _split_row(row, sep, width)
        if len(cells) < width:
            raise FlowFieldError(
                f"{table.source} line {table.lines[r]}: {len(cells)} values; the header (line "
                f"{table.header_line}) names {width} columns: {table.header_text()}")
        cells_of.append(cells)
    for i in used:
        texts = [cells[i] for cells in cells_of]
        try:
            table.values[i] = np.array(texts, dtype=np.float64)
        except ValueError:
            for r, t in enumerate(texts):
                try:
                    float(t)
                except ValueError:
                    raise FlowFieldError(
                        f"{table.source} line {table.lines[r]}: {table.columns[i].name} = "
                        f"{t!r} is not a number") from None
            raise  # numpy refused what float() takes: not expected
