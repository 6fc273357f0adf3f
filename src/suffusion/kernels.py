"""Numba kernels of the contact-plane model: the fast path of :mod:`suffusion.model`.

The same equations as the NumPy reference, one function per equation, each citing it as
"(sN)" (equation N of the seed paper), so the two files read side by side. The kernels
work on plain arrays: the rule as contiguous float64 arrays (``normals``, ``s``, ``t`` of
shape (N, 3), ``weights`` of shape (N,)) and the material constants as a float64 vector
``c`` indexed by the ``C_*`` names below (``kp_hertz`` stored as 1.0 / 0.0). Loops over
planes run in index order, like the reference's sums.

Public API (the Python wrappers only pack and unpack):

- :func:`make_response` -> ``(state, sigma1, fe1, e_guess, e_tol, max_iter)`` returning a
  :class:`suffusion.model.PlaneResponse`, as ``model.stress_increment_response``;
- :func:`make_tangent` -> ``(state, active_or_None)`` returning a
  :class:`suffusion.model.Tangent`, as ``model.tangent``;
- :func:`make_integrate` -> the whole ``MaterialPoint.integrate`` of one increment
  (Newton loop included) in one compiled call, returning an
  :class:`suffusion.material_point.Outcome`;
- :func:`warmup` compiles (or loads from the cache) every kernel.

Failure reasons are small ints inside the kernels (see ``REASONS``).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from . import model as ref
from .rules import IntegrationRule

__all__ = [
    "REASONS",
    "make_response",
    "make_response_at",
    "make_tangent",
    "pack_constants",
    "warmup",
]

#: reason code -> reason string (0 is success)
REASONS = ("", "tension", "limit", "csl", "feedback", "newton", "singular")
OK, TENSION, LIMIT, CSL, FEEDBACK, NEWTON, SINGULAR = range(7)

# indices of the constants vector (order of model.Constants)
C_E_REF = 0
C_P_REF = 1
C_LAM = 2
C_TAN_MU = 3
C_TAN_0 = 4
C_M = 5
C_KN0 = 6
C_KT0 = 7
C_KP0 = 8
C_N = 9
C_GG = 10
C_L = 11
C_XI_REF = 12
C_E_XI = 13
C_KP_HERTZ = 14

_SQRT2 = math.sqrt(2.0)
# Mandel order (11, 22, 33, 23, 13, 12), as suffusion.tensors
_MI = np.array([0, 1, 2, 1, 0, 0], dtype=np.int64)
_MJ = np.array([0, 1, 2, 2, 2, 1], dtype=np.int64)
_MW = np.array([1.0, 1.0, 1.0, _SQRT2, _SQRT2, _SQRT2])

_jit = numba.njit(cache=True, nogil=True)


def pack_constants(c: ref.Constants) -> np.ndarray:
    """model.Constants -> the float64 vector the kernels read (kp_hertz as 1.0/0.0)."""
    return np.array([float(v) for v in c], dtype=np.float64)


def _rule_arrays(rule: IntegrationRule):
    return tuple(
        np.ascontiguousarray(a, dtype=np.float64)
        for a in (rule.normals, rule.s, rule.t, rule.weights)
    )


# ----------------------------------------------------------------------------------------
# One function per equation (scalars: one plane)
# ----------------------------------------------------------------------------------------


@_jit
def array_power(x, y):
    """x**y as NumPy evaluates ``array ** scalar`` (sqrt for 0.5, square for 2), so that
    the per-plane powers round as the reference's."""
    if y == 0.5:
        return math.sqrt(x)
    if y == 2.0:
        return x * x
    return x**y


@_jit
def dot3(x0, x1, x2, y0, y1, y2):
    """x . y of 3-vectors summed as NumPy's einsum sums a contiguous length-3 contraction
    (two SIMD lanes: (x0 y0 + x2 y2) + x1 y1), so that a shear force that is zero up to
    round-off rounds as in the reference (it decides whether a plane counts as sliding)."""
    return (x0 * y0 + x2 * y2) + x1 * y1


@_jit
def contact_density(e, c):
    """Contact density xi = N l^3 / V at void ratio e, (s18) tied to (xi_ref, e_xi)."""
    return c[C_XI_REF] * c[C_E_XI] * (1.0 + c[C_E_XI]) / (e * (1.0 + e))


@_jit
def contact_density_log_slope(e):
    """-d ln(xi)/de of (s18): (1 + 2e) / (e (1 + e))."""
    return (1.0 + 2.0 * e) / (e * (1.0 + e))


@_jit
def critical_void_ratio(p, c):
    """Critical void ratio e_c = e_ref - lambda ln(p'/p_ref), (s9b) with the natural log."""
    return c[C_E_REF] - c[C_LAM] * math.log(p / c[C_P_REF])


@_jit
def interlocking_friction(e, p, c):
    """tan(phi_p) = (e_c/e)^m tan(phi_mu), (s8)."""
    return (critical_void_ratio(p, c) / e) ** c[C_M] * c[C_TAN_MU]


@_jit
def contact_forces(sigma, xi, normals, s, t, c, fn, fs, ft):
    """Mean contact force of each plane from stress (static hypothesis), (s13).

    f_alpha = (3 l^2 / xi) sigma . n_alpha; writes (f_n, f_s, f_t) (local frame) of every
    plane into fn, fs, ft.
    """
    scale = 3.0 * (c[C_L] * c[C_L]) / xi
    for a in range(normals.shape[0]):
        # traction_j = n_i sigma_ij (sigma symmetric)
        tr0 = (
            normals[a, 0] * sigma[0, 0] + normals[a, 1] * sigma[1, 0] + normals[a, 2] * sigma[2, 0]
        )
        tr1 = (
            normals[a, 0] * sigma[0, 1] + normals[a, 1] * sigma[1, 1] + normals[a, 2] * sigma[2, 1]
        )
        tr2 = (
            normals[a, 0] * sigma[0, 2] + normals[a, 1] * sigma[1, 2] + normals[a, 2] * sigma[2, 2]
        )
        fn[a] = scale * dot3(tr0, tr1, tr2, normals[a, 0], normals[a, 1], normals[a, 2])
        fs[a] = scale * dot3(tr0, tr1, tr2, s[a, 0], s[a, 1], s[a, 2])
        ft[a] = scale * dot3(tr0, tr1, tr2, t[a, 0], t[a, 1], t[a, 2])


@_jit
def shear_force(fs, ft):
    """T = sqrt(f_s^2 + f_t^2), (s5a)."""
    return math.hypot(fs, ft)


@_jit
def significant_shear(T, fn):
    """T with round-off (T <= 1e-12 f_n, e.g. under isotropic stress) set to zero."""
    return T if T > 1e-12 * fn else 0.0


@_jit
def hertz_mindlin_ratio(fn, c):
    """(f_n/(G_g l^2))^n, the factor of (s3)."""
    return array_power(fn / (c[C_GG] * (c[C_L] * c[C_L])), c[C_N])


@_jit
def normal_stiffness(fn, c):
    """k_n = k_n0 (f_n/(G_g l^2))^n, (s3)."""
    return c[C_KN0] * hertz_mindlin_ratio(fn, c)


@_jit
def tangential_stiffness(fn, c):
    """k_t = k_t0 (f_n/(G_g l^2))^n, (s3)."""
    return c[C_KT0] * hertz_mindlin_ratio(fn, c)


@_jit
def elastic_normal_displacement(fn, c):
    """delta_n^e(f_n) = integral of df_n / k_n(f_n), the exact integral of (s1)-(s3)."""
    n = c[C_N]
    return (c[C_GG] * (c[C_L] * c[C_L])) ** n * array_power(fn, 1.0 - n) / (c[C_KN0] * (1.0 - n))


@_jit
def plastic_stiffness(fn, c):
    """k_p of (s6): k_p0 (f_n/(G_g l^2))^n (model.md's scaling) or the constant k_p0."""
    if c[C_KP_HERTZ] != 0.0:
        return c[C_KP0] * hertz_mindlin_ratio(fn, c)
    return c[C_KP0]


@_jit
def hardening(slip, fn, tan_p, kp):
    """kappa = k_p tan(phi_p) Dp / (|f_n| tan(phi_p) + k_p Dp), (s6)."""
    return kp * tan_p * slip / (abs(fn) * tan_p + kp * slip)


@_jit
def equilibrium_sliding(T, fn, tan_p, kp):
    """Inverse of (s6) on the yield surface T = f_n kappa (4): the sliding Dp at which
    the plane is in equilibrium, Dp = eta f_n tan_p / (k_p (tan_p - eta)), eta = T/f_n.

    Only meaningful for eta < tan_p (the caller checks the plastic limit first).
    """
    eta = T / fn
    return T * tan_p / (kp * (tan_p - eta))


@_jit
def dilatancy(T, fn, tan_0):
    """d(delta_n^p)/d(Dp) = tan(phi_0) - T/f_n, (s7) compression positive."""
    return tan_0 - T / fn


@_jit
def strain_from_displacements(dd, normals, w, c, out):
    """Strain increment from plane displacement increments (global components), (s11):
    du_{j,i} = (3/l) sum_a w_a ddelta_{a,j} n_{a,i}; writes the symmetric part to out."""
    g = np.zeros((3, 3))
    for i in range(3):
        for j in range(3):
            acc = 0.0
            for a in range(normals.shape[0]):
                acc += w[a] * dd[a, j] * normals[a, i]
            g[i, j] = (3.0 / c[C_L]) * acc
    for i in range(3):
        for j in range(3):
            out[i, j] = 0.5 * (g[i, j] + g[j, i])


# ----------------------------------------------------------------------------------------
# Increment response
# ----------------------------------------------------------------------------------------


@_jit
def plane_displacements(fn0, fs0, ft0, fn1, fs1, ft1, d_slip, normals, s, t, c, order, dd):
    """Displacement increment of each plane (global components) for forces f0 -> f1 and
    sliding increment d_slip, into dd (N, 3). order=2: mid-increment quadrature of k_t,
    of the sliding direction and of the dilatancy ratio; order=1: start-of-increment."""
    for a in range(normals.shape[0]):
        if order == 2:
            fnq = 0.5 * (fn0[a] + fn1[a])
            fsq = 0.5 * (fs0[a] + fs1[a])
            ftq = 0.5 * (ft0[a] + ft1[a])
        else:
            fnq, fsq, ftq = fn0[a], fs0[a], ft0[a]
        Tq = shear_force(fsq, ftq)
        # sliding direction: along the shear force (normality of (4) in the plane)
        T1 = shear_force(fs1[a], ft1[a])
        use_end = Tq <= 1e-12 * fnq  # no shear force yet: use the end direction
        Tdir = T1 if use_end else Tq
        safe = Tdir if Tdir > 0.0 else 1.0
        us = (fs1[a] if use_end else fsq) / safe
        ut = (ft1[a] if use_end else ftq) / safe
        kt = tangential_stiffness(fnq, c)
        dn = elastic_normal_displacement(fn1[a], c) - elastic_normal_displacement(fn0[a], c)
        dn = dn + d_slip[a] * dilatancy(Tq, fnq, c[C_TAN_0])  # (s7)
        ds = (fs1[a] - fs0[a]) / kt + d_slip[a] * us
        dt = (ft1[a] - ft0[a]) / kt + d_slip[a] * ut
        for j in range(3):
            dd[a, j] = dn * normals[a, j] + ds * s[a, j] + dt * t[a, j]


@_jit
def _end_state(
    e1,
    sigma1,
    p1,
    e0,
    slip0,
    erosion_factor,
    fn0,
    fs0,
    ft0,
    normals,
    s,
    t,
    w,
    c,
    fn1,
    fs1,
    ft1,
    slip1,
    d_slip,
    deps,
    dd,
):
    """phi(e1) of the reference: the end-of-increment planes at void ratio e1.

    Fills fn1.., slip1, d_slip, deps; returns (reason, e_new, max utilisation)."""
    xi1 = contact_density(e1, c)
    contact_forces(sigma1, xi1, normals, s, t, c, fn1, fs1, ft1)
    N = normals.shape[0]
    for a in range(N):
        if fn1[a] <= 0.0:
            return TENSION, 0.0, 0.0
    tan_p = interlocking_friction(e1, p1, c)
    umax = -np.inf
    for a in range(N):
        u = significant_shear(shear_force(fs1[a], ft1[a]), fn1[a]) / (fn1[a] * tan_p)
        if not u <= umax:  # (NaN propagates)
            umax = u
    if not umax < 1.0:  # (also catches NaN)
        return LIMIT, 0.0, 0.0
    for a in range(N):
        T1 = significant_shear(shear_force(fs1[a], ft1[a]), fn1[a])
        eq = equilibrium_sliding(T1, fn1[a], tan_p, plastic_stiffness(fn1[a], c))
        slip1[a] = slip0[a] if slip0[a] >= eq else eq
        d_slip[a] = slip1[a] - slip0[a]
    plane_displacements(fn0, fs0, ft0, fn1, fs1, ft1, d_slip, normals, s, t, c, 2, dd)
    strain_from_displacements(dd, normals, w, c, deps)
    tr = deps[0, 0] + deps[1, 1] + deps[2, 2]
    e_new = (1.0 + e0) * (1.0 - tr) * erosion_factor - 1.0
    return OK, e_new, umax


@_jit
def response_kernel(
    normals,
    s,
    t,
    w,
    c,
    sigma0,
    e0,
    fe0,
    slip0,
    sigma1,
    fe1,
    has_guess,
    e_guess,
    e_tol,
    max_iter,
):
    """Strain increment for the stress path sigma0 -> sigma1 (linear) and fe0 -> fe1.

    The same secant iteration on the end-of-increment void ratio as
    ``model.stress_increment_response``. Returns (reason, e1, deps, deps_low, slip1,
    active, utilisation, iterations); on failure only the reason is meaningful.
    """
    N = normals.shape[0]
    deps = np.zeros((3, 3))
    deps_low = np.zeros((3, 3))
    slip_out = np.empty(N)
    active = np.zeros(N, dtype=np.bool_)
    xi0 = contact_density(e0, c)
    fn0 = np.empty(N)
    fs0 = np.empty(N)
    ft0 = np.empty(N)
    contact_forces(sigma0, xi0, normals, s, t, c, fn0, fs0, ft0)
    p1 = (sigma1[0, 0] + sigma1[1, 1] + sigma1[2, 2]) / 3.0
    if p1 <= 0.0:
        return TENSION, e0, deps, deps_low, slip_out, active, 1.0, 0
    ec1 = critical_void_ratio(p1, c)
    if ec1 <= 0.0:
        return CSL, e0, deps, deps_low, slip_out, active, 1.0, 0
    erosion_factor = (1.0 - fe0) / (1.0 - fe1)
    # two sets of end-of-increment buffers: "a" (last good point) and "b" (trial)
    fn_a, fs_a, ft_a = np.empty(N), np.empty(N), np.empty(N)
    fn_b, fs_b, ft_b = np.empty(N), np.empty(N), np.empty(N)
    slip_a, dsl_a, slip_b, dsl_b = np.empty(N), np.empty(N), np.empty(N), np.empty(N)
    deps_a = np.zeros((3, 3))
    deps_b = np.zeros((3, 3))
    dd = np.empty((N, 3))

    # secant iteration on r(e) = phi(e) - e, safeguarded by halving towards a good point
    e_a = e_guess if has_guess else (1.0 + e0) * erosion_factor - 1.0
    why, enew_a, util_a = _end_state(
        e_a,
        sigma1,
        p1,
        e0,
        slip0,
        erosion_factor,
        fn0,
        fs0,
        ft0,
        normals,
        s,
        t,
        w,
        c,
        fn_a,
        fs_a,
        ft_a,
        slip_a,
        dsl_a,
        deps_a,
        dd,
    )
    if why != OK:
        return why, e0, deps, deps_low, slip_out, active, 1.0, 0
    r_a = enew_a - e_a
    e_b = enew_a
    it = 1
    e_next = 0.0
    while abs(r_a) > e_tol * (1.0 + abs(e_a)) and it < max_iter:
        if e_b <= 0.0:
            return FEEDBACK, e0, deps, deps_low, slip_out, active, 1.0, 0
        why, enew_b, util_b = _end_state(
            e_b,
            sigma1,
            p1,
            e0,
            slip0,
            erosion_factor,
            fn0,
            fs0,
            ft0,
            normals,
            s,
            t,
            w,
            c,
            fn_b,
            fs_b,
            ft_b,
            slip_b,
            dsl_b,
            deps_b,
            dd,
        )
        it += 1
        if why != OK:
            e_b = 0.5 * (e_a + e_b)
            continue
        r_b = enew_b - e_b
        converged = abs(r_b) <= e_tol * (1.0 + abs(e_b))
        if not converged:
            denom = r_b - r_a
            e_next = e_b - r_b * (e_b - e_a) / denom if denom != 0.0 else enew_b
        # out_a <- out_b
        e_a, r_a, enew_a, util_a = e_b, r_b, enew_b, util_b
        fn_a, fn_b = fn_b, fn_a
        fs_a, fs_b = fs_b, fs_a
        ft_a, ft_b = ft_b, ft_a
        slip_a, slip_b = slip_b, slip_a
        dsl_a, dsl_b = dsl_b, dsl_a
        deps_a, deps_b = deps_b, deps_a
        if converged:
            break
        e_b = e_next
    if abs(r_a) > e_tol * (1.0 + abs(e_a)):
        return FEEDBACK, e0, deps, deps_low, slip_out, active, 1.0, 0
    plane_displacements(fn0, fs0, ft0, fn_a, fs_a, ft_a, dsl_a, normals, s, t, c, 1, dd)
    strain_from_displacements(dd, normals, w, c, deps_low)
    for a in range(N):
        slip_out[a] = slip_a[a]
        active[a] = dsl_a[a] > 0.0
    return OK, enew_a, deps_a, deps_low, slip_out, active, util_a, it


@_jit
def response_at_kernel(normals, s, t, w, c, sigma0, e0, fe0, slip0, sigma1, e1, fe1):
    """``model.response_at_void_ratio``: the increment with the end void ratio taken as
    e1. Returns (reason, implied e, deps, deps_check, slip1, active, utilisation)."""
    N = normals.shape[0]
    deps = np.zeros((3, 3))
    deps_check = np.zeros((3, 3))
    slip1 = np.empty(N)
    active = np.zeros(N, dtype=np.bool_)
    p1 = (sigma1[0, 0] + sigma1[1, 1] + sigma1[2, 2]) / 3.0
    if not p1 > 0.0:
        return TENSION, e0, deps, deps_check, slip1, active, 1.0
    if not critical_void_ratio(p1, c) > 0.0:
        return CSL, e0, deps, deps_check, slip1, active, 1.0
    if not e1 > 0.0:
        return FEEDBACK, e0, deps, deps_check, slip1, active, 1.0
    fn0, fs0, ft0 = np.empty(N), np.empty(N), np.empty(N)
    contact_forces(sigma0, contact_density(e0, c), normals, s, t, c, fn0, fs0, ft0)
    fn1, fs1, ft1 = np.empty(N), np.empty(N), np.empty(N)
    d_slip = np.empty(N)
    dd = np.empty((N, 3))
    why, e_new, util = _end_state(
        e1,
        sigma1,
        p1,
        e0,
        slip0,
        (1.0 - fe0) / (1.0 - fe1),
        fn0,
        fs0,
        ft0,
        normals,
        s,
        t,
        w,
        c,
        fn1,
        fs1,
        ft1,
        slip1,
        d_slip,
        deps,
        dd,
    )
    if why != OK:
        return why, e0, deps, deps_check, slip1, active, 1.0
    plane_displacements(fn0, fs0, ft0, fn1, fs1, ft1, d_slip, normals, s, t, c, 1, dd)
    strain_from_displacements(dd, normals, w, c, deps_check)
    for a in range(N):
        active[a] = d_slip[a] > 0.0
    return OK, e_new, deps, deps_check, slip1, active, util


# ----------------------------------------------------------------------------------------
# Tangent
# ----------------------------------------------------------------------------------------


@_jit
def at_yield_kernel(normals, s, t, c, sigma, e, slip, rtol):
    """Planes that are on their hardening curve (loading would make them slide)."""
    N = normals.shape[0]
    p = (sigma[0, 0] + sigma[1, 1] + sigma[2, 2]) / 3.0
    fn, fs, ft = np.empty(N), np.empty(N), np.empty(N)
    contact_forces(sigma, contact_density(e, c), normals, s, t, c, fn, fs, ft)
    tan_p = interlocking_friction(e, p, c)
    out = np.zeros(N, dtype=np.bool_)
    for a in range(N):
        T = shear_force(fs[a], ft[a])
        eq = equilibrium_sliding(T, fn[a], tan_p, plastic_stiffness(fn[a], c))
        # a shear force at round-off level (isotropic stress) is no shear force
        out[a] = (T > 1e-12 * fn[a]) and (slip[a] > 0.0) and (eq >= slip[a] * (1.0 - rtol))
    return out


@_jit
def plane_utilisation_kernel(normals, s, t, c, sigma, e):
    """eta_alpha / tan(phi_p) for each plane: 1 is the plastic limit of that plane."""
    N = normals.shape[0]
    p = (sigma[0, 0] + sigma[1, 1] + sigma[2, 2]) / 3.0
    fn, fs, ft = np.empty(N), np.empty(N), np.empty(N)
    contact_forces(sigma, contact_density(e, c), normals, s, t, c, fn, fs, ft)
    tan_p = interlocking_friction(e, p, c)
    out = np.empty(N)
    for a in range(N):
        out[a] = shear_force(fs[a], ft[a]) / (fn[a] * tan_p)
    return out


@_jit
def tangent_kernel(normals, s, t, w, c, sigma, e, fe, slip, has_active, active_in):
    """Tangent compliance (s15)-(s16) with the void-ratio and pressure couplings.

    C_ijmp = (9 l / xi) sum_a w_a (k^ep_a)^-1_jp n_i n_m (symmetrised), where
    (k^ep)^-1 = K_e^-1 + b (x) g on sliding planes (b: flow direction with dilatancy (s7),
    g: gradient of the equilibrium sliding, the inverse of (s6)); the couplings of
    tan(phi_p) with p' ((s9b), (s8)) and with e (s8), of xi with e (s18) and of e with
    eps_v and fe are eliminated exactly (a rank-one update). Returns (C (6,6) Mandel,
    c_fe (6,), feedback).
    """
    N = normals.shape[0]
    lc = c[C_L]
    p = (sigma[0, 0] + sigma[1, 1] + sigma[2, 2]) / 3.0
    xi = contact_density(e, c)
    fn, fs, ft = np.empty(N), np.empty(N), np.empty(N)
    contact_forces(sigma, xi, normals, s, t, c, fn, fs, ft)
    tan_p = interlocking_friction(e, p, c)
    ec = critical_void_ratio(p, c)
    if has_active:
        active = active_in
    else:
        active = at_yield_kernel(normals, s, t, c, sigma, e, slip, 1e-9)
    n_kp = c[C_N] if c[C_KP_HERTZ] != 0.0 else 0.0
    beta = contact_density_log_slope(e)
    kp_press = tan_p * c[C_M] * (-c[C_LAM] / (p * ec)) / 3.0
    k_e = -tan_p * c[C_M] / e
    # per plane: Dg = R Dl R^T (global compliance of the plane), Rb h, and dd/de
    Dg = np.empty((N, 3, 3))
    Rbh = np.empty((N, 3))  # Rb * (h kp_press)
    dd_de = np.empty((N, 3))
    R = np.empty((3, 3))
    Dl = np.empty((3, 3))
    b = np.empty(3)
    g = np.empty(3)
    Rb = np.empty(3)
    fglob = np.empty(3)
    for a in range(N):
        T = shear_force(fs[a], ft[a])
        kn = normal_stiffness(fn[a], c)
        kt = tangential_stiffness(fn[a], c)
        kp = plastic_stiffness(fn[a], c)
        act = active[a] and (T > 1e-12 * fn[a])
        safeT = T if T > 0.0 else 1.0
        eta = T / fn[a]
        D = tan_p - eta if act else 1.0
        slip_eq = T * tan_p / (kp * D) if act else 0.0
        dS_dT = tan_p**2 / (kp * D**2)
        dS_dfn = -n_kp * slip_eq / fn[a] - eta**2 * tan_p / (kp * D**2)
        dS_dtan = -T * eta / (kp * D**2)
        # local frame R = [n s t] (columns)
        for i in range(3):
            R[i, 0] = normals[a, i]
            R[i, 1] = s[a, i]
            R[i, 2] = t[a, i]
        b[0] = dilatancy(T, fn[a], c[C_TAN_0])
        b[1] = fs[a] / safeT
        b[2] = ft[a] / safeT
        g[0] = dS_dfn
        g[1] = dS_dT * fs[a] / safeT
        g[2] = dS_dT * ft[a] / safeT
        for i in range(3):
            for j in range(3):
                Dl[i, j] = 0.0
        Dl[0, 0] = 1.0 / kn
        Dl[1, 1] = 1.0 / kt
        Dl[2, 2] = 1.0 / kt
        if act:
            for i in range(3):
                for j in range(3):
                    Dl[i, j] += b[i] * g[j]
        for i in range(3):
            for m in range(3):
                acc = 0.0
                for j in range(3):
                    for k in range(3):
                        acc += R[i, j] * Dl[j, k] * R[m, k]
                Dg[a, i, m] = acc
        h = dS_dtan if act else 0.0
        for i in range(3):
            Rb[i] = dot3(R[i, 0], R[i, 1], R[i, 2], b[0], b[1], b[2]) if act else 0.0
            Rbh[a, i] = Rb[i] * (h * kp_press)
        # void-ratio part: df = f beta de (xi), d tan_p = -tan_p m de / e
        for i in range(3):
            fglob[i] = fn[a] * normals[a, i] + fs[a] * s[a, i] + ft[a] * t[a, i]
        for j in range(3):
            acc = dot3(Dg[a, j, 0], Dg[a, j, 1], Dg[a, j, 2], fglob[0], fglob[1], fglob[2])
            dd_de[a, j] = beta * acc + Rb[j] * (h * k_e)
    scale = 3.0 * (lc * lc) / xi
    k_s = (3.0 / lc) * scale
    # stress part: A_ijpq = (3/l) scale sum w n_i Dg_jp n_q
    #   + (3/l) sum w n_i Rb_j h kp_press delta_pq (pressure dependence of tan_p via e_c)
    A = np.zeros((3, 3, 3, 3))
    for i in range(3):
        for j in range(3):
            for pp in range(3):
                for q in range(3):
                    acc = 0.0
                    for a in range(N):
                        acc += w[a] * normals[a, i] * Dg[a, j, pp] * normals[a, q]
                    A[i, j, pp, q] = k_s * acc
            for pp in range(3):
                acc = 0.0
                for a in range(N):
                    acc += w[a] * normals[a, i] * Rbh[a, j]
                A[i, j, pp, pp] += (3.0 / lc) * acc
    # a_e: d eps / de at fixed stress
    ae = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            acc = 0.0
            for a in range(N):
                acc += w[a] * dd_de[a, j] * normals[a, i]
            ae[i, j] = (3.0 / lc) * acc
    ae_s = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            ae_s[i, j] = 0.5 * (ae[i, j] + ae[j, i])
    # Mandel form of the symmetrised A, built directly
    AM = np.empty((6, 6))
    for I in range(6):
        i, j = _MI[I], _MJ[I]
        for J in range(6):
            pp, q = _MI[J], _MJ[J]
            a1 = 0.5 * (A[i, j, pp, q] + A[j, i, pp, q])
            a2 = 0.5 * (A[i, j, q, pp] + A[j, i, q, pp])
            AM[I, J] = 0.5 * (a1 + a2) * _MW[I] * _MW[J]
    aeM = np.empty(6)
    for I in range(6):
        aeM[I] = ae_s[_MI[I], _MJ[I]] * _MW[I]
    tr_ae = ae_s[0, 0] + ae_s[1, 1] + ae_s[2, 2]
    feedback = 1.0 + (1.0 + e) * tr_ae
    fac = (1.0 + e) / feedback
    C = np.empty((6, 6))
    for J in range(6):
        tr_A = AM[0, J] + AM[1, J] + AM[2, J]
        for I in range(6):
            C[I, J] = AM[I, J] - fac * (aeM[I] * tr_A)
    c_fe = np.empty(6)
    for I in range(6):
        c_fe[I] = aeM[I] * (1.0 + e) / ((1.0 - fe) * feedback)
    return C, c_fe, feedback, AM, aeM


# ----------------------------------------------------------------------------------------
# Python wrappers: pack, call, unpack
# ----------------------------------------------------------------------------------------


def _f64(a) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float64)


def make_response(rule: IntegrationRule, constants: ref.Constants):
    """``(state, sigma1, fe1, e_guess, e_tol, max_iter) -> model.PlaneResponse``, the
    same as ``model.stress_increment_response(state, sigma1, fe1, rule, constants,
    e_guess, e_tol, max_iter)``."""
    n, s, t, w = _rule_arrays(rule)
    c = pack_constants(constants)

    def response(state, sigma1, fe1, e_guess=None, e_tol=1e-12, max_iter=60):
        has = e_guess is not None
        why, e1, deps, deps_low, slip1, active, util, it = response_kernel(
            n,
            s,
            t,
            w,
            c,
            _f64(state.sigma),
            float(state.e),
            float(state.fe),
            _f64(state.slip),
            _f64(sigma1),
            float(fe1),
            has,
            float(e_guess) if has else 0.0,
            float(e_tol),
            int(max_iter),
        )
        if why != OK:
            return ref._fail(REASONS[why], state)
        return ref.PlaneResponse(True, "", e1, deps, deps_low, slip1, active, util, it)

    return response


def make_response_at(rule: IntegrationRule, constants: ref.Constants):
    """``(state, sigma1, e1, fe1) -> model.PlaneResponse``, the same as
    ``model.response_at_void_ratio(state, sigma1, e1, fe1, rule, constants)``."""
    n, s, t, w = _rule_arrays(rule)
    c = pack_constants(constants)

    def response_at(state, sigma1, e1, fe1):
        why, e_new, deps, deps_check, slip1, active, util = response_at_kernel(
            n,
            s,
            t,
            w,
            c,
            _f64(state.sigma),
            float(state.e),
            float(state.fe),
            _f64(state.slip),
            _f64(sigma1),
            float(e1),
            float(fe1),
        )
        if why != OK:
            return ref._fail(REASONS[why], state)
        return ref.PlaneResponse(True, "", e_new, deps, deps_check, slip1, active, util, 0)

    return response_at


def make_tangent(rule: IntegrationRule, constants: ref.Constants):
    """``(state, active_or_None) -> model.Tangent``, the same as
    ``model.tangent(state, rule, constants, active)``."""
    n, s, t, w = _rule_arrays(rule)
    c = pack_constants(constants)
    none = np.zeros(n.shape[0], dtype=np.bool_)

    def tangent(state, active=None):
        has = active is not None
        act = np.ascontiguousarray(active, dtype=np.bool_) if has else none
        C, c_fe, fb, AM, aeM = tangent_kernel(
            n,
            s,
            t,
            w,
            c,
            _f64(state.sigma),
            float(state.e),
            float(state.fe),
            _f64(state.slip),
            has,
            act,
        )
        return ref.Tangent(C, c_fe, fb, AM, aeM)

    return tangent


def make_utilisation(rule: IntegrationRule, constants: ref.Constants):
    """``state -> (N,)`` the same as ``model.plane_utilisation(state, rule, constants)``."""
    n, s, t, _w = _rule_arrays(rule)
    c = pack_constants(constants)

    def utilisation(state):
        return plane_utilisation_kernel(n, s, t, c, _f64(state.sigma), float(state.e))

    return utilisation


def warmup(rule: IntegrationRule | None = None) -> None:
    """Compile (or load from the on-disk cache) every kernel by running each once on a
    tiny rule (the 21-direction one unless given) and the Table 1 preset."""
    from .material import get_preset
    from .rules import get_rule

    rule = rule if rule is not None else get_rule("bazant-oh-21")
    c = ref.Constants.from_material(get_preset("hicher2013_table1"))
    sigma = np.diag([280e3, 280e3, 340e3])
    st = ref.initial_state(sigma, 0.35, 0.0, rule, c)
    make_tangent(rule, c)(st, None)
    make_tangent(rule, c)(st, np.ones(rule.n_directions, bool))
    make_response(rule, c)(st, sigma * 1.001, 0.0, None, 1e-12, 60)
    make_response(rule, c)(st, sigma * 1.001, 0.001, 0.35, 1e-12, 60)
    make_utilisation(rule, c)(st)
    make_response_at(rule, c)(st, sigma * 1.001, 0.35, 0.0)
