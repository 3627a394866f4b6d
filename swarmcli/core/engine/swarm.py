"""The particle state of a batch of trials: what the engine needs of it, and the cpu one.

``Swarm`` is what the engine calls, on either backend; ``HostSwarm`` keeps the state in numpy
arrays (``backend.DeviceSwarm`` keeps it on a GPU), and ``backend.make_swarm`` is the one
place that picks between them (this module knows no GPU).

A swarm holds positions, statuses and exit times of ``trials`` independent trials of
``per_trial`` chains each, of one network and flow field, one trial after the other; a major
step advances them all, each under its own magnetic drift, and refreshes the per-trial counts
of each status code on the host. A single trial is a batch of one.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Protocol

import numpy as np

from swarmcli.core.kernels import minor_loop as kernels
from swarmcli.core.kernels import raster as kernels_raster
from swarmcli.core.kernels import rig_loop
from swarmcli.core.kernels.region import (
    canonical_grid,
    in_parts,
    readonly,
    readonly_table,
    threads_for,
)
from swarmcli.core.kernels.rig_loop import DriftTable
from swarmcli.core.kernels.tables import KernelTables
from swarmcli.errors import ParameterError

if TYPE_CHECKING:
    from swarmcli.core.flow.field import FlowField
    from swarmcli.core.grid.raster import Raster

# From this many chains a trial on, its state is kept sorted by grid cell, re-sorted every
# SORT_EVERY major steps (chains move a few cells per major step; neighbours in memory then
# read the same flow table rows). Smaller swarms fit in the caches in any order.
SORT_MIN_PARTICLES = 16_384
SORT_EVERY = 4


class Swarm(Protocol):
    """What the engine needs of a swarm, wherever its state lives."""

    trials: int
    per_trial: int  # chains per trial
    counts: np.ndarray  # (trials, 1 + caps) int64: chains per status code, on the host

    def advance(self, drift: np.ndarray, t0: float, dt: float, n_steps: int,
                friction: float, kicks: np.ndarray | None = None) -> None:
        """One major step of every trial from time t0 (s): n_steps minor steps of dt (s),
        trial t under the magnetic drift drift[t] (m/s, (trials, 2)), chain i in step k also
        under the random velocity kicks[k, i] (m/s, (n_steps, N, 2) in the chains' order;
        None: none)."""
        ...

    def advance_rig(self, table: DriftTable, t0: float, dt: float, n_steps: int,
                    friction: float, kicks: np.ndarray | None = None) -> None:
        """``advance`` of a single trial, each chain under the drift (m/s) that ``table``
        gives where it is (a rig's field: engine.coils)."""
        ...

    def set_flow(self, velocity: np.ndarray) -> None:
        """Step with this flow (m/s, the (ny, nx, 2) velocity of the swarm's grid) from now on
        (a pulsatile inflow changes it every major step)."""
        ...

    def positions(self, trial: int) -> np.ndarray:
        """(per_trial, 2) m."""
        ...

    def status(self, trial: int) -> np.ndarray:
        """(per_trial,) int16 status codes."""
        ...

    def exit_time(self, trial: int) -> np.ndarray:
        """(per_trial,) s, NaN while in the network."""
        ...


def kernel_tables(raster: Raster, flow: FlowField) -> KernelTables:
    """The minor loop's tables of (raster, flow): the raster's grid, walls, region, caps and
    fast-path cells (built once per raster), and the flow's node velocities."""
    velocity = flow.velocity.reshape(-1)  # C-contiguous: a view
    return KernelTables(raster.grid.scalars(), velocity, raster.walls, raster.region,
                        raster.caps, raster.free_cells)


def split_trials(n: int, trials: int) -> int:
    """Chains per trial of n chains in that many trials, which must split them equally."""
    if trials < 1 or n % trials:
        raise ParameterError(f"{n} particles do not split into {trials} equal trials")
    return n // trials


NO_KICKS = readonly(np.zeros((0, 0, 2)))  # kernels.advance's "no random velocities"


def checked_kicks(kicks: np.ndarray | None, n_steps: int, n: int) -> np.ndarray:
    """Random velocities as the kernels take them: float64, C-contiguous, read-only,
    (n_steps, n, 2); NO_KICKS for None."""
    if kicks is None:
        return NO_KICKS
    k = np.ascontiguousarray(kicks, dtype=np.float64)
    if k.shape != (n_steps, n, 2):
        raise ParameterError(f"random velocities of shape {k.shape}; allowed: {(n_steps, n, 2)}")
    return readonly(k)


def one_signature(tables: KernelTables) -> KernelTables:
    """The tables as kernels.advance is compiled for them: every array read-only and
    C-contiguous, the grid's numbers Python floats and ints. numba compiles a kernel again for
    each writability and layout of an argument (20 s for advance on the 2-core machine when
    the cache is cold): a field from another source, writable, would cost that again."""
    return KernelTables(canonical_grid(tables.grid), readonly(tables.flow),
                        readonly_table(tables.walls), readonly_table(tables.region),
                        readonly_table(tables.caps), readonly(tables.free))


class HostSwarm:
    """A swarm in numpy arrays, stepped by kernels.advance, one call per major step for every
    trial of the batch (shared among threads from kernels.region.PARALLEL_MIN_PARTICLES chains
    on).

    The arrays are in the kernel's order: slot s holds chain _perm[s] (None: chain s). Large
    trials are kept sorted by grid cell, each within its own slots; positions, statuses and
    exit times then come back in the chains' own order as read-only copies, taken at most
    once per major step. Small ones hand out the arrays themselves.
    """

    def __init__(self, tables: KernelTables, positions: np.ndarray, trials: int = 1):
        n = len(positions)
        self.per_trial = split_trials(n, trials)
        self.tables, self.trials, self.n = one_signature(tables), trials, n
        # writable and C-contiguous (a copy only if not): what advance is compiled for
        self._pos = np.require(positions, np.float64, ["C", "W"])
        self._status = np.zeros(n, dtype=np.int16)
        self._exit_time = np.full(n, np.nan)
        self._perm: np.ndarray | None = None
        self._view: tuple[int, np.ndarray, np.ndarray, np.ndarray] | None = None
        self.counts = np.zeros((trials, 1 + len(tables.caps.status)), dtype=np.int64)
        self.counts[:, kernels.ACTIVE] = self.per_trial
        self.version = 0  # major steps run
        self._code_base: np.ndarray | None = None  # per slot: its trial x status codes

    def _slots(self, trial: int) -> slice:
        return slice(trial * self.per_trial, (trial + 1) * self.per_trial)

    def advance(self, drift: np.ndarray, t0: float, dt: float, n_steps: int,
                friction: float, kicks: np.ndarray | None = None) -> None:
        d = readonly(np.asarray(drift, dtype=np.float64).reshape(self.trials, 2))
        if self.per_trial >= SORT_MIN_PARTICLES and self.version % SORT_EVERY == 0:
            self.sort()
        if kicks is not None and self._perm is not None:  # into the slots' order
            kicks = np.asarray(kicks)[:, self._perm]
        k = checked_kicks(kicks, n_steps, self.n)
        tb = self.tables
        args = (self._pos, self._status, self._exit_time, d, self.per_trial, float(t0),
                float(dt), int(n_steps), float(friction), tb.grid, tb.flow, tb.walls,
                tb.region, tb.caps, tb.free, k)
        in_parts(kernels.advance, args, threads_for(self.n))
        self._count()

    def advance_rig(self, table: DriftTable, t0: float, dt: float, n_steps: int,
                    friction: float, kicks: np.ndarray | None = None) -> None:
        """``advance`` of a single trial under a rig's field: each chain under the drift of
        ``table`` where it is (kernels.rig_loop)."""
        if self.trials != 1:
            raise ParameterError("a trial steered through a rig's coils is a batch of one")
        if self.per_trial >= SORT_MIN_PARTICLES and self.version % SORT_EVERY == 0:
            self.sort()
        if kicks is not None and self._perm is not None:
            kicks = np.asarray(kicks)[:, self._perm]
        k = checked_kicks(kicks, n_steps, self.n)
        tb = self.tables
        args = (self._pos, self._status, self._exit_time, table, float(t0), float(dt),
                int(n_steps), float(friction), tb.grid, tb.flow, tb.walls, tb.region, tb.caps,
                tb.free, k)
        in_parts(rig_loop.advance_rig, args, threads_for(self.n))
        self._count()

    def _count(self) -> None:
        """The per-trial counts of each status code after a major step."""
        codes = self.counts.shape[1]
        if self.trials == 1:
            self.counts[0] = np.bincount(self._status, minlength=codes)
        else:  # one count over the batch: status code + codes x trial
            if self._code_base is None:
                self._code_base = np.repeat(np.arange(self.trials) * codes, self.per_trial)
            self.counts[:] = np.bincount(self._status + self._code_base,
                                         minlength=codes * self.trials).reshape(self.trials,
                                                                                codes)
        self.version += 1

    def set_flow(self, velocity: np.ndarray) -> None:
        v = np.ascontiguousarray(velocity, dtype=np.float64).reshape(-1)
        if v.shape != self.tables.flow.shape:
            raise ParameterError(f"a flow of {v.size} values for a grid of "
                                 f"{self.tables.flow.size}")
        self.tables = self.tables._replace(flow=readonly(v))

    def set_positions(self, trial: int, chains: np.ndarray, positions: np.ndarray) -> None:
        """Place chains ``chains`` of trial ``trial`` (indices in the trial's own order, 0 to
        per_trial - 1) at ``positions`` ((len(chains), 2) m); their statuses and exit times
        stay. Sorted slots stay where they are (the next sort orders them again); the next
        read of positions sees the new ones."""
        idx = np.asarray(chains, dtype=np.intp).ravel()
        new = np.asarray(positions, dtype=np.float64)
        if not 0 <= trial < self.trials:
            raise ParameterError(f"trial {trial}; allowed: 0 to {self.trials - 1}")
        if new.shape != (len(idx), 2):
            raise ParameterError(f"positions of shape {new.shape} for {len(idx)} chains; "
                                 f"allowed: {(len(idx), 2)}")
        bad = idx[(idx < 0) | (idx >= self.per_trial)]
        if bad.size:
            raise ParameterError(f"chain {int(bad[0])}; allowed: 0 to {self.per_trial - 1}")
        slots = idx + trial * self.per_trial
        if self._perm is not None:  # slot s holds chain _perm[s]: chain c is in inverse[c]
            inverse = np.empty_like(self._perm)
            inverse[self._perm] = np.arange(self.n)
            slots = inverse[slots]
        self._pos[slots] = new
        self._view = None  # the read-only copies in the chains' order are stale

    def sort(self) -> None:
        """Reorder each trial's slots by grid cell (exited chains last); _perm keeps track.
        advance does this itself from SORT_MIN_PARTICLES chains per trial on."""
        g = self.tables.grid
        count = np.empty((g.nx - 1) * (g.ny - 1) + 2, dtype=np.int64)
        perm = np.arange(self.n) if self._perm is None else self._perm
        pos, status, exit_time = (np.empty_like(self._pos), np.empty_like(self._status),
                                  np.empty_like(self._exit_time))
        order = np.empty_like(perm)
        for t in range(self.trials):
            s = self._slots(t)
            kernels_raster.sort_state(self._pos[s], self._status[s], self._exit_time[s],
                                      perm[s], g, count, pos[s], status[s], exit_time[s],
                                      order[s])
        self._pos, self._status, self._exit_time, self._perm = pos, status, exit_time, order

    def _in_particle_order(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if self._perm is None:
            return self._pos, self._status, self._exit_time
        if self._view is None or self._view[0] != self.version:
            out = (np.empty_like(self._pos), np.empty_like(self._status),
                   np.empty_like(self._exit_time))
            args = (self._pos, self._status, self._exit_time, self._perm, *out)
            in_parts(kernels_raster.unsort_state, args, threads_for(self.n))
            for a in out:
                a.setflags(write=False)  # a copy: writing to it would change nothing
            self._view = (self.version, *out)
        return self._view[1:]

    def _of_trial(self, a: np.ndarray, trial: int) -> np.ndarray:
        return a if self.trials == 1 else a[self._slots(trial)]

    def positions(self, trial: int) -> np.ndarray:
        return self._of_trial(self._in_particle_order()[0], trial)

    def status(self, trial: int) -> np.ndarray:
        return self._of_trial(self._in_particle_order()[1], trial)

    def exit_time(self, trial: int) -> np.ndarray:
        return self._of_trial(self._in_particle_order()[2], trial)
