"""The Python API (``import swarmcli as sw``): the same trials as the command line, many of them
in this process, on a local pool and on a real Dask cluster, logs read back with their arrays,
figures returned open, bad input as the CLI's one-line errors, and mypy strict on the API."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

import swarmcli as sw
from swarmcli.cli.app import app
from swarmcli.errors import NetworkError, ParameterError, SwarmError
from tests.replay.experiment_logs import track_log

ROOT = Path(__file__).resolve().parents[1]
SMALL = {"particles": 150, "seed": 4}


def test_the_names_of_all_are_the_api_and_load_lazily():
    import swarmcli.api

    # the package lists the API's names itself (to load them lazily): the same names
    assert set(sw.__all__) == {*swarmcli.api.__all__, "__version__"}
    assert set(sw.__all__) <= set(dir(sw))
    for name in sw.__all__:
        assert getattr(sw, name) is not None
    with pytest.raises(AttributeError, match="no attribute 'nothing'"):
        sw.nothing  # noqa: B018
    # importing the package alone loads neither the API nor numba (swarm --help stays fast)
    out = subprocess.run([sys.executable, "-c", "import sys, swarmcli; "
                          "print('swarmcli.api' in sys.modules, 'numba' in sys.modules)"],
                         capture_output=True, text=True, check=True, cwd=ROOT)
    assert out.stdout.split() == ["False", "False"]


def test_the_version_is_one_number(tmp_path):
    from swarmcli._version import __version__

    assert sw.__version__ == __version__
    result = CliRunner().invoke(app, ["--version"])
    assert result.output.strip() == f"swarm {__version__}"
    import importlib.metadata

    assert importlib.metadata.version("swarmcli") == __version__


def test_networks_load_by_name_and_are_made_from_a_document():
    net = sw.load_network("tree5")
    assert isinstance(net, sw.Network)
    assert net.outlets == ("o1", "o2", "o3", "o4", "o5") and net.goal == "o4"
    assert isinstance(sw.load_network("tree5-3d"), sw.TubeNetwork)
    doc = json.loads(net.text)
    made = sw.network_from_dict(doc, name="mine")
    assert made.nodes == net.nodes and made.vessels == net.vessels
    assert made.polygon.equals(net.polygon)
    del doc["inlet"]
    with pytest.raises(NetworkError):
        sw.network_from_dict(doc)


def test_a_trial_is_the_one_swarm_steer_headless_runs():
    trial = sw.Trial(input="autopilot", options=SMALL)
    result = sw.run(trial)
    cli = CliRunner().invoke(app, ["steer", "--headless", "--json", "--no-log",
                                   "--input", "autopilot", "--particles", "150",
                                   "--seed", "4"])
    assert cli.exit_code == 0, cli.output
    outcome = json.loads(cli.stdout)
    assert result.outlets == outcome["outlets"]
    assert result.success_percent == pytest.approx(outcome["success_percent"])
    assert result.duration_s == pytest.approx(outcome["duration_s"])
    assert result.exit_time_s == outcome["exit_time_s"]
    assert result.positions_m.shape == (150, 2) and result.status.shape == (150,)
    # the final status agrees with the counts
    counts = np.bincount(result.status, minlength=2 + len(result.outlets))
    assert counts[2:].tolist() == list(result.outlets.values())
    assert counts[0] == result.in_network and counts[1] == result.inlet
    # options take underscores too, and with_options adds to them
    same = sw.run(sw.Trial(input="autopilot").with_options(particles=150, seed=4))
    assert same.outlets == result.outlets


def test_bad_trials_are_the_command_lines_one_line_errors():
    with pytest.raises(ParameterError, match="option 'gradient_limt' is not known; allowed"):
        sw.run(sw.Trial(options={"gradient_limt": 5}))
    with pytest.raises(SwarmError, match="gradient-limit"):
        sw.run(sw.Trial(options={"gradient-limit": -5}))
    with pytest.raises(SwarmError, match="--input 'joystick'"):
        sw.run(sw.Trial(input="joystick", options=SMALL))
    with pytest.raises(SwarmError, match="nowhere"):
        sw.run(sw.Trial(network="nowhere"))
    with pytest.raises(ParameterError, match="no trials"):
        sw.run_many([])


def _grid() -> list[sw.Trial]:
    return [sw.Trial(input="autopilot", options={"gradient-limit": g, "seed": s,
                                                 "particles": 80})
            for g in (200, 1000) for s in (1, 2)]


@pytest.fixture(scope="module")
def serial_table():
    return sw.run_many(_grid(), workers=1)


def test_many_trials_are_one_row_each_in_order(serial_table):
    table = serial_table
    assert list(table["gradient-limit"]) == [200, 200, 1000, 1000]
    assert list(table["seed"]) == [1, 2, 1, 2]
    one = sw.run(_grid()[2])
    row = table.iloc[2]
    assert row["success_percent"] == one.success_percent
    assert [row[f"outlet:{o}"] for o in one.outlets] == list(one.outlets.values())
    seen = []
    results = sw.run_many(_grid()[:2], workers=1, results=True,
                          progress=lambda done, total: seen.append((done, total)))
    assert seen == [(1, 2), (2, 2)]
    assert isinstance(results["result"][0], sw.TrialResult)


@pytest.mark.slow
def test_a_local_pool_gives_the_same_table(serial_table):
    pooled = sw.run_many(_grid(), workers=2)
    cols = ["gradient-limit", "seed", "success_percent", "inlet", "in_network"]
    assert pooled[cols].equals(serial_table[cols])


@pytest.mark.slow
def test_a_dask_client_gives_the_same_table(serial_table):
    from dask.distributed import Client, LocalCluster

    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                      dashboard_address=None) as cluster, Client(cluster) as client:
        table = sw.run_many(_grid(), client=client)
    cols = ["gradient-limit", "seed", "success_percent", "duration_s"]
    assert table[cols].equals(serial_table[cols])


def test_a_session_log_opens_with_its_arrays(tmp_path):
    path = tmp_path / "s.h5"
    result = sw.run(sw.Trial(input="constant:300,0", options={"particles": 60, "seed": 2,
                                                               "duration": 3}), log=path)
    assert result.log == path
    with sw.open_log(path) as log:
        assert isinstance(log, sw.SessionLog)
        n = log.frames
        assert n == len(log.times_s) > 10
        assert log.gradient_mT_per_m.shape == (n, 2)
        np.testing.assert_allclose(log.gradient_mT_per_m[1:], [[300.0, 0.0]] * (n - 1))
        pos = log.positions_m()
        assert pos.shape == (n, 60, 2)
        np.testing.assert_array_equal(pos[5], log.positions_m(5))
        centroid = log.centroid_m()
        assert centroid.shape == (n, 2)
        np.testing.assert_allclose(centroid[0], np.nanmean(pos[0], axis=0))
        assert set(log.trial_numbers) == {1}
        (only,) = log.trials
        assert only["trial"] == 1 and only["frames"] == n
        assert only["stop_reason"] == "time limit reached" and only["in_network"] == 60
        assert log.meta["seed"] == 2 and log.meta["input"] == "constant:300,0"
        assert log.summary["particles"] == 60
        assert [kind for _, kind, _ in log.events] == ["trial-start", "trial-stop", "close"]
        # the last frame's chains: the result's status, those gone NaN
        last = log.frame(-1)
        np.testing.assert_array_equal(last.status, result.status)


def test_an_experiment_log_opens_as_an_experiment(tmp_path):
    path = track_log(tmp_path)
    exp = sw.open_log(path)
    assert isinstance(exp, sw.Experiment)
    assert "centroid" in exp.frames and exp.frames["centroid"].shape[1] == 2


def test_figures_come_back_open(tmp_path):
    from matplotlib.figure import Figure

    fig = sw.network_figure("tree5")
    assert isinstance(fig, Figure) and "tree5" in fig.axes[0].get_title()
    fig3 = sw.network_figure(sw.load_network("tree5-3d"))
    assert len(fig3.axes) == 3
    flow = sw.flow_figure("tree5", model="poiseuille")
    assert "poiseuille" in flow.axes[0].get_title()
    path = tmp_path / "s.h5"
    sw.run(sw.Trial(input="autopilot", options={"particles": 40, "seed": 1}), log=path)
    overview = sw.report_figure(path)
    assert len(overview.axes) >= 4
    success = sw.report_figure([path], kind="outlets")
    assert success.axes
    with pytest.raises(SwarmError, match="--kind|kind"):
        sw.report_figure(path, kind="nonsense")
    fig.savefig(tmp_path / "net.png")
    assert (tmp_path / "net.png").stat().st_size > 1000


def test_a_flow_is_solved_once_and_loaded_from_a_file(tmp_path):
    flow = sw.solve_flow("tree5", model="poiseuille")
    assert isinstance(flow, sw.FlowField)
    assert flow.velocity.shape == (*flow.grid.shape, 2)
    out = tmp_path / "f.npz"
    cli = CliRunner().invoke(app, ["flow", "solve", "--network", "tree5", "--flow-model",
                                   "poiseuille", "-o", str(out)])
    assert cli.exit_code == 0, cli.output
    again = sw.load_flow(out)
    np.testing.assert_allclose(again.velocity, flow.velocity, atol=1e-12)
    # a trial on the field file runs on it (its own network), as steer --flow-field does
    on_file = sw.run(sw.Trial(flow_field=str(out), options={"particles": 30, "seed": 1}))
    cli = CliRunner().invoke(app, ["steer", "--headless", "--json", "--no-log",
                                   "--flow-field", str(out), "--particles", "30",
                                   "--seed", "1"])
    assert cli.exit_code == 0, cli.output
    assert on_file.outlets == json.loads(cli.stdout)["outlets"]
    assert sw.Trial(flow_field=str(out)).labels()["flow_model"] == "(the flow field's)"
    with pytest.raises(ParameterError, match="option 'viscosty'"):
        sw.solve_flow(options={"viscosty": 1})


def test_a_script_without_a_main_guard_is_told_why(tmp_path):
    """Each spawned worker imports the script again; run_many says so instead of hanging."""
    script = tmp_path / "study.py"
    script.write_text("import swarmcli as sw\n"
                      "trials = [sw.Trial(options={'particles': 20, 'seed': s}) "
                      "for s in range(2)]\n"
                      "print(sw.run_many(trials, workers=2))\n")
    out = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                         timeout=240, cwd=tmp_path)
    assert out.returncode != 0
    assert 'call run_many under `if __name__ == "__main__":`' in out.stderr


def test_the_api_module_passes_mypy_strict():
    out = subprocess.run([sys.executable, "-m", "mypy", "--strict", "--follow-imports=silent",
                          "--no-incremental", "swarmcli/api.py", "swarmcli/__init__.py",
                          "swarmcli/_version.py", "swarmcli/plots/figure.py"],
                         capture_output=True, text=True, cwd=ROOT)
    assert out.returncode == 0, out.stdout + out.stderr
    assert (ROOT / "swarmcli" / "py.typed").exists()
