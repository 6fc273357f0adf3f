"""The material-point contract: ``integrate(state, increment) -> outcome``.

Modelled on MGIS ``integrate``: one increment of linear constraints on
(d sigma, d eps) plus an erosion increment d fe, solved to consistency, returning the new
state, the tangent, a status (``"ok"``, ``"unreliable"``, ``"failed"``) and a suggested
step factor. A finite-element code calls this with a pure strain increment; the driver
calls it with the constraints of each step kind. Everything is in SI and Mandel form
(see :mod:`suffusion.tensors`).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from . import model as ref
from .material import Material
from .rules import IntegrationRule, get_rule
from .tensors import from_mandel, to_mandel


class Increment(NamedTuple):
    """``P d sigma_M + Q d eps_M = r`` (six rows) and the rise ``dfe`` of the eroded fraction."""

    P: np.ndarray
    Q: np.ndarray
    r: np.ndarray
    dfe: float = 0.0

    @classmethod
    def stress(cls, dsigma: np.ndarray, dfe: float = 0.0) -> Increment:
        """Prescribed stress increment (3x3, Pa)."""
        return cls(np.eye(6), np.zeros((6, 6)), to_mandel(np.asarray(dsigma, float)), dfe)

    @classmethod
    def strain(cls, deps: np.ndarray, dfe: float = 0.0) -> Increment:
        """Prescribed strain increment (3x3), as a finite-element code would."""
        return cls(np.zeros((6, 6)), np.eye(6), to_mandel(np.asarray(deps, float)), dfe)

    @property
    def stress_driven(self) -> bool:
        return not np.any(self.Q)


class Outcome(NamedTuple):
    """Result of one increment.

    status : "ok"; "unreliable" (converged but the local error estimate exceeds stol);
        "failed" (no equilibrium: plastic limit, tension, or no convergence).
    reason : why it failed ("limit", "feedback", "tension", "csl", "newton", "singular").
    step_factor : suggested factor for the next increment size (Sloan-type).
    """

    state: ref.State
    tangent: ref.Tangent | None
    status: str
    reason: str
    error: float
    step_factor: float
    iterations: int
    residual: float
    dsigma: np.ndarray  # Mandel, Pa
    deps: np.ndarray  # Mandel
    utilisation: float


class MaterialPoint:
    """A material (parameter set) on an integration rule, with a backend.

    ``backend="reference"`` uses the readable NumPy model (:mod:`suffusion.model`);
    ``"fast"`` the Numba kernels (:mod:`suffusion.kernels`), the same equations.
    """

    def __init__(
        self,
        material: Material,
        rule: IntegrationRule | str = "bazant-oh-37",
        backend: str = "reference",
    ):
        self.material = material
        self.rule = get_rule(rule) if isinstance(rule, str) else rule
        self.constants = ref.Constants.from_material(material)
        self.backend = backend
        if backend == "fast":
            from . import kernels

            self._response = kernels.make_response(self.rule, self.constants)
            self._tangent = kernels.make_tangent(self.rule, self.constants)
        else:
            rule_, c = self.rule, self.constants
            self._response = lambda s, sig, fe, eg, tol, it: ref.stress_increment_response(
                s, sig, fe, rule_, c, eg, tol, it
            )
            self._tangent = lambda s, act: ref.tangent(s, rule_, c, act)

    # -- state construction ------------------------------------------------------------
    def initial_state(self, sigma: np.ndarray, e0: float, fe0: float = 0.0) -> ref.State:
        return ref.initial_state(sigma, e0, fe0, self.rule, self.constants)

    def utilisation(self, state: ref.State) -> float:
        return float(np.max(ref.plane_utilisation(state, self.rule, self.constants)))

    def tangent(self, state: ref.State, active=None) -> ref.Tangent:
        return self._tangent(state, active)

    # -- the contract ------------------------------------------------------------------
    def integrate(
        self,
        state: ref.State,
        inc: Increment,
        stol: float = 1e-4,
        eps_abs: float = 1e-6,
        newton_tol: float = 1e-10,
        newton_max_iter: int = 30,
        e_tol: float = 1e-13,
        e_max_iter: int = 60,
    ) -> Outcome:
        """Solve one increment to consistency (no substepping: the caller controls size)."""
        fe1 = state.fe + inc.dfe
        sig0 = to_mandel(state.sigma)
        p0 = max(float(np.trace(state.sigma)) / 3.0, 1.0)
        tan0 = self._tangent(state, None)
        if not np.all(np.isfinite(tan0.C)):
            return self._failed(state, "singular")
        J = inc.P + inc.Q @ tan0.C
        rhs = inc.r - inc.Q @ (tan0.c_fe * inc.dfe)
        try:
            ds = np.linalg.solve(J, rhs)
        except np.linalg.LinAlgError:
            return self._failed(state, "singular")
        deps_pred = tan0.C @ ds + tan0.c_fe * inc.dfe
        e_guess = (
            state.e
            - (1.0 + state.e) * (deps_pred[0] + deps_pred[1] + deps_pred[2])
            + ((1.0 + state.e) * inc.dfe / (1.0 - fe1))
        )
        it = 0
        resid = 0.0
        iters = 0
        while True:
            sig1 = from_mandel(sig0 + ds)
            resp = self._response(state, sig1, fe1, e_guess, e_tol, e_max_iter)
            iters += resp.iterations
            if not resp.ok:
                return self._failed(state, resp.reason)
            deps = to_mandel(resp.deps)
            if inc.stress_driven:
                break
            R = inc.P @ ds + inc.Q @ deps - inc.r
            new_state = ref.State(sig1, state.eps + resp.deps, resp.e1, fe1, resp.slip1)
            tan = self._tangent(new_state, resp.active)
            J = inc.P + inc.Q @ tan.C
            try:
                corr = np.linalg.solve(J, R)
            except np.linalg.LinAlgError:
                return self._failed(state, "singular")
            resid = float(np.linalg.norm(corr)) / p0
            ds = ds - corr
            e_guess = resp.e1
            it += 1
            if resid <= newton_tol:
                sig1 = from_mandel(sig0 + ds)
                resp = self._response(state, sig1, fe1, e_guess, e_tol, e_max_iter)
                if not resp.ok:
                    return self._failed(state, resp.reason)
                deps = to_mandel(resp.deps)
                break
            if it >= newton_max_iter or not np.all(np.isfinite(ds)):
                return self._failed(state, "newton")
        new_state = ref.State(sig1, state.eps + resp.deps, resp.e1, fe1, resp.slip1)
        eps_scale = max(float(np.linalg.norm(new_state.eps)), eps_abs)
        err = float(np.linalg.norm(resp.deps - resp.deps_low)) / eps_scale
        factor = 0.9 * np.sqrt(stol / err) if err > 0.0 else 4.0
        factor = float(min(4.0, max(0.1, factor)))
        status = "ok" if err <= stol else "unreliable"
        return Outcome(
            new_state, None, status, "", err, factor, it, resid, ds, deps, resp.utilisation
        )

    def integrate_safe(self, state: ref.State, inc: Increment, *args) -> Outcome:
        """:meth:`integrate`, with any floating-point trouble (overflow, a singular
        matrix, a non-finite number) turned into a failed outcome, never an exception."""
        try:
            with np.errstate(over="raise", divide="raise", invalid="raise", under="ignore"):
                out = self.integrate(state, inc, *args)
        except (FloatingPointError, ZeroDivisionError, OverflowError, np.linalg.LinAlgError):
            return self._failed(state, "nonfinite")
        if out.status != "failed":
            st = out.state
            if not (
                np.all(np.isfinite(st.sigma))
                and np.all(np.isfinite(st.eps))
                and np.isfinite(st.e)
                and np.all(np.isfinite(st.slip))
            ):
                return self._failed(state, "nonfinite")
        return out

    def _failed(self, state, reason) -> Outcome:
        z = np.zeros(6)
        return Outcome(state, None, "failed", reason, np.inf, 0.25, 0, np.inf, z, z, 1.0)
