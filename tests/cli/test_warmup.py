"""``swarm warmup``: kernels and flow fields prepared before a study; the compile time reported."""

from __future__ import annotations

import json

from typer.testing import CliRunner

from swarmcli.cli.app import app

runner = CliRunner()


def test_warmup_compiles_the_kernels_and_prepares_each_flow_of_a_grid():
    r = runner.invoke(app, ["warmup", "--json", "--backend", "cpu", "--network", "straight",
                            "--flow-model", "poiseuille", "--vary", "flow=0.004,0.008",
                            "--vary", "gradient-limit=200,800"])
    assert r.exit_code == 0, r.output
    out = json.loads(r.stdout.splitlines()[-1])
    [cpu] = out["kernels"]
    assert cpu["backend"] == "cpu" and cpu["compiled"] + cpu["loaded"] >= 0
    assert cpu["seconds"] >= 0 and "cache_dir" in cpu and isinstance(cpu["helper_process"], bool)
    # two flow fields: the gradient limit does not change the flow
    assert [f["flow_m_per_s"] for f in out["flows"]] == [0.004, 0.008]
    assert {f["network"] for f in out["flows"]} == {"straight"}
    lines = [x for x in r.stderr.splitlines() if x.startswith("swarm: flow field")]
    assert len(lines) == 2 and lines[0].startswith("swarm: flow field 1/2: poiseuille at 0.004")


def test_warmup_of_one_trial_and_its_flow_from_the_cache_the_second_time():
    args = ["warmup", "--json", "--backend", "cpu", "--network", "y", "--flow", "0.003",
            "--flow-model", "stokes", "--mesh-size", "0.25"]
    first = json.loads(runner.invoke(app, args).stdout.splitlines()[-1])
    again = json.loads(runner.invoke(app, args).stdout.splitlines()[-1])
    assert first["flows"][0]["key"] == again["flows"][0]["key"]
    assert again["flows"][0]["cached_before"] is True


def test_warmup_says_when_a_helper_process_compiled_beside_it(monkeypatch):
    from swarmcli.core import compile as compile_

    def warm_kernels(backend, **options):
        return compile_.CompileReport(backend, 5.2, 29, 0, "/tmp/numba", True)

    monkeypatch.setattr(compile_, "warm_kernels", warm_kernels)
    r = runner.invoke(app, ["warmup", "--json", "--backend", "cpu", "--network", "straight",
                            "--flow-model", "zero"])
    assert r.exit_code == 0, r.output
    assert ("swarm: kernels (cpu): compiled 29 kernels in 5.2 s in two processes; "
            "cache: /tmp/numba") in r.stderr.splitlines()
    assert json.loads(r.stdout.splitlines()[-1])["kernels"][0]["helper_process"] is True


def test_bad_backends_are_refused_in_one_line():
    r = runner.invoke(app, ["warmup", "--backend", "gpu"])
    assert r.exit_code == 2 and "installed | cpu | cuda" in r.stderr
    r = runner.invoke(app, ["warmup", "--backend", "cuda", "--network", "straight"])
    assert r.exit_code == 2 and len(r.stderr.strip().splitlines()) == 1  # no GPU here


def test_a_wrong_network_is_refused_before_the_kernels_compile(tmp_path, monkeypatch):
    import swarmcli.cli.warmup as warmup_module

    def no_compile(*_args, **_kw):
        raise AssertionError("the kernels were compiled before the network was checked")

    monkeypatch.setattr(warmup_module, "_kernels", no_compile)
    (tmp_path / "broken.json").write_text("{")
    for network, said in [(str(tmp_path / "none.json"), "is neither a shipped network"),
                          (str(tmp_path / "broken.json"), "not valid JSON")]:
        r = runner.invoke(app, ["warmup", "--backend", "cpu", "--network", network])
        assert r.exit_code == 2, r.output
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("swarm: error: ") and said in lines[0]


def test_a_bad_flow_field_or_network_is_refused_before_the_kernels_compile(tmp_path,
                                                                          monkeypatch):
    import swarmcli.cli.warmup as warmup_module

    def no_compile(*_args, **_kw):
        raise AssertionError("the kernels were compiled before the flow field was checked")

    monkeypatch.setattr(warmup_module, "_kernels", no_compile)
    (tmp_path / "bad.npz").write_text("not a field")
    cases = [(["--flow-field", str(tmp_path / "bad.npz")], "not a swarm flow-field file"),
             (["--flow-field", str(tmp_path / "none.npz")], "does not exist"),
             (["--network", "nosuch"], "nosuch")]
    for args, said in cases:
        r = runner.invoke(app, ["warmup", "--backend", "cpu", *args])
        assert r.exit_code == 2, r.output
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("swarm: error: ") and said in lines[0], (
            r.stderr)


def test_a_headless_trial_reports_its_compile_apart_from_its_wall_time():
    r = runner.invoke(app, ["steer", "--headless", "--json", "--no-log", "--network", "straight",
                            "--flow-model", "zero", "--duration", "0.2", "--particles", "10"])
    assert r.exit_code == 0, r.output
    out = json.loads(r.stdout)
    assert out["compile_s"] >= 0 and out["kernels_compiled"] >= 0
    assert out["wall_s"] > 0 and out["major_steps"] == 4


def test_warmup_of_a_3d_network_compiles_the_3d_kernels_and_has_no_flow_to_cache():
    r = runner.invoke(app, ["warmup", "--json", "--backend", "cpu", "--network", "tree5-3d",
                            "--vary", "flow=0.005,0.01"])
    assert r.exit_code == 0, r.output
    d = json.loads(r.stdout.splitlines()[-1])
    assert [f["flow_model"] for f in d["flows"]] == ["poiseuille-tubes"] * 2
    assert r.stderr.count("is 3-D: its tubes' Poiseuille flow") == 1  # said once
    from swarmcli.core.compile import kernels_look_cached

    assert kernels_look_cached(tubes=True)
    bad = runner.invoke(app, ["warmup", "--network", "tree5-3d", "--flow-model", "stokes"])
    assert bad.exit_code == 2 and "3-D" in bad.output
    assert len(bad.output.strip().splitlines()) == 1


def test_warmup_of_several_navier_stokes_fields_sets_up_their_mesh_once(tmp_path, monkeypatch):
    """The second solve on a mesh starts from the first's matrices (fem.keep_setups), and
    the warm-up keeps none once it is done."""
    from swarmcli.core.flow import fem

    monkeypatch.setenv("SWARM_CACHE_DIR", str(tmp_path))
    made = []
    real = fem._Setup

    def counted(*args, **kw):
        made.append(args[0].name)
        return real(*args, **kw)

    monkeypatch.setattr(fem, "_Setup", counted)
    r = runner.invoke(app, ["warmup", "--json", "--backend", "cpu", "--network", "y",
                            "--flow-model", "navier-stokes", "--mesh-size", "0.25",
                            "--vary", "flow=0.01,0.02"])
    assert r.exit_code == 0, r.output
    out = json.loads(r.stdout.splitlines()[-1])
    assert [(f["flow_m_per_s"], f["cached_before"]) for f in out["flows"]] == [
        (0.01, False), (0.02, False)]
    assert made == ["y"]
    assert fem._LAST_SETUP.setup is None and not fem._LAST_SETUP.keep
