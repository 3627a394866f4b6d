"""Inputs of the report tests: a real small sweep (with logs), a hand-written sweep folder
(known numbers, no logs) and short labelled steer sessions, made once per test session."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import h5py
import numpy as np
import pytest
from typer.testing import CliRunner

from swarmcli.cli.app import app

runner = CliRunner()
FAST = ["--network", "y", "--particles", "16", "--duration", "3", "--flow-model", "poiseuille"]
# hand-written sweep: start x flow, 4 trials a point, chains of 50
HAND_FLOWS = (0.005, 0.01, 0.02)
HAND_STARTS = ("clump", "split")
HAND_TRIALS = 4
HAND_CHAINS = 50


def invoke(*args: str):
    result = runner.invoke(app, list(args))
    assert result.exit_code == 0, result.output
    return result


@pytest.fixture(scope="session")
def real_sweep(tmp_path_factory) -> Path:
    """flow x gradient-limit on the y network, greedy autopilot, 3 trials a point, logs."""
    out = tmp_path_factory.mktemp("sweep") / "real"
    invoke("sweep", *FAST, "--controller", "greedy", "--vary", "flow=0.004,0.008",
           "--vary", "gradient-limit=100,400", "--trials", "3", "--workers", "1",
           "--log-every", "2", "--out", str(out))
    return out


@pytest.fixture(scope="session")
def hand_sweep(tmp_path_factory) -> Path:
    """A sweep folder written by hand after schemas/sweep-v1.md, outcomes from a seeded RNG."""
    out = tmp_path_factory.mktemp("sweep") / "hand"
    out.mkdir()
    cols = ["point", "start", "flow", "trial", "seed", "goal", "success_percent", "outlet_o1",
            "outlet_o4", "inlet", "in_network", "duration_s", "wall_s", "log"]
    settings = {"controller": "expert", "seed": 0, "trials": HAND_TRIALS, "preset": None,
                "axes": {"start": list(HAND_STARTS), "flow": list(HAND_FLOWS)},
                "fixed": {"network": "tree5", "goal": None, "field": 3.0,
                          "gradient-limit": 500.0, "particles": HAND_CHAINS, "duration": 30.0},
                "logs": False, "log_every": 1}
    (out / "sweep.json").write_text(json.dumps({"format": "swarm-sweep", "version": 1,
                                                "software_version": "0.1.0",
                                                "settings": settings, "columns": cols}))
    rng = np.random.default_rng(7)
    with (out / "summary.csv").open("w", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(cols)
        point = 0
        for start in HAND_STARTS:
            for flow in HAND_FLOWS:
                for trial in range(HAND_TRIALS):
                    goal = int(rng.integers(0, HAND_CHAINS + 1))
                    o1 = int(rng.integers(0, HAND_CHAINS - goal + 1))
                    inlet = int(rng.integers(0, HAND_CHAINS - goal - o1 + 1))
                    inside = HAND_CHAINS - goal - o1 - inlet
                    w.writerow([point, start, repr(flow), trial, 1000 + trial, "o4",
                                repr(100.0 * goal / HAND_CHAINS), o1, goal, inlet, inside,
                                30.0, 0.5, ""])
                point += 1
    return out


@pytest.fixture(scope="session")
def cohort(tmp_path_factory) -> list[Path]:
    """Two participants, three labelled sessions each (recorded out of order)."""
    folder = tmp_path_factory.mktemp("cohort")
    paths = []
    for k, (who, label) in enumerate([("P1", "2"), ("P2", "1"), ("P1", "1"), ("P2", "3"),
                                      ("P1", "3"), ("P2", "2")]):
        path = folder / f"{who}-{label}.h5"
        invoke("steer", "--headless", *FAST, "--flow", "0.006", "--input", "autopilot",
               "--seed", str(k + 1), "--participant", who, "--trial", label, "--log",
               str(path))
        paths.append(path)
    return paths


def h5_summary(path: Path) -> dict:
    """A log's stored summary, read with h5py alone (not swarm's reader)."""
    with h5py.File(path, "r") as f:
        return json.loads(f["summary"][:].tobytes())


def h5_arrays(path: Path) -> dict:
    """Frames and exits of a log, read and decoded with h5py and numpy alone."""
    with h5py.File(path, "r") as f:
        pos = f["frames/positions"]
        xy = (pos[:].astype(float) + pos.attrs["offset_um"]) * 1e-6
        return {"time": f["frames/time"][:], "gradient": f["frames/gradient"][:],
                "positions": xy, "status": f["frames/status"][:],
                "trial": f["frames/trial"][:], "exits": f["exits"][:],
                "outlets": [str(o) for o in f.attrs["outlets"]],
                "goal": str(f.attrs["goal"]), "network": str(f.attrs["network"])}


def read_csv(path: Path) -> list[dict]:
    with path.open(newline="") as f:
        return list(csv.DictReader(f))
