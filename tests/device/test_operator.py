"""The simulated operator (autopilot:operator): what it sees, when it acts, how its hand moves,
and that the same trial gives the same commands."""

from __future__ import annotations

import json
import statistics

import numpy as np
import pytest
from typer.testing import CliRunner

from swarmcli.cli.app import app
from swarmcli.core.engine.simulation import Simulation
from swarmcli.core.model.params import Params
from swarmcli.device.autopilot import check_autopilot, parse_autopilot
from swarmcli.device.operator import OperatorController, OperatorParams, operator_params
from swarmcli.errors import InputSpecError, ParameterError

STILL = {"tremor": 0.0, "drift": 0.0, "hand_lag": 0.0, "direction_sd": 0.0,
         "reaction_sd": 0.0, "anticipation": 0.0}


def _recorded(rasters, flows, steps=30, seed=3):
    """A swarm's positions and statuses at each major step under no gradient: a picture
    sequence that does not depend on the operator's commands (open loop)."""
    raster, flow = rasters("tree5"), flows("tree5", "poiseuille", 0.01)
    sim = Simulation(Params(particles=300, seed=seed, flow_m_per_s=0.01), raster, flow)
    frames = []
    for _ in range(steps):
        frames.append((sim.time_s, sim.positions.copy(), sim.status.copy()))
        sim.major_step((0.0, 0.0))
    return raster, sim.goal, frames


def _commands(op, raster, goal, frames, seed=7):
    op.reset(raster, goal, 0.5, seed=seed)
    return [op.command(t, pos, st) for t, pos, st in frames]


def test_the_same_trial_gives_the_same_commands_and_another_seed_others(rasters, flows):
    raster, goal, frames = _recorded(rasters, flows)
    a = _commands(OperatorController(), raster, goal, frames, seed=7)
    b = _commands(OperatorController(), raster, goal, frames, seed=7)
    c = _commands(OperatorController(), raster, goal, frames, seed=8)
    assert a == b and a != c
    assert all(np.hypot(*g) <= 0.5 + 1e-12 for g in a)


def test_it_sees_the_picture_not_the_chains(rasters, flows):
    """Two swarms with the same picture (the same count in every view cell) but other chains
    in other places within the cells and another order get the same commands."""
    raster, goal, frames = _recorded(rasters, flows)
    rng = np.random.default_rng(0)
    h = OperatorParams().cell * 1e-3
    shuffled = []
    for t, pos, st in frames:
        order = rng.permutation(len(pos))
        cell = np.floor(pos / h)
        moved = (cell + rng.uniform(0.05, 0.95, pos.shape)) * h  # elsewhere in the same cell
        shuffled.append((t, moved[order], st[order]))
    assert _commands(OperatorController(), raster, goal, frames) == \
        _commands(OperatorController(), raster, goal, shuffled)
    # ... and the picture is what it acts on: another picture, other commands
    other = [(t, pos + 0.5e-3, st) for t, pos, st in frames]
    assert _commands(OperatorController(), raster, goal, frames) != \
        _commands(OperatorController(), raster, goal, other)


def test_the_reaction_time_delays_the_commands_by_itself(rasters, flows):
    """With the greedy strategy (whose decisions depend on the picture alone) and a still
    hand, the commands with a 0.2 s reaction are those without it, 0.2 s (4 steps) later; the
    first decision, on the start picture, acts at once in both."""
    raster, goal, frames = _recorded(rasters, flows, steps=40)

    def run(reaction):
        op = OperatorController(OperatorParams(base="greedy", reaction=reaction, **STILL))
        return _commands(op, raster, goal, frames)

    quick, slow = run(0.0), run(0.2)
    k = 4  # 0.2 s at 20 Hz; the looks are every 2 steps (10 Hz)
    assert len({g for g in quick}) > 2  # the decisions change over the trial
    assert slow[:k + 2] == [quick[0]] * (k + 2)  # the start decision until the next arrives
    assert np.allclose(slow[k + 2:], quick[2:-k], rtol=0, atol=1e-12)


def test_the_tremor_peaks_at_its_frequency(rasters, flows):
    raster, goal, frames = _recorded(rasters, flows, steps=5)
    op = OperatorController(OperatorParams(tremor_hz=9.0, tremor=0.3, drift=0.0, hand_lag=0.0))
    op.reset(raster, goal, 0.5, seed=1)
    t = np.arange(0.0, 4.0, 1e-3)  # the hand between commands, sampled at 1 kHz
    u = np.array([op.hand_position(s)[0] for s in t])
    spectrum = np.abs(np.fft.rfft(u - u.mean()))
    freq = np.fft.rfftfreq(len(t), 1e-3)
    assert freq[int(np.argmax(spectrum))] == pytest.approx(9.0, abs=0.25)
    amplitude = 0.3e-3 / op.mapping.half_range_m
    assert np.max(np.abs(u - u.mean())) == pytest.approx(amplitude, rel=0.01)


@pytest.mark.slow
def test_its_success_lies_between_no_input_and_the_expert_at_0_06():
    runner = CliRunner()

    def mean(pilot):
        out = []
        for seed in range(1, 6):
            r = runner.invoke(app, ["steer", "--headless", "--no-log", "--input",
                                    f"autopilot:{pilot}", "--flow", "0.06", "--seed",
                                    str(seed), "--json"])
            assert r.exit_code == 0, r.output
            out.append(json.loads(r.stdout.strip().splitlines()[-1])["success_percent"])
        return statistics.fmean(out)

    none, operator, expert = mean("none"), mean("operator"), mean("expert")
    assert none < operator < expert


def test_settings_in_the_input_spec_and_bad_ones_refused():
    pilot = parse_autopilot("autopilot:operator:reaction=0.3,tremor=0.2,base=greedy", 0.5)
    assert pilot.controller.params == OperatorParams(reaction=0.3, tremor=0.2, base="greedy")
    assert operator_params({"hand-lag": 0.05}).hand_lag == 0.05
    for spec, message in (("autopilot:operator:reaction=-1", "reaction = -1.0"),
                          ("autopilot:operator:speed=2", "'speed' is unknown"),
                          ("autopilot:operator:reaction", "not KEY=VALUE"),
                          ("autopilot:expert:reaction=0.2", "are for autopilot:operator")):
        with pytest.raises(InputSpecError, match=message):
            parse_autopilot(spec, 0.5)
    with pytest.raises(ParameterError, match="base = 'none'"):
        OperatorParams(base="none")
    assert check_autopilot("operator:view-hz=5") == "operator:view-hz=5"


def test_a_sweep_varies_the_operator_and_a_live_session_plays_it(tmp_path):
    runner = CliRunner()
    r = runner.invoke(app, ["sweep", "--controller", "operator", "--vary",
                            "operator.reaction=0.1,0.3", "--network", "straight", "--particles",
                            "20", "--duration", "1", "--trials", "1", "--no-logs", "--workers",
                            "1", "--flow-model", "poiseuille", "--out", str(tmp_path / "s"),
                            "--json"])
    assert r.exit_code == 0, r.output
    points = json.loads(r.stdout.strip().splitlines()[-1])["points"]
    assert [p["parameters"]["operator.reaction"] for p in points] == [0.1, 0.3]
    assert "autopilot:operator:reaction=0.3" in points[1]["rerun"]
    bad = runner.invoke(app, ["sweep", "--controller", "expert", "--vary",
                              "operator.reaction=0.1", "--no-logs", "--out",
                              str(tmp_path / "b")])
    assert bad.exit_code == 2 and "are for --controller operator" in bad.output


def test_a_cohort_of_simulated_participants_learns_and_reports_by_participant(tmp_path):
    """swarm sweep --participants K: K participants with their own drawn limits, each doing
    --trials in order with its experience counted (learning), logged with their labels, so
    that swarm report --by participant draws their learning curves."""
    from swarmcli.device.operator import participant_settings

    runner = CliRunner()
    out = tmp_path / "cohort"
    r = runner.invoke(app, ["sweep", "--controller", "operator", "--participants", "2",
                            "--trials", "3", "--network", "straight", "--particles", "20",
                            "--duration", "1", "--workers", "1", "--flow-model", "poiseuille",
                            "--out", str(out), "--json"])
    assert r.exit_code == 0, r.output
    points = json.loads(r.stdout.strip().splitlines()[-1])["points"]
    assert [p["parameters"]["participant"] for p in points] == ["p01", "p02"]
    assert participant_settings(0, 1) != participant_settings(0, 2)  # two people
    assert participant_settings(0, 1) == participant_settings(0, 1)  # drawn from the seed
    from swarmcli.replay.reader import LogReader

    with LogReader(out / "logs" / "p0001-t002.h5") as log:
        assert log.attrs["participant"] == "p02"
        drawn = ",".join(f"{k}={v}" for k, v in participant_settings(0, 2).items())
        assert log.attrs["input"] == f"autopilot:operator:{drawn},experience=2"
    png = tmp_path / "learning.png"
    drawn_report = runner.invoke(app, ["report", *map(str, sorted((out / "logs").glob("*.h5"))),
                                       "--by", "participant", "-o", str(png), "--table",
                                       "json"])
    assert drawn_report.exit_code == 0, drawn_report.output
    table = json.loads(png.with_suffix(".json").read_text())
    curves = [row for row in table["panels"][0]["rows"] if row["participant"] != "(mean)"]
    assert sorted((c["participant"], c["trial_number"]) for c in curves) == [
        ("p01", 1), ("p01", 2), ("p01", 3), ("p02", 1), ("p02", 2), ("p02", 3)]
    bad = runner.invoke(app, ["sweep", "--participants", "2", "--no-logs", "--out",
                              str(tmp_path / "b")])
    assert bad.exit_code == 2 and "--controller operator" in bad.output


def test_learning_shrinks_the_direction_error_over_a_participants_trials():
    op = OperatorController(OperatorParams(learning=1.0, learning_trials=2.0, experience=0))
    op.trial, op.session_s = 1, 0.0
    first = op._skill(0.0)
    op.params = OperatorParams(learning=1.0, learning_trials=2.0, experience=4)
    later = op._skill(0.0)
    assert first == pytest.approx(2.0) and later == pytest.approx(1 + np.exp(-2.0))
    tired = OperatorController(OperatorParams(fatigue=0.1))
    tired.trial, tired.session_s = 1, 120.0
    assert tired._skill(60.0) == pytest.approx(1.3)  # 3 minutes at 10% per minute


def test_attention_sees_only_the_main_mass(rasters, flows):
    """With attention, chains far from the densest cell are not in the picture: moving them
    changes nothing it decides."""
    raster, goal, frames = _recorded(rasters, flows, steps=10)
    op = OperatorController(OperatorParams(attention=0.3))
    op.reset(raster, goal, 0.5, seed=1)
    t, pos, st = frames[-1]  # spread along the inlet vessel by the flow
    cells, counts = op._picture(pos, st)
    h = op.params.cell * 1e-3
    main = cells[int(np.argmax(counts))]
    assert np.all(np.hypot(*(cells - main).T) * h <= 0.3e-3 + 1e-12)
    cell_of = np.floor(pos / h).astype(np.int64)
    far = np.hypot(*(cell_of - main).T) * h > 0.8e-3
    assert far.sum() > 10  # the swarm has spread beyond the attended mass
    moved = pos.copy()
    moved[far] += 0.3e-3  # elsewhere, still far from the main mass
    again_cells, again_counts = op._picture(moved, st)
    assert np.array_equal(again_cells, cells) and np.array_equal(again_counts, counts)
    everything = OperatorController(OperatorParams())
    everything.reset(raster, goal, 0.5, seed=1)
    assert everything._picture(pos, st)[1].sum() == int((st == 0).sum()) > counts.sum()
