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

The copies round every product on its own, as the CPU does: NVVM fuses a multiply and an add
into one fused multiply-add (rounded once instead of twice) wherever it can, and numba gives
no way to turn that off (its ``-fma`` option is not passed through), so that near a wall or a
cap a chain's path, and then its status and outlet, could differ from the CPU's. Each copy is
compiled from its function's source with every ``a * b`` written ``mul_rn(a, b)``: on the
device a product of floats is libdevice's ``dmul_rn`` (PTX ``mul.rn.f64``, which is never
fused), of integers the plain product; in the simulator, and for the reader, it is ``a * b``.
The PTX of ``advance`` then has no ``fma.rn.f64`` but the ones inside libdevice's own
``hypot`` (which only the wall bounce's grid-normal fallback calls, and which may differ from
the C library's in the last bit); tests/core/kernels/test_kernels_cuda.py counts them where NVVM is
installed.

``advance`` is kept in numba's on-disk cache, as the CPU kernels are (``cache=True``; numba
keys it by signature and compute capability), tied to every kernel source (``stamp``).

Importing this module imports numba.cuda; ``backend`` imports it only when a trial asks for
the cuda backend. With ``NUMBA_ENABLE_CUDASIM=1`` numba's CUDA simulator runs the same code
in plain Python, without a GPU.
"""

from __future__ import annotations

import ast
import inspect
import textwrap
import types as pytypes
import warnings
from typing import Any

from numba import cuda, types
from numba.core.extending import overload

from swarmcli.core.kernels import minor_loop as kernels
from swarmcli.core.kernels import region as kernels_region
from swarmcli.core.kernels import walls as kernels_walls
from swarmcli.core.kernels.stamp import tie_caches
from swarmcli.core.kernels.tables import Caps, GridScalars, Region, Walls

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


def mul_rn(a, b):
    """a * b, rounded once: on the device never fused with an add into an FMA (see the
    module's docstring); a plain product in Python and in numba's simulator."""
    return a * b


@overload(mul_rn, target="cuda")
def _mul_rn_device(a, b):
    if isinstance(a, types.Integer) and isinstance(b, types.Integer):
        return lambda a, b: a * b  # index arithmetic stays integer
    from numba.cuda import libdevice

    return lambda a, b: libdevice.dmul_rn(float(a), float(b))


class _RoundEachProduct(ast.NodeTransformer):
    """``a * b`` -> ``mul_rn(a, b)``, ``x *= b`` -> ``x = mul_rn(x, b)``."""

    def visit_BinOp(self, node: ast.BinOp) -> ast.AST:
        self.generic_visit(node)
        if not isinstance(node.op, ast.Mult):
            return node
        return ast.copy_location(
            ast.Call(ast.Name("mul_rn", ast.Load()), [node.left, node.right], []), node)

    def visit_AugAssign(self, node: ast.AugAssign) -> ast.AST:
        self.generic_visit(node)
        if not isinstance(node.op, ast.Mult):
            return node
        load = ast.parse(ast.unparse(node.target), mode="eval").body
        product = ast.Call(ast.Name("mul_rn", ast.Load()), [load, node.value], [])
        return ast.copy_location(ast.Assign([node.target], product), node)


def rounded_copy(f: Any, namespace: dict[str, Any]) -> Any:
    """The Python function f compiled again from its source, with every product rounded on
    its own (_RoundEachProduct), its decorators dropped and its globals ``namespace``; line
    numbers as in f's file. Without the source (an install of compiled files only) f's own
    code with those globals, and a warning: NVVM may then fuse multiply-adds."""
    try:
        source = inspect.getsource(f)
    except (OSError, TypeError):
        warnings.warn(f"swarm: no Python source for {f.__qualname__}: its CUDA copy is "
                      "compiled from its bytecode, and the GPU may fuse multiply-adds that "
                      "the CPU rounds apart", RuntimeWarning, stacklevel=2)
        clone = pytypes.FunctionType(f.__code__, namespace, f.__name__, f.__defaults__,
                                   f.__closure__)
        clone.__doc__ = f.__doc__
        return clone
    tree = ast.parse(textwrap.dedent(source))
    ast.increment_lineno(tree, f.__code__.co_firstlineno - 1)
    (definition,) = tree.body
    if not isinstance(definition, ast.FunctionDef):
        raise TypeError(f"{f.__qualname__} is not a plain function")
    definition.decorator_list = []
    tree = ast.fix_missing_locations(_RoundEachProduct().visit(tree))
    scope: dict[str, Any] = {}
    exec(compile(tree, f.__code__.co_filename, "exec"), namespace, scope)  # noqa: S102
    clone = scope[f.__name__]
    clone.__doc__ = f.__doc__
    return clone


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
    namespace.update(max=_max2, min=_min2, mul_rn=mul_rn)
    for name, dispatcher in cpu_helpers().items():
        # the source: CPU helpers have no Python entry point
        namespace[name] = cuda.jit(device=True)(rounded_copy(dispatcher.py_func, namespace))
    return {name: namespace[name] for name in cpu_helpers()}


DEVICE = _device_copies()
minor_step = DEVICE["minor_step"]


@cuda.jit(cache=True)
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


# The kernel is kept in numba's on-disk cache like the CPU ones (compiled once per machine and
# GPU model); it is compiled from the helpers' sources, so its cache is tied to them all.
tie_caches(globals(), __name__)
