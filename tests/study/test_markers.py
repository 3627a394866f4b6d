"""``swarm study run --lsl``: event markers on a Lab Streaming Layer outlet (a fake pylsl
here: the outlet's calls are what pylsl is asked to do), and the one line without pylsl."""

from __future__ import annotations

import importlib.util
import json
import sys
import types

import pytest

from swarmcli.cli.app import _run
from swarmcli.study.runner import ParticipantRun

PROTOCOL = """\
format = 1
[study]
name = "lsl"
repetitions = 1
[trial]
network = "y"
flow-model = "poiseuille"
duration = 0.5
particles = 10
[conditions.low]
gradient-limit = 100
[conditions.high]
gradient-limit = 1000
[practice]
trials = 1
[breaks]
rest_s = 10
[questionnaires]
after_block = ["nasa-tlx"]
"""


@pytest.fixture
def fake_pylsl(monkeypatch):
    pushed: list[tuple[str, float]] = []
    opened: list[tuple] = []
    clock = iter(range(1000, 2000))
    module = types.ModuleType("pylsl")
    module.IRREGULAR_RATE = 0.0
    module.cf_string = "string"
    module.local_clock = lambda: float(next(clock))
    module.StreamInfo = lambda *args: ("info", *args)

    class StreamOutlet:
        def __init__(self, info):
            opened.append(info)

        def push_sample(self, sample, timestamp):
            assert len(sample) == 1
            pushed.append((sample[0], timestamp))

    module.StreamOutlet = StreamOutlet
    monkeypatch.setitem(sys.modules, "pylsl", module)
    return opened, pushed


def test_markers_of_a_run_in_order_with_the_lsl_clock(tmp_path, fake_pylsl):
    from swarmcli.study.markers import lsl_outlet

    opened, pushed = fake_pylsl
    (tmp_path / "protocol.toml").write_text(PROTOCOL)
    job = ParticipantRun(tmp_path, "P01", headless=True, say=lambda line: None)
    job.markers = lsl_outlet(job.protocol.name, job.participant)
    assert job.run().finished
    assert opened == [("info", "swarm-study lsl", "Markers", 1, 0.0, "string",
                       "swarm-study-lsl-P01")]
    events = [json.loads(text) for text, _ in pushed]
    assert [t for _, t in pushed] == sorted(t for _, t in pushed)  # stamped as they happen
    names = [(e["event"], e.get("block", e.get("order"))) for e in events]
    assert names == [
        ("session_start", None), ("block_start", 0), ("trial_start", 0), ("trial_end", 1),
        ("block_end", 0), ("block_start", 1), ("trial_start", 1), ("trial_end", 2),
        ("block_end", 1), ("questionnaire_start", 1), ("questionnaire_end", 1),
        ("rest_start", 1), ("block_start", 2), ("trial_start", 2), ("trial_end", 3),
        ("block_end", 2), ("questionnaire_start", 2), ("questionnaire_end", 2),
        ("session_end", None)]
    starts = [e for e in events if e["event"] == "trial_start"]
    assert [e["order"] for e in starts] == [1, 2, 3] and starts[0]["practice"] is True
    assert all(e["participant"] == "P01" for e in events)
    assert events[3]["completed"] is True and 0 <= events[3]["success_percent"] <= 100


@pytest.mark.skipif(importlib.util.find_spec("pylsl") is not None, reason="pylsl installed")
def test_lsl_without_pylsl_is_one_line(tmp_path, capsys):
    (tmp_path / "protocol.toml").write_text(PROTOCOL)
    code = _run(["study", "run", str(tmp_path), "--participant", "P01", "--headless", "--lsl"])
    lines = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and "pip install pylsl" in lines[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["protocol.toml"]
