"""swarm: steer a simulated magnetic microswarm through a vascular network in real time.

``import swarmcli as sw`` is the Python API (``swarmcli.api``): networks, flows, trials, many
trials locally or on Dask, logs and figures. The names load on first use, so that importing
the package (and ``swarm --help``) stays fast."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from swarmcli._version import __version__

if TYPE_CHECKING:
    from swarmcli.api import (
        Experiment,
        FlowField,
        Network,
        SessionLog,
        Trial,
        TrialResult,
        TubeNetwork,
        flow_figure,
        load_flow,
        load_network,
        network_figure,
        network_from_dict,
        open_log,
        report_figure,
        run,
        run_many,
        solve_flow,
    )

__all__ = [
    "Experiment",
    "FlowField",
    "Network",
    "SessionLog",
    "Trial",
    "TrialResult",
    "TubeNetwork",
    "__version__",
    "flow_figure",
    "load_flow",
    "load_network",
    "network_figure",
    "network_from_dict",
    "open_log",
    "report_figure",
    "run",
    "run_many",
    "solve_flow",
]


def __getattr__(name: str) -> Any:
    if name in __all__:
        from swarmcli import api

        return getattr(api, name)
    raise AttributeError(f"module 'swarmcli' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(__all__)
