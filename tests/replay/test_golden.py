"""The committed golden log (tests/data/golden-v1.h5) checks clean and verifies: re-run from
what it records, every frame of both trials comes out exactly; and it is what its script makes."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import h5py
import numpy as np

from swarmcli.replay.check import check_log
from swarmcli.replay.reader import LogReader
from swarmcli.session.verify import verify_log
from tests.replay.damage import invoke

DATA = Path(__file__).parents[1] / "data"
GOLDEN = DATA / "golden-v1.h5"


def _script():
    spec = importlib.util.spec_from_file_location("make_golden_log", DATA / "make_golden_log.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _verifies(path: Path) -> None:
    assert check_log(path).ok, check_log(path).text()
    result = verify_log(path, use_cache=False)  # the flow built again, not a cached field
    assert [(t.trial, t.seed, t.frames) for t in result.trials] == [(1, 5, 21), (2, 5, 16)]
    assert result.ok and result.max_diff_m == 0.0, result.text()


def test_the_committed_golden_log_verifies():
    _verifies(GOLDEN)


def test_swarm_replay_verify_passes_on_the_golden_log():
    result = invoke("replay", GOLDEN, "--verify")
    assert result.exit_code == 0, result.output
    assert "OK: the re-run reproduces the recording exactly" in result.stdout


def test_the_script_makes_the_committed_content_and_it_verifies(tmp_path):
    """Byte equality would break whenever a parameter is added (the log records every one);
    what the readers are tested against, the frames and the events, must be the script's."""
    fresh = tmp_path / "golden.h5"
    _script().main(fresh)
    _verifies(fresh)
    with h5py.File(GOLDEN, "r") as old, h5py.File(fresh, "r") as new:
        names: list[str] = []
        old["frames"].visit(names.append)
        assert names and sorted(names) == sorted(_names(new["frames"]))
        for name in names:
            if isinstance(old["frames"][name], h5py.Dataset):
                np.testing.assert_array_equal(new["frames"][name][()], old["frames"][name][()],
                                              err_msg=name)
        for key in ("created_utc", "format_version", "network", "participant", "trial"):
            assert new.attrs[key] == old.attrs[key], key
    with LogReader(GOLDEN) as old_log, LogReader(fresh) as new_log:
        assert new_log.events() == old_log.events()
        assert new_log.trials == old_log.trials and new_log.summary == old_log.summary


def _names(group) -> list[str]:
    out: list[str] = []
    group.visit(out.append)
    return out
