"""Drawings the command-line fuzz of issue 29 found leaking numpy RuntimeWarnings (overflow in
arithmetic on 1e308 mm): coordinates and widths a network cannot hold are refused first."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from swarmcli.errors import ParameterError
from swarmcli.importers.vector import lines_from_polylines


@pytest.mark.parametrize(("polylines", "says"), [
    ([(np.array([[0.0, 5.0], [1e308, 5.0]]), 1.0)], "1e+308 mm from its origin"),
    ([(np.array([[0.0, 5.0], [np.inf, 5.0]]), 1.0)], "beyond any finite coordinate"),
    ([(np.array([[0.0, 5.0], [20_000.0, 5.0]]), 1.0)], "within +-10000 mm"),
    ([(np.array([[0.0, 0.0], [10.0, 0.0]]), 1e308)], "1e+308 mm wide"),
    ([(np.array([[0.0, 0.0], [10.0, 0.0]]), 0.001)], "0.01 to 1000 mm"),
])
def test_drawings_beyond_a_network_are_refused_without_warnings(polylines, says):
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a RuntimeWarning fails the test
        with pytest.raises(ParameterError, match=says.replace("+", r"\+")):
            lines_from_polylines(polylines, (0.0, 0.0, 10.0, 10.0))

