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
from .errors import SettingsError
from .material import Material
from .rules import IntegrationRule, get_rule
from .tensors import ISO_M, from_mandel, to_mandel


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


def constraint_residual(inc: Increment, R, ds, deps, p0: float) -> float:
    """Largest residual of the constraint rows, each relative to the size of its terms:
    |R_i| / (|P_i| (|d sigma| + 1e-9 p0) + |Q_i| (|d eps| + 1e-15) + |r_i|)."""
    s_sig = float(np.linalg.norm(ds)) + 1e-9 * p0
    s_eps = float(np.linalg.norm(deps)) + 1e-15
    scale = np.abs(inc.P).sum(axis=1) * s_sig + np.abs(inc.Q).sum(axis=1) * s_eps + np.abs(inc.r)
    return float(np.max(np.abs(R) / scale))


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

            if self.constants.rate_form:
                raise SettingsError(
                    "settings.backend",
                    backend,
                    "'reference' for consistency = 'rate' (the Numba kernels implement the "
                    "total form)",
                )

            self._response = kernels.make_response(self.rule, self.constants)
            self._response_at = kernels.make_response_at(self.rule, self.constants)
            self._tangent = kernels.make_tangent(self.rule, self.constants)
            # the whole increment (Newton loop included) in one compiled call: an instance
            # attribute shadowing the method (integrate_safe calls it)
            self.integrate = kernels.make_integrate(self.rule, self.constants)
            util = kernels.make_utilisation(self.rule, self.constants)
            self._utilisation = lambda st: util(st)
        else:
            rule_, c = self.rule, self.constants
            self._response = lambda s, sig, fe, eg, tol, it: ref.stress_increment_response(
                s, sig, fe, rule_, c, eg, tol, it
            )
            self._response_at = lambda s, sig, e1, fe: ref.response_at_void_ratio(
                s, sig, e1, fe, rule_, c
            )
            self._tangent = lambda s, act: ref.tangent(s, rule_, c, act)
            self._utilisation = lambda st: ref.plane_utilisation(st, rule_, c)

    # -- state construction ------------------------------------------------------------
    def initial_state(self, sigma: np.ndarray, e0: float, fe0: float = 0.0) -> ref.State:
        return ref.initial_state(sigma, e0, fe0, self.rule, self.constants)

    def utilisation(self, state: ref.State) -> float:
        """Largest eta / tan(phi_p) over the planes: 1 is the plastic limit."""
        return float(np.max(self._utilisation(state)))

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
        newton_accept: float = 1e-6,
    ) -> Outcome:
        """Solve one increment to consistency (no substepping: the caller controls size)."""
        fe1 = state.fe + inc.dfe
        sig0 = to_mandel(state.sigma)
        p0 = max(float(np.trace(state.sigma)) / 3.0, 1.0)
        tan0 = self._tangent(state, None)
        if not np.all(np.isfinite(tan0.A)):
            return self._failed(state, "singular")
        it = 0
        resid = 0.0
        if inc.stress_driven:
            ds = np.linalg.solve(inc.P, inc.r)
            deps_pred = tan0.C @ ds + tan0.c_fe * inc.dfe
            e_guess = (1.0 + state.e) * (1.0 - float(ISO_M @ deps_pred)) * (1.0 - state.fe) / (
                1.0 - fe1
            ) - 1.0
            sig1 = from_mandel(sig0 + ds)
            resp = self._response(state, sig1, fe1, e_guess, e_tol, e_max_iter)
            if not resp.ok:
                return self._failed(state, resp.reason)
            deps = to_mandel(resp.deps)
        else:
            out = self._solve_mixed(
                state, inc, tan0, fe1, p0, newton_tol, newton_max_iter, newton_accept
            )
            if isinstance(out, str):
                return self._failed(state, out)
            ds, resp, deps, resid, it = out
            sig1 = from_mandel(sig0 + ds)
        new_state = ref.State(sig1, state.eps + resp.deps, resp.e1, fe1, resp.slip1, resp.memory1)
        eps_scale = max(float(np.linalg.norm(new_state.eps)), eps_abs)
        err = float(np.linalg.norm(resp.deps - resp.deps_check)) / eps_scale
        factor = 0.9 * np.sqrt(stol / err) if err > 0.0 else 4.0
        factor = float(min(4.0, max(0.1, factor)))
        status = "ok" if err <= stol else "unreliable"
        return Outcome(
            new_state, None, status, "", err, factor, it, resid, ds, deps, resp.utilisation
        )

    def _solve_mixed(self, state, inc, tan0, fe1, p0, newton_tol, newton_max_iter, newton_accept):
        """Newton on (d sigma, e1) for an increment with strain constraints.

        Unknowns: the stress increment and the end void ratio; equations: the six
        constraints and e1 = the void ratio the strain implies. Solving for e1 jointly
        (rather than by the inner fixed point of the stress-driven response) keeps the
        system regular at the peak of a strain-driven test, where the inner fixed point
        folds (its feedback factor vanishes). Returns (ds, response, deps, residual,
        iterations) or a failure reason.
        """
        sig0 = to_mandel(state.sigma)
        k = (1.0 + state.e) * (1.0 - state.fe) / (1.0 - fe1)

        def jacobian(tan):
            J = np.zeros((7, 7))
            J[:6, :6] = inc.P + inc.Q @ tan.A
            J[:6, 6] = inc.Q @ tan.a_e
            J[6, :6] = k * (ISO_M @ tan.A)
            J[6, 6] = 1.0 + k * float(ISO_M @ tan.a_e)
            return J

        # first guess: the linearised system at the start of the increment
        try:
            x0 = np.linalg.solve(jacobian(tan0), np.concatenate([inc.r, [k - 1.0 - state.e]]))
        except np.linalg.LinAlgError:
            return "singular"
        ds, e1 = x0[:6], state.e + x0[6]
        best = None
        stalled = 0
        it = 0
        step = None  # last Newton correction (for damping after a failed evaluation)
        while True:
            resp = self._response_at(state, from_mandel(sig0 + ds), e1, fe1)
            if not resp.ok:
                # the trial went past a limit of the planes: damp the last correction
                if step is None or it >= newton_max_iter:
                    return resp.reason
                step = 0.5 * step  # back off half of the last correction
                ds, e1 = ds - step[:6], e1 - step[6]
                it += 1
                continue
            deps = to_mandel(resp.deps)
            Rc = inc.P @ ds + inc.Q @ deps - inc.r
            Re = e1 - resp.e1
            resid = max(constraint_residual(inc, Rc, ds, deps, p0), abs(Re) / (1.0 + e1))
            if best is None or resid < 0.1 * best[0]:
                stalled = 0
            else:
                stalled += 1
            if best is None or resid < best[0]:
                best = (resid, ds, resp._replace(e1=e1), deps, it)
            if resid <= newton_tol:
                break
            if (stalled >= 4 or it >= newton_max_iter) and best[0] <= newton_accept:
                break
            if it >= newton_max_iter:
                return "newton"
            end = ref.State(
                from_mandel(sig0 + ds), state.eps + resp.deps, e1, fe1, resp.slip1, resp.memory1
            )
            tan = self._tangent(end, resp.active)
            try:
                step = -np.linalg.solve(jacobian(tan), np.concatenate([Rc, [Re]]))
            except np.linalg.LinAlgError:
                return "singular"
            if not np.all(np.isfinite(step)):
                return "newton"
            ds, e1 = ds + step[:6], e1 + step[6]
            it += 1
        resid, ds, resp, deps, _ = best
        return ds, resp, deps, resid, it

    def integrate_with_tangent(self, state: ref.State, inc: Increment, *args) -> Outcome:
        """:meth:`integrate_safe`, and the tangent at the new state with the planes that slid
        in the increment taken as loading (``Outcome.tangent``: ``C`` is the compliance
        d eps_M = C d sigma_M + c_fe d fe; its inverse the stiffness). This is the call for
        a finite-element code; the driver skips the tangent to save time."""
        out = self.integrate_safe(state, inc, *args)
        if out.status == "failed":
            return out
        act = ref.at_yield(out.state, self.rule, self.constants)
        return out._replace(tangent=self.tangent(out.state, act))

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
