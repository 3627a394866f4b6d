"""swarm's Python API: networks, flows, trials, many trials, logs and figures, from a notebook.

``import swarmcli as sw`` gives every name of ``__all__`` below; nothing else of the package
is public (the command line is built on the same rooms, documented as internal in the
documentation's Layout page). Units are SI unless a name says otherwise (``_mT_per_m``,
``_percent``); options take the keys and units of ``swarm steer``'s options::

    import swarmcli as sw

    trials = [sw.Trial(input="autopilot", options={"gradient-limit": g, "seed": s,
                                                   "particles": 200})
              for g in (250, 1000) for s in range(3)]
    table = sw.run_many(trials)  # a pandas DataFrame, one row per trial
    print(table.groupby("gradient-limit")["success_percent"].mean())

Errors of input raise ``swarmcli.errors.SwarmError`` subclasses (``ParameterError``,
``NetworkError``, ...) with the same one-line messages the command line prints.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal, cast

import numpy as np
import numpy.typing as npt

from swarmcli.core.flow.field import FlowField
from swarmcli.core.network.tubes import TubeNetwork
from swarmcli.core.network.vessels import Network
from swarmcli.errors import ParameterError
from swarmcli.replay.experiment import Experiment

if TYPE_CHECKING:
    import pandas as pd

    from swarmcli.plots.figure import Figure
    from swarmcli.replay.reader import LogReader
    from swarmcli.session.settings import TrialSettings

__all__ = [
    "Experiment",
    "FlowField",
    "Network",
    "SessionLog",
    "Trial",
    "TrialResult",
    "TubeNetwork",
    "flow_figure",
    "load_flow",
    "load_network",
    "network_figure",
    "network_from_dict",
    "open_log",
    "report_figure",
    "run",
    "run_many",
    "solve_flow",
]

FloatArray = npt.NDArray[np.float64]
Option = float | int | str | bool


# -- networks ------------------------------------------------------------------------------

def load_network(spec: str | Path) -> Network | TubeNetwork:
    """A network by built-in name (``"tree5"``, ``"tree5-3d"``, ...) or from a network file
    (``schemas/network-v1.md``, 2-D; ``network-v2.md``, vessels as tubes in space).

    Returns a ``Network`` (2-D: geometry in metres, its ``polygon``, ``outlets``, ``goal``)
    or a ``TubeNetwork`` (3-D). Raises ``NetworkError`` for a bad file."""
    from swarmcli.core.network.tubes import load_any

    return load_any(spec)


def network_from_dict(doc: Mapping[str, Any], name: str = "<dict>") -> Network:
    """A 2-D network made in code: ``doc`` is the JSON document of ``network-v1.md``
    (``nodes``, ``vessels``, ``inlet``, ``outlets``, ...), checked as a file would be."""
    from swarmcli.core.network.vessels import parse_network

    return parse_network(json.dumps(dict(doc)), source=name)


def network_figure(network: Network | TubeNetwork | str | Path) -> Figure:
    """The network drawn as ``swarm network show --plot`` draws it (a 3-D network in three
    projections); a matplotlib Figure."""
    from swarmcli.plots import figure as figures

    net = load_network(network) if isinstance(network, str | Path) else network
    return figures.network(net)


# -- flows ---------------------------------------------------------------------------------

def _flow_settings(network: str | Path, model: str, speed_m_per_s: float | None,
                   options: Mapping[str, Option] | None) -> TrialSettings:
    values: dict[str, Option] = {"network": str(network), "flow-model": model}
    if speed_m_per_s is not None:
        values["flow"] = speed_m_per_s
    return _resolve({**values, **_option_keys(options or {})})


def solve_flow(network: str | Path = "tree5", model: str = "navier-stokes",
               speed_m_per_s: float | None = None, *, use_cache: bool = True,
               options: Mapping[str, Option] | None = None,
               progress: Callable[[str], None] | None = None) -> FlowField:
    """The flow field of a network, as trials use it: from the solve cache, else solved
    (scikit-fem for ``navier-stokes`` and ``stokes``; ``poiseuille``, ``uniform`` are
    analytic) and kept in the cache (``use_cache=False``: neither read nor kept).

    ``speed_m_per_s``: the inlet's centre-line speed (default: the paper's); ``options``:
    others of ``swarm flow solve``'s settings, e.g. ``{"mesh-size": 40e-6}`` in its units.
    ``FlowField.velocity`` is (ny, nx, 2) in m/s on ``FlowField.grid``."""
    from swarmcli.session.setup import prepare_flow

    settings = _flow_settings(network, model, speed_m_per_s, options)
    _, flow, _ = prepare_flow(settings, use_cache, progress)
    return flow


def load_flow(path: str | Path, network: str | Path | None = None) -> FlowField:
    """A flow field file (``swarm flow solve -o``, ``flow import``), on its own network or on
    ``network``'s grid."""
    from swarmcli.session.setup import prepare_flow

    values: dict[str, Option] = {"flow-field": str(path)}
    if network is not None:
        values["network"] = str(network)
    _, flow, _ = prepare_flow(_resolve(values))
    return flow


def flow_figure(network: str | Path = "tree5", model: str = "navier-stokes",
                speed_m_per_s: float | None = None) -> Figure:
    """The speed of a network's flow field over its vessels (as ``swarm flow show --plot``);
    a matplotlib Figure."""
    from swarmcli.plots import figure as figures
    from swarmcli.session.setup import prepare_flow

    raster, flow, _ = prepare_flow(_flow_settings(network, model, speed_m_per_s, None))
    return figures.flow(flow, raster)


# -- trials --------------------------------------------------------------------------------

def _option_keys(options: Mapping[str, Option]) -> dict[str, Option]:
    """Options under the command line's keys (``gradient_limit`` is ``gradient-limit``);
    an unknown one is refused, naming the known."""
    from swarmcli.session.settings import known_keys

    known = set(known_keys())
    out: dict[str, Option] = {}
    for key, value in options.items():
        norm = key.replace("_", "-")
        if norm not in known:
            raise ParameterError(f"option {key!r} is not known; allowed: "
                                 f"{', '.join(sorted(known))}")
        out[norm] = value
    return out


def _resolve(values: Mapping[str, Option]) -> TrialSettings:
    from swarmcli.session.settings import resolve

    return resolve(dict(values))


@dataclass(frozen=True)
class Trial:
    """One trial, as ``swarm steer --headless`` runs it: a network, its flow, an input and
    the physics and numerical options.

    ``input``: ``none`` (the flow alone), ``constant:GX,GY`` (mT/m), ``script:FILE`` or
    ``autopilot[:NAME[,k=v...]]`` (``swarm steer --help`` lists them). ``options``: any of
    steer's physics and numerical options under their names and units, e.g.
    ``{"gradient-limit": 500, "particles": 1000, "seed": 3, "mobility": "rotne-prager"}``
    (``gradient_limit`` works too). ``rig``: a calibration (``ideal``, ``minimag-maps``,
    a file), with its ``max_current_A``, ``coil_tau_s`` and ``rig_target``.
    """

    network: str | None = None  # None: tree5, or the flow field file's own network
    input: str = "none"
    start: str = "clump"
    goal: str | None = None  # None: the network's own goal
    flow_model: str | None = None  # None: navier-stokes (or the flow field file)
    flow_field: str | None = None  # a field file (swarm flow solve -o, flow import)
    options: Mapping[str, Option] = field(default_factory=dict)
    rig: str | None = None
    max_current_A: float | None = None
    coil_tau_s: float | None = None
    rig_target: str | None = None
    backend: Literal["cpu", "cuda"] = "cpu"

    def with_options(self, **options: Option) -> Trial:
        """This trial with more options (``trial.with_options(gradient_limit=250)``)."""
        return replace(self, options={**self.options, **options})

    def settings(self) -> TrialSettings:
        """The trial's settings, merged and checked as the command line does (internal
        type: ``session.settings.TrialSettings``)."""
        from swarmcli.core.engine.backend import check_backend
        from swarmcli.session.coils import trial_rig

        values: dict[str, Option] = {"input": self.input, "start": self.start}
        for key, value in (("network", self.network), ("goal", self.goal),
                           ("flow-model", self.flow_model), ("flow-field", self.flow_field)):
            if value is not None:
                values[key] = value
        settings = _resolve({**values, **_option_keys(self.options)})
        settings = replace(settings, backend=check_backend(self.backend))
        rig = trial_rig(self.rig, self.max_current_A, self.coil_tau_s, self.rig_target,
                        backend=self.backend)
        return replace(settings, rig=rig)

    def labels(self) -> dict[str, Option]:
        """The trial's choices as one flat row (its options under the command line's keys):
        the columns that describe it in ``run_many``'s table."""
        row: dict[str, Option] = {"network": self.network or "tree5", "input": self.input,
                                  "start": self.start,
                                  "flow_model": self.flow_model or "navier-stokes"}
        if self.flow_field is not None:
            row["flow_model"] = self.flow_model or "(the flow field's)"
            if self.network is None:
                row["network"] = "(the flow field's)"
        for key, value in (("goal", self.goal), ("flow_field", self.flow_field),
                           ("rig", self.rig)):
            if value is not None:
                row[key] = value
        row.update(_option_keys(self.options))
        return row


@dataclass(frozen=True)
class TrialResult:
    """What one trial did: its outcome, its chains at the end, and where its log is."""

    trial: Trial
    network: str
    goal: str
    seed: int
    particles: int
    duration_s: float  # simulated time until the last chain left, or the time limit
    success_percent: float  # chains that left through the goal, of all
    outlets: dict[str, int]  # chains that left through each outlet
    inlet: int  # chains carried back out of the inlet
    in_network: int  # chains still inside at the end
    exit_time_s: dict[str, dict[str, float] | None]  # per outlet: first, mean, last (s)
    positions_m: FloatArray  # (N, 2) where each chain was at the end
    status: npt.NDArray[np.int16]  # (N,) 0 inside, 1 inlet, 2 + j outlet j
    wall_s: float  # wall time of the trial loop (no setup)
    log: Path | None = None

    def row(self) -> dict[str, Any]:
        """One flat row: the trial's labels, then the outcome (an ``outlet:NAME`` column
        per outlet)."""
        out: dict[str, Any] = dict(self.trial.labels())
        out.update(seed=self.seed, particles=self.particles, goal=self.goal,
                   success_percent=self.success_percent, inlet=self.inlet,
                   in_network=self.in_network, duration_s=self.duration_s,
                   wall_s=self.wall_s)
        for name, count in self.outlets.items():
            out[f"outlet:{name}"] = count
        if self.log is not None:
            out["log"] = str(self.log)
        return out


def run(trial: Trial, *, log: str | Path | None = None, use_cache: bool = True,
        progress: Callable[[str], None] | None = None) -> TrialResult:
    """Run one trial headless, as fast as the machine allows (``swarm steer --headless``).

    ``log``: write the session's HDF5 log there (``open_log`` reads it back); ``progress``
    hears of a flow solve or a kernel compile, in words."""
    from swarmcli.core.engine.simulation import Simulation
    from swarmcli.device.scripted import parse_input
    from swarmcli.replay.meta import LogRequest
    from swarmcli.session.headless import run_headless

    settings = trial.settings()
    source = parse_input(settings.input, limit_T_per_m=settings.params.gradient_limit_T_per_m)
    last: list[Simulation] = []

    def keep(sim: Simulation) -> None:  # the simulation as it ends
        last[:] = [sim]

    request = None if log is None else LogRequest(Path(log))
    result = run_headless(settings, source, on_step=keep, log=request, write=progress,
                          use_cache=use_cache, progress=progress)
    return _result(trial, result.outcome, last[0] if last else None, result.wall_s,
                   result.log_path)


def _result(trial: Trial, outcome: Any, sim: Any, wall_s: float, log: Path | None
            ) -> TrialResult:
    if sim is None:
        positions = np.empty((0, 2))
        status = np.empty(0, np.int16)
    else:
        positions = np.array(sim.positions, dtype=np.float64)
        status = np.array(sim.status, dtype=np.int16)
    return TrialResult(trial, str(outcome.network), str(outcome.goal), int(outcome.seed),
                       int(outcome.particles), float(outcome.duration_s),
                       float(outcome.success_percent), dict(outcome.outlets),
                       int(outcome.inlet), int(outcome.in_network),
                       dict(outcome.exit_time_s), positions, status, wall_s, log)


def _run_quietly(trial: Trial) -> TrialResult:
    """One trial of ``run_many`` in a worker (module level: it pickles)."""
    from swarmcli.core.engine.simulation import Simulation
    from swarmcli.device.scripted import parse_input
    from swarmcli.replay.recording import NoLog
    from swarmcli.session.headless import trial_loop
    from swarmcli.session.setup import trial_simulation
    from swarmcli.sweep.worker import prepared

    settings = trial.settings()
    raster, flow, params = prepared(settings)  # a worker keeps the last fields in memory
    sim: Simulation = trial_simulation(replace(settings, params=params), raster, flow, params)
    source = parse_input(settings.input, limit_T_per_m=params.gradient_limit_T_per_m)
    t0 = time.perf_counter()
    trial_loop(sim, source, NoLog())
    return _result(trial, sim.outcome(), sim, time.perf_counter() - t0, None)


def run_many(trials: Sequence[Trial], *, workers: int | None = None,
             client: Any = None, scheduler: str | None = None,
             progress: Callable[[int, int], None] | None = None,
             results: bool = False) -> pd.DataFrame:
    """Run many trials, on every local core (``workers``: how many processes; 1: in this
    process) or on a Dask cluster (``client``: a ``dask.distributed.Client``; or
    ``scheduler``: its address, ``"local"`` for a LocalCluster of ``workers``), and return
    one pandas DataFrame row per trial, in the order given (``TrialResult.row``).

    The flow fields the trials need are solved (or found in the cache) once, here, before
    any trial starts. ``progress(done, total)`` is called as trials finish. ``results``:
    also keep each ``TrialResult`` (final positions and all) in the frame's ``result``
    column."""
    import pandas as pd

    from swarmcli.sweep import executor
    from swarmcli.sweep.worker import flow_key, prepared

    _refuse_in_worker()
    trials = list(trials)
    if not trials:
        raise ParameterError("run_many: no trials; allowed: a list of at least one Trial")
    if client is not None:
        if scheduler is not None:
            raise ParameterError("run_many: client and scheduler exclude each other")
        scheduler = str(client.scheduler.address)
    backend = executor.choose(workers, None if scheduler in (None, "local") else scheduler,
                              "local" if scheduler == "local" else None)
    settings = [t.settings() for t in trials]
    seen: set[Any] = set()
    for s in settings:  # each flow solved once, before the workers start
        key = flow_key(s)
        if key not in seen:
            seen.add(key)
            prepared(s)
    indexed = list(enumerate(trials))
    done: dict[int, TrialResult] = {}

    def collect(item: tuple[int, TrialResult]) -> None:
        done[item[0]] = item[1]
        if progress is not None:
            progress(len(done), len(trials))

    backend = executor.capped(backend, len(trials))
    if backend.kind != "processes":
        executor.run_tasks(indexed, _indexed_run, backend, collect)
    else:
        from concurrent.futures.process import BrokenProcessPool

        with _Pool(backend.workers) as pool:
            try:
                executor.run_tasks(indexed, _indexed_run, backend, collect, pool=pool)
            except BrokenProcessPool:
                raise ParameterError(
                    "run_many: the worker processes could not start; allowed: in a script, "
                    "call run_many under `if __name__ == \"__main__\":` (each worker imports "
                    "the script again), or workers=1") from None
    rows = []
    for i in range(len(trials)):
        row = done[i].row()
        if results:
            row["result"] = done[i]
        rows.append(row)
    return pd.DataFrame(rows)


class _Pool:
    """A local pool of spawned worker processes for ``run_many``, as ``run_tasks`` uses a
    pool (``imap_unordered``), which, unlike multiprocessing's, notices a worker that dies as
    it starts (a script without a main guard runs ``run_many`` again in each worker:
    ``_refuse_in_worker``) instead of starting new ones for ever."""

    def __init__(self, workers: int) -> None:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor

        from swarmcli.sweep.executor import load_worker

        self._pool = ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn"),
                                         initializer=load_worker)

    def __enter__(self) -> _Pool:
        return self

    def __exit__(self, *exc: object) -> None:
        self._pool.shutdown(wait=exc[0] is None, cancel_futures=True)

    def imap_unordered(self, fn: Callable[[Any], Any], jobs: Sequence[Any]) -> Iterator[Any]:
        from concurrent.futures import as_completed

        futures = [self._pool.submit(fn, job) for job in jobs]
        for future in as_completed(futures):
            yield future.result()


def _refuse_in_worker() -> None:
    """Stop a spawned worker that is importing the user's script (its ``__main__`` is
    ``__mp_main__``) from calling ``run_many`` again: it ends, and the parent says why."""
    import multiprocessing as mp
    import sys

    main = sys.modules.get("__main__")
    if mp.parent_process() is not None and getattr(main, "__name__", "") == "__mp_main__":
        raise SystemExit("run_many: called while a worker process starts")


def _indexed_run(item: tuple[int, Trial]) -> tuple[int, TrialResult]:
    return item[0], _run_quietly(item[1])


# -- logs ----------------------------------------------------------------------------------

class SessionLog:
    """A session log (``swarm steer``, ``run(log=...)``) read back: its metadata, trials,
    events and per-frame arrays. Use it as a context manager, or ``close()`` it."""

    def __init__(self, path: str | Path) -> None:
        from swarmcli.replay.reader import LogReader

        self.path = Path(path)
        self._reader: LogReader = LogReader(self.path)

    def __enter__(self) -> SessionLog:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        self._reader.close()

    @property
    def reader(self) -> LogReader:
        """The full reader (``replay.reader.LogReader``, internal) for what this class
        does not wrap."""
        return self._reader

    @property
    def frames(self) -> int:
        return int(self._reader.frames)

    @property
    def particles(self) -> int:
        return int(self._reader.particles)

    @property
    def meta(self) -> dict[str, Any]:
        """The session's metadata: network, parameters, input, start, seed, labels."""
        from dataclasses import asdict

        return cast(dict[str, Any], json.loads(json.dumps(asdict(self._reader.meta()),
                                                          default=str)))

    @property
    def summary(self) -> dict[str, Any]:
        """Per trial and overall: success, outlet counts, exit times (``swarm info``)."""
        return dict(self._reader.summary)

    @property
    def trials(self) -> list[dict[str, Any]]:
        """Each trial's number, start and end times, frames and outcome."""
        return list(self._reader.trials)

    @property
    def events(self) -> list[tuple[float, str, str]]:
        """(simulated time s, kind, text) of each event: trial starts and ends, marks."""
        return [(float(e.time_s), str(e.kind), str(e.text)) for e in self._reader.events()]

    @property
    def times_s(self) -> FloatArray:
        """Simulated time of every frame (s), (frames,)."""
        return np.asarray(self._reader.times, dtype=np.float64)

    def _column(self, name: str) -> npt.NDArray[Any]:
        parts = [block[name] for _, block in self._reader.blocks(names=(name,))]
        if not parts:
            return np.empty((0,))
        return np.concatenate(parts)

    @property
    def gradient_mT_per_m(self) -> FloatArray:
        """The applied gradient per frame (mT/m), (frames, 2)."""
        return np.asarray(self._column("gradient"), dtype=np.float64).reshape(-1, 2)

    @property
    def trial_numbers(self) -> npt.NDArray[np.int64]:
        """The trial (1, 2, ...) each frame belongs to, (frames,)."""
        return np.asarray(self._column("trial"), dtype=np.int64)

    def frame(self, i: int) -> Any:
        """Frame ``i`` (negative: from the end), decoded: ``time_s``, ``gradient_mT_per_m``,
        ``positions_m``, ``status``, the device's position, buttons and force, ``trial``."""
        return self._reader.frame(i)

    def frames_iter(self) -> Iterator[Any]:
        """Every frame in turn, decoded (as ``frame``)."""
        for i in range(self.frames):
            yield self._reader.frame(i)

    def positions_m(self, frame: int | None = None) -> FloatArray:
        """Chain positions (m): of one frame, (N, 2), or of every frame, (frames, N, 2)
        (N: the logged chains; a subsampled large swarm logs a sample of them). Chains that
        left the network are NaN."""
        from swarmcli.replay import format as fmt

        r = self._reader
        if frame is not None:
            f = r.frame(frame)
            return self._gone(np.asarray(f.positions_m, dtype=np.float64), f.status)
        out = []
        for _, block in r.blocks(names=("positions", "status")):
            pos = fmt.decode_positions(block["positions"], r.offset_um)
            out.append(self._gone(pos, block["status"]))
        if not out:
            return np.empty((0, r.columns, 2))
        return np.concatenate(out)

    @staticmethod
    def _gone(positions: FloatArray, status: npt.NDArray[Any]) -> FloatArray:
        positions = np.array(positions, dtype=np.float64)
        positions[np.asarray(status) != 0] = np.nan
        return positions

    def centroid_m(self) -> FloatArray:
        """The centroid of the chains inside the network per frame (m), (frames, 2); NaN
        where none is inside."""
        import warnings

        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # a frame of no chain: NaN
            return np.asarray(np.nanmean(self.positions_m(), axis=1), dtype=np.float64)


def open_log(path: str | Path) -> SessionLog | Experiment:
    """A session log (``SessionLog``) or an experiment log (``swarm track``: an
    ``Experiment`` with ``frames``, a dict of per-frame arrays such as ``centroid_mm``,
    ``area_mm2``, and ``attrs``), whichever the file is."""
    from swarmcli.replay.experiment import is_experiment, read_experiment

    if is_experiment(path):
        return read_experiment(path)
    return SessionLog(path)


# -- figures -------------------------------------------------------------------------------

def report_figure(paths: str | Path | Sequence[str | Path], kind: str | None = None, *,
                  x: str | None = None, group: str | None = None, by: str | None = None,
                  paper: str | None = None) -> Figure:
    """A figure of ``swarm report`` (success against a parameter, outlets, density, input,
    time-to-goal, learning, overview, currents, sensitivity; experiment logs: overview,
    track, distance, area, spread) from sweep folders or logs; a matplotlib Figure."""
    from swarmcli.plots.report import draw
    from swarmcli.report import make_report
    from swarmcli.report.collect import EXPERIMENT, input_kind

    items: list[str | Path] = [Path(p) for p in
                               ([paths] if isinstance(paths, str | Path) else paths)]
    if input_kind(items) == EXPERIMENT:
        from swarmcli.plots.experiment import draw as draw_experiment
        from swarmcli.report.experiment import experiment_report

        given = [name for name, v in (("x", x), ("group", group), ("by", by),
                                      ("paper", paper)) if v is not None]
        if given:
            raise ParameterError(f"{', '.join(given)}: for sweeps and session logs; a report "
                                 "of experiment logs takes kind only")
        return cast("Figure", draw_experiment(experiment_report(items, kind)))
    return cast("Figure", draw(make_report(items, kind=kind, x=x, group=group, by=by,
                                           paper=paper)))
