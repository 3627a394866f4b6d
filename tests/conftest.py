"""Shared fixtures: shipped networks rasterised once per test session."""

from __future__ import annotations

import functools
from pathlib import Path

import pytest

from swarmcli.core.flow import analytic_flow
from swarmcli.core.grid import rasterise
from swarmcli.core.network import load_network

DATA = Path(__file__).parent / "data"


@functools.cache
def raster_of(name: str, spacing: float = 20e-6):
    return rasterise(load_network(name), spacing)


@functools.cache
def flow_of(name: str, model: str, speed: float):
    return analytic_flow(raster_of(name), model, speed)


@pytest.fixture(scope="session")
def rasters():
    return raster_of


@pytest.fixture(scope="session")
def flows():
    return flow_of
