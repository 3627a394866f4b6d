"""Finite element solve of steady incompressible flow (Stokes or Navier-Stokes) in a network.

The vessel polygon is meshed with ``triangle`` (quality triangles, a maximum edge length) and
the flow solved with scikit-fem on Taylor-Hood elements (P2 velocity, P1 pressure): no slip on
the walls, a parabolic profile at the inlet whose centre-line speed is the inlet speed, and the
do-nothing condition (traction-free in the gradient form: zero pressure and no normal velocity
gradient) at every outlet. Navier-Stokes is solved by Newton's method from the Stokes solution,
with continuation in the Reynolds number when a full Newton step does not converge; or, given a
``Guess`` (the solution at a nearby Reynolds number, or the line through two of them), from that
guess: Newton converges to the same discrete solution (to NEWTON_TOL), in fewer steps and
without the Stokes solve, and falls back to the plain path should it fail. Each Newton run
factorises one Jacobian and solves its later steps by GMRES preconditioned with it (``_Linear``).
A Newton step's matrices come from arrays made once per mesh (``fem_forms``), and what every
solve on a mesh shares (mesh, bases, Stokes matrix, boundary dofs) is kept from one solve to the
next on the same mesh (``_setup``): a sweep solves one network at many inlet speeds.

The problem is solved without dimensions: lengths in mm, velocities in units of the inlet
speed, so Re = rho * U * (1 mm) / mu (``reynolds_number`` with L = LENGTH_SCALE_M). The result
is a ``FemSolution``, which evaluates the velocity anywhere on the mesh (``sample``) and
integrates the flux through every end cap.
"""

from __future__ import annotations

import hashlib
import math
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from swarmcli.core.network.vessels import Network
from swarmcli.errors import FlowFieldError, ParameterError

SOLVER_VERSION = "fem-2"  # change whenever a change of this module changes solutions
LENGTH_SCALE_M = 1e-3  # the mesh is in mm
MAX_TRIANGLES = 2_000_000
# Newton stops when its update is below NEWTON_TOL of the solution, or when the quadratic
# convergence it shows (update r_k after r_{k-1}: the next is about r_k^3 / r_{k-1}^2) puts the
# next update below NEWTON_TOL / 10: either way the solution is the discrete one to ~1e-12
NEWTON_TOL = 1e-10
NEWTON_MAX_STEPS = 12
LINEAR_TOL = 1e-10  # relative residual a Newton step's GMRES solve aims at (accepted: 100x)
GMRES_RESTART = 30  # GMRES iterations before a Newton step's system is factorised afresh
# a Newton step after an update larger than this (of the solution) factorises its Jacobian:
# the velocity it is linearised at has moved too far for the last LU to precondition it
REFACTOR_AFTER = 1e-2
# P2 with 10 elements across a 1 mm vessel (mesh size 0.1 mm): the outlet shares of tree5 are
# within 0.005 percentage points of those on a mesh twice as fine (bench/flow.py)
DEFAULT_MESH_SIZE_M = 1e-4
REFERENCE_WIDTH_M = 1e-3  # narrower vessels get proportionally smaller triangles
MIN_ELEMENTS_ACROSS = 4

Progress = Callable[[str], None]


def _quiet(_: str) -> None:
    pass


@dataclass(frozen=True)
class FemSolution:
    """A solved flow: the mesh (mm), P2 velocity dofs in m/s, fluxes through the caps."""

    points: np.ndarray  # (V, 2) mesh vertices, m
    triangles: np.ndarray  # (T, 3) int32
    cap_flux_m2_per_s: tuple[float, ...]  # outward flux through caps[0] (inlet), caps[1:]...
    model: str
    reynolds: float
    newton_steps: int
    _evaluate: Callable[[np.ndarray, np.ndarray], np.ndarray]  # (tind, ref coords) -> (K, 2)
    dofs: np.ndarray | None = None  # the solution without dimensions (u / inlet speed, p)
    mesh_digest: str = ""  # what identifies the mesh (and so the meaning of the dofs)
    re_mm: float = 0.0  # the Reynolds number of the problem without dimensions (1 mm scale)
    started_from: str = "stokes"  # what Newton started from: stokes, or the guess's source

    @property
    def inlet_flux_m2_per_s(self) -> float:
        """Flux into the network through the inlet (positive), per unit depth."""
        return -self.cap_flux_m2_per_s[0]

    def sample(self, tind: np.ndarray, ref: np.ndarray) -> np.ndarray:
        """Velocity (m/s) at points given by triangle index and reference coordinates (K, 2)."""
        return self._evaluate(tind, ref)


@dataclass(frozen=True)
class Guess:
    """Where a Navier-Stokes solve may start: a solution at another Reynolds number.

    ``dofs``: the dofs without dimensions of a solve on the mesh ``mesh_digest`` (exact); else
    ``velocity``: the velocity in units of its inlet speed at (K, 2) points in metres (a sampled
    field). ``re_mm`` is the Reynolds number it solves (``FemSolution.re_mm``). With
    ``previous`` (a solution at another Reynolds number), Newton starts on the line through the
    two (a secant predictor: about ten times nearer than the nearest solution alone).
    """

    source: str  # said in the progress lines, e.g. "0.01 m/s (in memory)"
    re_mm: float
    dofs: np.ndarray | None = None
    mesh_digest: str = ""
    velocity: Callable[[np.ndarray], np.ndarray] | None = None
    previous: Guess | None = None

    def describe(self) -> str:
        before = self.previous
        return self.source + (f", extrapolated from {before.source}" if before else "")


def mesh_network(network: Network, mesh_size_m: float) -> tuple[np.ndarray, np.ndarray]:
    """A quality triangle mesh of the vessel polygon (vertices in mm, triangles).

    mesh_size_m is the largest triangle edge in vessels of REFERENCE_WIDTH_M (1 mm) or wider;
    in a narrower vessel it shrinks in proportion to the width, so that every vessel gets as many
    elements across as a 1 mm vessel does (ten at the default 0.1 mm).
    """
    import triangle
    from shapely.geometry import Polygon
    from shapely.geometry.polygon import orient

    poly = orient(network.polygon, sign=1.0)
    widths = np.array([w for _, _, w in network.vessels]) / LENGTH_SCALE_M
    edge = edge_lengths(network, mesh_size_m) / LENGTH_SCALE_M
    areas = math.sqrt(3) / 4 * edge**2  # of an equilateral triangle of that edge
    expected = sum(w * _length(network, v) / LENGTH_SCALE_M**2 / a
                   for v, (w, a) in enumerate(zip(widths * LENGTH_SCALE_M, areas, strict=True)))
    if expected > MAX_TRIANGLES:
        raise ParameterError(
            f"mesh-size = {mesh_size_m * 1e3:g} mm gives about {expected:,.0f} triangles for "
            f"network {network.name!r}; allowed: at most {MAX_TRIANGLES:,} (use a coarser size)"
        )
    verts: list[np.ndarray] = []
    segs: list[np.ndarray] = []
    holes: list[tuple[float, float]] = []
    for ring in (poly.exterior, *poly.interiors):
        xy = _distinct_vertices(np.asarray(ring.coords)[:-1] / LENGTH_SCALE_M)
        n0 = sum(len(v) for v in verts)
        verts.append(xy)
        k = np.arange(len(xy))
        segs.append(np.column_stack([n0 + k, n0 + (k + 1) % len(xy)]))
    for ring in poly.interiors:
        pt = Polygon(ring).representative_point()
        holes.append((pt.x / LENGTH_SCALE_M, pt.y / LENGTH_SCALE_M))
    pslg = {"vertices": np.concatenate(verts), "segments": np.concatenate(segs)}
    if holes:
        pslg["holes"] = np.array(holes)
    # p: the polygon and its segments; q30: no angle below 30 degrees; a: the largest area
    mesh = triangle.triangulate(pslg, f"pq30a{areas.max():.10f}")
    if areas.min() < areas.max():  # refine where the vessels are narrower (r: refine, a: areas)
        centres = mesh["vertices"][mesh["triangles"]].mean(axis=1) * LENGTH_SCALE_M
        mesh["triangle_max_area"] = areas[_nearest_vessel(network, centres)][:, None]
        mesh = triangle.triangulate(mesh, "rpq30a")
    return (np.asarray(mesh["vertices"], dtype=np.float64),
            np.asarray(mesh["triangles"], dtype=np.int32))


# Ring vertices closer than this (mm) to the one before are one vertex to the mesher: the union
# of the strips of vessels that meet at an angle or change width gives such pairs, 1e-16 mm
# apart, and triangle crashes (a segmentation fault) on a polygon with (almost) repeated
# vertices. 1 nm: far below any mesh edge, so a polygon without such pairs meshes as before.
DISTINCT_VERTEX_MM = 1e-6


def _distinct_vertices(xy: np.ndarray) -> np.ndarray:
    """A closed ring's vertices (K, 2), mm, without those within DISTINCT_VERTEX_MM of the
    vertex kept before them (nor a last one that close to the first)."""
    keep = [0]
    for i in range(1, len(xy)):
        if np.hypot(*(xy[i] - xy[keep[-1]])) >= DISTINCT_VERTEX_MM:
            keep.append(i)
    if len(keep) > 1 and np.hypot(*(xy[keep[-1]] - xy[0])) < DISTINCT_VERTEX_MM:
        keep.pop()
    return xy[keep]


def edge_lengths(network: Network, mesh_size_m: float) -> np.ndarray:
    """The largest triangle edge (m) in each vessel; refuses fewer than 4 elements across."""
    if not (math.isfinite(mesh_size_m) and mesh_size_m > 0):
        raise ParameterError(f"mesh-size = {mesh_size_m!r} m; allowed: a number > 0")
    widths = np.array([w for _, _, w in network.vessels])
    edge = mesh_size_m * np.minimum(1.0, widths / REFERENCE_WIDTH_M)
    across = widths / edge
    if across.min() < MIN_ELEMENTS_ACROSS:
        v = int(across.argmin())
        allowed = widths[v] / MIN_ELEMENTS_ACROSS * max(1.0, REFERENCE_WIDTH_M / widths[v])
        raise ParameterError(
            f"mesh-size = {mesh_size_m * 1e3:g} mm leaves {across[v]:.2g} elements across the "
            f"{widths[v] * 1e3:g} mm vessel {network.vessels[v][0]}-{network.vessels[v][1]} of "
            f"network {network.name!r}; allowed: at most {allowed * 1e3:g} mm "
            f"({MIN_ELEMENTS_ACROSS} elements across)"
        )
    return edge


def _length(network: Network, v: int) -> float:
    a, b, _ = network.vessels[v]
    return float(np.hypot(*np.subtract(network.nodes[b], network.nodes[a])))


def _nearest_vessel(network: Network, pts: np.ndarray) -> np.ndarray:
    """Index of the vessel whose centre line is nearest to each point (K, 2), metres."""
    best = np.full(len(pts), np.inf)
    which = np.zeros(len(pts), dtype=np.int64)
    for v, (a, b, _) in enumerate(network.vessels):
        pa, pb = np.asarray(network.nodes[a]), np.asarray(network.nodes[b])
        e = pb - pa
        t = np.clip((pts - pa) @ e / (e @ e), 0.0, 1.0)
        d = np.hypot(*(pts - pa - t[:, None] * e).T)
        closer = d < best
        best[closer], which[closer] = d[closer], v
    return which


def _cap_facets(mesh, network: Network) -> list[np.ndarray]:
    """Boundary facets of the mesh on each cap (inlet first), by geometry."""
    bf = mesh.boundary_facets()
    ends = mesh.p[:, mesh.facets[:, bf]]  # (2, 2, F): coordinate, end, facet
    out = []
    for cap in network.caps:
        a = np.asarray(cap.a) / LENGTH_SCALE_M
        b = np.asarray(cap.b) / LENGTH_SCALE_M
        e = (b - a) / np.hypot(*(b - a))
        nrm = np.array([-e[1], e[0]])
        tol = 1e-9 * (1 + np.abs(a).max())
        dist = np.abs(np.einsum("i,ijk->jk", nrm, ends - a[:, None, None]))
        along = np.einsum("i,ijk->jk", e, ends - a[:, None, None])
        length = cap.width / LENGTH_SCALE_M
        on = ((dist < tol) & (along > -tol) & (along < length + tol)).all(axis=0)
        out.append(bf[on])
    return out


def _setup_key(digest: str, network: Network) -> tuple[str, str]:
    """What a ``_Setup`` is for: the mesh (its digest) and the caps (inlet and outlets)."""
    return digest, repr(network.caps)


class _Setup:
    """What every solve on one mesh of one network shares, whatever its inlet speed: the
    mesh, the Taylor-Hood bases, the Stokes matrix, the caps' facets, the fixed dofs and the
    inlet profile, and (made at the first Newton step) the convection form's and condensed
    Jacobian's arrays (``fem_forms``). A sweep's worker solves one network at many inlet
    speeds; each solve after the first starts here (``_setup``)."""

    def __init__(self, network: Network, pts: np.ndarray, tris: np.ndarray, digest: str,
                 progress: Progress) -> None:
        from scipy.sparse import bmat
        from skfem import Basis, ElementTriP1, ElementTriP2, ElementVector, MeshTri
        from skfem.models.general import divergence
        from skfem.models.poisson import vector_laplace

        self.key = _setup_key(digest, network)
        self.digest = digest
        self.mesh = mesh = MeshTri(pts.T.copy(), tris.T.copy())
        self.elem_u = ElementVector(ElementTriP2())
        self.basis_u = basis_u = Basis(mesh, self.elem_u, intorder=4)
        self.basis_p = basis_p = Basis(mesh, ElementTriP1(), intorder=4)
        self.n_u, self.n_p = n_u, n_p = basis_u.N, basis_p.N
        progress(f"assembling: {n_u + n_p:,} unknowns")
        lap = vector_laplace.assemble(basis_u)
        dv = divergence.assemble(basis_u, basis_p)
        self.stokes = bmat([[lap, -dv.T], [-dv, None]], "csr")

        self.caps = caps = _cap_facets(mesh, network)
        outlet_facets = np.concatenate(caps[1:]) if len(caps) > 1 else np.zeros(0, np.int64)
        dirichlet_facets = np.setdiff1d(mesh.boundary_facets(), outlet_facets)
        self.fixed = basis_u.get_dofs(dirichlet_facets).all()
        # the inlet profile, in units of the inlet speed, at the inlet's dof locations
        self.x_fixed = x_fixed = np.zeros(n_u + n_p)
        inlet_dofs = basis_u.get_dofs(caps[0])
        cap = network.caps[0]
        a = np.asarray(cap.a) / LENGTH_SCALE_M
        e = np.subtract(cap.b, cap.a) / cap.width
        half = cap.width / LENGTH_SCALE_M / 2
        inward = -np.asarray(cap.outward)
        for comp, name in enumerate(("u^1", "u^2")):
            dofs = inlet_dofs.nodal.get(name, np.zeros(0, np.int64))
            dofs = np.concatenate([dofs, inlet_dofs.facet.get(name, np.zeros(0, np.int64))])
            s = (basis_u.doflocs[:, dofs] - a[:, None]).T @ e - half
            x_fixed[dofs] = inward[comp] * np.clip(1 - (s / half) ** 2, 0.0, None)
        self._forms: tuple[Any, Any] | None = None

    def forms(self):
        """(Convection, CondensedJacobian) of this mesh, made the first time they are asked."""
        if self._forms is None:
            from swarmcli.core.flow.fem_forms import CondensedJacobian, Convection

            conv = Convection(self.basis_u)
            self._forms = conv, CondensedJacobian(conv, self.stokes, self.n_u, self.fixed)
        return self._forms


class _LastSetup(threading.local):
    """The last ``_Setup`` this thread made, kept where ``keep_setups`` asked for it (one per
    thread: a Dask worker may solve on several; a setup's arrays are only read, but one slot
    per thread keeps that plain)."""

    def __init__(self) -> None:
        self.setup: _Setup | None = None
        self.keep = False


_LAST_SETUP = _LastSetup()


def keep_setups(keep: bool = True) -> None:
    """Whether this thread keeps a solve's ``_Setup`` for its next solve on the same mesh (a
    sweep's flow worker: ``worker.solve_flow_job``); off by default, since the setup holds about
    150 MB on the default tree5 mesh and a process that solves one field (swarm steer) would
    only carry it."""
    _LAST_SETUP.keep = keep
    if not keep:
        _LAST_SETUP.setup = None


def forget_setup() -> None:
    """Drop this thread's kept ``_Setup`` (``field.forget_solutions``)."""
    _LAST_SETUP.setup = None


def _setup(network: Network, mesh_size_m: float, progress: Progress) -> _Setup:
    """The mesh of the network and what a solve on it shares with the solve before it on the
    same mesh (``_Setup``; made again when the mesh or the caps differ)."""
    progress("meshing")
    pts, tris = mesh_network(network, mesh_size_m)
    digest = hashlib.sha256(pts.tobytes() + tris.astype(np.int64).tobytes()).hexdigest()[:32]
    progress(f"meshed: {tris.shape[0]:,} triangles, {pts.shape[0]:,} vertices")
    last = _LAST_SETUP.setup
    if last is not None and last.key == _setup_key(digest, network):
        progress(f"assembling: {last.n_u + last.n_p:,} unknowns (as for the solve before)")
        return last
    _LAST_SETUP.setup = None  # the old one's arrays go before the new one's are made
    made = _Setup(network, pts, tris, digest, progress)
    if _LAST_SETUP.keep:
        _LAST_SETUP.setup = made
    return made


def solve_flow(network: Network, inlet_speed_m_per_s: float, model: str, mesh_size_m: float,
               viscosity_Pa_s: float, density_kg_m3: float,
               progress: Progress = _quiet, guess: Guess | None = None) -> FemSolution:
    """Solve the steady flow of the network at an inlet centre-line speed (m/s); Navier-Stokes
    from ``guess`` when one is given (see the module's text), else from Stokes."""
    from skfem import Basis, ElementTriP2, FacetBasis, Functional, condense
    from skfem.helpers import dot

    if model not in ("stokes", "navier-stokes"):
        raise FlowFieldError(f"FEM flow model {model!r}; allowed: stokes, navier-stokes")
    edge_lengths(network, mesh_size_m)  # a bad mesh size fails before any progress line
    st = _setup(network, mesh_size_m, progress)
    mesh, basis_u, n_u, n_p = st.mesh, st.basis_u, st.n_u, st.n_p
    digest, fixed, x_fixed = st.digest, st.fixed, st.x_fixed
    re_mm = reynolds_number(inlet_speed_m_per_s, viscosity_Pa_s, density_kg_m3, LENGTH_SCALE_M)
    reynolds = reynolds_number(inlet_speed_m_per_s, viscosity_Pa_s, density_kg_m3,
                               inlet_width_m(network))

    x, steps, started = None, 0, "stokes"
    newton = model == "navier-stokes" and re_mm > 0
    start = _start(guess, digest, basis_u, fixed, x_fixed, re_mm) if newton and guess else None
    if start is not None and guess is not None:
        progress(f"starting Newton from the solution at {guess.describe()}")
        try:
            x, steps = _newton(start[0], st, re_mm, reynolds, progress,
                               reached=guess.re_mm if start[1] else None)
            started = guess.describe()
        except FlowFieldError:
            progress("Newton did not converge from that solution: solving from Stokes")
    if x is None:
        progress("solving Stokes")
        # a copy: condense returns the x it is given, and the setup's is the next solve's too
        A, b, x, inner = condense(st.stokes, np.zeros(n_u + n_p), x=x_fixed.copy(), D=fixed)
        x[inner] = factorise(A.tocsc()).solve(b)
        if newton:
            x, more = _newton(x, st, re_mm, reynolds, progress)
            steps += more
    u = x[:n_u] * inlet_speed_m_per_s
    fluxes = []
    for facets in st.caps:
        fb = FacetBasis(mesh, st.elem_u, facets=facets, intorder=4)

        @Functional
        def normal_flux(w):
            return dot(w["u"], w.n)

        fluxes.append(float(normal_flux.assemble(fb, u=fb.interpolate(u))) * LENGTH_SCALE_M)
    scalar = Basis(mesh, ElementTriP2())
    comps = [np.zeros(scalar.N), np.zeros(scalar.N)]
    for comp in range(2):
        comps[comp][scalar.nodal_dofs[0]] = u[basis_u.nodal_dofs[comp]]
        comps[comp][scalar.facet_dofs[0]] = u[basis_u.facet_dofs[comp]]
    elem_dofs = scalar.element_dofs  # (6, T)
    p2 = ElementTriP2()

    def evaluate(tind: np.ndarray, ref: np.ndarray) -> np.ndarray:
        out = np.zeros((len(tind), 2))
        X = np.ascontiguousarray(ref.T)
        for i in range(elem_dofs.shape[0]):
            phi = p2.lbasis(X, i)[0]
            for comp in range(2):
                out[:, comp] += phi * comps[comp][elem_dofs[i, tind]]
        return out

    return FemSolution(mesh.p.T * LENGTH_SCALE_M, mesh.t.T.astype(np.int32), tuple(fluxes),
                       model, reynolds, steps, evaluate, x, digest, re_mm, started)


def _start(guess: Guess, digest: str, basis_u, fixed: np.ndarray, x_fixed: np.ndarray,
           re_mm: float) -> tuple[np.ndarray, bool] | None:
    """Newton's first iterate from a guess at Reynolds number ``re_mm``, and whether it is an
    exact solution (at ``guess.re_mm``): its dofs (on this mesh), or its velocity sampled at
    the velocity dofs, or the line through it and ``guess.previous`` at re_mm; the boundary
    values are this problem's in every case. The pressure needs no guess: the equations are
    linear in it, so Newton's first step sets it."""
    def dofs_of(g: Guess) -> tuple[np.ndarray, bool] | None:
        if g.dofs is not None and g.mesh_digest == digest and len(g.dofs) == len(x_fixed):
            return np.array(g.dofs, dtype=np.float64), True
        if g.velocity is None:
            return None
        x = np.zeros(len(x_fixed))
        # P2 dofs sit at the vertices and edge midpoints, one per component at each point
        at = [np.concatenate([basis_u.nodal_dofs[c], basis_u.facet_dofs[c]]) for c in (0, 1)]
        vel = np.asarray(g.velocity(basis_u.doflocs[:, at[0]].T * LENGTH_SCALE_M))
        x[at[0]], x[at[1]] = vel[:, 0], vel[:, 1]
        return x, False

    first = dofs_of(guess)
    if first is None:
        return None
    (x, exact), before = first, guess.previous
    other = dofs_of(before) if before is not None and before.re_mm != guess.re_mm else None
    if other is not None and before is not None:  # the secant through the two, at re_mm
        x = x + (x - other[0]) * ((re_mm - guess.re_mm) / (guess.re_mm - before.re_mm))
        exact = False
    x[fixed] = x_fixed[fixed]
    return x, exact


def reynolds_number(inlet_speed_m_per_s: float, viscosity_Pa_s: float, density_kg_m3: float,
                    length_m: float) -> float:
    """The Reynolds number Re = rho v L / mu: the one definition every part of swarm uses.

    rho: the fluid's density (kg/m^3, --fluid-density); v: the inlet's centre-line speed (m/s,
    --flow, the peak of the parabolic inlet profile); mu: the fluid's dynamic viscosity (Pa*s,
    --viscosity); L: the length scale (m). The Reynolds number a field reports (``swarm flow
    show``, a solve's info) takes L = the inlet vessel's width (``inlet_width_m``); the problem
    the solver solves without dimensions takes L = LENGTH_SCALE_M (1 mm, its mesh unit).
    """
    return density_kg_m3 * inlet_speed_m_per_s * length_m / viscosity_Pa_s


def solver_reynolds_number(inlet_speed_m_per_s: float, viscosity_Pa_s: float,
                           density_kg_m3: float) -> float:
    """The Reynolds number of the problem the solver solves without dimensions (L =
    LENGTH_SCALE_M, 1 mm): what continuation measures the distance between solutions by."""
    return reynolds_number(inlet_speed_m_per_s, viscosity_Pa_s, density_kg_m3, LENGTH_SCALE_M)


def inlet_width_m(network: Network) -> float:
    """The length scale of a network's reported Reynolds number: its inlet's width (m)."""
    return network.caps[0].width


class _Linear:
    """The linear solves of one Newton run (jac dx = rhs on the free dofs ``inner``, dx = 0 on
    the fixed ones): the first, and any after an update above REFACTOR_AFTER, is an LU
    factorisation (SuperLU, ``factorise``); the others are GMRES preconditioned with the last
    LU, whose Jacobian differs from theirs only through the velocity the convection is
    linearised at, so about ten iterations reach ``LINEAR_TOL``. Where they do not (residual
    above 100x that), the system is factorised afresh and its LU kept. An inexact step only
    slows Newton: the solution it converges to is the one the residual defines."""

    def __init__(self, inner: np.ndarray) -> None:
        self.inner = inner
        self.lu: Any = None  # scipy's SuperLU of the last factorised Jacobian

    def solve(self, A, rhs: np.ndarray, fresh: bool = False) -> np.ndarray:
        """dx, for A the condensed Jacobian (CSC); ``fresh``: factorise it rather than
        precondition with the last."""
        from scipy.sparse.linalg import LinearOperator, gmres

        b = rhs[self.inner]  # the condensed right-hand side (dx is 0 on the fixed dofs)
        y = None
        if self.lu is not None and not fresh:
            lu = self.lu
            M = LinearOperator(A.shape, matvec=lu.solve, dtype=float)
            y, _ = gmres(A, b, x0=lu.solve(b), M=M, rtol=LINEAR_TOL, atol=0.0,
                            restart=GMRES_RESTART, maxiter=1)
            off = float(np.linalg.norm(A @ y - b)) / max(float(np.linalg.norm(b)), 1e-300)
            if not off <= 100 * LINEAR_TOL:  # NaN too: factorised afresh
                y = None
        if y is None:
            try:
                self.lu = factorise(A)
            except FlowFieldError:  # a Jacobian at NaN: this Newton run has failed
                return np.full_like(rhs, np.nan)
            y = self.lu.solve(b)
        dx = np.zeros_like(rhs)
        dx[self.inner] = y
        return dx


def factorise(A):
    """SuperLU of a condensed Taylor-Hood system, in its default column ordering (COLAMD; the
    minimum-degree ordering of A + A^T fills less on the Stokes system but took a minute on
    some Jacobians)."""
    from scipy.sparse.linalg import splu

    try:
        return splu(A)
    except RuntimeError as e:  # "Factor is exactly singular"
        raise FlowFieldError(f"the finite element system cannot be solved: {e}") from None


def _newton(x, st: _Setup, reynolds, reported_re, progress, reached=0.0):
    """Newton's method for the steady Navier-Stokes equations from x: the Stokes solution, or
    the solution at the Reynolds number ``reached`` (None: a guess that solves none exactly),
    on the mesh and matrices of ``st``.

    Without dimensions (lengths in mm): -lap u + Re (u . grad) u + grad p = 0, div u = 0. When
    Newton does not converge at the full Reynolds number, it is reached by continuation (from
    ``reached``; from a guess that solves none, the failure is raised at once).
    """
    conv, jacobian = st.forms()
    stokes, n_u = st.stokes, st.n_u
    linear = _Linear(jacobian.inner)

    def newton_at(x, re):
        x, last = x.copy(), math.inf
        for k in range(1, NEWTON_MAX_STEPS + 1):
            data = conv.data(x[:n_u])  # the convection form linearised at the velocity now
            res = stokes @ x  # + Re (u . grad) u, which is half the linearised form at u = w
            res[:n_u] += 0.5 * re * (conv.matrix_of(data) @ x[:n_u])
            dx = linear.solve(jacobian.matrix(data, re), -res, fresh=last > REFACTOR_AFTER)
            x += dx
            rel = float(np.linalg.norm(dx[:n_u])) / max(float(np.linalg.norm(x[:n_u])), 1e-300)
            progress(f"Newton step {k} at Re = {re / reynolds * reported_re:.3g}: relative "
                     f"update {rel:.1e}")
            if not math.isfinite(rel) or rel > 1e3:
                return None, k
            if rel < NEWTON_TOL or (rel < last < 1e-2 and rel ** 3 / last ** 2 < NEWTON_TOL / 10):
                return x, k
            last = rel
        return None, NEWTON_MAX_STEPS

    steps, target = 0, reynolds
    while True:
        x_new, used = newton_at(x, target)
        steps += used
        if x_new is not None:
            x, reached = x_new, target
            if reached == reynolds:
                return x, steps
            target = reynolds
        elif reached is None or abs(target - reached) < reynolds / 64:
            reached = 0.0 if reached is None else reached
            raise FlowFieldError(
                f"the Navier-Stokes solve did not converge at Re = {reported_re:.3g} (reached "
                f"Re = {reached / reynolds * reported_re:.3g} after {steps} Newton steps); "
                "lower --flow, use a finer "
                "--mesh-size, or use --flow-model stokes"
            )
        else:
            target = (reached + target) / 2
