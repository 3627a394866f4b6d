"""The trial options are declared once (cli.options) and read the same in every command that
runs trials: steer, sweep, warmup and sensitivity."""

from __future__ import annotations

import pytest
import typer.main

from swarmcli.cli.app import app
from swarmcli.cli.options import PHYSICS_OPTIONS, TRIAL_OPTIONS

COMMANDS = ("steer", "sweep", "warmup", "sensitivity")
# sensitivity's operating points (--at) set the other trial options
SENSITIVITY_TRIAL = {"network", "goal", "particles", "duration", "flow_model"}
# options of the same name that are another option in each command, on purpose
DIFFERENT = {
    "--seed": "steer: the start positions; sweep, sensitivity: the study's seed",
    "--trials": "trials of a session, per grid point, per point of a site",
    "--json": "each command prints its own object",
    "--out": "each study's own folder",
    "--preset": "sweep runs a preset; warmup solves its flow fields",
    "--vary": "sweep runs the grid; warmup solves its flow fields",
}


@pytest.fixture(scope="module")
def options() -> dict[str, dict]:
    """command -> option string -> its click option, as the app builds them."""
    root = typer.main.get_command(app)
    out = {}
    for name in COMMANDS:
        command = root.commands[name]  # type: ignore[attr-defined]
        out[name] = {opt: p for p in command.params if p.param_type_name == "option"
                     for opt in p.opts}
    return out


def _flag(name: str) -> str:
    return "--" + name.replace("_", "-")


def test_every_command_that_runs_trials_has_the_trial_options(options):
    for command in COMMANDS:
        want = SENSITIVITY_TRIAL if command == "sensitivity" else set(TRIAL_OPTIONS)
        have = {k for k in TRIAL_OPTIONS if _flag(k) in options[command]}
        assert have == want, command
        assert {_flag(k) for k in PHYSICS_OPTIONS} | {"--config"} <= set(options[command])


def test_a_shared_option_has_one_help_text_and_default(options):
    shared = 0
    flags = sorted({flag for opts in options.values() for flag in opts if flag.startswith("--")})
    for flag in flags:
        having = [c for c in COMMANDS if flag in options[c]]
        if len(having) < 2 or flag in DIFFERENT:
            continue
        if flag == "--backend":  # warmup compiles for every installed backend: its own
            having.remove("warmup")
        seen = {(options[c][flag].help, repr(options[c][flag].default),
                 repr(options[c][flag].bare_type), options[c][flag].name) for c in having}
        assert len(seen) == 1, (flag, having, seen)
        shared += 1
    # the trial and physics options, --config, --backend (steer, sweep), the log-scale
    # options (steer, sweep) and the study options of sweep and sensitivity
    assert shared >= len(TRIAL_OPTIONS) + len(PHYSICS_OPTIONS) + 2


def test_the_trial_options_reach_the_settings_in_every_command(tmp_path, monkeypatch):
    """A value given to a shared trial option arrives where the command resolves its trials:
    settings.resolve for steer and warmup, a point's resolve for sweep and sensitivity."""
    from typer.testing import CliRunner

    from swarmcli.session import settings as settings_module

    seen: list[dict] = []

    def recorded(values, config=None):
        seen.append(dict(values))
        raise SystemExit(0)  # stop before anything runs

    from swarmcli.sweep import plan, sensitivity

    monkeypatch.setattr(settings_module, "resolve", recorded)
    monkeypatch.setattr(plan, "resolve", recorded)  # sweep and sensitivity resolve their points
    monkeypatch.setattr(sensitivity, "resolve", recorded)
    monkeypatch.chdir(tmp_path)
    runner = CliRunner()
    extra = {"steer": ["--headless"], "warmup": [], "sweep": ["--out", "s"],
             "sensitivity": ["--out", "t"]}
    for command, more in extra.items():
        given = ["--network", "y", "--particles", "7", "--flow-model", "zero"]
        if command == "sensitivity":  # its trial options are network, particles, ...
            given = [g for g in given if g not in ("--flow-model", "zero")]
        result = runner.invoke(app, [command, *given, *more])
        assert result.exit_code == 0, (command, result.output)
    assert len(seen) == 4
    steer, warmup, sweep, study = seen
    for values in (steer, warmup):
        assert (values["network"], values["particles"], values["flow_model"]) == ("y", 7,
                                                                                  "zero")
        assert values["goal"] is None and values["friction"] is None
    # a sweep's point: the options given, by their config-file names
    assert (sweep["network"], sweep["particles"], sweep["flow-model"]) == ("y", 7, "zero")
    assert (study["network"], study["particles"]) == ("y", 7)
