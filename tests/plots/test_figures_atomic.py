"""Every figure writer in swarmcli.plots writes through fileio's temporary: a save that fails
midway (half a file written, then an error) leaves the old file byte for byte and no temporary;
a save that works replaces the old file with a whole figure."""

from __future__ import annotations

import errno
import os
from pathlib import Path
from types import SimpleNamespace

import pytest
from matplotlib.figure import Figure

from swarmcli.core.network.info import summary
from swarmcli.core.network.vessels import load_network
from swarmcli.errors import DiskFullError
from swarmcli.plots import pyplot
from swarmcli.plots.flow import plot_flow
from swarmcli.plots.network import plot_network
from swarmcli.plots.network_preview import plot_network_preview
from swarmcli.plots.report import save
from swarmcli.plots.validate import plot_validation

OLD = b"the figure from yesterday"
PNG = b"\x89PNG\r\n\x1a\n"


def _report(path: Path) -> None:
    fig = pyplot().figure()
    fig.add_subplot().plot([0, 1], [1, 0])
    save(fig, path)


def _validation(path: Path) -> None:
    points = [SimpleNamespace(field_mT=3.0, gradient_mT_per_m=g, simulated_s=500 / g,
                              experiment_s=None, sd_s=None) for g in (100.0, 500.0, 1000.0)]
    plot_validation(path, points)


def _network(path: Path) -> None:
    network = load_network("straight")
    plot_network(path, network, summary(network))


def _preview(path: Path) -> None:
    document = {"nodes": {"in": [0, 0], "b": [5, 0], "o": [8, 2]}, "inlet": "in",
                "outlets": ["o"], "vessels": [{"from": "in", "to": "b", "width": 1.0},
                                              {"from": "b", "to": "o", "width": 0.8}]}
    plot_network_preview(path, document)


def _flow(path: Path) -> None:
    from tests.conftest import flow_of, raster_of

    plot_flow(path, flow_of("straight", "poiseuille", 0.005), raster_of("straight"),
              {"reynolds": 0.005})


WRITERS = {"report": _report, "validation": _validation, "network": _network,
           "preview": _preview, "flow": _flow}


@pytest.mark.parametrize("name", WRITERS)
def test_a_save_failing_midway_leaves_the_old_figure_and_no_temporary(tmp_path, monkeypatch,
                                                                     name):
    write = WRITERS[name]
    target = tmp_path / "fig.png"
    target.write_bytes(OLD)
    written = []

    def half(self, fname, *args, **kwargs):
        with open(fname, "wb") as fh:  # some bytes out, then the disk is full
            fh.write(PNG + b"half")
        written.append(Path(fname))
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(Figure, "savefig", half)
    open_before = pyplot().get_fignums()
    with pytest.raises(DiskFullError) as e:  # no room: a failure (exit 1), not bad input
        write(target)
    assert written and written[0] != target  # it wrote to a temporary, never to the target
    line = str(e.value)
    assert "\n" not in line and ".tmp" not in line
    assert line.startswith("cannot write ") and str(target) in line
    assert f": {os.strerror(errno.ENOSPC)} (" in line and line.endswith("free on its disk)")
    assert target.read_bytes() == OLD
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fig.png"]
    assert pyplot().get_fignums() == open_before  # the figure is closed all the same


@pytest.mark.parametrize("name", WRITERS)
def test_a_save_that_works_replaces_the_old_figure_whole(tmp_path, name):
    write = WRITERS[name]
    target = tmp_path / "fig.png"
    target.write_bytes(OLD)
    write(target)
    data = target.read_bytes()
    assert data.startswith(PNG) and data.endswith(b"IEND\xaeB`\x82")  # a whole PNG
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fig.png"]


def test_an_interrupted_save_leaves_nothing_new(tmp_path, monkeypatch):
    """Ctrl-C while a figure is written: no file where there was none, no temporary."""
    def interrupted(self, fname, *args, **kwargs):
        Path(fname).write_bytes(PNG)
        raise KeyboardInterrupt

    monkeypatch.setattr(Figure, "savefig", interrupted)
    with pytest.raises(KeyboardInterrupt):
        _report(tmp_path / "new.svg")
    assert list(tmp_path.iterdir()) == []
