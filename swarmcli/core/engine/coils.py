"""Steering through the coils (``swarm steer --rig``): each major step's command as currents,
and the magnetic drift those currents make where each chain is.

A ``CoilDrive`` belongs to one trial's network and parameters. Each major step it turns the
command (the field ``field_T`` along the field's direction, and the 2-D pulling gradient)
into currents at the target point (the workspace centre, or the swarm's centroid as a
closed-loop system would) by bounded least squares (``field.actuation.Allocator``, each
current within +-``max_current_A``); the coils follow with a first-order lag of
``coil_tau_s`` (the step is driven by the mean current over it). From those currents it
tabulates, on a grid of 0.2 mm over the network's plane, the field B and gradient G the coils
realise (two matrix products with per-ampere tables made once per trial) and the drift of a
chain there (design.md 9):

    F = V M(|B|) rho (b . grad) B,    b = B / |B|,

with the model's V and rho (``Params.derived``) and its magnetization law M at the local |B|.
In the plane, (Fx, Fy) moves the chain against its drag (a rod's along and across its axis,
which lies along the local field's in-plane direction). The out-of-plane part Fz matters only
with floor friction (``--floor-friction``): the chain presses on the floor with its
submerged weight minus Fz (Fz < 0 presses it down, Fz above the weight lifts it off), and an
in-plane force below floor friction times that pressure moves nothing, a larger one is
reduced by it. Without floor friction Fz is ignored. The minor loop reads the drift
bilinearly per chain (``kernels.rig_loop``).

Where the field's direction comes from: ``--field-angle`` if given, else the commanded
gradient's direction (the paper's B along the gradient), else (no gradient yet) +x, and
afterwards the last one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import shapely

from swarmcli.core.field.actuation import Allocation, Allocator
from swarmcli.core.field.rig import CoilRig
from swarmcli.core.field.steering import (
    TABLE_SPACING_M,
    Placement,
    PlaneTables,
    first_order_lag,
    pull_of,
    request_for,
)
from swarmcli.core.kernels.rig_loop import DriftTable, node_drift
from swarmcli.core.model.params import (
    GRAVITY_M_S2,
    Params,
    magnetization_eq5,
    saturating_magnetization,
)
from swarmcli.errors import ParameterError

TARGETS = ("centre", "swarm")
MAX_CURRENT_LIMIT_A = 1000.0  # beyond this an amplifier limit is a typing error
MAX_TAU_S = 60.0
# |B| of the magnetization table node_drift reads for every law (0.01 mT apart, up to 200 mT;
# linear between: eq. 5 within 1e-5 of M above 0.1 mT), and of a saturating law's own table
# (0.1 mT apart: each value is a Python call; the laws are smooth, linear at small |B|)
LAW_TABLE_T = np.linspace(0.0, 0.2, 20001)
SATURATING_TABLE_T = np.linspace(0.0, 0.2, 2001)


@dataclass(frozen=True)
class RigOptions:
    """How a trial steers through its rig's coils (``swarm steer --rig``)."""

    max_current_A: float = 10.0  # each coil's amplifier limit, +-
    coil_tau_s: float = 0.0  # the coils' first-order lag; 0: none
    target: str = "centre"  # where the request is met: the workspace centre, or the swarm's
    allow_extrapolation: bool = False  # a multipole model beyond its calibrated box

    def __post_init__(self) -> None:
        a = self.max_current_A
        if isinstance(a, bool) or not isinstance(a, int | float) or not (
                math.isfinite(a) and 0.0 < a <= MAX_CURRENT_LIMIT_A):
            raise ParameterError(f"--max-current {a!r} A; allowed: 0 < A <= "
                                 f"{MAX_CURRENT_LIMIT_A:g}")
        t = self.coil_tau_s
        if isinstance(t, bool) or not isinstance(t, int | float) or not (
                math.isfinite(t) and 0.0 <= t <= MAX_TAU_S):
            raise ParameterError(f"--coil-tau {t!r} s; allowed: 0 <= S <= {MAX_TAU_S:g} "
                                 "(0: no lag)")
        if self.target not in TARGETS:
            raise ParameterError(f"--rig-target {self.target!r}; allowed: "
                                 f"{', '.join(TARGETS)}")


@dataclass(frozen=True)
class CoilStep:
    """What one major step asked of the coils and what they gave."""

    currents_A: np.ndarray  # (k,) the mean over the step, which drove it
    commanded_A: np.ndarray  # (k,) what the allocation asked (the lag's target)
    saturated: tuple[int, ...]  # coils whose commanded current is at the limit
    feasible: bool  # the request was met at the target point


class CoilDrive:
    """One trial's steering through the coils of ``rig`` (see the module)."""

    def __init__(self, rig: CoilRig, options: RigOptions, params: Params, polygon,
                 network: str = "the network"):
        """``polygon``: the network's lumen (shapely), in network m."""
        bounds_m = polygon.bounds
        if params.chain_table:
            raise ParameterError("--chain-table with --rig: the chain length would vary with "
                                 "the local field; allowed: a fixed --chain-length")
        self.rig, self.options, self.params = rig, options, params
        self.placement = Placement.centred(rig, bounds_m)
        corner = self.placement.outside(rig, bounds_m)
        if corner is not None and not (rig.extrapolates and options.allow_extrapolation):
            ws = rig.workspace * 1e3
            box = " x ".join(f"{lo:g}..{hi:g}" for lo, hi in ws)
            hint = (" (or --allow-extrapolation: this multipole model extrapolates)"
                    if rig.extrapolates else " (a field map does not extrapolate)")
            raise ParameterError(
                f"--rig {rig.name}: {network} ({(bounds_m[2] - bounds_m[0]) * 1e3:g} x "
                f"{(bounds_m[3] - bounds_m[1]) * 1e3:g} mm, centred on the workspace) leaves "
                f"the calibrated volume {box} mm at ({corner[0] * 1e3:g}, "
                f"{corner[1] * 1e3:g}) mm; allowed: a network within it{hint}")
        # the table's nodes a chain can read: those of the cells that reach into the lumen
        x0, y0, nx, ny = PlaneTables.grid(bounds_m)
        h = TABLE_SPACING_M
        gx, gy = np.meshgrid(x0 + h * np.arange(nx), y0 + h * np.arange(ny))
        keep = shapely.contains_xy(polygon.buffer(1.5 * h), gx, gy)
        self.tables = PlaneTables.over(rig, self.placement, bounds_m, keep=keep)
        self._drift = np.zeros(nx * ny * 2)  # the table's nodes; those not kept stay zero
        self._magnetization = _magnetization_law(params)
        self._law = self._magnetization(LAW_TABLE_T)  # node_drift's M(|B|), 0.01 mT apart
        d = params.derived
        self._per_m = d.volume_m3 * params.particle_density_kg_m3  # F / (M pull), kg
        self._weight = ((params.particle_density_kg_m3 - params.fluid_density_kg_m3)
                        * GRAVITY_M_S2 * d.volume_m3)
        self.k = len(rig.coils)
        self._centre = np.asarray(rig.centre, dtype=np.float64)
        # node_drift's arguments after the tables and currents, up to its output
        self._constants = (float(LAW_TABLE_T[1]), self._law, self._per_m, self._weight,
                           float(params.floor_friction), d.drag_coefficient_N_s_per_m,
                           d.drag_across_N_s_per_m, params.mobility == "rod")
        self._allocated: tuple[bytes, Allocation, tuple[int, ...]] | None = None
        self._allocator: Allocator | None = None
        self._table: tuple[bytes, DriftTable] | None = None
        self.reset()

    def reset(self) -> None:
        """A new trial: the coils start at zero current (what was solved and tabulated for
        a command is kept: the same command gives the same currents and table)."""
        self._current = np.zeros(self.k)  # at the end of the last step: where the lag starts
        self._direction = (1.0, 0.0)
        self.last: CoilStep | None = None
        self.steps = 0  # major steps this trial
        self.saturated_steps = 0  # ... whose request drove a coil to the limit
        self.short_steps = 0  # ... whose request was not met at the target point
        self.peak_A = np.zeros(self.k)  # the largest |current| of each coil this trial

    def summary(self) -> dict:
        """This trial's use of the coils, for the outcome's report."""
        return {"coils": list(self.rig.coils), "steps": self.steps,
                "saturated_steps": self.saturated_steps, "short_steps": self.short_steps,
                "peak_current_A": [float(c) for c in self.peak_A],
                "max_current_A": self.options.max_current_A}

    # -- one major step ---------------------------------------------------------------------

    def step(self, gradient_T_per_m: tuple[float, float],
             centroid_m: tuple[float, float] | None) -> DriftTable:
        """The drift table of the coming major step under the (clipped) command;
        ``centroid_m``: the swarm's centroid (network m), for the target ``swarm``."""
        p = self.params
        gx, gy = gradient_T_per_m
        if p.field_angle_deg is not None:
            a = math.radians(p.field_angle_deg)
            self._direction = (math.cos(a), math.sin(a))
        elif gx != 0.0 or gy != 0.0:
            size = math.hypot(gx, gy)
            self._direction = (gx / size, gy / size)
        if self.options.target == "swarm" and centroid_m is not None:
            point = self.placement.to_rig(np.array([centroid_m]))[0]
        else:
            point = self._centre
        field, five = request_for(p.field_T, (gx, gy), self._direction)
        key = point.tobytes() + field.tobytes() + five.tobytes()
        if self._allocated is None or self._allocated[0] != key:  # a held command: solved once
            if self._allocator is None or self._allocator.point.tobytes() != key[:24]:
                self._allocator = Allocator(self.rig, point)  # the centre's: kept
            alloc = self._allocator.solve(field, five, self.options.max_current_A)
            self._allocated = (key, alloc, tuple(alloc.saturated))
        alloc = self._allocated[1]
        mean, end = first_order_lag(self._current, alloc.currents_A, p.major_period_s,
                                    self.options.coil_tau_s)
        self._current = end
        self.last = CoilStep(mean, alloc.currents_A, self._allocated[2], alloc.feasible)
        self.steps += 1
        self.saturated_steps += bool(self.last.saturated)
        self.short_steps += not alloc.feasible
        np.maximum(self.peak_A, np.abs(mean), out=self.peak_A)
        if self._table is None or self._table[0] != mean.tobytes():
            self._table = (mean.tobytes(), self.drift_table(mean))
        return self._table[1]

    def drift_table(self, currents_A: np.ndarray) -> DriftTable:
        """The magnetic drift (m/s) at the plane table's nodes under the currents."""
        t = self.tables
        drift = self._drift.copy()
        node_drift(t.b, t.g, t.b0, t.g0, np.ascontiguousarray(currents_A, dtype=np.float64),
                   t.nodes, *self._constants, drift)
        drift.flags.writeable = False  # as kernels.region.readonly: one signature
        return DriftTable(t.x0, t.y0, 1.0 / t.h, t.nx, t.ny, drift)

    def drift_of(self, field_T: np.ndarray, gradient_T_per_m: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray]:
        """The drift (m/s, x and y) of a chain in the field (n, 3) with its gradient
        (n, 3, 3): the force of the module's docstring against the drag, M(|B|) exact (the
        reference of ``kernels.rig_loop.node_drift``, which reads M from a fine table)."""
        p, d = self.params, self.params.derived
        size, pull = pull_of(field_T, gradient_T_per_m)
        force = (self._per_m * self._magnetization(size))[:, None] * pull  # N, (n, 3)
        fx, fy = force[:, 0], force[:, 1]
        if p.floor_friction > 0.0:
            resist = p.floor_friction * np.maximum(self._weight - force[:, 2], 0.0)
            inplane = np.hypot(fx, fy)
            keep = np.divide(inplane - resist, inplane, out=np.zeros_like(inplane),
                             where=inplane > resist)
            fx, fy = fx * keep, fy * keep
        if p.mobility != "rod":
            return fx / d.drag_coefficient_N_s_per_m, fy / d.drag_coefficient_N_s_per_m
        bxy = np.hypot(field_T[:, 0], field_T[:, 1])
        tx = np.divide(field_T[:, 0], bxy, out=np.ones_like(bxy), where=bxy > 0)
        ty = np.divide(field_T[:, 1], bxy, out=np.zeros_like(bxy), where=bxy > 0)
        along = fx * tx + fy * ty
        px, py = along * tx, along * ty
        return (px / d.drag_coefficient_N_s_per_m + (fx - px) / d.drag_across_N_s_per_m,
                py / d.drag_coefficient_N_s_per_m + (fy - py) / d.drag_across_N_s_per_m)

    def field_at(self, xy_m: tuple[float, float]) -> np.ndarray:
        """The field (3,) in T that the last step's currents make at a network point."""
        currents = self._current if self.last is None else self.last.currents_A
        b, _ = self.rig.field(self.placement.to_rig(np.array([xy_m])), currents)
        return b[0]


def _magnetization(law: str, saturation: float):
    table = np.array([0.0, *(saturating_magnetization(law, float(b), saturation)
                             for b in SATURATING_TABLE_T[1:])])

    def m(size_T: np.ndarray) -> np.ndarray:
        return np.interp(size_T, SATURATING_TABLE_T, table)

    return m


def _magnetization_law(p: Params):
    """M_m (A m^2/kg) as a function of |B| (T, an array): the override, eq. 5, or a
    saturating law (tabulated on LAW_TABLE_T, linear between, its last value beyond)."""
    if p.magnetization_A_m2_per_kg is not None:
        fixed = p.magnetization_A_m2_per_kg
        return lambda size_T: np.full_like(size_T, fixed)
    if p.magnetization_law == "eq5":
        return magnetization_eq5
    return _magnetization(p.magnetization_law, p.saturation_A_m2_per_kg)
