"""Large-swarm logs (schemas/log-v1.md, Large swarms): sample, counts, density, and every reader."""

from __future__ import annotations

import json
import shutil
from dataclasses import dataclass

import h5py
import numpy as np
import pytest
from typer.testing import CliRunner

from swarmcli.cli.app import app
from swarmcli.device.scripted import NoInput
from swarmcli.replay import format as fmt
from swarmcli.replay import scale
from swarmcli.replay.check import check_log
from swarmcli.replay.export import export_log
from swarmcli.replay.info import describe, text
from swarmcli.replay.meta import LogRequest
from swarmcli.replay.reader import LogReader
from swarmcli.replay.recover import recover_log
from swarmcli.session.settings import resolve
from swarmcli.session.setup import build_simulation, open_log

N, K = 30_000, 400
runner = CliRunner()


@dataclass
class Big:
    path: object
    counts: np.ndarray  # (F, codes) the engine's, per frame
    sample_um: np.ndarray  # (F, K, 2) the engine's positions of the sampled chains, um
    histogram: np.ndarray  # (ny, nx) numpy's histogram of the active chains, frame HIST
    exits: dict  # chain -> (code, time) of trial 2 (the last), from the engine
    frames: int


HIST = 30  # a frame with chains both inside and gone


def _settings(particles: int, seconds: float, seed: int = 3):
    return resolve({"network": "straight", "particles": particles, "flow": 0.0,
                    "flow-model": "poiseuille", "duration": seconds, "seed": seed})


@pytest.fixture(scope="module")
def big(tmp_path_factory) -> Big:
    """Two trials of 30000 chains pulled out through the inlet at 1000 mT/m (limit 500)."""
    path = tmp_path_factory.mktemp("scale") / "big.h5"
    settings = _settings(N, 1.8)
    sim = build_simulation(settings)
    counts, pos, exits = [], [], {}
    request = LogRequest(path, sample=K)
    with open_log(sim, settings, NoInput(), request, "headless") as w:
        sample = w._scale.sample
        for trial in (1, 2):
            if trial == 2:  # the next seed, as the live loop does
                sim = build_simulation(_settings(N, 1.8, seed=4))
            t0 = w.next_trial_start_s
            w.begin_trial(trial, t0, f"{N} particles")
            w.frame(t0, (0.0, 0.0), sim.positions, sim.status)

            def note(sim=sim):
                counts.append(np.bincount(sim.status, minlength=3))
                pos.append(np.rint(sim.positions[sample] * 1e6))

            note()
            while not sim.finished:
                sim.major_step((-1.0, 0.0))
                w.frame(t0 + sim.time_s, (-1000.0, 0.0), sim.positions, sim.status,
                        exit_time=t0 + sim.exit_time)
                note()
                if len(counts) == HIST + 1:
                    grid = scale.DensityGrid.over(w.meta.bounds_m)
                    x0, y0 = (v * 1e-6 for v in grid.origin_um)
                    b = grid.bin_um * 1e-6
                    ny, nx = grid.shape
                    live = sim.positions[sim.status == 0]
                    hist, _, _ = np.histogram2d(live[:, 1], live[:, 0],
                                                bins=(y0 + b * np.arange(ny + 1),
                                                      x0 + b * np.arange(nx + 1)))
            w.end_trial(t0 + sim.time_s, "time limit reached")
            if trial == 2:
                left = np.flatnonzero(sim.status)
                exits = {int(p): (int(sim.status[p]), float(t0 + sim.exit_time[p]))
                         for p in left}
        frames = w.frames
    return Big(path, np.array(counts), np.array(pos), hist, exits, frames)


def test_the_layout_is_the_extension(big):
    with h5py.File(big.path, "r") as f:
        sample = f["sample"][:]
        assert sample.dtype == np.int32 and sample.shape == (K,)
        assert np.all(np.diff(sample) > 0) and 0 <= sample[0] and sample[-1] < N
        assert f["sample"].attrs["seed"] == 3
        assert f["frames/positions"].shape == (big.frames, K, 2)
        assert f["frames/status"].shape == (big.frames, K)
        c, d = f["frames/counts"], f["frames/density"]
        assert c.dtype == np.int32 and c.shape == (big.frames, 3)
        assert list(c.attrs["labels"]) == ["active", "inlet", "out"]
        assert d.dtype == np.uint16 and d.ndim == 3 and d.shape[0] == big.frames
        assert d.attrs["bin_um"] == scale.DEFAULT_BIN_UM
        for ds in (c, d, f["frames/positions"]):
            assert ds.compression == "gzip" and ds.chunks[0] == fmt.CHUNK_FRAMES
            assert ds.maxshape[0] is None
        assert f.attrs["particles"] == N
    # the same chains as a fresh choice with the same seed
    assert np.array_equal(sample, scale.choose_sample(N, K, 3))


def test_counts_and_exits_are_complete_and_the_engines(big):
    with LogReader(big.path) as r:
        assert r.subsampled and r.columns == K
        assert np.array_equal(r.counts(), big.counts)
        assert (r.counts().sum(axis=1) == N).all()
        rows = r.trial_exits(2)
        assert len(rows) == len(big.exits) > 10_000
        for row in rows[::97]:
            code, when = big.exits[int(row["particle"])]
            assert scale.exit_codes(row[None])[0] == code
            assert row["time"] == pytest.approx(when, abs=1e-12)
        assert len(r.exits()) == len(r.trial_exits(1)) + len(rows)
        # every chain's status at the last frame, rebuilt from the exits
        last = r.full_status(-1 + r.frames)
        assert np.array_equal(np.bincount(last, minlength=3), big.counts[-1])
        s = r.summary
        assert s["inlet"] == big.counts[-1][1] and s["in_network"] == big.counts[-1][0]
        assert [t["inlet"] for t in s["trials"]] == [big.counts[r.frames // 2 - 1][1],
                                                   big.counts[-1][1]]
        assert r.computed_summary() == r.stored_summary


def test_sample_positions_and_density(big):
    with LogReader(big.path) as r:
        raw = r.dataset("positions")[:]
        assert np.array_equal(raw + np.asarray(r.offset_um), big.sample_um)
        assert np.array_equal(r.frame(5).status,
                              r.full_status(5)[r.sample])
        dens = r.density(slice(None)).astype(np.int64)
        assert np.array_equal(dens.sum(axis=(1, 2)), big.counts[:, 0])
        assert np.array_equal(dens[HIST], big.histogram)
        assert r.grid.shape == big.histogram.shape


def test_check_accepts_it_and_catches_broken_counts_and_density(big, tmp_path):
    assert check_log(big.path).ok
    for name, change, words in (
            ("counts", lambda f: f["frames/counts"].__setitem__((3, 1), 7), "sum to"),
            ("density", lambda f: f["frames/density"].__setitem__((4, 0, 0), 9), "active"),
            ("sample", lambda f: f["sample"].__setitem__(1, f["sample"][0]), "sorted")):
        bad = tmp_path / f"{name}.h5"
        shutil.copy(big.path, bad)
        with h5py.File(bad, "r+") as f:
            change(f)
        res = check_log(bad)
        assert not res.valid
        assert any(words in p for p in res.problems), res.problems


def test_counts_that_disagree_with_the_exits_are_found(big, tmp_path):
    bad = tmp_path / "moved.h5"
    shutil.copy(big.path, bad)
    with h5py.File(bad, "r+") as f:
        c = f["frames/counts"][10]
        f["frames/counts"][10] = (c[0] + 1, c[1] - 1, c[2])  # still sums to N
    problems = check_log(bad).problems
    assert any("disagree with /exits" in p for p in problems), problems


def test_info_says_subsampled(big):
    d = describe(big.path)
    assert d["subsample"]["sample"] == K and d["subsample"]["bin_um"] == 100
    assert "subsampled positions of 400 of 30000 chains" in text(d)
    out = runner.invoke(app, ["info", str(big.path)])
    assert out.exit_code == 0 and "subsampled" in out.output


def test_export_npz_and_csv(big, tmp_path):
    out, names = export_log(big.path, "npz", tmp_path / "x.npz")
    z = np.load(out)
    assert {"sample", "counts", "density", "density_bin_um"} <= set(names)
    assert z["positions_mm"].shape == (big.frames, K, 2)
    assert np.array_equal(z["counts"], big.counts)
    with LogReader(big.path) as r:
        assert np.array_equal(z["density"], r.density(slice(None)))
        assert np.array_equal(z["sample"], r.sample)
    folder, files = export_log(big.path, "csv", tmp_path / "csv")
    assert "counts.csv" in files
    lines = (folder / "counts.csv").read_text().splitlines()
    assert lines[0] == "frame,time_s,trial,active,inlet,out" and len(lines) == big.frames + 1
    last = [int(v) for v in lines[-1].split(",")[2:]]
    assert last == [2, *big.counts[-1]]
    first = (folder / "positions.csv").read_text().splitlines()[1:K + 1]
    with LogReader(big.path) as r:
        assert [int(x.split(",")[2]) for x in first] == r.sample.tolist()


def test_recover_keeps_the_extension(big, tmp_path):
    out = tmp_path / "copy.h5"
    recover_log(big.path, out)
    assert check_log(out).ok
    with LogReader(big.path) as a, LogReader(out) as b:
        assert b.subsampled and np.array_equal(a.sample, b.sample)
        assert np.array_equal(a.counts(), b.counts())
        assert np.array_equal(a.density(slice(None)), b.density(slice(None)))
        assert np.array_equal(a.exits(), b.exits())
        assert b.summary["trials"] == a.summary["trials"]


def test_recover_of_a_dead_writer(tmp_path):
    """A subsampled log whose writer died: recover copies its flushed frames, valid."""
    path = tmp_path / "dead.h5"
    settings = _settings(600, 1.5)
    sim = build_simulation(settings)
    w = open_log(sim, settings, NoInput(), LogRequest(path, sample=50, threshold=100),
                 "headless")
    w.frame(0.0, (0.0, 0.0), sim.positions, sim.status)
    for _ in range(25):
        sim.major_step((-1.0, 0.0))
        w.frame(sim.time_s, (-1000.0, 0.0), sim.positions, sim.status, exit_time=sim.exit_time)
    w.flush()
    w._f.close()  # the process dies: no close, no summary
    out = tmp_path / "fixed.h5"
    recover_log(path, out)
    assert check_log(out).ok
    with LogReader(out) as r:
        assert r.frames == 26 and r.subsampled and len(r.sample) == 50
        assert np.array_equal(r.counts()[-1], np.bincount(sim.status, minlength=3))


def test_replay_plain_json_and_view(big):
    out = runner.invoke(app, ["replay", str(big.path), "--json"])
    assert out.exit_code == 0, out.output
    summary = json.loads(out.output)["summary"]
    assert summary["inlet"] == big.counts[-1][1]
    from types import SimpleNamespace

    from swarmcli.cli.replay import ReplayScreen
    from swarmcli.view.terminal import compose

    with LogReader(big.path) as r:
        screen = ReplayScreen(r)
        ps = SimpleNamespace(index=HIST, position_s=float(r.times[HIST]), paused=True,
                             ended=False, message="", label="")
        state = screen.view_state(ps)
        assert state.in_network == big.counts[HIST][0] and state.particles == N
        assert state.density is not None and state.positions.shape == (K, 2)
        pic = compose(state, 120, 40).canvas
        # every active chain is drawn from the grid, not only the sample
        assert pic.counts.sum() == big.counts[HIST][0]


def test_report_density_uses_every_chain(big, tmp_path):
    fig = tmp_path / "d.png"
    out = runner.invoke(app, ["report", str(big.path), "-o", str(fig), "--kind", "density",
                              "--table", "json"])
    assert out.exit_code == 0, out.output
    table = json.loads(fig.with_suffix(".json").read_text())
    panel = table["panels"][0]
    assert panel["chain_frames"] == int(big.counts[:, 0].sum()) > 100 * K
    assert sum(row["count"] for row in panel["rows"]) == panel["chain_frames"]


def test_verify_compares_the_sample_and_the_counts(big, tmp_path):
    from swarmcli.session.verify import verify_log

    assert verify_log(big.path).ok
    bad = tmp_path / "nudged.h5"
    shutil.copy(big.path, bad)
    with h5py.File(bad, "r+") as f:
        f["frames/positions"][12, 7, 0] += 5
        c = f["frames/counts"][20]
        f["frames/counts"][20] = (c[0] + 1, c[1] - 1, c[2])
    res = verify_log(bad)
    assert not res.ok
    t = res.trials[0]
    assert t.max_diff_m == pytest.approx(5e-6) and t.at_chain == int(
        LogReader(big.path).sample[7])
    assert t.status_mismatches == 1 and t.first_status_frame == 20


def test_small_swarms_and_log_full_keep_every_position(tmp_path):
    assert scale.plan(20_000, (0, 0, 1e-2, 1e-2), 0) is None
    assert scale.plan(50_000, (0, 0, 1e-2, 1e-2), 0, full=True) is None
    p = scale.plan(50_000, (0, 0, 1e-2, 1e-2), 0, sample=10)
    assert p.size == 10 and p.grid.shape == (100, 100)
    path = tmp_path / "small.h5"
    settings = _settings(300, 0.2)
    sim = build_simulation(settings)
    with open_log(sim, settings, NoInput(), LogRequest(path, threshold=100, full=True),
                  "headless") as w:
        w.frame(0.0, (0.0, 0.0), sim.positions, sim.status)
    with LogReader(path) as r:
        assert not r.subsampled and r.columns == 300 and r.grid is None
        assert np.array_equal(r.counts(), [[300, 0, 0]])


def test_a_log_without_the_extension_reads_as_before():
    from pathlib import Path

    golden = Path(__file__).parents[1] / "data" / "golden-v1.h5"
    with LogReader(golden) as r:
        assert not r.subsampled and r.sample is None and r.columns == r.particles
        counts = r.counts()
        assert counts.shape == (r.frames, 3) and counts[20].tolist() == [0, 16, 0]
        assert np.array_equal(r.full_status(-1 + r.frames), r.frame(-1).status)
    assert check_log(golden).ok


def test_steer_options(tmp_path):
    path = tmp_path / "cli.h5"
    out = runner.invoke(app, ["steer", "--headless", "--network", "straight", "--particles",
                              "500", "--flow", "0", "--duration", "0.3", "--log", str(path),
                              "--log-threshold", "100", "--log-sample", "20"])
    assert out.exit_code == 0, out.output
    with LogReader(path) as r:
        assert r.subsampled and len(r.sample) == 20
    bad = runner.invoke(app, ["steer", "--headless", "--log", str(tmp_path / "b.h5"),
                              "--log-sample", "0"])
    assert bad.exit_code == 2 and "--log-sample 0" in bad.output


def test_histogram_matches_numpy():
    rng = np.random.default_rng(1)
    grid = scale.DensityGrid.over((-1e-3, -2e-3, 3e-3, 2e-3), 50)
    xy = rng.uniform([-1e-3, -2e-3], [3e-3, 2e-3], size=(5000, 2))
    status = rng.integers(0, 3, size=5000).astype(np.int16)
    got = grid.histogram(xy, status)
    x0, y0 = (v * 1e-6 for v in grid.origin_um)
    ny, nx = grid.shape
    live = xy[status == 0]
    want, _, _ = np.histogram2d(live[:, 1], live[:, 0],
                                bins=(y0 + 50e-6 * np.arange(ny + 1),
                                      x0 + 50e-6 * np.arange(nx + 1)))
    assert np.array_equal(got, want) and got.sum() == np.count_nonzero(status == 0)
