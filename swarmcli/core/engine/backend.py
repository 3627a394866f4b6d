"""Where the minor loop runs: the backend names, and the particle state kept on a CUDA GPU.

``cpu`` keeps the particle state in numpy arrays (``swarm.HostSwarm``). ``cuda`` keeps
positions, statuses and exit times on the GPU between major steps (``DeviceSwarm``): a major
step is one kernel launch and one copy back of the per-trial counts (a few numbers);
positions, statuses and exit times come back only when asked for (the log, the view, an
autopilot, the outcome), at most once per major step. Either holds a batch of independent
trials of the same network, flow field and size (``Simulation.batch``); on the GPU they are
stepped together in one launch.

numba.cuda is imported only here and in ``kernels_cuda``, and only when a cuda backend is
asked for; importing this module imports neither numba nor the kernels.
``NUMBA_ENABLE_CUDASIM=1`` runs it on numba's CUDA simulator (slow, pure Python).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from swarmcli.errors import ParameterError

if TYPE_CHECKING:
    from swarmcli.core.engine.swarm import Swarm
    from swarmcli.core.flow.field import FlowField
    from swarmcli.core.grid.raster import Raster
    from swarmcli.core.kernels.tables import KernelTables

BACKENDS = ("cpu", "cuda")
INSTALL_HINT = "pip install 'swarmcli[gpu]'"
RIG_ON_CUDA = ("--rig with --backend cuda: the rig's minor loop runs on the cpu only; allowed: "
               "--backend cpu, or no --rig (the ideal rig)")


def check_backend(name: str) -> str:
    """The backend name, validated; cuda also needs a usable GPU (or the simulator)."""
    if name not in BACKENDS:
        raise ParameterError(f"backend = {name!r}; allowed: {', '.join(BACKENDS)}")
    if name == "cuda":
        require_cuda()
    return name


def require_cuda() -> None:
    """Raise a one-line ParameterError unless numba.cuda can run kernels here."""
    try:
        from numba import cuda
    except ImportError as e:  # numba without its CUDA target
        raise ParameterError(f"backend = 'cuda' needs numba's CUDA target ({e}); install it "
                             f"with {INSTALL_HINT}") from None
    try:
        usable = cuda.is_available()
    except Exception:  # a broken driver or toolkit: is_available itself can fail
        usable = False
    if not usable:
        raise ParameterError("backend = 'cuda', but no usable CUDA GPU was found (driver and "
                             f"toolkit); allowed: cpu, or cuda on a machine with an NVIDIA GPU "
                             f"after {INSTALL_HINT}")


def make_swarm(backend: str, raster: Raster, flow: FlowField, positions: np.ndarray,
               trials: int = 1) -> Swarm:
    """The swarm of a (checked) backend: ``trials`` trials starting at positions (N, 2), m,
    one trial's chains after the other's (``swarm.HostSwarm`` on the cpu, ``DeviceSwarm``)."""
    from swarmcli.core.engine.swarm import HostSwarm, kernel_tables

    tables = kernel_tables(raster, flow)
    if backend == "cuda":
        return DeviceSwarm(device_tables(raster, flow, tables), positions, trials)
    return HostSwarm(tables, positions, trials)


class DeviceTables:
    """The kernel tables of a (raster, flow) pair on the GPU, uploaded once."""

    def __init__(self, tables: KernelTables):
        from numba import cuda

        from swarmcli.core.kernels.tables import Caps, GridScalars, Region, Walls

        def up(a: np.ndarray) -> Any:
            return cuda.to_device(np.ascontiguousarray(a))

        g = tables.grid
        self.grid = GridScalars(float(g.x0), float(g.y0), float(g.inv_h), int(g.nx), int(g.ny))
        self.flow = up(tables.flow)
        self.walls = Walls(*(up(a) for a in tables.walls))
        self.region = Region(*(up(a) for a in tables.region))
        self.caps = Caps(*(up(a) for a in tables.caps))
        self.n_codes = 1 + len(tables.caps.status)  # ACTIVE and one status per cap

    def arguments(self) -> tuple:
        """The tables as kernels.cuda.advance takes them: every field, in order."""
        return (*self.grid, self.flow, *self.walls, *self.region, *self.caps)


_tables: dict[tuple[int, int], tuple[object, object, DeviceTables]] = {}
KEEP_TABLES = 2  # (raster, flow) pairs kept on the GPU


def device_tables(raster: Raster, flow: FlowField, tables: KernelTables) -> DeviceTables:
    """The GPU tables of (raster, flow), uploaded on first use and kept for the next trials."""
    key = (id(raster), id(flow))
    hit = _tables.get(key)
    if hit is None:
        while len(_tables) >= KEEP_TABLES:
            _tables.pop(next(iter(_tables)))
        # keep raster and flow alive with their tables, so that their ids are not reused
        hit = _tables[key] = (raster, flow, DeviceTables(tables))
    return hit[2]


class DeviceSwarm:
    """A swarm on the GPU, stepped by kernels.cuda.advance, all trials in one launch; the
    host keeps the per-trial counts and copies of the rest taken on demand."""

    def __init__(self, tables: DeviceTables, positions: np.ndarray, trials: int = 1):
        from numba import cuda

        from swarmcli.core.engine.swarm import split_trials
        from swarmcli.core.kernels.region import ACTIVE

        n = len(positions)
        self.tables, self.trials, self.n = tables, trials, n
        # divides the thread index: never 0
        self.per_trial = max(1, split_trials(n, trials))
        self._pos = cuda.to_device(np.ascontiguousarray(positions, dtype=np.float64))
        self._status = cuda.to_device(np.zeros(n, dtype=np.int16))
        self._exit_time = cuda.to_device(np.full(n, np.nan))
        counts = np.zeros((trials, tables.n_codes), dtype=np.int64)
        counts[:, ACTIVE] = n // trials
        self._counts = cuda.to_device(counts)
        self.counts = counts  # host copy, refreshed by every advance
        self.version = 0  # major steps run: what the host copies below were taken at
        self._host: dict[str, tuple[int, np.ndarray]] = {}
        self._flow: Any = None  # a flow set by set_flow, on the GPU (None: the tables')

    def set_flow(self, velocity: np.ndarray) -> None:
        from numba import cuda

        v = np.ascontiguousarray(velocity, dtype=np.float64).reshape(-1)
        if self._flow is None or self._flow.shape != v.shape:
            self._flow = cuda.to_device(v)
        else:
            self._flow.copy_to_device(v)

    def _arguments(self) -> tuple:
        args = self.tables.arguments()
        if self._flow is None:
            return args
        at = 5  # the grid's five scalars, then the flow (DeviceTables.arguments)
        return (*args[:at], self._flow, *args[at + 1:])
    def advance_rig(self, table: Any, t0: float, dt: float, n_steps: int, friction: float,
                    kicks: np.ndarray | None = None) -> None:
        """Not on the GPU yet: the CLI refuses --rig with --backend cuda before this."""
        raise ParameterError(RIG_ON_CUDA)

    def advance(self, drift: np.ndarray, t0: float, dt: float, n_steps: int,
                friction: float, kicks: np.ndarray | None = None) -> None:
        from numba import cuda

        from swarmcli.core.engine.swarm import checked_kicks
        from swarmcli.core.kernels import cuda as kernels_cuda

        d = np.ascontiguousarray(np.asarray(drift, dtype=np.float64).reshape(self.trials, 2))
        k = np.array(checked_kicks(kicks, n_steps, self.n))  # writable: to_device copies it
        kernels_cuda.launch_advance(
            self.n, self._pos, self._status, self._exit_time, cuda.to_device(d),
            cuda.to_device(k), self.per_trial, self._counts, float(t0), float(dt),
            int(n_steps), float(friction), *self._arguments())
        self.counts = self._counts.copy_to_host()
        self.version += 1

    def _copy(self, name: str, trial: int) -> np.ndarray:
        held = self._host.get(name)
        if held is None or held[0] != self.version:
            a = getattr(self, "_" + name).copy_to_host()
            a.setflags(write=False)  # a copy: writing to it would change nothing on the GPU
            held = self._host[name] = (self.version, a)
        return held[1][trial * self.per_trial:(trial + 1) * self.per_trial]

    def positions(self, trial: int) -> np.ndarray:
        return self._copy("pos", trial)

    def status(self, trial: int) -> np.ndarray:
        return self._copy("status", trial)

    def exit_time(self, trial: int) -> np.ndarray:
        return self._copy("exit_time", trial)
