"""Files the command-line fuzz of issue 29 gave where a regular file belongs: a FIFO as a
config file, a chain table or a flow point table is refused before it is opened (opening a
FIFO to read waits for a writer, for ever)."""

from __future__ import annotations

import os
import threading

from swarmcli.errors import ConfigError, FlowFieldError, ParameterError
from swarmcli.session.flowstore import read_table
from swarmcli.session.settings import load_config, read_chain_table


def _error_within(seconds: float, work) -> Exception | None:
    box: list = []

    def run():
        try:
            work()
            box.append(None)
        except Exception as e:
            box.append(e)

    thread = threading.Thread(target=run, daemon=True)  # left behind if it blocks
    thread.start()
    thread.join(seconds)
    assert box, f"still blocked after {seconds} s"
    return box[0]


def test_a_fifo_is_refused_as_config_chain_table_and_point_table(tmp_path):
    fifo = tmp_path / "fifo.csv"
    os.mkfifo(fifo)
    for work, kind in ((lambda: load_config(fifo), ConfigError),
                       (lambda: read_chain_table(fifo), ParameterError),
                       (lambda: read_table(fifo, raster=None), FlowFieldError)):
        error = _error_within(5, work)
        assert isinstance(error, kind) and "not a regular file" in str(error), error
        assert str(fifo) in str(error)
