"""Inputs the command-line fuzz of issue 29 found accepted or hanging: a gradient no limit
allows, a FIFO given as a script or a firmware image (opening one waits for a writer)."""

from __future__ import annotations

import os
import threading

import pytest

from swarmcli.device.falcon.firmware import load_image
from swarmcli.device.scripted import parse_input
from swarmcli.errors import FirmwareError, InputSpecError


def _within(seconds: float, work):
    """work()'s exception (or None), failing the test if it has not ended in time (a FIFO
    opened for reading would block for ever: the thread is a daemon, left behind)."""
    box: list = []

    def run():
        try:
            work()
            box.append(None)
        except Exception as e:  # the refusal under test
            box.append(e)

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    thread.join(seconds)
    assert box, f"still blocked after {seconds} s"
    return box[0]


@pytest.mark.parametrize("spec", ["constant:1e308,0", "constant:0,-1001"])
def test_a_constant_gradient_beyond_every_limit_is_refused(spec):
    with pytest.raises(InputSpecError, match="up to 1000 mT/m"):
        parse_input(spec)


def test_a_script_of_huge_gradients_is_refused(tmp_path):
    path = tmp_path / "huge.csv"
    path.write_text("0,1e308,0\n1,-1e308,0\n")
    with pytest.raises(InputSpecError, match="line 1: .*up to 1000 mT/m"):
        parse_input(f"script:{path}")
    path.write_text("0,1000,-1000\n")  # at the largest gradient-limit: still a script
    assert parse_input(f"script:{path}").peak_T_per_m == pytest.approx(2 ** 0.5)


def test_a_fifo_as_script_is_refused_without_opening_it(tmp_path):
    fifo = tmp_path / "fifo.csv"
    os.mkfifo(fifo)
    error = _within(5, lambda: parse_input(f"script:{fifo}"))
    assert isinstance(error, InputSpecError) and "not a regular file" in str(error)


def test_a_fifo_as_firmware_is_refused_without_opening_it(tmp_path):
    fifo = tmp_path / "fw.bin"
    os.mkfifo(fifo)
    error = _within(5, lambda: load_image(fifo))
    assert isinstance(error, FirmwareError) and "not a regular file" in str(error)


def test_a_firmware_name_too_long_is_one_firmware_error(tmp_path):
    with pytest.raises(FirmwareError, match="File name too long"):
        load_image(tmp_path / ("x" * 300))
