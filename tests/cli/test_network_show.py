"""``swarm network show`` and ``swarm network check``: text, JSON, plots, every problem."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest
from typer.testing import CliRunner

from swarmcli.cli.app import app
from tests.core.network.test_network_info import BROKEN, LOOPED

runner = CliRunner()


def invoke(*args: str):
    return runner.invoke(app, ["network", *args])


def write(tmp_path, name: str, doc) -> str:
    path = tmp_path / name
    path.write_text(doc if isinstance(doc, str) else json.dumps(doc))
    return str(path)


def test_show_tree5_text():
    result = invoke("show", "tree5")
    assert result.exit_code == 0, result.output
    out = result.stdout
    assert "network tree5 (builtin:tree5): 10 nodes, 9 vessels" in out
    assert "outlets: o1, o2, o3, o4, o5\n" in out and "goal: o4\n" in out
    assert "  o4  (16.16, 9.33)        outlet, goal\n" in out
    assert "narrowest vessel: 0 (in-b1), 1 mm (9 of 9 vessels as narrow)" in out
    assert "largest minor step it allows: 0.25 mm" in out
    assert "grid spacing it needs: at most 200 um (5 cells across" in out
    assert "branch 0.8 mm square at (6.299, 0.75) mm, turned 30 deg" in out
    assert "starts: split = 50% clump + 50% branch" in out
    assert "loops: none\n" in out and "dead ends: none\n" in out


@pytest.mark.parametrize("name, outlets, nodes, vessels", [
    ("tree5", ["o1", "o2", "o3", "o4", "o5"], 10, 9),
    ("straight", ["out"], 2, 1),
    ("y", ["up", "down"], 4, 3),
])
def test_show_json(name, outlets, nodes, vessels):
    result = invoke("show", name, "--json")
    assert result.exit_code == 0, result.output
    info = json.loads(result.stdout)  # exactly one object
    assert info["network"] == name and info["outlets"] == outlets
    assert len(info["nodes_mm"]) == nodes and len(info["vessels"]) == vessels
    assert info["narrowest_vessel"]["width_mm"] == pytest.approx(1.0)
    assert info["max_minor_step_mm"] == pytest.approx(0.25)
    assert info["max_grid_spacing_um"] == pytest.approx(200.0)
    assert info["loop_count"] == 0 and info["loops"] == [] and info["dead_ends"] == []
    assert info["inlet"] == "in" and info["start_regions"]["clump"]["size_mm"] == 0.8


def test_show_loop_and_dead_end(tmp_path):
    path = write(tmp_path, "looped.json", LOOPED)
    text = invoke("show", path)
    assert text.exit_code == 0, text.output
    assert "loops: 1\n  c - a - b - d - c\n" in text.stdout
    assert "dead ends: x\n" in text.stdout
    assert "  x    (10, 8)              dead end\n" in text.stdout
    info = json.loads(invoke("show", path, "--json").stdout)
    assert info["loop_count"] == 1 and sorted(info["loops"][0]) == ["a", "b", "c", "d"]
    assert info["dead_ends"] == ["x"]
    # the default start region: 0.8 of the inlet vessel's width, 1.5 mm into it
    assert info["start_regions"]["clump"]["center_mm"] == pytest.approx([1.5, 0.0])


@pytest.mark.parametrize("suffix, magic", [(".png", b"\x89PNG\r\n\x1a\n"), (".svg", b"<svg")])
def test_show_plot(tmp_path, suffix, magic):
    path = tmp_path / f"net{suffix}"
    result = invoke("show", write(tmp_path, "looped.json", LOOPED), "--plot", str(path))
    assert result.exit_code == 0, result.output
    assert result.stderr == f"swarm: wrote {path}\n"
    data = path.read_bytes()
    head = data[:8] if suffix == ".png" else data[:2000]
    assert head.startswith(magic) if suffix == ".png" else magic in head
    assert len(data) > 1000
    assert list(tmp_path.glob(".*")) == []  # no temporary left


def test_show_plot_bad_suffix(tmp_path):
    result = invoke("show", "tree5", "--plot", str(tmp_path / "net.jpg"))
    assert result.exit_code == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "net.jpg" in lines[0] and ".png, .svg, .pdf" in lines[0]
    assert result.stdout == ""


def test_show_refuses_a_broken_file_in_one_line(tmp_path):
    result = invoke("show", write(tmp_path, "broken.json", BROKEN))
    assert result.exit_code == 2
    lines = result.stderr.strip().splitlines()
    assert lines == [f"swarm: error: network file {tmp_path / 'broken.json'}: outlet 'd' must "
                     "end exactly one vessel, but 2 vessels meet there"]


@pytest.mark.parametrize("name", ["tree5", "straight", "y"])
def test_check_shipped_networks_are_valid(name):
    from importlib import resources

    path = str(resources.files("swarmcli.networks").joinpath(f"{name}.json"))
    for spec in (name, path):
        result = invoke("check", spec)
        assert result.exit_code == 0, result.output
        (line,) = result.stdout.splitlines()
        assert line.startswith(f"{spec}: valid: network {name}, ")
        assert "narrowest 1 mm" in line and "grid spacing at most 200 um" in line


def test_check_lists_every_problem(tmp_path):
    path = write(tmp_path, "broken.json", BROKEN)
    result = invoke("check", path)
    assert result.exit_code == 1
    lines = result.stdout.splitlines()
    assert len(lines) == 6 and all(line.startswith(f"{path}: ") for line in lines)
    problems = "\n".join(lines[:5])
    for expected in ("outlet 'd' must end exactly one vessel",
                     "start region 'far' lies (almost) outside the vessels",
                     "vessels 1 (j-u) and 3 (d-e) overlap but share no node",
                     "vessel 1 (j-u) is 0.08 mm wide, narrower than the grid allows",
                     "start region 'edge' reaches outside the vessels"):
        assert expected in problems
    assert lines[5] == f"{path}: 5 problems; see schemas/network-v1.md"


def test_check_grid_spacing(tmp_path):
    path = write(tmp_path, "looped.json", LOOPED)
    assert invoke("check", path, "--grid-spacing", "200").exit_code == 0
    result = invoke("check", path, "--grid-spacing", "250")
    assert result.exit_code == 1
    assert result.stdout.count("narrower than the grid allows") == 7
    for value in ("0", "1e308", "inf", "nan"):
        bad = invoke("check", path, "--grid-spacing", value)
        assert bad.exit_code == 2 and len(bad.stderr.strip().splitlines()) == 1, value
        assert "--grid-spacing " in bad.stderr and "<= 10000 um" in bad.stderr


def test_check_of_a_fifo_is_one_problem_not_a_hang(tmp_path):
    """In a real process with a time limit: reading a FIFO waited for a writer for ever."""
    fifo = tmp_path / "net.json"
    os.mkfifo(fifo)
    done = subprocess.run([sys.executable, "-m", "swarmcli", "network", "check", str(fifo)],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 1, (done.stdout, done.stderr)
    assert f"{fifo}: is not a regular file" in done.stdout


def test_check_missing_keys(tmp_path):
    doc = {k: v for k, v in LOOPED.items() if k not in ("inlet", "goal")}
    del doc["format"]
    path = write(tmp_path, "missing.json", doc)
    result = invoke("check", path)
    assert result.exit_code == 1
    assert result.stdout.splitlines() == [
        f"{path}: 'format' must be 'swarm-network', found None",
        f"{path}: missing required key 'inlet'",
        f"{path}: 2 problems; see schemas/network-v1.md"]


@pytest.mark.parametrize("content, expected", [
    ('{"format": "swarm-network", "version": 1,', "not valid JSON ("),
    (None, "no such file"),
])
def test_check_unreadable_is_one_problem(tmp_path, content, expected):
    path = write(tmp_path, "bad.json", content) if content else str(tmp_path / "none.json")
    result = invoke("check", path)
    assert result.exit_code == 1
    lines = result.stdout.splitlines()
    assert len(lines) == 2 and lines[0].startswith(f"{path}: {expected}")
    assert lines[1] == f"{path}: 1 problem; see schemas/network-v1.md"
