"""Outputs never overwrite inputs, and one rule for existing outputs (issue 29).

An output that is one of the command's inputs (the same file by name, by ``./`` or by a hard
link), or a file of an input sweep folder, is refused, --force or not; an existing output is
refused without --force and replaced with it. Each refusal is one line on stderr, exit 2, and
the input is left byte for byte as it was. Also: a --gradients grid too large to run is
refused at once (it hung)."""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from swarmcli.cli.app import app
from swarmcli.fileio import is_hdf5, same_file

DATA = Path(__file__).resolve().parents[1] / "data"
NETWORKS = Path(__file__).resolve().parents[2] / "swarmcli" / "networks"
FAST = ["--network", "y", "--particles", "16", "--duration", "1", "--flow-model", "poiseuille"]
VALIDATE_FAST = ["validate", "--fields", "3", "--gradients", "1000", "--particles", "8",
                 "--duration", "5"]
runner = CliRunner()


def invoke(*args) -> object:
    return runner.invoke(app, [str(a) for a in args])


def digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def refused(result, *words: str) -> str:
    """The one line of a refusal (exit 2), which names each of ``words``."""
    assert result.exit_code == 2, (result.exit_code, result.output)
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("swarm: error: "), result.stderr
    for w in words:
        assert str(w) in lines[0], lines[0]
    return lines[0]


@pytest.fixture(scope="module")
def inputs(tmp_path_factory) -> Path:
    """A session log and a sweep folder with logs, made once."""
    folder = tmp_path_factory.mktemp("inputs")
    made = invoke("steer", "--headless", *FAST, "--input", "autopilot", "--log",
                  folder / "run.h5")
    assert made.exit_code == 0, made.output
    made = invoke("sweep", *FAST, "--controller", "greedy", "--vary", "flow=0.004",
                  "--trials", "1", "--workers", "1", "--out", folder / "sweep")
    assert made.exit_code == 0, made.output
    return folder


@pytest.fixture
def here(inputs, tmp_path, monkeypatch) -> Path:
    """A working folder with copies of the inputs (a case that damages one spoils no other)."""
    shutil.copy(inputs / "run.h5", tmp_path / "run.h5")
    shutil.copytree(inputs / "sweep", tmp_path / "sweep")
    shutil.copy(NETWORKS / "y.json", tmp_path / "net.json")
    (tmp_path / "existing.png").write_bytes(b"an old figure")
    (tmp_path / "existing.csv").write_text("an,old\ntable,\n")
    monkeypatch.chdir(tmp_path)
    return tmp_path


# -- report ---------------------------------------------------------------------------------

@pytest.mark.parametrize("force", [[], ["--force"]])
@pytest.mark.parametrize("target", ["run.h5", "./run.h5", "link.h5"])
def test_report_table_never_replaces_the_log_it_reads(here, target, force):
    os.link(here / "run.h5", here / "link.h5")
    before = digest(here / "run.h5")
    result = invoke("report", "run.h5", "-o", "r.png", "--table", "csv", "--table-out", target,
                    *force)
    refused(result, "--table-out", "input", "--force or not")
    assert digest(here / "run.h5") == before and is_hdf5(here / "run.h5")
    assert not (here / "r.png").exists()  # refused before any work


@pytest.mark.parametrize("force", [[], ["--force"]])
@pytest.mark.parametrize("target", ["sweep/summary.csv", "sweep/sweep.json",
                                    "sweep/../sweep/summary.csv", "sweep/summary.json"])
def test_report_never_writes_into_the_sweeps_own_files(here, target, force):
    files = {p: digest(p) for p in (here / "sweep").rglob("*") if p.is_file()}
    result = invoke("report", "sweep", "-o", "r.png", "--table", "csv", "--table-out", target,
                    *force)
    refused(result, "--table-out", "--force or not")
    assert {p: digest(p) for p in (here / "sweep").rglob("*") if p.is_file()} == files


def test_report_figure_never_replaces_a_log_of_the_sweep(here):
    log = next((here / "sweep" / "logs").glob("*.h5"))
    png = log.with_suffix(".png")
    os.link(log, png)  # the same file under a figure's name
    before = digest(log)
    refused(invoke("report", "sweep", "-o", png, "--force"), "--out", "--force or not")
    assert digest(log) == before


def test_report_refuses_an_existing_figure_without_force(here):
    refused(invoke("report", "run.h5", "-o", "existing.png"), "existing.png", "--force")
    assert (here / "existing.png").read_bytes() == b"an old figure"
    done = invoke("report", "run.h5", "-o", "existing.png", "--force")
    assert done.exit_code == 0, done.output
    assert (here / "existing.png").read_bytes().startswith(b"\x89PNG")


@pytest.mark.parametrize("table", [["--table-out", "existing.csv"],
                                   ["--table", "csv"]])  # the default: next to the figure
def test_report_refuses_an_existing_table_without_force(here, table):
    name = "existing.csv" if table[0] == "--table-out" else "r.csv"
    if name != "existing.csv":
        shutil.copy(here / "existing.csv", here / name)
    old = (here / name).read_text()
    refused(invoke("report", "run.h5", "-o", "r.png", *table), name, "--force")
    assert (here / name).read_text() == old and not (here / "r.png").exists()
    done = invoke("report", "run.h5", "-o", "r.png", *table, "--force")
    assert done.exit_code == 0, done.output
    assert (here / name).read_text().startswith("panel,")


# -- validate -------------------------------------------------------------------------------

@pytest.mark.parametrize("force", [[], ["--force"]])
@pytest.mark.parametrize("target", ["exp.csv", "./exp.csv", "hard.csv"])
def test_validate_table_never_replaces_the_experiment(here, target, force):
    exp = here / "exp.csv"
    exp.write_text("field_mT,gradient_mT_per_m,seconds\n3,1000,0.55\n")
    os.link(exp, here / "hard.csv")
    refused(invoke(*VALIDATE_FAST, "--experiment", "exp.csv", "--table", target, *force),
            "--table", "input")
    assert exp.read_text() == "field_mT,gradient_mT_per_m,seconds\n3,1000,0.55\n"


@pytest.mark.parametrize("option,name", [("--plot", "existing.png"), ("--table", "existing.csv")])
def test_validate_refuses_an_existing_output_without_force(here, option, name):
    old = (here / name).read_bytes()
    refused(invoke(*VALIDATE_FAST, option, name), name, "--force")
    assert (here / name).read_bytes() == old
    done = invoke(*VALIDATE_FAST, option, name, "--force")
    assert done.exit_code == 0, done.output
    assert (here / name).read_bytes() != old


@pytest.mark.parametrize("args,words", [
    (["--gradients", "1:1000:1e-9"], ["--gradients", "1:1000:1e-9", "at most 1,000"]),
    (["--fields", "1:100:0.1", "--gradients", "1:1000:1"], ["991,000 points", "at most 10,000"]),
    (["--gradients", "1:inf:1"], ["--gradients", "inf", "<= 1000"]),
])
def test_validate_refuses_a_grid_too_large_at_once(args, words):
    """In a real process, with a time limit: it hung (a trillion points) or took days."""
    done = subprocess.run([sys.executable, "-m", "swarmcli", "validate", *args],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 2, (done.stdout, done.stderr)
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and all(w in lines[0] for w in words), done.stderr


# -- network show, flow show ----------------------------------------------------------------

def test_network_show_plot_needs_force_to_replace(here):
    refused(invoke("network", "show", "net.json", "--plot", "existing.png"), "existing.png",
            "--force")
    assert (here / "existing.png").read_bytes() == b"an old figure"
    done = invoke("network", "show", "net.json", "--plot", "existing.png", "--force")
    assert done.exit_code == 0, done.output
    assert (here / "existing.png").read_bytes().startswith(b"\x89PNG")


@pytest.mark.parametrize("command", [["network", "show", "net.svg"],
                                     ["flow", "show", "--network", "net.svg"]])
def test_show_plot_never_replaces_the_network_it_reads(here, command):
    shutil.copy(here / "net.json", here / "net.svg")  # a network file under a figure's name
    before = digest(here / "net.svg")
    refused(invoke(*command, "--plot", "./net.svg", "--force"), "--plot", "input")
    assert digest(here / "net.svg") == before


def test_flow_show_plot_needs_force_to_replace(here):
    refused(invoke("flow", "show", "--network", "y", "--flow-model", "poiseuille", "--plot",
                   "existing.png"), "existing.png", "--force")
    assert (here / "existing.png").read_bytes() == b"an old figure"


# -- network from-image, from-svg -----------------------------------------------------------

def test_from_image_never_replaces_its_picture(here):
    from PIL import Image

    pixels = np.zeros((60, 200), np.uint8)
    pixels[25:35, :] = 255
    Image.fromarray(pixels).save(here / "vessel.json", format="PNG")  # a picture named .json
    before = digest(here / "vessel.json")
    refused(invoke("network", "from-image", "vessel.json", "-o", "vessel.json", "--scale", "10",
                   "--force"), "--output", "input")
    assert digest(here / "vessel.json") == before


def test_from_svg_never_replaces_its_drawing(here):
    shutil.copy(DATA / "networks" / "y-inkscape.svg", here / "y.svg")
    before = digest(here / "y.svg")
    for args in (["-o", "y.svg"], ["-o", "n.json", "--plot", "y.svg"]):
        refused(invoke("network", "from-svg", "y.svg", *args, "--force"), "y.svg", "input")
    assert digest(here / "y.svg") == before and not (here / "n.json").exists()


# -- the shared helper ----------------------------------------------------------------------

def test_same_file_by_link_and_by_name(tmp_path):
    a = tmp_path / "a.png"
    a.write_bytes(b"x")
    os.link(a, tmp_path / "b.png")
    (tmp_path / "c.png").symlink_to(a)
    assert same_file(a, tmp_path / "b.png") and same_file(a, tmp_path / "c.png")
    assert same_file(tmp_path / "new.png", tmp_path / "sub" / ".." / "new.png")  # neither there
    assert not same_file(a, tmp_path / "new.png")
    assert not same_file(a, tmp_path / ("x" * 300))  # a name too long: not the same, no raise
