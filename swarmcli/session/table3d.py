"""A 3-D session's flow from a CFD table file (``swarm steer --network NET3D --flow-field
TABLE``): the file read once, checked against the network, its name and SHA-256 kept.

The table is read as ``flowstore.read_table`` reads a 2-D one (UTF-8, UTF-16 or cp1252; a
folder, a FIFO or a binary file refused) and made a field by ``core.flow.cfd_grid3d``. A
session's trials share it: the field of a file is kept while its size, time and network stay
the same, so that checking the settings and building each trial read it once (a sweep: once
per worker process). ``table_sha256`` is a file's digest alone, as the log records it, for
``swarm replay --verify`` to find the session's table before it builds the field.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

from swarmcli.core.flow.cfd_grid3d import TableField3D, grid_field, parse_table_3d
from swarmcli.core.network.tubes import TubeNetwork
from swarmcli.session.flowstore import decode_table, table_bytes, table_stat

TABLE = "a CFD point table (x, y, z, u, v, w)"


def table_sha256(path: str | Path, name: str = "table") -> str:
    """The SHA-256 (hex) of a table file, as ``table_field`` records it (FlowFieldError: a
    folder, a FIFO, a missing or unreadable file, in one line naming ``name`` and the path)."""
    return hashlib.sha256(table_bytes(Path(path), name, TABLE)).hexdigest()


def table_field(path: str | Path, network: TubeNetwork, length_unit: str | None = None,
                velocity_unit: str | None = None, solution: str | None = None) -> TableField3D:
    """The flow field of a 3-D CFD table file in a 3-D network (FlowFieldError: exit 2)."""
    path = Path(path)
    stat = table_stat(path, "table", TABLE)
    key = (str(path), stat.st_size, stat.st_mtime_ns, network.text, length_unit,
           velocity_unit, solution)
    if key not in _FIELDS:
        data = table_bytes(path, "table", TABLE)
        points = parse_table_3d(decode_table(data, path), str(path), length_unit,
                                velocity_unit, solution)
        field = grid_field(network, points, str(path), hashlib.sha256(data).hexdigest())
        _FIELDS.clear()  # one table at a time: a field may hold a hundred megabytes
        _FIELDS[key] = field
    return _FIELDS[key]


_FIELDS: dict[tuple, TableField3D] = {}
