"""A package a lab installs without the repository: the wheel and the sdist build and pass
``twine check``; installed from the wheel (not editable) into a fresh environment, away from
the source tree, swarm runs a headless trial, a flow solve, a report, a 3-D trial (replayed
and reported), the rig's built-in calibration and the API's ten-line study, with the same
version everywhere."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from swarmcli._version import __version__

ROOT = Path(__file__).resolve().parents[1]
SOURCES = ("pyproject.toml", "README.md", "LICENSE", "swarmcli")


def _run(args, cwd, timeout=900, env=None):
    out = subprocess.run(args, cwd=cwd, capture_output=True, text=True, timeout=timeout,
                         env=env)
    assert out.returncode == 0, f"{args}:\n{out.stdout[-3000:]}\n{out.stderr[-3000:]}"
    return out


@pytest.mark.slow
def test_the_wheel_installs_and_runs_without_the_repository(tmp_path):
    src = tmp_path / "src"
    src.mkdir()
    for name in SOURCES:  # a copy, so that the build writes nothing into the repository
        if (ROOT / name).is_dir():
            shutil.copytree(ROOT / name, src / name,
                            ignore=shutil.ignore_patterns("__pycache__", "*.nbi", "*.nbc"))
        else:
            shutil.copy2(ROOT / name, src / name)
    dist = tmp_path / "dist"
    _run([sys.executable, "-m", "build", "--outdir", str(dist), str(src)], cwd=tmp_path)
    wheel, = dist.glob("swarmcli-*.whl")
    sdist, = dist.glob("swarmcli-*.tar.gz")
    assert wheel.name.startswith(f"swarmcli-{__version__}-")
    assert sdist.name == f"swarmcli-{__version__}.tar.gz"
    _run([sys.executable, "-m", "twine", "check", "--strict", str(wheel), str(sdist)],
         cwd=tmp_path)
    names = zipfile.ZipFile(wheel).namelist()
    for data in ("swarmcli/networks/tree5.json", "swarmcli/networks/tree5-3d.json",
                 "swarmcli/rigs/ideal.toml", "swarmcli/rigs/minimag/LICENSE",
                 "swarmcli/rigs/minimag/field-maps/vfield_00.txt", "swarmcli/py.typed"):
        assert data in names

    venv = tmp_path / "venv"
    _run([sys.executable, "-m", "venv", str(venv)], cwd=tmp_path)
    py = venv / "bin" / "python"
    _run([str(py), "-m", "pip", "install", "--quiet", str(wheel)], cwd=tmp_path)
    swarm = str(venv / "bin" / "swarm")
    work = tmp_path / "lab"  # far from the source tree: only the installed package is found
    work.mkdir()
    env = {"PATH": f"{venv / 'bin'}:/usr/bin:/bin", "HOME": str(tmp_path),
           "XDG_CACHE_HOME": str(tmp_path / "cache"), "NUMBA_CACHE_DIR": str(tmp_path / "nb")}
    where = _run([str(py), "-c", "import swarmcli; print(swarmcli.__file__)"], work, env=env)
    assert str(venv) in where.stdout and str(ROOT) not in where.stdout
    assert _run([swarm, "--version"], work, env=env).stdout.strip() == f"swarm {__version__}"

    flow = _run([swarm, "flow", "solve", "--network", "tree5", "-o", "tree5.npz"], work,
                env=env)
    assert (work / "tree5.npz").exists(), flow.stdout
    trial = _run([swarm, "steer", "--headless", "--json", "--input", "autopilot",
                  "--particles", "100", "--log", "one.h5"], work, env=env)
    outcome = json.loads(trial.stdout)
    assert outcome["particles"] == 100 and outcome["success_percent"] > 50
    _run([swarm, "report", "one.h5", "--out", "one.png"], work, env=env)
    assert (work / "one.png").stat().st_size > 10_000
    # the 3-D demo needs no file: tree5-3d ships, its trial logs, replays and reports
    tubes = _run([swarm, "steer", "--network", "tree5-3d", "--headless", "--json", "--input",
                  "autopilot", "--particles", "60", "--duration", "3", "--log", "three.h5"],
                 work, env=env)
    assert json.loads(tubes.stdout)["dimensions"] == 3
    assert "compiling the simulation kernels" in tubes.stderr  # a fresh install says so
    verified = _run([swarm, "replay", "three.h5", "--verify"], work, env=env)
    assert "difference 0 m" in verified.stdout
    _run([swarm, "report", "three.h5", "--out", "three.png"], work, env=env)
    assert (work / "three.png").stat().st_size > 10_000
    rig = _run([swarm, "rig", "show", "minimag-maps"], work, env=env)
    assert "8 coils" in rig.stdout or "coils" in rig.stdout
    api = _run([str(py), "-c",
                "import swarmcli as sw\n"
                "trials = [sw.Trial(input='autopilot', options={'gradient-limit': g, "
                "'seed': s, 'particles': 60}) for g in (100, 500) for s in range(2)]\n"
                "table = sw.run_many(trials, workers=1)\n"
                "print(table.groupby('gradient-limit')['success_percent'].mean().to_json())\n"
                "fig = sw.network_figure('tree5-3d'); print(len(fig.axes))\n"],
               work, env=env)
    means, axes = api.stdout.strip().splitlines()[-2:]
    assert set(json.loads(means)) == {"100", "500"} and axes == "3"
