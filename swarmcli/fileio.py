"""Output files written whole or not at all: a temporary file beside the target, then a rename."""

from __future__ import annotations

import os
from pathlib import Path

from swarmcli.errors import ParameterError


def write_atomic(path: Path, text: str, what: str = "") -> Path:
    """Write ``text`` to ``path`` (UTF-8) through a temporary file in the same folder, so a
    reader never sees half a file; a failure is one line naming ``what`` (or the path)."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        tmp.write_text(text, encoding="utf-8")
        os.replace(tmp, path)
    except OSError as e:
        tmp.unlink(missing_ok=True)
        raise ParameterError(f"cannot write {what or path}: {e.strerror or e}") from None
    return path
