"""Quasi-static drained mechanics of the skeleton: P2 plane strain, Newton over the points.

Weak form (tension positive on the finite-element side, the laws are compression positive:
sigma_fe = -sigma_law, eps_fe = -eps_law, and the tangent is unchanged by the double sign):

    int sigma'_fe : eps(v) = int_foundation p div v + int rho g . v - int_water p_w n . v

with Terzaghi's effective stress sigma = sigma' - p I, the pore pressure p = gamma_w (h - y)
from the seepage (:mod:`suffusion.dike.seepage`) in the saturated foundation, the dike body
dry (p = 0, moist unit weight), the foundation saturated (gamma_sat), and the water
standing on the upstream ground and slope (and on the downstream ground, tail water) as a
pressure p_w = gamma_w (level - y) normal to the surface. Plane strain: eps_zz = eps_xz =
eps_yz = 0, the laws carry sigma_zz. Small strain. Boundary conditions: the base fixed, the far
vertical sides on rollers.

Each Newton iteration integrates every Gauss point from the state at the start of the
increment with the total strain increment of the iterate (no path dependence inside an
increment), assembles the internal force and the consistent tangent
K = int B^T D B (D the points' d sigma / d eps, non-symmetric for a non-associated law) and
solves with SuperLU. A backtracking line search on the residual norm (Armijo, halving) guards
each update; an increment that does not converge in ``max_iterations``, whose points fail,
or whose Newton iterations stall (the best residual norm of the last ``stall_iterations``
iterations not below half the best before them: the sliding planes of the contact-plane model
switch between loading and unloading from one iterate to the next and the iterates cycle) is
cut in half (an attempt at the smallest fraction is never abandoned on a stall: it has all
``max_iterations``) (:meth:`Mechanics.advance`) down to ``min_step_fraction``; below it the
increment has no equilibrium found, which the time loop reports as diffuse failure.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import splu
from skfem import (
    Basis,
    BilinearForm,
    ElementTriP2,
    ElementVector,
    FacetBasis,
    LinearForm,
    MeshTri,
)
from skfem.helpers import div, dot, sym_grad

from .geometry import DikeMesh
from .laws import state_stress
from .seepage import GAMMA_W_KN_M3

__all__ = ["Mechanics", "NewtonSettings", "StepInfo"]


@BilinearForm
def _stiffness(u, v, w):
    return np.einsum("ijkl...,kl...,ij...->...", w["D"], sym_grad(u), sym_grad(v))


@LinearForm
def _internal(v, w):
    return np.einsum("ij...,ij...->...", w["S"], sym_grad(v))


@LinearForm
def _weight(v, w):
    return -w["gamma"] * v[1]


@LinearForm
def _pore(v, w):
    return w["p"] * div(v)


@LinearForm
def _water(v, w):
    pw = GAMMA_W_KN_M3 * np.maximum(w["level"] - w.x[1], 0.0)
    return -pw * dot(w.n, v)


def factorize(A):
    """SuperLU of a sparse matrix, minimum-degree ordering on A^T + A (the P2 matrices are
    structurally symmetric: 2-3 times fewer fill-ins than the default COLAMD, as measured)."""
    return splu(A.tocsc(), permc_spec="MMD_AT_PLUS_A")


@dataclass(frozen=True)
class NewtonSettings:
    """Numerics of the mechanics (data, with their defaults; visible in events.json)."""

    tolerance: float = 1e-8  # on |R_free| / |gravity load|
    max_iterations: int = 25
    min_step_fraction: float = 1.0 / 64.0
    line_search_min: float = 1.0 / 16.0
    #: an attempt is abandoned (and the increment cut back) when the best residual of its
    #: last ``stall_iterations`` iterations is not below half the best before them
    stall_iterations: int = 10


@dataclass
class StepInfo:
    """Convergence of one increment: Newton iterations and residual norms of each
    accepted sub-increment, the number of cut-backs, and timings (s)."""

    converged: bool = True
    iterations: list = field(default_factory=list)
    residuals: list = field(default_factory=list)  # relative norms, per sub-increment
    cutbacks: int = 0
    #: Newton iterations spent in attempts that were abandoned (cut back)
    iterations_abandoned: int = 0
    done: float = 1.0  # fraction of the increment reached (< 1 if it failed)
    t_material: float = 0.0
    t_assembly: float = 0.0
    t_solve: float = 0.0


def _stalled(hist: list, window: int) -> bool:
    """True if the best of the last ``window`` residual norms of ``hist`` (the first the
    start of the attempt) is not below half the best before them: the iterates cycle
    instead of converging, and more iterations only cost material integrations."""
    if window <= 0 or len(hist) <= window + 1:
        return False
    return min(hist[-window:]) > 0.5 * min(hist[:-window])


class Mechanics:
    """The displacement problem on a :class:`~suffusion.dike.geometry.DikeMesh`.

    Parameters
    ----------
    dmesh : DikeMesh
    laws : sequence of 3 laws, by region (dike, cover, sand)
    gamma_kN_m3 : sequence of 3 unit weights, by region (moist for the dike, saturated for
        the foundation layers)
    """

    def __init__(self, dmesh: DikeMesh, laws, gamma_kN_m3, settings: NewtonSettings | None = None):
        self.dmesh = dmesh
        self.settings = settings or NewtonSettings()
        g = dmesh.geometry
        self.mesh = MeshTri(dmesh.p, dmesh.t)
        self.basis = Basis(self.mesh, ElementVector(ElementTriP2()), intorder=2)
        self.nel, self.nq = self.basis.dx.shape
        self.npts = self.nel * self.nq
        self.laws = list(laws)
        self.region_pts = np.repeat(dmesh.region, self.nq)
        self.groups = [np.flatnonzero(self.region_pts == r) for r in range(len(self.laws))]
        self.weights = self.basis.dx.reshape(-1)  # area of each point (m2 per metre)
        self.xy_pts = self.basis.global_coordinates().value.reshape(2, -1)
        tol = 1e-9
        xmin, xmax = dmesh.p[0].min(), dmesh.p[0].max()
        ymin = dmesh.p[1].min()
        base = self.basis.get_dofs(lambda x: np.abs(x[1] - ymin) < tol).all()
        sides = self.basis.get_dofs(
            lambda x: (np.abs(x[0] - xmin) < tol) | (np.abs(x[0] - xmax) < tol)
        ).all("u^1")
        self.fixed = np.unique(np.concatenate([base, sides]))
        self.free = np.setdiff1d(np.arange(self.basis.N), self.fixed)
        self._gamma_regions = np.asarray(gamma_kN_m3, float)
        gam = self._gamma_regions[dmesh.region]
        self.f_weight_region = [
            _weight.assemble(self.basis, gamma=np.where(dmesh.region == r, gam, 0.0)[:, None])
            for r in range(len(self.laws))
        ]
        self.foundation = np.flatnonzero(dmesh.region > 0)
        self._water_bases = self._water_facets() if g is not None else None
        self.scale = float(np.linalg.norm(sum(self.f_weight_region)[self.free]))
        self.states = None
        self._prepare_operators()

    # ------------------------------------------------------------------ loads
    def _water_facets(self):
        g = self.dmesh.geometry
        m = self.mesh
        bf = m.boundary_facets()
        mid = m.p[:, m.facets[:, bf]].mean(axis=1)
        tol = 1e-9
        ground = np.abs(mid[1]) < tol
        xl = g.x_toe_upstream + g.slope_upstream * mid[1]
        xr = g.x_toe_downstream - g.slope_downstream * mid[1]
        on_dike = (mid[1] > tol) & (mid[1] < g.height_m - tol)
        up = bf[(ground & (mid[0] < g.x_toe_upstream)) | (on_dike & (np.abs(mid[0] - xl) < 1e-6))]
        dn = bf[(ground & (mid[0] > g.x_toe_downstream)) | (on_dike & (np.abs(mid[0] - xr) < 1e-6))]
        e = self.basis.elem
        return (FacetBasis(m, e, facets=up, intorder=4), FacetBasis(m, e, facets=dn, intorder=4))

    def water_load(self, level_up: float, level_down: float) -> np.ndarray:
        """Nodal forces of the water standing upstream and downstream (kN per metre)."""
        if self._water_bases is None:
            return np.zeros(self.basis.N)
        bu, bd = self._water_bases
        return _water.assemble(bu, level=level_up) + _water.assemble(bd, level=level_down)

    def pore_load(self, p_found: np.ndarray) -> np.ndarray:
        """Nodal forces int p div v of the pore pressure p (kPa) at the foundation points."""
        p = np.zeros((self.nel, self.nq))
        p[self.foundation] = p_found
        return _pore.assemble(self.basis, p=p)

    def external_load(self, p_found, level_up, level_down, dike_factor=1.0) -> np.ndarray:
        """Gravity (the dike's weight times `dike_factor`), pore pressure and water."""
        fw = self.f_weight_region
        return (
            fw[1]
            + fw[2]
            + dike_factor * fw[0]
            + self.pore_load(p_found)
            + self.water_load(level_up, level_down)
        )

    # ------------------------------------------------------------------ points
    def _prepare_operators(self):
        """B (nel, nq, 3, 12), Voigt (xx, yy, 2 xy), of the 12 basis functions of each element,
        and the COO pattern of the element matrices: the element loops as array products."""
        b = self.basis
        nb = b.Nbfun
        B = np.zeros((self.nel, self.nq, 3, nb))
        for i in range(nb):
            gr = b.basis[i][0].grad  # (2, 2, nel, nq): d phi_c / d x_d
            B[:, :, 0, i] = gr[0, 0]
            B[:, :, 1, i] = gr[1, 1]
            B[:, :, 2, i] = gr[0, 1] + gr[1, 0]
        self._B = B
        self._W = b.dx
        dofs = b.element_dofs.T  # (nel, 12)
        self._edofs = dofs
        self._rows = np.broadcast_to(dofs[:, :, None], (self.nel, nb, nb)).reshape(-1)
        self._cols = np.broadcast_to(dofs[:, None, :], (self.nel, nb, nb)).reshape(-1)

    def strain(self, u: np.ndarray) -> np.ndarray:
        """Strain at the points (npts, 3, 3), compression positive (plane strain)."""
        ev = np.einsum("eqai,ei->eqa", self._B, u[self._edofs]).reshape(-1, 3)
        eps = np.zeros((self.npts, 3, 3))
        eps[:, 0, 0] = -ev[:, 0]
        eps[:, 1, 1] = -ev[:, 1]
        eps[:, 0, 1] = eps[:, 1, 0] = -0.5 * ev[:, 2]
        return eps

    def integrate(self, states, deps, dfe):
        """Integrate every group from `states` with `deps`; dfe (npts,) eroded fraction."""
        ups = []
        for law, idx, st in zip(self.laws, self.groups, states, strict=True):
            ups.append(law.integrate(st, deps[idx], dfe[idx]))
        return ups

    def gather(self, ups, attr: str, shape) -> np.ndarray:
        out = np.zeros((self.npts, *shape))
        for idx, up in zip(self.groups, ups, strict=True):
            out[idx] = getattr(up, attr)
        return out

    def stress(self, states=None) -> np.ndarray:
        states = states or self.states
        out = np.zeros((self.npts, 3, 3))
        for idx, st in zip(self.groups, states, strict=True):
            out[idx] = state_stress(st)
        return out

    def point_field(self, name: str, states=None) -> np.ndarray:
        states = states or self.states
        out = np.zeros(self.npts)
        for idx, st in zip(self.groups, states, strict=True):
            out[idx] = getattr(st, name)
        return out

    def internal_force(self, stress_law: np.ndarray) -> np.ndarray:
        """int sigma_fe : eps(v) for the law's stresses (npts, 3, 3), compression positive."""
        sv = -np.stack([stress_law[:, 0, 0], stress_law[:, 1, 1], stress_law[:, 0, 1]], axis=1)
        fe = np.einsum("eq,eqai,eqa->ei", self._W, self._B, sv.reshape(self.nel, self.nq, 3))
        return np.bincount(self._edofs.reshape(-1), fe.reshape(-1), minlength=self.basis.N)

    def tangent_matrix(self, tangent: np.ndarray):
        """K = int B^T D B for the points' tangents (npts, 3, 3, 3, 3) (CSR)."""
        T = tangent[:, :2, :2, :2, :2]
        rows = (T[:, 0, 0], T[:, 1, 1], 0.5 * (T[:, 0, 1] + T[:, 1, 0]))  # (npts, 2, 2) each
        Dv = np.empty((self.npts, 3, 3))
        for a, r in enumerate(rows):
            Dv[:, a, 0] = r[:, 0, 0]
            Dv[:, a, 1] = r[:, 1, 1]
            Dv[:, a, 2] = 0.5 * (r[:, 0, 1] + r[:, 1, 0])
        Dv = Dv.reshape(self.nel, self.nq, 3, 3) * self._W[:, :, None, None]
        Ke = np.einsum("eqai,eqab,eqbj->eij", self._B, Dv, self._B, optimize=True)
        n = self.basis.N
        return sp.coo_matrix((Ke.reshape(-1), (self._rows, self._cols)), shape=(n, n)).tocsr()

    def tangent_matrix_skfem(self, tangent: np.ndarray):
        """The same matrix assembled by scikit-fem's BilinearForm (a cross-check; slower)."""
        D = tangent[:, :2, :2, :2, :2].reshape(self.nel, self.nq, 2, 2, 2, 2)
        return _stiffness.assemble(self.basis, D=D.transpose(2, 3, 4, 5, 0, 1)).tocsr()

    def residual(self, states, du, f_ext, dfe):
        """(R, updates): R = f_int - f_ext for the displacement increment du."""
        ups = self.integrate(states, self.strain(du), dfe)
        return self.internal_force(self.gather(ups, "stress_kPa", (3, 3))) - f_ext, ups

    # ------------------------------------------------------------------ Newton
    def newton(self, states, f_ext, dfe, info: StepInfo, du0=None, stall: bool = True):
        """Solve R(du) = 0 from `states`; returns (converged, du, updates, residual history).
        ``stall``: abandon the attempt when its iterations stall (:func:`_stalled`); off for
        the last attempt before the cut-back floor, which has all ``max_iterations``."""
        s = self.settings
        free = self.free
        du = np.zeros(self.basis.N) if du0 is None else du0.copy()
        t0 = time.perf_counter()
        R, ups = self.residual(states, du, f_ext, dfe)
        info.t_material += time.perf_counter() - t0
        hist = [float(np.linalg.norm(R[free])) / self.scale]
        for _ in range(s.max_iterations):
            if hist[-1] <= s.tolerance:
                return True, du, ups, hist
            if any(np.any(up.status == "failed") for up in ups):
                return False, du, ups, hist
            t0 = time.perf_counter()
            K = self.tangent_matrix(self.gather(ups, "tangent_kPa", (3, 3, 3, 3)))
            t1 = time.perf_counter()
            info.t_assembly += t1 - t0
            try:
                delta = factorize(K[free][:, free]).solve(-R[free])
            except RuntimeError:  # singular tangent
                return False, du, ups, hist
            info.t_solve += time.perf_counter() - t1
            if not np.all(np.isfinite(delta)):
                return False, du, ups, hist
            alpha = 1.0
            while True:
                trial = du.copy()
                trial[free] += alpha * delta
                t0 = time.perf_counter()
                R1, ups1 = self.residual(states, trial, f_ext, dfe)
                info.t_material += time.perf_counter() - t0
                n1 = float(np.linalg.norm(R1[free])) / self.scale
                if any(np.any(up.status == "failed") for up in ups1):
                    n1 = np.inf  # an iterate some points cannot carry: shorten it
                if n1 <= (1.0 - 1e-4 * alpha) * hist[-1] or alpha <= s.line_search_min:
                    break
                alpha *= 0.5
            du, R, ups = trial, R1, ups1
            hist.append(n1)
            if stall and _stalled(hist, s.stall_iterations):
                return False, du, ups, hist
        return hist[-1] <= s.tolerance, du, ups, hist

    def advance(self, u, f_start, f_end, dfe_total, info: StepInfo | None = None):
        """Move from the current states (in equilibrium with f_start) to f_end and the rise
        dfe_total of the eroded fraction (npts,), loads and erosion linear in a sub-step
        fraction, halving it on failure. Returns (u, info); on failure the states are those
        of the last accepted sub-increment and info.converged is False."""
        info = info or StepInfo()
        done, size = 0.0, 1.0
        while done < 1.0 - 1e-12:
            s = min(size, 1.0 - done)
            f = f_start + (done + s) * (f_end - f_start)
            # the last attempt before the floor is not abandoned on a stall: the verdict
            # "no equilibrium" is given only after all max_iterations at the smallest step
            last = 0.5 * s < self.settings.min_step_fraction
            ok, du, ups, hist = self.newton(self.states, f, s * dfe_total, info, stall=not last)
            if ok:
                self.states = [up.states for up in ups]
                u = u + du
                done += s
                info.iterations.append(len(hist) - 1)
                info.residuals.append(hist)
                size = min(1.0, 2.0 * s)
            else:
                info.cutbacks += 1
                size = 0.5 * s
                if last:
                    info.converged = False
                    info.done = done
                    info.iterations.append(len(hist) - 1)
                    info.residuals.append(hist)
                    self.last_failed = (ups, du)
                    return u, info
                info.iterations_abandoned += len(hist) - 1
        self.last_updates = ups
        return u, info

    def set_fixed(self, fixed: np.ndarray) -> None:
        """Replace the fixed degrees of freedom (default: base fixed, sides on rollers)."""
        self.fixed = np.unique(np.asarray(fixed, np.int64))
        self.free = np.setdiff1d(np.arange(self.basis.N), self.fixed)

    def initial_states_k0(self, e_by_region, fe_by_region, p_found_hydro, k0_by_region):
        """K0 procedure for the level foundation: sigma'_v = sum of buoyant weights above,
        sigma'_h = sigma'_zz = K0 sigma'_v, the dike body at zero stress (built afterwards).
        `p_found_hydro` is the hydrostatic pore pressure (kPa) at the foundation points, so
        that sigma'_v = total vertical stress - p."""
        g = self.dmesh.geometry
        gam = self._gamma_regions
        y = self.xy_pts[1]
        sv_total = np.where(
            y > -g.cover_thickness_m,
            -y * gam[1],
            g.cover_thickness_m * gam[1] + (-g.cover_thickness_m - y) * gam[2],
        )
        p = np.zeros(self.npts)
        p[self.foundation_pts] = p_found_hydro.reshape(-1)
        sv = np.where(self.region_pts > 0, sv_total - p, 0.0)
        states = []
        for r, (law, idx) in enumerate(zip(self.laws, self.groups, strict=True)):
            s = np.zeros((len(idx), 3, 3))
            s[:, 1, 1] = sv[idx]
            s[:, 0, 0] = s[:, 2, 2] = k0_by_region[r] * sv[idx]
            states.append(law.initial_states(s, e_by_region[r], fe_by_region[r]))
        self.states = states
        return states

    @property
    def foundation_pts(self) -> np.ndarray:
        return (self.foundation[:, None] * self.nq + np.arange(self.nq)).reshape(-1)
