"""CUDA kernels (numba.cuda) of the minor loop: the CPU kernels' physics, one thread a chain.

The physics has one source: every scalar helper of the CPU kernels (locate, bilinear_vector, inside,
crossed_cap, slide, reflect, round_corner, first_wall_crossed, bounce_exact, minor_step ...) is
compiled a second time, from its Python source, as a CUDA device function. Each copy gets its
own globals, in which the names of the other helpers are bound to their device copies, so that
no device function ever calls a CPU-compiled one (the simulator would allow that, a GPU would
not, and a test under the simulator would then prove nothing). The helpers allocate nothing,
raise nothing and use only scalar maths, named tuples and array indexing, which CUDA has; only
``advance``, whose loop over chunks of particles is a CPU idea, is written again here as a
kernel with one thread per particle.

Importing this module imports numba.cuda; ``backend`` imports it only when a trial asks for
the cuda backend. With ``NUMBA_ENABLE_CUDASIM=1`` numba's CUDA simulator runs the same code
in plain Python, without a GPU.
"""

from __future__ import annotations

import types
from typing import Any

from numba import cuda

from swarmcli.core import kernels, kernels_region, kernels_walls
from swarmcli.core.tables import Caps, GridScalars, Region, Walls

ACTIVE = kernels.ACTIVE
THREADS_PER_BLOCK = 128

# The CPU helpers compiled again for the device, callees before callers (the order does not
# matter to numba, which resolves a device function's globals when it compiles the kernel,
# but it reads well), each with the module it comes from.
SHARED_HELPERS = {
    kernels_region: ("locate", "bilinear_vector", "bilinear2", "flow_at", "in_convex",
                     "inside_cell", "inside"),
    kernels_walls: ("crossed_cap", "slide", "segment_normal", "first_wall_crossed",
                    "round_corner", "_grid_normal", "reflect", "bounce_exact"),
    kernels: ("minor_step",),
}


@cuda.jit(device=True)
def _max2(a, b):
    return b if b > a else a  # Python's max(a, b): the first of equals, a against NaN


@cuda.jit(device=True)
def _min2(a, b):
    return b if b < a else a


def cpu_helpers() -> dict[str, Any]:
    """The CPU dispatchers of the shared helpers, by name."""
    return {name: getattr(module, name) for module, names in SHARED_HELPERS.items()
            for name in names}


def _device_copies() -> dict[str, Any]:
    """The shared helpers compiled from their Python source as device functions.

    The builtins max and min of two numbers are bound to device functions of their own:
    numba 0.68's CUDA target fails to type them (a signature mismatch in its overload).
    """
    namespace: dict[str, Any] = {}
    for module in SHARED_HELPERS:  # math, np, the status and cell codes of each
        namespace.update(vars(module))
    namespace.update(max=_max2, min=_min2)
    for name, dispatcher in cpu_helpers().items():
        f = dispatcher.py_func  # the source: CPU helpers have no Python entry point
        clone = types.FunctionType(f.__code__, namespace, f.__name__, f.__defaults__,
                                   f.__closure__)
        clone.__doc__ = f.__doc__
        namespace[name] = cuda.jit(device=True)(clone)
    return {name: namespace[name] for name in cpu_helpers()}


DEVICE = _device_copies()
minor_step = DEVICE["minor_step"]


@cuda.jit
def advance(pos, status, exit_time, drift, kicks, per_trial, counts, t0, dt, n_steps,
            friction, x0, y0, inv_h, nx, ny, flow,
            sdf, normal, cell_walls, wall_ptr, wall_ids, segments, seg_on_cap,
            cell_kind, cell_line, lines, cell_corner, corner_ptr, corner_pieces, pieces,
            cell_cap, cap_ends, cap_outward, cap_status):
    """Advance particle i (one thread each) by n_steps minor steps of dt from time t0.

    The particles of a batch of independent trials lie one trial after the other, per_trial
    each: particle i belongs to trial i // per_trial and drifts at drift[trial] (m/s), plus
    kicks[k, i] in step k where kicks is not empty (kernels.advance). The
    arguments after ``flow`` are the fields of the tables' named tuples (backend.DeviceTables
    .arguments), spelt out and gathered into the named tuples again here, where that costs
    nothing: plain arrays and scalars are the kernel arguments that numba's GPU target and its
    simulator prepare alike (the simulator passes a tuple argument on as it is, arrays and
    all). A particle that leaves moves its count in counts[trial] (int64, (trials, 1 + caps))
    from ACTIVE to its status, so that the host needs only that small table after each major
    step.
    """
    # numba types an @intrinsic's call as its typing function's, typing context first
    i: int = cuda.grid(1)  # type: ignore[call-arg]
    if i >= pos.shape[0] or status[i] != ACTIVE:
        return
    trial = i // per_trial
    vmx = drift[trial, 0]
    vmy = drift[trial, 1]
    grid = GridScalars(x0, y0, inv_h, nx, ny)
    walls = Walls(sdf, normal, cell_walls, wall_ptr, wall_ids, segments, seg_on_cap)
    region = Region(cell_kind, cell_line, lines, cell_corner, corner_ptr, corner_pieces, pieces)
    caps = Caps(cell_cap, cap_ends, cap_outward, cap_status)
    noisy = kicks.shape[0] > 0
    for k in range(n_steps):
        vx = vmx
        vy = vmy
        if noisy:
            vx += kicks[k, i, 0]
            vy += kicks[k, i, 1]
        minor_step(i, k, pos, status, exit_time, vx, vy, t0, dt, friction, grid, flow, walls,
                   region, caps)
        if status[i] != ACTIVE:
            cuda.atomic.add(counts, (trial, ACTIVE), -1)
            cuda.atomic.add(counts, (trial, status[i]), 1)
            return


def launch_advance(n: int, *args: Any) -> None:
    """Launch ``advance`` over n particles (args as it takes them, device arrays)."""
    if n == 0:
        return
    blocks = (n + THREADS_PER_BLOCK - 1) // THREADS_PER_BLOCK
    advance[blocks, THREADS_PER_BLOCK](*args)
