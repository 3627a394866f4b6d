"""``swarm sweep --rig`` (issue 31 item 3): every trial steered through the coils (version-3
logs, the rig in the sweep's manifest), the same rows with logs as without (a rig's trials run
one by one, never as a batch), and bad rig input refused before the first line."""

from __future__ import annotations

import json

from typer.testing import CliRunner

from swarmcli.cli.app import app
from swarmcli.replay.reader import LogReader

ARGS = ["sweep", "--network", "straight", "--flow-model", "poiseuille", "--vary",
        "flow=0,0.002", "--trials", "2", "--particles", "30", "--duration", "5",
        "--workers", "1", "--rig", "minimag-maps", "--max-current", "8"]


def run(*args: str):
    return CliRunner().invoke(app, [*ARGS, *args])


def test_a_sweep_through_the_coils_logs_version_3_and_keeps_its_rig(tmp_path):
    r = run("--out", str(tmp_path / "logged"), "--json")
    assert r.exit_code == 0, r.output
    logs = sorted((tmp_path / "logged" / "logs").glob("*.h5"))
    assert len(logs) == 4
    for path in logs:
        with LogReader(path) as log:
            assert log.version == 3 and log.rig["max_current_A"] == 8.0
            assert log.coil_currents().currents_A.shape[1] == 8
    manifest = json.loads((tmp_path / "logged" / "sweep.json").read_text())
    assert "minimag-maps" in json.dumps(manifest)
    bare = run("--out", str(tmp_path / "bare"), "--no-logs", "--json")
    assert bare.exit_code == 0, bare.output
    def outcomes(doc: dict) -> list:
        return [{k: v for k, v in p.items() if "wall" not in k} for p in doc["points"]]

    assert outcomes(json.loads(bare.stdout)) == outcomes(json.loads(r.stdout))
    point = json.loads(r.stdout)["points"][1]
    assert point["success_percent"]["mean"] > 50  # chains went through: not a trivial match
    rerun = point["rerun"].split()
    assert rerun[rerun.index("--rig") + 1] == "minimag-maps" and "--max-current" in rerun
    steer = CliRunner().invoke(app, [*rerun[1:-1], "0", "--json"])  # the rerun runs as given
    assert steer.exit_code == 0, steer.output


def test_a_sweep_of_a_network_outside_the_volume_is_refused(tmp_path):
    r = CliRunner().invoke(app, [*ARGS[:2], "tree5", *ARGS[3:], "--out", str(tmp_path / "x")])
    assert r.exit_code == 2
    assert "leaves the calibrated volume" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "x").exists()
