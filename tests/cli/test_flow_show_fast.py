"""``swarm flow show`` of a cached field: the light path (no raster, no numba) reports exactly
what the full path (raster, then ``flow_report``) does, and falls back to it where it must."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from swarmcli.cli import flow as flow_cli
from swarmcli.cli.app import app

runner = CliRunner()
Y = ("--network", "y", "--flow", "0.01")  # navier-stokes, the default model
STRAIGHT = ("--network", "straight", "--flow-model", "stokes")
CASES = (Y, STRAIGHT)


def invoke(*args: str):
    return runner.invoke(app, ["flow", *args])


def _timeless(stderr: str) -> str:
    """Progress lines without their seconds."""
    return re.sub(r"flow: +[0-9.]+ s", "flow: T s", stderr)


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    """One cache folder holding the solved fields of CASES."""
    folder = tmp_path_factory.mktemp("show-cache")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("SWARM_CACHE_DIR", str(folder))
        for args in CASES:
            solved = invoke("solve", *args, "--quiet")
            assert solved.exit_code == 0, solved.stderr
    return folder


@pytest.fixture(autouse=True)
def own_cache(monkeypatch, cache):
    monkeypatch.setenv("SWARM_CACHE_DIR", str(cache))


def _cache_file(folder: Path, args) -> Path:
    shown = invoke("show", *args, "--json")
    return folder / "flow" / f"{json.loads(shown.stdout)['key']}.npz"


@pytest.fixture
def light_used(monkeypatch):
    """Records, per call, whether the light path gave the report."""
    used: list[bool] = []
    real = flow_cli.cached_report

    def spy(*args):
        report = real(*args)
        used.append(report is not None)
        return report

    monkeypatch.setattr(flow_cli, "cached_report", spy)
    return used


@pytest.mark.parametrize("args", CASES)
@pytest.mark.parametrize("as_json", [False, True])
def test_the_light_path_prints_what_the_full_path_prints(monkeypatch, light_used, args,
                                                         as_json):
    extra = ("--json",) if as_json else ()
    light = invoke("show", *args, *extra)
    assert light.exit_code == 0, light.stderr
    assert light_used == [True]
    monkeypatch.setattr(flow_cli, "cached_report", lambda *_: None)  # the full path only
    full = invoke("show", *args, *extra)
    assert full.exit_code == 0, full.stderr
    assert light.stdout == full.stdout
    assert _timeless(light.stderr) == _timeless(full.stderr)
    if as_json:
        assert json.loads(light.stdout)["cached"] is True
    else:
        assert "from the cache" in light.stdout and "flow field from the cache:" in light.stderr


def test_a_file_without_the_node_count_takes_the_full_path(tmp_path, monkeypatch, cache,
                                                           light_used):
    """Files written before the count was kept in info: the raster counts, same report."""
    before = invoke("show", *Y)
    source = _cache_file(cache, Y)
    old = tmp_path / "flow" / source.name
    old.parent.mkdir()
    with np.load(source, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    info = json.loads(str(arrays["info"]))
    del info["grid_points"]
    arrays["info"] = np.array(json.dumps(info))
    np.savez_compressed(old, **arrays)
    monkeypatch.setenv("SWARM_CACHE_DIR", str(tmp_path))
    light_used.clear()
    after = invoke("show", *Y)
    assert after.exit_code == 0, after.stderr
    assert light_used == [False]
    assert after.stdout == before.stdout


def test_a_damaged_cache_file_is_reported_and_solved_again(tmp_path, monkeypatch, cache,
                                                           light_used):
    source = _cache_file(cache, STRAIGHT)
    damaged = tmp_path / "flow" / source.name
    damaged.parent.mkdir()
    damaged.write_bytes(source.read_bytes()[:1000])
    monkeypatch.setenv("SWARM_CACHE_DIR", str(tmp_path))
    light_used.clear()
    shown = invoke("show", *STRAIGHT)
    assert shown.exit_code == 0, shown.stderr
    assert light_used == [False]
    assert "ignoring a damaged cache file" in shown.stderr
    assert "solved in" in shown.stdout


def test_a_field_file_takes_the_full_path(tmp_path, cache, light_used):
    field = tmp_path / "y.npz"
    shutil.copyfile(_cache_file(cache, Y), field)
    light_used.clear()
    shown = invoke("show", "--flow-field", str(field))
    assert shown.exit_code == 0, shown.stderr
    assert light_used == [False]
    assert "from the cache" not in shown.stdout


def _modules_after_show(args, cache) -> tuple[str, dict]:
    """Run ``swarm flow show ARGS`` in a fresh interpreter: its report, and whether it
    imported numba."""
    code = (
        "import json, sys\n"
        "from swarmcli.cli.app import main\n"
        f"sys.argv = ['swarm', 'flow', 'show', *{list(args)!r}]\n"
        "try:\n"
        "    main()\n"
        "except SystemExit as e:\n"
        "    assert not e.code, e.code\n"
        "print(json.dumps({'numba': 'numba' in sys.modules}))\n"
    )
    env = {**os.environ, "SWARM_CACHE_DIR": str(cache)}
    done = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                          text=True, timeout=120, check=False)
    assert done.returncode == 0, done.stderr
    *report, modules = done.stdout.strip().splitlines()
    return "\n".join(report), json.loads(modules)


def test_show_of_a_cached_field_imports_no_numba(cache):
    report, modules = _modules_after_show(Y, cache)
    assert "from the cache" in report
    assert modules == {"numba": False}
    # the check sees numba where a raster is built: an analytic field
    report, modules = _modules_after_show(("--network", "y", "--flow-model", "poiseuille"),
                                          cache)
    assert "analytic" in report and modules["numba"]
