"""Bad protocols and participant IDs: one line on stderr, exit 2, nothing written."""

from __future__ import annotations

import pytest

from swarmcli.cli.app import _run
from swarmcli.errors import ParameterError
from swarmcli.study.records import check_participant_id
from swarmcli.study.template import template

GOOD = """\
format = 1
[study]
repetitions = 2
[trial]
network = "y"
flow-model = "poiseuille"
duration = 1
particles = 10
[conditions.a]
gradient-limit = 100
[conditions.b]
gradient-limit = 1000
"""


def refused(capsys, *argv: str) -> str:
    code = _run(list(argv))
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert code == 2 and len(lines) == 1 and lines[0].startswith("swarm: error: "), err
    return lines[0]


def study_with(tmp_path, text: str):
    folder = tmp_path / "s"
    folder.mkdir()
    (folder / "protocol.toml").write_text(text)
    return folder


def assert_nothing_written(folder) -> None:
    assert sorted(p.name for p in folder.iterdir()) == ["protocol.toml"]


@pytest.mark.parametrize("text, words", [
    (GOOD.replace("gradient-limit = 100", "gradiant-limit = 100"),
     ["[conditions.a]", "unknown key 'gradiant-limit'", "allowed:"]),
    (GOOD.replace("gradient-limit = 100", "gradient-limit = -5"),
     ["[conditions.a]", "gradient-limit"]),
    (GOOD.replace("gradient-limit = 1000", "gradient-limit = 100.0"),
     ["conditions 'a' and 'b' are the same trial"]),
    (GOOD.replace("[conditions.b]\ngradient-limit = 1000", "[conditions.b]\n"
                  "[conditions.c]\ngradient-limit = 500"),  # b is the default: 500 mT/m
     ["conditions 'b' and 'c' are the same trial"]),
    (GOOD.replace("repetitions = 2", "repetitions = 0"), ["repetitions = 0", ">= 1"]),
    (GOOD.replace("repetitions = 2", "repetitions = 2\ncounterbalance = \"balanced\""),
     ["counterbalance = 'balanced'", "williams"]),
    (GOOD.replace("[trial]", "[trial]\nhaptics = \"strong\""), ["haptics = 'strong'"]),
    (GOOD + "[breaks]\nrest = 30\n", ["[breaks]", "unknown key 'rest'"]),
    (GOOD + "[questionnaires]\nafter_block = [\"likert\"]\n", ["no [[likert]] items"]),
    (GOOD + "[practice]\ncondition = \"z\"\n", ["condition = 'z'", "a, b"]),
    ("[conditions]\n", ["no [conditions.NAME] tables"]),
    ("nonsense = 1\n", ["unknown key 'nonsense'"]),
    ("[[conditions\n", ["not valid TOML"]),
])
def test_a_bad_protocol_is_refused_in_one_line(tmp_path, capsys, text, words):
    folder = study_with(tmp_path, text)
    line = refused(capsys, "study", "run", str(folder), "--participant", "P01", "--headless")
    for word in words:
        assert word in line
    assert_nothing_written(folder)


def test_an_unknown_option_is_refused_as_steer_refuses_it(tmp_path, capsys):
    folder = study_with(tmp_path, GOOD.replace("gradient-limit = 100", "gradiant-limit = 100"))
    line = refused(capsys, "study", "status", str(folder))
    config = tmp_path / "steer.toml"
    config.write_text("gradiant-limit = 100\n")
    steer = refused(capsys, "steer", "--headless", "--config", str(config))
    assert line.split("]: ", 1)[1] == steer.split(f"{config}: ", 1)[1]


@pytest.mark.parametrize("ident, why", [
    ("jane.doe@example.org", "looks like an e-mail address"),
    ("Alice", "looks like a name"), ("JohnSmith1990", "looks like a name"),
    ("Jane Doe", "pseudonym"), ("../P01", "pseudonym"), ("", "pseudonym"),
])
def test_a_participant_id_that_is_no_pseudonym_is_refused(tmp_path, capsys, ident, why):
    folder = study_with(tmp_path, GOOD)
    line = refused(capsys, "study", "run", str(folder), "--participant", ident, "--headless")
    assert why in line and repr(ident) in line
    assert_nothing_written(folder)


def test_allow_id_accepts_a_name_but_never_a_path():
    assert check_participant_id("Alice", allow_id=True) == "Alice"
    assert check_participant_id("jane@example.org", allow_id=True) == "jane@example.org"
    for ok in ("P01", "p1", "S-017", "sub_03", "017"):
        assert check_participant_id(ok) == ok
    with pytest.raises(ParameterError):
        check_participant_id("../x", allow_id=True)


def test_headless_with_a_person_input_and_live_real_time_are_refused(tmp_path, capsys):
    folder = study_with(tmp_path, GOOD)
    line = refused(capsys, "study", "run", str(folder), "--participant", "P01", "--headless",
                   "--input", "keyboard")
    assert "--input keyboard needs the live view" in line
    line = refused(capsys, "study", "run", str(folder), "--participant", "P01", "--real-time")
    assert "--real-time is for --headless" in line
    line = refused(capsys, "study", "run", str(folder), "--participant", "P01")
    assert "needs a terminal" in line  # the protocol's keyboard, and stdin is no terminal
    assert_nothing_written(folder)


def test_init_writes_a_template_that_runs_and_refuses_to_overwrite(tmp_path, capsys):
    folder = tmp_path / "pilot"
    assert _run(["study", "init", str(folder)]) == 0
    assert "swarm: wrote" in capsys.readouterr().err
    text = (folder / "protocol.toml").read_text()
    assert text == template("pilot") and "williams" in text and "nasa-tlx" in text
    line = refused(capsys, "study", "init", str(folder))
    assert "exists already" in line
    assert _run(["study", "status", str(folder)]) == 0
    assert "0 participants" in capsys.readouterr().out
    line = refused(capsys, "study", "init", str(tmp_path / "no" / "such"))
    assert "does not exist" in line


def test_a_second_run_of_the_same_participant_at_once_is_refused(tmp_path, capsys):
    import fcntl

    folder = study_with(tmp_path, GOOD)
    people = folder / "participants" / "P01"
    people.mkdir(parents=True)
    with open(people / ".lock", "a") as held:  # as a run in progress holds it
        fcntl.flock(held, fcntl.LOCK_EX | fcntl.LOCK_NB)
        line = refused(capsys, "study", "run", str(folder), "--participant", "P01",
                       "--headless")
    assert "P01 is being run already" in line
    assert sorted(p.name for p in people.iterdir()) == [".lock"]
