"""A compiled driver: N material points integrated in one parallel Numba call, or one
point with its whole history.

:func:`run_batch_compact` runs programmes made of the step kinds ``isotropic``,
``constant_q``, ``drained_triaxial`` and ``erosion`` (fast backend, total-form
consistency) without the Python driver: the whole of :func:`suffusion.driver._run_step`
for these kinds (output increments, the driving variable's target clipped exactly, the
other targets by regula falsi, the instability onset interpolated and re-integrated,
the plastic limit of stress- and strain-driven steps, the caps) is re-stated in
:func:`_run_point`, which calls :func:`suffusion.kernels.substep_kernel` for every
output increment, exactly as the fast backend's ``_Integrator`` does. The points run in
a ``numba.prange`` loop; each is independent (no shared accumulator), so the output is
the same bytes whatever the number of threads.

Only compact per-point arrays come back (no per-row history): the status, and per step
the outcome, the end row and the instability / plastic-limit event rows, each row being
the 8 values of :data:`ROW_KEYS`. A programme using anything else (another step kind, a
target this path does not evaluate, the reference backend, the rate form) is rejected
with a :class:`~suffusion.errors.ProgrammeError` naming it, so that the caller can fall
back to :func:`suffusion.batch.run_batch`.

:func:`run_history` runs one programme through the same compiled ``_run_point`` with its
``record`` flag set: it also returns every row the driver makes (the state, the increment
that led to it, its utilisation), every operation the driver does on its result (add a
row, remove the last one, add an event: kind and message code) in order, with the step's
diagnostics so far, and the state of a numerical failure. The driver's
:func:`~suffusion.driver.run_programme` builds its :class:`~suffusion.result.Result` from
that history with its own row and message functions: the same result as its Python loop.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numba
import numpy as np

from . import kernels as K
from . import model as ref
from .errors import ProgrammeError, SettingsError
from .programme import Programme
from .rules import IntegrationRule, get_rule

__all__ = [
    "BatchResult",
    "ROW_KEYS",
    "STATUSES",
    "OUTCOMES",
    "run_batch_compact",
    "check_supported",
    "run_history",
    "History",
]

KPA = 1.0e3

#: the values of each stored row, in order
ROW_KEYS = ("eps_a", "eps_v", "p_kPa", "q_kPa", "eta", "e", "fe", "u_kPa")
R_EPS_A, R_EPS_V, R_P, R_Q, R_ETA, R_E, R_FE, R_U = range(8)
NROW = 8
_KEY_CODE = {k: i for i, k in enumerate(ROW_KEYS)}

#: step kind codes
KINDS = ("isotropic", "constant_q", "drained_triaxial", "erosion")
K_ISO, K_CQ, K_DRAINED, K_EROSION = range(4)
#: the targets (``until`` keys) each supported kind may use: every one a row value
SUPPORTED_UNTIL = {
    "isotropic": ("p_kPa", "e", "eps_v"),
    "constant_q": ("p_kPa", "eps_a", "eps_v", "e", "u_kPa"),
    "drained_triaxial": ("q_kPa", "eta", "eps_a", "eps_v", "p_kPa", "e"),
    "erosion": ("fe", "e", "eps_a", "eps_v"),
}
_DRIVING = {
    "isotropic": "p_kPa",
    "constant_q": "p_kPa",
    "drained_triaxial": "eps_a",
    "erosion": "fe",
}

#: programme status codes (as ``Result.status``)
STATUSES = ("completed", "plastic_limit", "cap_hit", "failed", "invalid")
S_COMPLETED, S_PLASTIC, S_CAP, S_FAILED, S_INVALID = range(5)
#: step outcome codes (as the driver's ``diagnostics[i]["outcome"]``); 0: not run
OUTCOMES = ("", "target", "event", "plastic_limit", "cap", "failed", "invalid")
O_NONE, O_TARGET, O_EVENT, O_PLASTIC, O_CAP, O_FAILED, O_INVALID = range(7)
#: why a programme is invalid (the driver's ProgrammeError of a step / the start)
INVALID_REASONS = ("", "initial state at or beyond the plastic limit", "ambiguous direction",
                   "p_kPa target puts a principal stress in tension")  # fmt: skip

# settings vectors
F_STOL, F_EPS_ABS, F_NEWTON_TOL, F_E_TOL, F_NEWTON_ACCEPT, F_H_MIN = range(6)
F_TARGET_RTOL, F_LIMIT_MOD, F_LIMIT_UTIL, F_EPS_CAP = range(6, 10)
NF = 10
I_NEWTON_MAX, I_E_MAX, I_MAX_SUB = range(3)
NI = 3

# the history of one point (record mode of _run_point)
#: columns of a history row: the state, the increment that led to it, its utilisation
H_SIG, H_EPS, H_E, H_FE, H_DSIG, H_DEPS, H_HASD, H_UTIL, H_STEP = 0, 9, 18, 19, 20, 29, 38, 39, 40
NH = 41
#: columns of an operation (ints; the floats max_residual, min_h in a second array)
X_CODE, X_STEP, X_REC, X_EVENT, X_DETAIL, X_SUBSTEPS, X_REJECTED, X_ITERATIONS = range(8)
NX = 8
#: operation codes: result.add_row, result.rows.pop, result.add_event, end of a step
OP_ROW, OP_POP, OP_EVENT, OP_END = range(1, 5)
#: event codes (the driver's event kind and message)
EV_TARGET, EV_TARGET_END, EV_INSTABILITY, EV_LIMIT_FAIL, EV_LIMIT_STALL = range(5)
EV_NUMFAIL, EV_CAP_INC, EV_CAP_EPS, EV_CAP_FE = range(5, 9)
#: the failure state vector: sigma, eps (row-major), e, fe, dt, slip
FS_SIG, FS_EPS, FS_E, FS_FE, FS_DT, FS_SLIP = 0, 9, 18, 19, 20, 21

_pjit = numba.njit(cache=True, nogil=True)
# small wrappers inlined where they are called (Numba IR): one less compiled layer over
# the substep kernel, each of which would be optimised again (cold compile time)
_ijit = numba.njit(cache=True, nogil=True, inline="always")


@_pjit
def _substep_start(kr, sig, eps, e, fe, slip, out, pr_sig, pr_eps, pr_slip):
    """Copy the start state of substep ``kr`` of an output increment (the increment's start
    state for kr = 0, else the end state of substep kr - 1 in the substep kernel's output
    ``out``) into pr_sig, pr_eps, pr_slip; return its (e, fe)."""
    if kr == 0:
        pr_sig[:, :] = sig
        pr_eps[:, :] = eps
        pr_slip[:] = slip
        return e, fe
    pr_sig[:, :] = out[6][kr - 1]
    pr_eps[:, :] = out[7][kr - 1]
    pr_slip[:] = out[10][kr - 1]
    return out[8][kr - 1], out[9][kr - 1]


# ----------------------------------------------------------------------------------------
# Compiled per-point driver
# ----------------------------------------------------------------------------------------


@_pjit
def _row(sig, eps, e, fe, base_p, is_cq, out):
    """row_from_state's values (ROW_KEYS) of a state; u as driver._u_of."""
    p = ((sig[0, 0] + sig[1, 1]) + sig[2, 2]) / 3.0
    sr = 0.5 * (sig[0, 0] + sig[1, 1])
    q = sig[2, 2] - sr
    out[R_EPS_A] = eps[2, 2]
    out[R_EPS_V] = (eps[0, 0] + eps[1, 1]) + eps[2, 2]
    out[R_P] = p / 1e3
    out[R_Q] = q / 1e3
    out[R_ETA] = q / p if p > 0 else np.nan
    out[R_E] = e
    out[R_FE] = fe
    out[R_U] = -(p - base_p) / KPA if is_cq else 0.0


@_pjit
def _sign(x):
    if x > 0.0:
        return 1.0
    if x < 0.0:
        return -1.0
    if x == 0.0:
        return 0.0
    return np.nan


@_pjit
def _utilisation(normals, s, t, c, sig, e):
    u = K.plane_utilisation_kernel(normals, s, t, c, sig, e)
    m = u[0]
    for a in range(1, u.shape[0]):
        v = u[a]
        if v > m or v != v:
            m = v
    return m


@_pjit
def _lowest_eig(a):
    """Smallest eigenvalue of a symmetric 3x3 matrix (closed form)."""
    p1 = a[0, 1] ** 2 + a[0, 2] ** 2 + a[1, 2] ** 2
    if p1 == 0.0:
        return min(a[0, 0], min(a[1, 1], a[2, 2]))
    q = (a[0, 0] + a[1, 1] + a[2, 2]) / 3.0
    p2 = (a[0, 0] - q) ** 2 + (a[1, 1] - q) ** 2 + (a[2, 2] - q) ** 2 + 2.0 * p1
    p = math.sqrt(p2 / 6.0)
    b = (a - q * np.eye(3)) / p
    r = (
        b[0, 0] * (b[1, 1] * b[2, 2] - b[1, 2] * b[2, 1])
        - b[0, 1] * (b[1, 0] * b[2, 2] - b[1, 2] * b[2, 0])
        + b[0, 2] * (b[1, 0] * b[2, 1] - b[1, 1] * b[2, 0])
    ) / 2.0
    r = min(1.0, max(-1.0, r))
    phi = math.acos(r) / 3.0
    return q + 2.0 * p * math.cos(phi + 2.0 * math.pi / 3.0)


@_ijit
def _advance(normals, s, t, w, c, sig, eps, e, fe, slip, P, Q, r, dfe_dt, dt, h, fs, ints):
    """driver._advance: integrate dt from a state (h not kept); the state if it fails.
    Returns (fail, n, sig, eps, e, fe, slip, h_next, arrays...)."""
    out = K.substep_kernel(
        normals, s, t, w, c, sig, eps, e, fe, slip, P, Q, r, dfe_dt, dt, h,
        fs[F_STOL], fs[F_EPS_ABS], fs[F_NEWTON_TOL], ints[I_NEWTON_MAX], fs[F_E_TOL],
        ints[I_E_MAX], fs[F_NEWTON_ACCEPT], ints[I_MAX_SUB], fs[F_H_MIN],
    )  # fmt: skip
    return out


@_ijit
def _end_of(out, sig, eps, e, fe, slip):
    """The state an increment ended at (its last accepted substep, or the start)."""
    n = out[1]
    if n == 0:
        return sig.copy(), eps.copy(), e, fe, slip.copy()
    return (
        out[6][n - 1].copy(),
        out[7][n - 1].copy(),
        out[8][n - 1],
        out[9][n - 1],
        out[10][n - 1].copy(),
    )


@_pjit
def _acc(out, sti, stf):
    """Add the stats of one substep-kernel call as driver._Integrator.integrate does:
    substeps, rejected, iterations summed (sti); max_residual by max, min_h by min (stf),
    with Python's max/min semantics (the new value only if strictly beyond)."""
    sti[0] += out[1]
    sti[1] += out[12]
    sti[2] += out[13]
    if out[14] > stf[0]:
        stf[0] = out[14]
    if out[15] < stf[1]:
        stf[1] = out[15]


@_ijit
def _advance_part(
    normals, s, t, w, c, sig, eps, e, fe, slip, P, Q, r, dfe_dt, dt, fs, ints, sti, stf
):
    """driver._advance(..., h0=1.0): integrate a part of an increment (to place an event
    or a target) from a state, starting with a whole span; the start state if it fails.
    Adds the call's stats to (sti, stf). Returns (sig, eps, e, fe, slip)."""
    out = _advance(normals, s, t, w, c, sig, eps, e, fe, slip, P, Q, r, dfe_dt, dt, 1.0, fs, ints)
    _acc(out, sti, stf)
    if out[0] != 0:
        return sig, eps, e, fe, slip
    return _end_of(out, sig, eps, e, fe, slip)


@_pjit
def _store(dst, src):
    for i in range(NROW):
        dst[i] = src[i]


@_pjit
def _grow(a, n):
    """A copy of ``a`` with room for n rows along the first axis."""
    b = np.empty((n,) + a.shape[1:], dtype=a.dtype)
    b[: a.shape[0]] = a
    return b


@_pjit
def _h_row(hist, n, normals, s, t, c, step, sig, eps, e, fe, psig, peps, has_d):
    """Record a row the driver makes (make_row): the state, its utilisation and, if
    has_d, the increment (sig - psig, eps - peps). Returns (hist, its index)."""
    if n >= hist.shape[0]:
        hist = _grow(hist, 2 * hist.shape[0])
    for a in range(3):
        for b in range(3):
            hist[n, H_SIG + 3 * a + b] = sig[a, b]
            hist[n, H_EPS + 3 * a + b] = eps[a, b]
            hist[n, H_DSIG + 3 * a + b] = sig[a, b] - psig[a, b] if has_d else 0.0
            hist[n, H_DEPS + 3 * a + b] = eps[a, b] - peps[a, b] if has_d else 0.0
    hist[n, H_E] = e
    hist[n, H_FE] = fe
    hist[n, H_HASD] = 1.0 if has_d else 0.0
    hist[n, H_UTIL] = _utilisation(normals, s, t, c, sig, e)
    hist[n, H_STEP] = step
    return hist, n


@_pjit
def _h_op(ops, opsf, n, code, step, rec, ev, detail, sti, stf):
    """Record an operation of the driver on the result (add_row, rows.pop, add_event, the
    end of a step) with the step's stats so far. Returns (ops, opsf, n + 1)."""
    if n >= ops.shape[0]:
        ops = _grow(ops, 2 * ops.shape[0])
        opsf = _grow(opsf, 2 * opsf.shape[0])
    ops[n, X_CODE] = code
    ops[n, X_STEP] = step
    ops[n, X_REC] = rec
    ops[n, X_EVENT] = ev
    ops[n, X_DETAIL] = detail
    ops[n, X_SUBSTEPS] = sti[0]
    ops[n, X_REJECTED] = sti[1]
    ops[n, X_ITERATIONS] = sti[2]
    opsf[n, 0] = stf[0]
    opsf[n, 1] = stf[1]
    return ops, opsf, n + 1


@_pjit
def _run_point(
    normals, s, t, w, c, fs, ints,
    sig0, e0, fe0, slip0,
    n_steps, kind, direction, increment, max_inc, stop_instab, stop_limit,
    has_until, until_val, n_targ, targ_key,
    outcome, end_row, instab_flag, instab_row, limit_flag, limit_row, n_incs, n_substeps,
    record,
):  # fmt: skip
    """run_programme + _run_step for one point; writes the per-step arrays.

    With ``record``, also the history: every row the driver makes (``hist``, of which
    row 0 stands for the initial row, made by the caller) and every operation on the
    result (``ops``, ``opsf``: code, step, row index, event kind and detail, and the
    step's stats so far), and the state and dt of a numerical failure (``fstate``).
    Returns (status, invalid_reason, fail reason code, hist, n_hist, ops, opsf, n_ops,
    fstate)."""
    N = normals.shape[0]
    cap = 64 if record else 1
    hist = np.zeros((cap, NH))
    ops = np.zeros((cap, NX), dtype=np.int64)
    opsf = np.zeros((cap, 2))
    fstate = np.zeros(FS_SLIP + N)
    nh = 1  # row 0: the initial row
    no = 0
    cur = 0  # the history row of the current row
    sig = sig0.copy()
    eps = np.zeros((3, 3))
    e = e0
    fe = fe0
    slip = slip0.copy()
    if _utilisation(normals, s, t, c, sig, e) >= 1.0:
        return S_INVALID, 1, 0, hist, nh, ops, opsf, no, fstate
    h = 1.0
    row = np.empty(NROW)
    _row(sig, eps, e, fe, 0.0, False, row)
    row_prev = np.empty(NROW)
    row_b = np.empty(NROW)
    best_row = np.empty(NROW)
    ev = np.empty(NROW)
    start_sign = np.zeros(targ_key.shape[1])
    P = np.zeros((6, 6))
    Q = np.zeros((6, 6))
    r = np.zeros(6)
    pr_sig = np.zeros((3, 3))
    pr_eps = np.zeros((3, 3))
    pr_slip = np.zeros(N)
    sti = np.zeros(3, dtype=np.int64)  # substeps, rejected, iterations of the step
    stf = np.zeros(2)  # max_residual, min_h of the step
    status = S_COMPLETED
    invalid = 0
    fail_code = 0
    for i in range(n_steps):
        k = kind[i]
        step = i + 1
        sti[:] = 0
        stf[0] = 0.0
        stf[1] = 1.0
        # ---- step_control
        P[:, :] = 0.0
        Q[:, :] = 0.0
        r[:] = 0.0
        dfe_dt = 0.0
        strain_driven = False
        stress_changes = True
        sign = 1.0
        if k == K_ISO or k == K_CQ:
            for j in range(6):
                P[j, j] = 1.0
            t_key = R_P
            if direction[i] != 0:
                sign = float(direction[i])
            else:
                sign = 1.0 if k == K_ISO else -1.0
                if has_until[i, R_P]:
                    d = until_val[i, R_P] - row[R_P]
                    if d != 0.0:
                        sign = 1.0 if d > 0 else -1.0
            for j in range(3):
                r[j] = KPA * sign
        elif k == K_EROSION:
            for j in range(6):
                P[j, j] = 1.0
            dfe_dt = 1.0
            t_key = R_FE
            stress_changes = False
        else:  # drained triaxial
            P[0, 0] = 1.0
            P[1, 1] = 1.0
            Q[2, 2] = 1.0
            P[3, 3] = 1.0
            P[4, 4] = 1.0
            P[5, 5] = 1.0
            t_key = R_EPS_A
            strain_driven = True
            if direction[i] != 0:
                sign = float(direction[i])
            else:
                sg = 0.0
                for kk in (R_EPS_A, R_Q, R_ETA):
                    if has_until[i, kk]:
                        d = until_val[i, kk] - row[kk]
                        if d == 0.0:
                            continue
                        s1 = 1.0 if d > 0 else -1.0
                        if sg != 0.0 and s1 != sg:
                            invalid = 2
                            break
                        sg = s1
                sign = 1.0 if sg == 0.0 else sg
            r[2] = sign
        is_cq = k == K_CQ
        base_p = ((sig[0, 0] + sig[1, 1]) + sig[2, 2]) / 3.0
        # stress-driven steps: the p target must leave every principal stress > 0
        if invalid == 0 and (not strain_driven) and t_key == R_P and has_until[i, R_P]:
            dp = (until_val[i, R_P] - row[R_P]) * KPA
            if _lowest_eig(sig) + dp <= 0.0:
                invalid = 3
        if invalid != 0:
            outcome[i] = O_INVALID
            status = S_INVALID
            break
        t0 = row[t_key]
        has_end = has_until[i, t_key]
        t_end = until_val[i, t_key]
        nt = n_targ[i]
        zero = False
        for j in range(nt):
            start_sign[j] = _sign(row[targ_key[i, j]] - until_val[i, targ_key[i, j]])
            if start_sign[j] == 0.0:
                zero = True
        res = O_NONE
        if zero:
            res = O_TARGET
        limit_key = -1
        if strain_driven:
            for kk in (R_Q, R_ETA, R_P, R_U):
                for j in range(nt):
                    if targ_key[i, j] == kk:
                        limit_key = kk
                        break
                if limit_key >= 0:
                    break
            if limit_key < 0 and stop_limit[i]:
                limit_key = R_Q
        toward = 1.0
        if limit_key >= 0:
            toward = 1.0
            for j in range(nt):
                if targ_key[i, j] == limit_key:
                    toward = -start_sign[j]
        has_first = False
        first_rate = 0.0
        has_best = False
        best_val = 0.0
        best_sig = sig.copy()
        best_e = e
        best_rec = cur
        tt = t0
        n_inc = 0
        n_rows = 0  # rows this step has in the result (driver: rows[-1]["step"] == step)
        instab_seen = False
        pr_has = False
        pr_ta = 0.0
        pr_tb = 0.0
        pr_nrm = 0.0
        pr_e = 0.0
        pr_fe = 0.0
        while res == O_NONE:
            if n_inc >= max_inc[i]:
                res = O_CAP
                if record:
                    ops, opsf, no = _h_op(
                        ops, opsf, no, OP_EVENT, step, cur, EV_CAP_INC, 0, sti, stf
                    )
                break
            dt = increment[i]
            last = False
            if has_end:
                remaining = (t_end - tt) * sign
                if remaining <= dt * (1.0 + 1e-9):
                    dt = remaining
                    last = True
                if remaining <= 0.0:
                    res = O_TARGET
                    break
            for j in range(NROW):
                row_prev[j] = row[j]
            out = _advance(
                normals, s, t, w, c, sig, eps, e, fe, slip, P, Q, r, dfe_dt, dt, h, fs, ints
            )
            _acc(out, sti, stf)
            fail = out[0]
            nrec = out[1]
            h = out[11]
            nsig, neps, ne, nfe, nslip = _end_of(out, sig, eps, e, fe, slip)
            tau0 = abs(tt - t0)
            if stress_changes and not instab_seen:
                onset = False
                tau_on = 0.0
                use_prev = False
                for kr in range(nrec):
                    ra = tau0 + out[2][kr] * dt
                    rb = tau0 + out[3][kr] * dt
                    nrm = out[5][kr]
                    if nrm <= 0.0:
                        if (not pr_has) or pr_nrm <= 0.0:
                            tau_on = ra
                            use_prev = False
                        else:
                            m0 = 0.5 * (pr_ta + pr_tb)
                            m1 = 0.5 * (ra + rb)
                            theta = pr_nrm / (pr_nrm - nrm)
                            tau_on = m0 + theta * (m1 - m0)
                            use_prev = tau_on < ra
                        if not use_prev:  # base: this substep's start state
                            pr_ta = ra
                            pr_tb = rb
                            pr_nrm = nrm
                            pr_e, pr_fe = _substep_start(
                                kr, sig, eps, e, fe, slip, out, pr_sig, pr_eps, pr_slip
                            )
                        onset = True
                        break
                    pr_has = True
                    pr_ta = ra
                    pr_tb = rb
                    pr_nrm = nrm
                    pr_e, pr_fe = _substep_start(
                        kr, sig, eps, e, fe, slip, out, pr_sig, pr_eps, pr_slip
                    )
                if onset:
                    # the base record is now in pr_*
                    osig, oeps, oe, ofe, oslip = (
                        pr_sig.copy(),
                        pr_eps.copy(),
                        pr_e,
                        pr_fe,
                        pr_slip.copy(),
                    )
                    if tau_on > pr_ta:
                        osig, oeps, oe, ofe, oslip = _advance_part(
                            normals, s, t, w, c, osig, oeps, oe, ofe, oslip,
                            P, Q, r, dfe_dt, tau_on - pr_ta, fs, ints, sti, stf,
                        )  # fmt: skip
                    _row(osig, oeps, oe, ofe, base_p, is_cq, ev)
                    _store(instab_row[i], ev)
                    instab_flag[i] = True
                    instab_seen = True
                    hx = cur
                    if record:
                        hist, hx = _h_row(
                            hist, nh, normals, s, t, c, step, osig, oeps, oe, ofe,
                            osig, oeps, False,
                        )  # fmt: skip
                        nh += 1
                        ops, opsf, no = _h_op(
                            ops, opsf, no, OP_EVENT, step, hx, EV_INSTABILITY, 0, sti, stf
                        )
                    if stop_instab[i]:
                        if record:
                            if tau_on < tau0 and n_rows > 0:
                                ops, opsf, no = _h_op(
                                    ops, opsf, no, OP_POP, step, hx, 0, 0, sti, stf
                                )
                            ops, opsf, no = _h_op(ops, opsf, no, OP_ROW, step, hx, 0, 0, sti, stf)
                            cur = hx
                        sig, eps, e, fe, slip = osig, oeps, oe, ofe, oslip
                        _store(row, ev)
                        res = O_EVENT
                        break
            if fail != 0:
                if (
                    fail == K.LIMIT
                    or fail == K.FEEDBACK
                    or (fail == K.TENSION and not strain_driven)
                ):
                    if nrec > 0:
                        _row(nsig, neps, ne, nfe, base_p, is_cq, row)
                        if record:
                            hist, cur = _h_row(
                                hist, nh, normals, s, t, c, step, nsig, neps, ne, nfe,
                                nsig, neps, False,
                            )  # fmt: skip
                            nh += 1
                            ops, opsf, no = _h_op(ops, opsf, no, OP_ROW, step, cur, 0, 0, sti, stf)
                    if record:
                        ops, opsf, no = _h_op(
                            ops, opsf, no, OP_EVENT, step, cur, EV_LIMIT_FAIL, fail, sti, stf
                        )
                    _store(limit_row[i], row)
                    limit_flag[i] = True
                    sig, eps, e, fe, slip = nsig, neps, ne, nfe, nslip
                    res = O_EVENT if stop_limit[i] else O_PLASTIC
                    break
                _row(nsig, neps, ne, nfe, base_p, is_cq, row)
                if record:
                    hist, cur = _h_row(
                        hist, nh, normals, s, t, c, step, nsig, neps, ne, nfe,
                        nsig, neps, False,
                    )  # fmt: skip
                    nh += 1
                    ops, opsf, no = _h_op(
                        ops, opsf, no, OP_EVENT, step, cur, EV_NUMFAIL, fail, sti, stf
                    )
                    for a in range(3):
                        for b in range(3):
                            fstate[FS_SIG + 3 * a + b] = nsig[a, b]
                            fstate[FS_EPS + 3 * a + b] = neps[a, b]
                    fstate[FS_E] = ne
                    fstate[FS_FE] = nfe
                    fstate[FS_DT] = dt
                    fstate[FS_SLIP:] = nslip
                sig, eps, e, fe, slip = nsig, neps, ne, nfe, nslip
                fail_code = fail
                res = O_FAILED
                break
            psig, peps, pe, pfe, pslip = sig, eps, e, fe, slip
            sig, eps, e, fe, slip = nsig, neps, ne, nfe, nslip
            tt = tt + sign * dt
            n_inc += 1
            _row(sig, eps, e, fe, base_p, is_cq, row)
            # targets other than the driving variable: locate the crossing
            hit = -1
            for j in range(nt):
                if _sign(row[targ_key[i, j]] - until_val[i, targ_key[i, j]]) != start_sign[j]:
                    hit = j
                    break
            if hit >= 0:
                key = targ_key[i, hit]
                target = until_val[i, key]
                # driver._locate: regula falsi inside the first substep whose end is past
                # the target (the last one at the latest), from that substep's start
                kx = nrec - 1
                for kr in range(nrec):
                    _row(out[6][kr], out[7][kr], out[8][kr], out[9][kr], base_p, is_cq, row_b)
                    if _sign(row_b[key] - target) != start_sign[hit]:
                        kx = kr
                        break
                xsig = np.empty((3, 3))
                xeps = np.empty((3, 3))
                xslip = np.empty(slip.shape[0])
                xe, xfe = _substep_start(kx, psig, peps, pe, pfe, pslip, out, xsig, xeps, xslip)
                _row(xsig, xeps, xe, xfe, base_p, is_cq, row_b)
                fa = row_b[key] - target
                bsig = out[6][kx].copy()
                beps = out[7][kx].copy()
                be = out[8][kx]
                bfe = out[9][kx]
                bslip = out[10][kx].copy()
                _row(bsig, beps, be, bfe, base_p, is_cq, row_b)
                fb = row_b[key] - target
                span = (out[3][kx] - out[2][kx]) * dt
                a = 0.0
                b = 1.0
                sig, eps, e, fe, slip = bsig, beps, be, bfe, bslip
                _store(row, row_b)
                tol = fs[F_TARGET_RTOL] * max(abs(target), 1.0)
                side = 0
                for _it in range(60):
                    if abs(fb) <= tol:
                        break
                    if fb != fa:
                        cc = b - fb * (b - a) / (fb - fa)
                    else:
                        cc = 0.5 * (a + b)
                    if not (a < cc < b):
                        cc = 0.5 * (a + b)
                    csig, ceps, ce, cfe, cslip = _advance_part(
                        normals, s, t, w, c, xsig, xeps, xe, xfe, xslip,
                        P, Q, r, dfe_dt, span * cc, fs, ints, sti, stf,
                    )  # fmt: skip
                    _row(csig, ceps, ce, cfe, base_p, is_cq, row_b)
                    fc = row_b[key] - target
                    if _sign(fc) == _sign(fb):
                        b = cc
                        fb = fc
                        if side == 1:
                            fa *= 0.5
                        side = 1
                    else:
                        a = cc
                        fa = fc
                        if side == -1:
                            fb *= 0.5
                        side = -1
                    sig, eps, e, fe, slip = csig, ceps, ce, cfe, cslip
                    _store(row, row_b)
                    if abs(fc) <= tol:
                        break
                if record:
                    hist, cur = _h_row(
                        hist, nh, normals, s, t, c, step, sig, eps, e, fe, psig, peps, True
                    )
                    nh += 1
                    ops, opsf, no = _h_op(ops, opsf, no, OP_ROW, step, cur, 0, 0, sti, stf)
                    ops, opsf, no = _h_op(
                        ops, opsf, no, OP_EVENT, step, cur, EV_TARGET, hit, sti, stf
                    )
                res = O_TARGET
                break
            if record:
                hist, cur = _h_row(
                    hist, nh, normals, s, t, c, step, sig, eps, e, fe, psig, peps, True
                )
                nh += 1
                ops, opsf, no = _h_op(ops, opsf, no, OP_ROW, step, cur, 0, 0, sti, stf)
            n_rows += 1
            # plastic limit of strain-driven steps
            if limit_key >= 0:
                val = row[limit_key] * toward
                rate = (row[limit_key] - row_prev[limit_key]) * toward / dt
                if (not has_best) or val > best_val:
                    has_best = True
                    best_val = val
                    _store(best_row, row)
                    best_sig = sig.copy()
                    best_e = e
                    best_rec = cur
                if not has_first:
                    has_first = True
                    first_rate = rate
                elif first_rate > 0 and rate <= fs[F_LIMIT_MOD] * first_rate:
                    if _utilisation(normals, s, t, c, sig, e) >= fs[F_LIMIT_UTIL]:
                        ev_rec = cur
                        if _utilisation(normals, s, t, c, best_sig, best_e) >= fs[F_LIMIT_UTIL]:
                            _store(limit_row[i], best_row)
                            ev_rec = best_rec
                        else:
                            _store(limit_row[i], row)
                        limit_flag[i] = True
                        if record:
                            ops, opsf, no = _h_op(
                                ops, opsf, no, OP_EVENT, step, ev_rec, EV_LIMIT_STALL,
                                limit_key, sti, stf,
                            )  # fmt: skip
                        res = O_EVENT if stop_limit[i] else O_PLASTIC
                        break
            ev_code = -1
            if last:
                res = O_TARGET
                ev_code = EV_TARGET_END
            elif abs(row[R_EPS_A]) > fs[F_EPS_CAP] or abs(row[R_EPS_V]) > fs[F_EPS_CAP]:
                res = O_CAP
                ev_code = EV_CAP_EPS
            elif k == K_EROSION and row[R_FE] > 0.99:
                res = O_CAP
                ev_code = EV_CAP_FE
            if ev_code >= 0:
                if record:
                    ops, opsf, no = _h_op(ops, opsf, no, OP_EVENT, step, cur, ev_code, 0, sti, stf)
                break
        outcome[i] = res
        _store(end_row[i], row)
        n_incs[i] = n_inc
        n_substeps[i] = sti[0]
        if record:
            ops, opsf, no = _h_op(ops, opsf, no, OP_END, step, cur, 0, res, sti, stf)
        if res == O_FAILED:
            status = S_FAILED
            break
        if res == O_PLASTIC:
            status = S_PLASTIC
            break
        if res == O_CAP:
            status = S_CAP
            break
    return status, invalid, fail_code, hist, nh, ops, opsf, no, fstate


@numba.njit(parallel=True, cache=True)
def batch_kernel(
    normals, s, t, w, c, fs, ints, sig0, e0, fe0, slip0,
    n_steps, kind, direction, increment, max_inc, stop_instab, stop_limit,
    has_until, until_val, n_targ, targ_key,
    status, invalid, fail_reason, outcome, end_row, instab_flag, instab_row,
    limit_flag, limit_row, n_incs, n_substeps, record,
):  # fmt: skip
    """All points, in parallel over points (each independent: no shared accumulator).
    ``record`` is False: passed as a variable, not a literal, so that _run_point has one
    compiled version for the batch and for run_history (a second would double its
    compile time)."""
    n = c.shape[0]
    for p in numba.prange(n):
        res = _run_point(
            normals, s, t, w, c[p], fs[p], ints[p], sig0[p], e0[p], fe0[p], slip0[p],
            n_steps[p], kind[p], direction[p], increment[p], max_inc[p], stop_instab[p],
            stop_limit[p], has_until[p], until_val[p], n_targ[p], targ_key[p],
            outcome[p], end_row[p], instab_flag[p], instab_row[p], limit_flag[p],
            limit_row[p], n_incs[p], n_substeps[p], record,
        )  # fmt: skip
        status[p] = res[0]
        invalid[p] = res[1]
        fail_reason[p] = res[2]


# ----------------------------------------------------------------------------------------
# Python API
# ----------------------------------------------------------------------------------------


def check_supported(prog: Programme, index: int | None = None) -> None:
    """Raise ProgrammeError naming what this compiled path does not support."""
    where = f"programmes[{index}]." if index is not None else ""
    st = prog.settings
    if st.backend != "fast":
        raise ProgrammeError(
            f"{where}settings.backend",
            st.backend,
            "'fast' for run_batch_compact (it reproduces the fast backend; use "
            "suffusion.batch.run_batch for the reference backend)",
        )
    if prog.material.consistency == "rate":
        raise ProgrammeError(
            f"{where}material.consistency",
            "rate",
            "'total' for run_batch_compact (the Numba kernels implement the total form)",
        )
    for j, step in enumerate(prog.steps):
        if step.kind not in KINDS:
            raise ProgrammeError(
                f"{where}steps[{j}].kind",
                step.kind,
                "one of " + ", ".join(KINDS) + " for run_batch_compact (use run_batch)",
            )
        for key in step.until:
            if key not in SUPPORTED_UNTIL[step.kind]:
                raise ProgrammeError(
                    f"{where}steps[{j}].until.{key}",
                    step.until[key],
                    f"a target of {step.kind} supported by run_batch_compact: "
                    + ", ".join(SUPPORTED_UNTIL[step.kind]),
                )
        for ev in step.stop_events:
            if ev not in ("instability", "plastic_limit"):  # pragma: no cover - validated
                raise ProgrammeError(f"{where}steps[{j}].until.event", ev, "a known event")


@dataclass
class BatchResult:
    """Compact results of :func:`run_batch_compact`, one entry per programme.

    ``status`` (n,) codes of :data:`STATUSES`; ``invalid_reason`` codes of
    ``INVALID_REASONS``; ``fail_reason`` codes of ``kernels.LOOP_REASONS``;
    ``n_steps`` (n,); per step (n, S): ``outcome`` (codes of :data:`OUTCOMES`),
    ``n_increments``, ``n_substeps``, ``instability`` / ``plastic_limit`` flags; rows
    (n, S, 8) of :data:`ROW_KEYS`: ``end`` (the step's last row), ``instability_row``
    and ``plastic_limit_row`` (the event's row, NaN where there is none).
    """

    status: np.ndarray
    invalid_reason: np.ndarray
    fail_reason: np.ndarray
    n_steps: np.ndarray
    outcome: np.ndarray
    n_increments: np.ndarray
    n_substeps: np.ndarray
    end: np.ndarray
    instability: np.ndarray
    instability_row: np.ndarray
    plastic_limit: np.ndarray
    plastic_limit_row: np.ndarray

    def __len__(self) -> int:
        return int(self.status.shape[0])

    @property
    def statuses(self) -> list[str]:
        return [STATUSES[k] for k in self.status]

    def status_counts(self) -> dict[str, int]:
        out: dict[str, int] = {}
        for k in self.status:
            out[STATUSES[k]] = out.get(STATUSES[k], 0) + 1
        return out

    def arrays(self) -> dict[str, np.ndarray]:
        return {f: getattr(self, f) for f in self.__dataclass_fields__}

    @property
    def nbytes(self) -> int:
        return int(sum(a.nbytes for a in self.arrays().values()))

    def to_csv(self, path=None) -> str:
        """One line per (programme, step run): status, outcome and the end / event rows;
        written to ``path`` if given, returned as text."""
        buf = io.StringIO()
        wr = csv.writer(buf, lineterminator="\n")
        head = ["programme", "status", "step", "outcome", "n_increments", "n_substeps"]
        for pre in ("end", "instability", "plastic_limit"):
            head += [f"{pre}_{k}" for k in ROW_KEYS]
        wr.writerow(head)
        for p in range(len(self)):
            for j in range(int(self.n_steps[p])):
                if self.outcome[p, j] == O_NONE:
                    continue
                line = [p, STATUSES[self.status[p]], j + 1, OUTCOMES[self.outcome[p, j]]]
                line += [int(self.n_increments[p, j]), int(self.n_substeps[p, j])]
                for arr, flag in (
                    (self.end, None),
                    (self.instability_row, self.instability),
                    (self.plastic_limit_row, self.plastic_limit),
                ):
                    if flag is not None and not flag[p, j]:
                        line += [""] * NROW
                    else:
                        line += [repr(float(v)) for v in arr[p, j]]
                wr.writerow(line)
        text = buf.getvalue()
        if path is not None:
            with open(path, "w", encoding="utf-8") as fh:
                fh.write(text)
        return text


_POSITIVE_WORDS = ("loading", "compression", "increase")


def _pack(progs: list[Programme], rule=None, points=None):
    """The arrays _run_point reads, one row per programme. ``rule`` (default: that of
    the first programme's settings) and ``points`` (per programme the model constants
    and the initial state, default: from its material and initial state) may be given."""
    n = len(progs)
    S = max(len(p.steps) for p in progs)
    MT = max(1, max(len(st.until) for p in progs for st in p.steps))
    c = None
    fs = np.empty((n, NF))
    ints = np.empty((n, NI), dtype=np.int64)
    sig0 = np.zeros((n, 3, 3))
    e0 = np.empty(n)
    fe0 = np.empty(n)
    if rule is None:
        rule = get_rule(progs[0].settings.rule)
    slip0 = np.empty((n, rule.n_directions))
    n_steps = np.empty(n, dtype=np.int64)
    kind = np.zeros((n, S), dtype=np.int64)
    direction = np.zeros((n, S), dtype=np.int64)
    increment = np.zeros((n, S))
    max_inc = np.zeros((n, S), dtype=np.int64)
    stop_instab = np.zeros((n, S), dtype=np.bool_)
    stop_limit = np.zeros((n, S), dtype=np.bool_)
    has_until = np.zeros((n, S, NROW), dtype=np.bool_)
    until_val = np.zeros((n, S, NROW))
    n_targ = np.zeros((n, S), dtype=np.int64)
    targ_key = np.zeros((n, S, MT), dtype=np.int64)
    consts: dict = {}
    for i, prog in enumerate(progs):
        st = prog.settings
        mat = prog.material
        if points is not None:
            cc = (points[i][0], K.pack_constants(points[i][0]))
        else:
            cc = consts.get(mat)
        if cc is None:
            cobj = ref.Constants.from_material(mat)
            cc = consts[mat] = (cobj, K.pack_constants(cobj))
        if c is None:
            c = np.empty((n, cc[1].shape[0]))
        c[i] = cc[1]
        fs[i] = (
            st.stol,
            st.eps_abs,
            st.newton_tol,
            st.e_tol,
            st.newton_accept,
            st.h_min,
            st.target_rtol,
            st.limit_modulus_ratio,
            st.limit_utilisation,
            st.eps_cap,
        )
        ints[i] = (st.newton_max_iter, st.e_max_iter, st.max_substeps)
        if points is not None:
            state = points[i][1]
            sig0[i] = state.sigma
            e0[i] = state.e
            fe0[i] = state.fe
            slip0[i] = state.slip
        else:
            sig = prog.initial.stress_tensor
            sig0[i] = sig
            e0[i] = prog.initial.e
            fe0[i] = prog.initial.fe
            slip0[i] = ref.initial_state(sig, prog.initial.e, prog.initial.fe, rule, cc[0]).slip
        n_steps[i] = len(prog.steps)
        for j, step in enumerate(prog.steps):
            kind[i, j] = KINDS.index(step.kind)
            if step.direction is not None and step.kind != "erosion":
                # +1: the driver's words[0] of step_control
                direction[i, j] = 1 if step.direction in _POSITIVE_WORDS else -1
            default = {
                "isotropic": st.d_p_kPa,
                "constant_q": st.d_p_kPa,
                "drained_triaxial": st.d_eps,
                "erosion": st.d_fe,
            }[step.kind]
            increment[i, j] = step.increment or default
            max_inc[i, j] = step.max_increments or st.max_increments
            stop_instab[i, j] = "instability" in step.stop_events
            stop_limit[i, j] = "plastic_limit" in step.stop_events
            m = 0
            for key, v in step.until.items():
                kc = _KEY_CODE[key]
                has_until[i, j, kc] = True
                until_val[i, j, kc] = float(v)
                if key != _DRIVING[step.kind]:
                    targ_key[i, j, m] = kc
                    m += 1
            n_targ[i, j] = m
    return (rule, c, fs, ints, sig0, e0, fe0, slip0, n_steps, kind, direction, increment,
            max_inc, stop_instab, stop_limit, has_until, until_val, n_targ, targ_key)  # fmt: skip


class History(NamedTuple):
    """The history of one programme from :func:`run_history` (see ``_run_point``).

    ``status``, ``invalid_reason``, ``fail_reason`` codes as in :class:`BatchResult`;
    ``outcome`` (S,) and ``end`` (S, 8) per step (the last row's :data:`ROW_KEYS` values
    as the compiled loop computed them); ``rows`` (n, NH): every row the driver makes,
    its state, increment and utilisation (``H_*`` columns; row 0 stands for the initial
    row);
    ``ops`` (m, NX) and ``ops_f`` (m, 2): the operations on the result in order (``X_*``
    columns, ``OP_*`` and ``EV_*`` codes) with the step's stats so far (max_residual,
    min_h in ``ops_f``); ``failure``: the state and dt of a numerical failure
    (``FS_*``)."""

    status: int
    invalid_reason: int
    fail_reason: int
    outcome: np.ndarray
    end: np.ndarray
    rows: np.ndarray
    ops: np.ndarray
    ops_f: np.ndarray
    failure: np.ndarray


def run_history(
    prog: Programme, rule: IntegrationRule, constants: ref.Constants, state: ref.State
) -> History:
    """Run ``prog`` from ``state`` (its initial state) on ``rule`` with the model
    ``constants`` in one compiled call of the same ``_run_point`` as the batch, with
    the history recorded; returns a :class:`History`. The caller checks the programme
    first (:func:`check_supported`)."""
    packed = _pack([prog], rule, [(constants, state)])
    normals, s, t, w = K._rule_arrays(rule)
    S = len(prog.steps)
    outcome = np.zeros(S, dtype=np.int64)
    end = np.full((S, NROW), np.nan)
    res = _run_point(
        normals, s, t, w, *(a[0] for a in packed[1:]),
        outcome, end, np.zeros(S, dtype=np.bool_),
        np.full((S, NROW), np.nan), np.zeros(S, dtype=np.bool_), np.full((S, NROW), np.nan),
        np.zeros(S, dtype=np.int64), np.zeros(S, dtype=np.int64), True,
    )  # fmt: skip
    status, inv, fr, rows, n_rows, ops, ops_f, n_ops, failure = res
    return History(
        int(status), int(inv), int(fr), outcome, end, rows[:n_rows], ops[:n_ops],
        ops_f[:n_ops], failure,
    )  # fmt: skip


def run_batch_compact(
    programmes: Sequence[Programme] | Iterable[Programme],
    threads: int | None = None,
    chunksize: int = 4,
) -> BatchResult:
    """Integrate independent programmes in one compiled, parallel call (``threads``
    Numba threads, default all). Raises ProgrammeError (naming the programme and the
    field) if one uses something this path does not support: check with
    :func:`check_supported` and fall back to :func:`suffusion.batch.run_batch`.

    The results are the same bytes whatever the number of threads."""
    progs = list(programmes)
    n = len(progs)
    if threads is not None and (
        isinstance(threads, bool) or not isinstance(threads, int) or threads < 1
    ):
        raise SettingsError("threads", threads, "an integer >= 1")
    for i, p in enumerate(progs):
        check_supported(p, i)
    if n == 0:
        z = np.zeros(0, dtype=np.int64)
        zz = np.zeros((0, 0), dtype=np.int64)
        zr = np.zeros((0, 0, NROW))
        zb = np.zeros((0, 0), dtype=np.bool_)
        return BatchResult(z, z, z, z, zz, zz, zz, zr, zb, zr, zb, zr)
    S = max(len(p.steps) for p in progs)
    out = BatchResult(
        status=np.zeros(n, dtype=np.int64),
        invalid_reason=np.zeros(n, dtype=np.int64),
        fail_reason=np.zeros(n, dtype=np.int64),
        n_steps=np.array([len(p.steps) for p in progs], dtype=np.int64),
        outcome=np.zeros((n, S), dtype=np.int64),
        n_increments=np.zeros((n, S), dtype=np.int64),
        n_substeps=np.zeros((n, S), dtype=np.int64),
        end=np.full((n, S, NROW), np.nan),
        instability=np.zeros((n, S), dtype=np.bool_),
        instability_row=np.full((n, S, NROW), np.nan),
        plastic_limit=np.zeros((n, S), dtype=np.bool_),
        plastic_limit_row=np.full((n, S, NROW), np.nan),
    )
    groups: dict[str, list[int]] = {}
    for i, p in enumerate(progs):
        groups.setdefault(p.settings.rule, []).append(i)
    old_threads = numba.get_num_threads()
    old_chunk = numba.get_parallel_chunksize()
    try:
        if threads is not None:
            numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
        numba.set_parallel_chunksize(chunksize)
        for idx in groups.values():
            packed = _pack([progs[i] for i in idx])
            rule = packed[0]
            normals, s, t, w = K._rule_arrays(rule)
            m = len(idx)
            Sg = packed[9].shape[1]
            res = [
                np.zeros(m, dtype=np.int64),
                np.zeros(m, dtype=np.int64),
                np.zeros(m, dtype=np.int64),
                np.zeros((m, Sg), dtype=np.int64),
                np.full((m, Sg, NROW), np.nan),
                np.zeros((m, Sg), dtype=np.bool_),
                np.full((m, Sg, NROW), np.nan),
                np.zeros((m, Sg), dtype=np.bool_),
                np.full((m, Sg, NROW), np.nan),
                np.zeros((m, Sg), dtype=np.int64),
                np.zeros((m, Sg), dtype=np.int64),
            ]
            batch_kernel(normals, s, t, w, *packed[1:], *res, False)
            ii = np.asarray(idx)
            out.status[ii] = res[0]
            out.invalid_reason[ii] = res[1]
            out.fail_reason[ii] = res[2]
            out.outcome[ii, :Sg] = res[3]
            out.end[ii, :Sg] = res[4]
            out.instability[ii, :Sg] = res[5]
            out.instability_row[ii, :Sg] = res[6]
            out.plastic_limit[ii, :Sg] = res[7]
            out.plastic_limit_row[ii, :Sg] = res[8]
            out.n_increments[ii, :Sg] = res[9]
            out.n_substeps[ii, :Sg] = res[10]
    finally:
        numba.set_parallel_chunksize(old_chunk)
        numba.set_num_threads(old_threads)
    return out
