"""Where the minor loop runs: the backend names, and the particle state kept on a CUDA GPU.

``cpu`` runs ``kernels.advance`` on numpy arrays in the engine. ``cuda`` keeps positions,
statuses and exit times on the GPU between major steps (``DeviceSwarm``): a major step is one
kernel launch and one copy back of the per-trial counts (a few numbers); positions, statuses
and exit times come back only when asked for (the log, the view, an autopilot, the outcome),
at most once per major step. One DeviceSwarm can hold a batch of independent trials of the
same network, flow field and size, stepped together in one launch (``Simulation.batch``).

numba.cuda is imported only here and in ``kernels_cuda``, and only when a cuda backend is
asked for. ``NUMBA_ENABLE_CUDASIM=1`` runs it on numba's CUDA simulator (slow, pure Python).
"""

from __future__ import annotations

import numpy as np

from swarmcli.errors import ParameterError

BACKENDS = ("cpu", "cuda")
INSTALL_HINT = "pip install 'swarmcli[gpu]'"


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


class DeviceTables:
    """The raster's and flow field's tables on the GPU, uploaded once per (raster, flow)."""

    def __init__(self, raster, flow, cap_ends: np.ndarray, cap_out: np.ndarray,
                 cap_status: np.ndarray):
        from numba import cuda

        up = cuda.to_device
        g = raster.grid.scalars()
        self.grid = (float(g[0]), float(g[1]), float(g[2]), int(g[3]), int(g[4]))
        self.flow = up(np.ascontiguousarray(flow.velocity.reshape(-1)))
        self.walls = tuple(up(np.ascontiguousarray(a)) for a in raster.wall_fields)
        self.region = tuple(up(np.ascontiguousarray(a)) for a in raster.region)
        self.caps = tuple(up(np.ascontiguousarray(a)) for a in
                          (raster.cell_cap, cap_ends, cap_out, cap_status))
        self.n_codes = 1 + len(cap_status)  # ACTIVE and one status per cap

    def arguments(self) -> tuple:
        return (*self.grid, self.flow, *self.walls, *self.region, *self.caps)


_tables: dict[tuple[int, int], tuple[object, object, DeviceTables]] = {}
KEEP_TABLES = 2  # (raster, flow) pairs kept on the GPU


def device_tables(raster, flow, cap_ends, cap_out, cap_status) -> DeviceTables:
    """The GPU tables of (raster, flow), uploaded on first use and kept for the next trials."""
    key = (id(raster), id(flow))
    hit = _tables.get(key)
    if hit is None:
        while len(_tables) >= KEEP_TABLES:
            _tables.pop(next(iter(_tables)))
        # keep raster and flow alive with their tables, so that their ids are not reused
        hit = _tables[key] = (raster, flow, DeviceTables(raster, flow, cap_ends, cap_out,
                                                         cap_status))
    return hit[2]


class DeviceSwarm:
    """Positions (N, 2), statuses and exit times of ``trials`` trials of N / trials particles
    each, on the GPU; the host keeps only the per-trial counts."""

    def __init__(self, tables: DeviceTables, positions: np.ndarray, trials: int = 1):
        from numba import cuda

        from swarmcli.core import kernels

        n = len(positions)
        if trials < 1 or n % trials:
            raise ParameterError(f"{n} particles do not split into {trials} equal trials")
        self.tables, self.trials, self.n = tables, trials, n
        self.per_trial = max(1, n // trials)
        self._pos = cuda.to_device(np.ascontiguousarray(positions, dtype=np.float64))
        self._status = cuda.to_device(np.zeros(n, dtype=np.int16))
        self._exit_time = cuda.to_device(np.full(n, np.nan))
        counts = np.zeros((trials, tables.n_codes), dtype=np.int64)
        counts[:, kernels.ACTIVE] = n // trials
        self._counts = cuda.to_device(counts)
        self.counts = counts  # host copy, refreshed by every advance
        self.version = 0  # major steps run: what the host copies below were taken at
        self._host: dict[str, tuple[int, np.ndarray]] = {}

    def advance(self, drift: np.ndarray, t0: float, dt: float, n_steps: int,
                friction: float) -> None:
        """One major step of every trial: drift[t] (m/s) is trial t's magnetic drift."""
        from numba import cuda

        from swarmcli.core import kernels_cuda

        d = np.ascontiguousarray(np.asarray(drift, dtype=np.float64).reshape(self.trials, 2))
        kernels_cuda.launch_advance(
            self.n, self._pos, self._status, self._exit_time, cuda.to_device(d), self.per_trial,
            self._counts, float(t0), float(dt), int(n_steps), float(friction),
            *self.tables.arguments())
        self.counts = self._counts.copy_to_host()
        self.version += 1

    def _copy(self, name: str) -> np.ndarray:
        held = self._host.get(name)
        if held is None or held[0] != self.version:
            a = getattr(self, "_" + name).copy_to_host()
            a.setflags(write=False)  # a copy: writing to it would change nothing on the GPU
            held = self._host[name] = (self.version, a)
        return held[1]

    def positions(self) -> np.ndarray:
        return self._copy("pos")

    def status(self) -> np.ndarray:
        return self._copy("status")

    def exit_time(self) -> np.ndarray:
        return self._copy("exit_time")
