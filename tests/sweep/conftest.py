"""Small sweeps for the tests: the y network, few chains, short trials, analytic flow."""

from __future__ import annotations

import pytest

from swarmcli.core.control.autopilots import controller_names
from swarmcli.sweep.plan import make_plan

# an autopilot that steers (its state must not leak between trials); none if it is missing
CONTROLLER = "greedy" if "greedy" in controller_names() else "none"
SMALL = dict(network="y", particles=40, duration=2.5, flow_model="poiseuille")
SMALL_ARGS = ["--network", "y", "--particles", "40", "--duration", "2.5", "--flow-model",
              "poiseuille", "--controller", CONTROLLER]


def small_plan(vary=("flow=0.004,0.008", "gradient-limit=200,800"), trials=2, **kw):
    options = {**SMALL, **kw.pop("options", {})}
    return make_plan(options, vary=list(vary), trials=trials,
                     controller=kw.pop("controller", CONTROLLER), **kw)


@pytest.fixture(autouse=True)
def _in_tmp_cwd(tmp_path, monkeypatch):
    """A sweep without --out writes under ./sweeps/: run every test in a fresh folder."""
    monkeypatch.chdir(tmp_path)
