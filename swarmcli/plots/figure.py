"""The figures of the Python API (``swarmcli.api``): each returned open, as a matplotlib
Figure, for a notebook to show or a script to save, never written here. The command line
writes the same figures through the modules they come from (``network``, ``network3d``,
``flow``); the report's figures are ``report.draw`` of a report, as for the command line."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, cast

if TYPE_CHECKING:
    from matplotlib.figure import Figure
else:
    Figure = Any

__all__ = ["Figure", "flow", "network"]


def network(net: Any) -> Figure:
    """A 2-D network's outline, caps and start regions; a 3-D one's three projections."""
    from swarmcli.core.network.tubes import TubeNetwork

    if isinstance(net, TubeNetwork):
        from swarmcli.core.network.tubes import summary as tube_summary
        from swarmcli.plots.network3d import projections_figure

        return cast("Figure", projections_figure(net, tube_summary(net)))
    from swarmcli.core.network.info import summary
    from swarmcli.plots.network import network_figure

    return cast("Figure", network_figure(net, summary(net)))


def flow(field: Any, raster: Any) -> Figure:
    """A flow field's speed and streamlines over its network."""
    from swarmcli.plots.flow import flow_figure

    return cast("Figure", flow_figure(field, raster))
