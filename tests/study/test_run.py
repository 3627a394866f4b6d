"""``swarm study run`` end to end: 3 conditions x 2 repetitions x 4 simulated participants,
one killed with SIGKILL in the middle of a trial and resumed; status and export."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from swarmcli.study.counterbalance import williams
from swarmcli.study.records import sha256_of

PROTOCOL = """\
format = 1
[study]
name = "dry"
seed = 5
counterbalance = "williams"
repetitions = 2
input = "keyboard"
instructions = "Steer the swarm to the goal."
[trial]
network = "y"
flow-model = "poiseuille"
duration = 1.5
particles = 20
[conditions.low]
gradient-limit = 100
[conditions.mid]
gradient-limit = 500
[conditions.high]
gradient-limit = 1000
[breaks]
every = 1
rest_s = 5
[questionnaires]
after_block = ["nasa-tlx"]
"""
NAMES = ["low", "mid", "high"]


def swarm(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "swarmcli", *args], capture_output=True,
                          text=True, timeout=timeout, stdin=subprocess.DEVNULL)


def rows_of(study: Path, who: str) -> list[dict[str, str]]:
    with open(study / "participants" / who / "trials.csv", newline="") as fh:
        return list(csv.DictReader(fh))


def kill_in_trial(study: Path, who: str, order: int) -> None:
    """Run ``who`` paced at real time and SIGKILL it while trial ``order`` runs."""
    folder = study / "participants" / who
    proc = subprocess.Popen([sys.executable, "-m", "swarmcli", "study", "run", str(study),
                             "--participant", who, "--headless", "--real-time"],
                            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and proc.poll() is None:
            try:
                current = json.loads((folder / "current.json").read_text())
            except (OSError, ValueError):
                current = None
            if current and current["order"] == order and (folder / current["log"]).exists():
                time.sleep(0.5)  # well inside the 1.5 s trial
                break
            time.sleep(0.02)
        assert proc.poll() is None, "the run ended before the trial to kill"
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == -signal.SIGKILL


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    folder = tmp_path_factory.mktemp("study") / "dry"
    folder.mkdir()
    (folder / "protocol.toml").write_text(PROTOCOL)
    for who in ("P01", "P02", "P03", "P04"):
        if who == "P02":
            kill_in_trial(folder, who, 3)
            assert [r["order"] for r in rows_of(folder, who)] == ["1", "2"]
            assert (folder / "participants" / who / "current.json").exists()
        proc = swarm("study", "run", str(folder), "--participant", who, "--headless")
        assert proc.returncode == 0, proc.stderr
    return folder


def test_every_planned_trial_once_and_the_interrupted_one_repeated(study):
    for number, who in enumerate(("P01", "P02", "P03", "P04")):
        rows = rows_of(study, who)
        assert [int(r["order"]) for r in rows] == list(range(1, 7))
        order = [NAMES[i] for i in williams(3)[number]]  # participant k: row k
        assert [r["condition"] for r in rows] == [c for c in order for _ in range(2)]
        assert [r["repetition"] for r in rows] == ["1", "2"] * 3
        assert [r["block"] for r in rows] == ["1", "1", "2", "2", "3", "3"]
        repeated = [int(r["order"]) for r in rows if r["repeated"] == "1"]
        assert repeated == ([3] if who == "P02" else [])
        for r in rows:
            assert r["attempt"] == ("2" if r["repeated"] == "1" else "1")
            assert r["gradient_limit"] == {"low": "100", "mid": "500", "high": "1000"}[
                r["condition"]]
            assert r["tlx_raw"] != "" and r["questionnaire_source"] == "simulated"
            assert r["practice"] == "0" and r["in_analysis"] == "1"
            assert float(r["trial_time_s"]) == pytest.approx(1.5)
    folder = study / "participants" / "P02"
    assert not (folder / "current.json").exists()
    p02 = rows_of(study, "P02")
    assert {r["session"] for r in p02[:2]} == {"1"} and {r["session"] for r in p02[2:]} == {"2"}
    interrupted = sorted(folder.glob("o003-*-a1.h5"))
    assert len(interrupted) == 1  # the interrupted attempt's log is kept, not in the table
    assert p02[2]["log"].endswith("-a2.h5")


def test_every_log_verifies_and_matches_its_hash(study):
    from swarmcli.session.verify import verify_log

    for who in ("P01", "P02", "P03", "P04"):
        for r in rows_of(study, who):
            log = study / "participants" / who / r["log"]
            assert sha256_of(log) == r["log_sha256"]
            result = verify_log(log)
            assert result.ok, result.text()


def test_status_and_export(study, tmp_path):
    proc = swarm("study", "status", str(study), "--json")
    assert proc.returncode == 0, proc.stderr
    status = json.loads(proc.stdout)
    assert status["complete"] == 4
    by = {p["participant"]: p for p in status["participants"]}
    assert by["P02"]["repeated"] == [3] and len(by["P02"]["sessions"]) == 2
    assert all(p["left"] == 0 and p["done"] == 6 for p in by.values())
    text = swarm("study", "status", str(study))
    assert "4 participants, 4 complete" in text.stdout
    out = tmp_path / "export"
    proc = swarm("study", "export", str(study), "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    dictionary = json.loads((out / "data-dictionary.json").read_text())
    with open(out / "trials.csv", newline="") as fh:
        reader = csv.DictReader(fh)
        rows = list(reader)
    assert list(dictionary["columns"]) == reader.fieldnames
    assert len(rows) == 24 and {r["participant"] for r in rows} == {"P01", "P02", "P03", "P04"}
    for entry in dictionary["columns"].values():
        assert entry["type"] in ("text", "integer", "number", "boolean") and entry["description"]
    assert dictionary["columns"]["success_percent"]["unit"] == "%"
    again = swarm("study", "export", str(study), "--out", str(out))
    assert again.returncode == 2 and "exists already" in again.stderr
    table = study / "participants" / "P01" / "trials.csv"
    before = table.read_bytes()
    onto = swarm("study", "export", str(study), "--out", str(table.parent), "--force")
    assert onto.returncode == 2 and "never writes among the records" in onto.stderr
    assert table.read_bytes() == before


def test_a_changed_protocol_needs_a_new_version(study, tmp_path):
    import shutil

    study = Path(shutil.copytree(study, tmp_path / "copy"))
    original = (study / "protocol.toml").read_text()
    (study / "protocol.toml").write_text(original.replace("repetitions = 2", "repetitions = 1"))
    proc = swarm("study", "run", str(study), "--participant", "P05", "--headless")
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "--new-version" in lines[0] and "differs" in lines[0]
    assert not (study / "participants" / "P05").exists()
    proc = swarm("study", "run", str(study), "--participant", "P05", "--headless",
                 "--new-version")
    assert proc.returncode == 0, proc.stderr
    rows = rows_of(study, "P05")
    assert len(rows) == 3 and {r["protocol_version"] for r in rows} == {"2"}
    record = json.loads((study / "study.json").read_text())
    assert [v["version"] for v in record["versions"]] == [1, 2]
