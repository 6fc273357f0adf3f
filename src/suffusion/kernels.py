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
- :func:`make_response_at` -> ``(state, sigma1, e1, fe1)``, as
  ``model.response_at_void_ratio`` (the end void ratio given);
- :func:`make_utilisation` -> ``state`` returning eta / tan(phi_p) per plane;
- :func:`make_integrate` -> the whole ``MaterialPoint.integrate`` of one increment
  (Newton loop included) in one compiled call, returning an
  :class:`suffusion.material_point.Outcome`;
- :func:`warmup` compiles (or loads from the cache) every kernel.

Failure reasons are small ints inside the kernels (see ``REASONS``, from
:mod:`suffusion.contract`).

Compile structure (what a first run compiles, see ``benchmarks/compile_profile.py``):
every compiled function is a separate Numba compilation per distinct argument-type
signature, and a literal argument (a constant code or flag such as ``True``) is a type of
its own. The functions called with literal flags (:func:`_tangent_of_rows`,
:func:`_end_state`, :func:`_fail`) are therefore small ``inline="always"`` wrappers that
pass the flags on as plain bools to one compiled function, so one specialisation serves
every caller.

Why one module of ~1500 lines: it is the compiled twin of :mod:`suffusion.model`, one
function per equation in the same order, so that the two read side by side (the
reference's 550 lines hold the same equations in NumPy's array form); the increment
(:func:`_integrate`) and its work arrays are one unit with the per-plane functions it
calls, and the Python wrappers at the end only pack and unpack for them.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np

from . import contract as _contract
from . import model as ref
from ._numba_stamp import install as _install_cache
from ._numba_startup import import_numba_arraymath
from .contract import pack_constants
from .contract import rule_arrays as _rule_arrays
from .rules import IntegrationRule

__all__ = [
    "REASONS",
    "make_integrate",
    "make_response",
    "make_response_at",
    "make_tangent",
    "pack_constants",
    "warmup",
]

#: the failure reasons, increment statuses and their codes (suffusion.contract)
REASONS, LOOP_REASONS, STATUSES = _contract.REASONS, _contract.LOOP_REASONS, _contract.STATUSES
OK, TENSION, LIMIT, CSL = _contract.OK, _contract.TENSION, _contract.LIMIT, _contract.CSL
FEEDBACK, NEWTON, SINGULAR = _contract.FEEDBACK, _contract.NEWTON, _contract.SINGULAR
NONFINITE, SUBSTEPS, TOLERANCE = _contract.NONFINITE, _contract.SUBSTEPS, _contract.TOLERANCE
ST_OK, ST_UNRELIABLE, ST_FAILED = _contract.ST_OK, _contract.ST_UNRELIABLE, _contract.ST_FAILED

#: the constants vector of :func:`pack_constants`: the fields of model.Constants in order
#: (the last, rate_form, is not read by the kernels: they implement the total form)
CONSTANT_NAMES = ref.Constants._fields
_C = {name: i for i, name in enumerate(CONSTANT_NAMES)}
C_E_REF, C_P_REF, C_LAM, C_TAN_MU = _C["e_ref"], _C["p_ref"], _C["lam"], _C["tan_mu"]
C_TAN_0, C_M, C_KN0, C_KT0, C_KP0 = _C["tan_0"], _C["m"], _C["k_n0"], _C["k_t0"], _C["k_p0"]
C_N, C_GG, C_L, C_XI_REF, C_E_XI = _C["n_exp"], _C["G_g"], _C["l"], _C["xi_ref"], _C["e_xi"]
C_KP_HERTZ = _C["kp_hertz"]

_SQRT2 = math.sqrt(2.0)
_INV_SQRT2 = 1.0 / _SQRT2
# Mandel order (11, 22, 33, 23, 13, 12), as suffusion.tensors
_MI = np.array([0, 1, 2, 1, 0, 0], dtype=np.int64)
_MJ = np.array([0, 1, 2, 2, 2, 1], dtype=np.int64)
_MW = np.array([1.0, 1.0, 1.0, _SQRT2, _SQRT2, _SQRT2])

_install_cache()  # cached on disk, keyed on all the compiled sources (_numba_cache)
_jit = numba.njit(cache=True, nogil=True)
# Kernels that neither allocate nor return arrays are compiled without the Numba runtime
# (NRT), so that Numba does not reference-count their array arguments: with it, every call
# of such a function increments and decrements (atomically) the count of each array it is
# given, and so does every loop iteration through a helper that is given an array and has
# a raise path (a division's ZeroDivisionError), as Numba's refcount pruning cannot remove
# them across loops and raise paths (they took a fifth of the time of an increment). Numba
# refuses to compile such a function if it allocates.
_leaf = numba.njit(cache=True, nogil=True, _nrt=False)
_inline = numba.njit(cache=True, nogil=True, inline="always")

# the substep resize rule of suffusion.contract, compiled
_step_factor = _leaf(_contract.step_factor)

# before the first dispatch: Numba's BLAS check without all of scipy.linalg (0.25 s)
import_numba_arraymath()


# ----------------------------------------------------------------------------------------
# One function per equation (scalars: one plane)
# ----------------------------------------------------------------------------------------


@_leaf
def array_power(x, y):
    """x**y as NumPy evaluates ``array ** scalar`` (sqrt for 0.5, square for 2), so that
    the per-plane powers round as the reference's."""
    if y == 0.5:
        return math.sqrt(x)
    if y == 2.0:
        return x * x
    return x**y


@_leaf
def dot3(x0, x1, x2, y0, y1, y2):
    """x . y of 3-vectors summed as NumPy's einsum sums a contiguous length-3 contraction
    (two SIMD lanes: (x0 y0 + x2 y2) + x1 y1), so that a shear force that is zero up to
    round-off rounds as in the reference (it decides whether a plane counts as sliding)."""
    return (x0 * y0 + x2 * y2) + x1 * y1


@_leaf
def contact_density(e, c):
    """Contact density xi = N l^3 / V at void ratio e, (s18) tied to (xi_ref, e_xi)."""
    return c[C_XI_REF] * c[C_E_XI] * (1.0 + c[C_E_XI]) / (e * (1.0 + e))


@_leaf
def contact_density_log_slope(e):
    """-d ln(xi)/de of (s18): (1 + 2e) / (e (1 + e))."""
    return (1.0 + 2.0 * e) / (e * (1.0 + e))


@_leaf
def critical_void_ratio(p, c):
    """Critical void ratio e_c = e_ref - lambda ln(p'/p_ref), (s9b) with the natural log."""
    return c[C_E_REF] - c[C_LAM] * math.log(p / c[C_P_REF])


@_leaf
def interlocking_friction(e, p, c):
    """tan(phi_p) = (e_c/e)^m tan(phi_mu), (s8)."""
    return (critical_void_ratio(p, c) / e) ** c[C_M] * c[C_TAN_MU]


@_leaf
def force_scale(xi, c):
    """3 l^2 / xi, the factor of (s13) from the traction sigma . n to the contact force."""
    return 3.0 * (c[C_L] * c[C_L]) / xi


@_leaf
def contact_forces(sigma, xi, normals, s, t, c, fn, fs, ft):
    """Mean contact force of each plane from stress (static hypothesis), (s13).

    f_alpha = (3 l^2 / xi) sigma . n_alpha; writes (f_n, f_s, f_t) (local frame) of every
    plane into fn, fs, ft.
    """
    scale = force_scale(xi, c)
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


@_leaf
def shear_force(fs, ft):
    """T = sqrt(f_s^2 + f_t^2), (s5a)."""
    return math.hypot(fs, ft)


@_leaf
def significant_shear(T, fn):
    """T with round-off (T <= 1e-12 f_n, e.g. under isotropic stress) set to zero."""
    return T if T > 1e-12 * fn else 0.0


@_leaf
def hertz_mindlin_ratio(fn, c):
    """(f_n/(G_g l^2))^n, the factor of (s3)."""
    return array_power(fn / (c[C_GG] * (c[C_L] * c[C_L])), c[C_N])


@_leaf
def scaled_hertz_mindlin_ratio(scale_ratio, b_pow):
    """The factor of (s3) for a force f_n = scale b: (scale/(G_g l^2))^n b^n, with
    ``scale_ratio`` = (scale/(G_g l^2))^n and ``b_pow`` = b^n computed once (the end
    forces of an increment scale with 1/xi(e1) only, so their powers are hoisted out of
    the void-ratio iteration; equal to :func:`hertz_mindlin_ratio` up to round-off)."""
    return scale_ratio * b_pow


@_leaf
def normal_stiffness(ratio, c):
    """k_n = k_n0 (f_n/(G_g l^2))^n, (s3), from the factor ``ratio``."""
    return c[C_KN0] * ratio


@_leaf
def tangential_stiffness(ratio, c):
    """k_t = k_t0 (f_n/(G_g l^2))^n, (s3), from the factor ``ratio``."""
    return c[C_KT0] * ratio


@_leaf
def elastic_normal_displacement(fn, ratio, c):
    """delta_n^e(f_n) = integral of df_n / k_n(f_n), the exact integral of (s1)-(s3):
    (G_g l^2)^n f_n^(1-n) / (k_n0 (1-n)) = f_n / (k_n0 ratio (1-n))."""
    return fn / (c[C_KN0] * ratio * (1.0 - c[C_N]))


@_leaf
def plastic_stiffness(ratio, c):
    """k_p of (s6): k_p0 (f_n/(G_g l^2))^n (model.md's scaling) or the constant k_p0."""
    if c[C_KP_HERTZ] != 0.0:
        return c[C_KP0] * ratio
    return c[C_KP0]


@_leaf
def hardening(slip, fn, tan_p, kp):
    """kappa = k_p tan(phi_p) Dp / (|f_n| tan(phi_p) + k_p Dp), (s6)."""
    return kp * tan_p * slip / (abs(fn) * tan_p + kp * slip)


@_leaf
def equilibrium_sliding(T, fn, tan_p, kp):
    """Inverse of (s6) on the yield surface T = f_n kappa (4): the sliding Dp at which
    the plane is in equilibrium, Dp = eta f_n tan_p / (k_p (tan_p - eta)), eta = T/f_n.

    Only meaningful for eta < tan_p (the caller checks the plastic limit first).
    """
    eta = T / fn
    return T * tan_p / (kp * (tan_p - eta))


@_inline
def equilibrium_sliding_gradient(T, fn, tan_p, kp, n_kp):
    """The gradient of the equilibrium sliding Dp = T tan_p / (k_p (tan_p - eta)), eta =
    T/f_n (:func:`equilibrium_sliding`, the inverse of (s6) on the yield surface (4)),
    with k_p ~ f_n^n_kp (n_kp = n with the Hertz-Mindlin scaling of k_p, else 0):
    returns (dDp/df_n, dDp/dT, dDp/dtan(phi_p)) at fixed (T, tan_p), (f_n, tan_p) and
    (f_n, T). For a plane that slides (T > 0, eta < tan_p).

    Inlined (``inline="always"``): compiled as part of each caller, with the caller's
    error model (points_kernels: NumPy's, a division by zero gives inf, not a raise)."""
    # (s6) inverted: Dp = T tan_p / (k_p D), D = tan_p - eta
    inv_fn = 1.0 / fn
    eta = T * inv_fn
    D = tan_p - eta
    inv_kD = 1.0 / (kp * D)
    inv_kD2 = inv_kD / D
    slip_eq = T * tan_p * inv_kD
    dS_dfn = -n_kp * slip_eq * inv_fn - eta * eta * tan_p * inv_kD2  # k_p(f_n) and eta(f_n)
    dS_dT = tan_p * tan_p * inv_kD2
    dS_dtan = -T * eta * inv_kD2
    return dS_dfn, dS_dT, dS_dtan


@_leaf
def dilatancy(T, fn, tan_0):
    """d(delta_n^p)/d(Dp) = tan(phi_0) - T/f_n, (s7) compression positive."""
    return tan_0 - T / fn


@_leaf
def add_plane_strain(wa, n0, n1, n2, d0, d1, d2, acc):
    """One plane's term of (s11): du_{j,i} = (3/l) sum_a w_a ddelta_{a,j} n_{a,i}, its
    symmetric part accumulated (without the factor 3/l) into acc = (11, 22, 33, 23, 13,
    12)."""
    acc[0] += wa * (d0 * n0)
    acc[1] += wa * (d1 * n1)
    acc[2] += wa * (d2 * n2)
    acc[3] += wa * (0.5 * (d2 * n1 + d1 * n2))
    acc[4] += wa * (0.5 * (d2 * n0 + d0 * n2))
    acc[5] += wa * (0.5 * (d1 * n0 + d0 * n1))


@_leaf
def strain_of_sum(acc, c, out):
    """The strain tensor (3/l) acc of :func:`add_plane_strain`'s sums, (s11)."""
    k = 3.0 / c[C_L]
    out[0, 0] = k * acc[0]
    out[1, 1] = k * acc[1]
    out[2, 2] = k * acc[2]
    out[1, 2] = out[2, 1] = k * acc[3]
    out[0, 2] = out[2, 0] = k * acc[4]
    out[0, 1] = out[1, 0] = k * acc[5]


@_leaf
def normal_displacement(fnq, Tq, d_el, d_slip, c):
    """Normal displacement increment of a plane: the exact elastic part d_el plus the
    dilatancy (s7) of the sliding d_slip at the quadrature forces (fnq, Tq)."""
    return d_el + d_slip * dilatancy(Tq, fnq, c[C_TAN_0])


@_inline
def sliding_direction(fnq, fsq, ftq, Tq, fs1, ft1, T1):
    """The unit direction (u_s, u_t) of the plastic sliding in the plane: along the shear
    force (normality of (4) in the plane), the quadrature one (fq, Tq = |fq_s, fq_t|), or
    with no shear force yet (round-off level, Tq <= 1e-12 fnq) the end one (f1, T1).
    Returns (use_end, u_s, u_t). Inlined: compiled with each caller's error model."""
    use_end = Tq <= 1e-12 * fnq
    Tdir = T1 if use_end else Tq
    safe = Tdir if Tdir > 0.0 else 1.0
    return use_end, (fs1 if use_end else fsq) / safe, (ft1 if use_end else ftq) / safe


@_leaf
def plane_displacement(fnq, fsq, ftq, fs0, ft0, fs1, ft1, T1, inv_kt, d_el, d_slip, c):
    """Local displacement increment (d_n, d_s, d_t) of one plane for forces f0 -> f1 and
    sliding increment d_slip. The path integrals of 1/k_t, of the sliding direction and
    of the dilatancy ratio (s7) use the quadrature forces fq (mid-increment: second
    order; start: first order, for the error estimate); ``inv_kt`` is 1/k_t(fnq) and
    ``d_el`` the exact elastic normal displacement delta_n^e(f_n1) - delta_n^e(f_n0)."""
    Tq = shear_force(fsq, ftq)
    _use_end, us, ut = sliding_direction(fnq, fsq, ftq, Tq, fs1, ft1, T1)
    dn = normal_displacement(fnq, Tq, d_el, d_slip, c)
    ds = (fs1 - fs0) * inv_kt + d_slip * us
    dt = (ft1 - ft0) * inv_kt + d_slip * ut
    return dn, ds, dt


# ----------------------------------------------------------------------------------------
# Increment response
# ----------------------------------------------------------------------------------------

# rows of the prepared per-plane quantities of an increment (_prepare_start, _prepare_end),
# and the shear forces (s5a) of the last end state evaluated (_end_state)
W_FN0, W_FS0, W_FT0, W_RATIO0, W_DEL0, W_BN1, W_BS1, W_BT1, W_BPOW1, W_T1 = range(10)
N_WORK = W_T1 + 1


@_leaf
def _prepare_forces(sigma, e, normals, s, t, c, work):
    """The forces (s13) at (sigma, e) and their (s3) factor (NaN or 0 on a plane in
    tension, as in ``model.tangent``), into the rows W_FN0 .. W_RATIO0 of ``work``."""
    contact_forces(sigma, contact_density(e, c), normals, s, t, c, work[W_FN0], work[W_FS0],
                   work[W_FT0])  # fmt: skip
    for a in range(normals.shape[0]):
        work[W_RATIO0, a] = hertz_mindlin_ratio(work[W_FN0, a], c)


@_leaf
def _prepare_start(sigma0, e0, normals, s, t, c, work):
    """The start of an increment: the forces (s13) at (sigma0, e0), their (s3) factor (1 on
    a plane in tension) and elastic normal displacement, into the rows W_FN0 .. W_DEL0 of
    ``work``. Returns whether every plane is in compression (then the rows W_FN0 ..
    W_RATIO0 are those of :func:`_prepare_forces`)."""
    _prepare_forces(sigma0, e0, normals, s, t, c, work)
    compression = True
    for a in range(normals.shape[0]):
        fn0 = work[W_FN0, a]
        if not fn0 > 0.0:
            work[W_RATIO0, a] = 1.0
            compression = False
        work[W_DEL0, a] = elastic_normal_displacement(fn0, work[W_RATIO0, a], c)
    return compression


@_leaf
def _prepare_end(sigma1, normals, s, t, c, work):
    """The end of an increment, as far as it does not depend on the end void ratio: the
    tractions b = sigma1.n in the local frame (the end forces are (3 l^2/xi(e1)) b,
    (s13)) and b_n^n, into the rows W_BN1 .. W_BPOW1 of ``work``."""
    # xi = 3 l^2 makes the scale of (s13) exactly 1: the tractions themselves
    contact_forces(sigma1, 3.0 * (c[C_L] * c[C_L]), normals, s, t, c, work[W_BN1], work[W_BS1],
                   work[W_BT1])  # fmt: skip
    for a in range(normals.shape[0]):
        bn = work[W_BN1, a]
        work[W_BPOW1, a] = array_power(bn, c[C_N]) if bn > 0.0 else 1.0


@_leaf
def _end_force_scale(e1, c):
    """The end forces of an increment are sc b, with b = sigma1.n, sc = 3 l^2/xi(e1) (s13);
    returns sc and (sc/(G_g l^2))^n, the factor of :func:`scaled_hertz_mindlin_ratio`."""
    sc = force_scale(contact_density(e1, c), c)
    return sc, array_power(sc / (c[C_GG] * (c[C_L] * c[C_L])), c[C_N])


@_inline
def _end_state(e1, p1, slip0, erosion_factor, e0, work, normals, s, t, w, c, slip1, deps, acc,
               full=True):  # fmt: skip
    """:func:`_end_state_at`, inlined with ``full`` as a plain bool: one compiled
    specialisation serves the calls with and without it (each would compile a copy)."""
    return _end_state_at(e1, p1, slip0, erosion_factor, e0, work, normals, s, t, w, c, slip1,
                         deps, acc, np.bool_(full))  # fmt: skip


@_leaf
def _end_state_at(e1, p1, slip0, erosion_factor, e0, work, normals, s, t, w, c, slip1, deps,
                  acc, full):  # fmt: skip
    """phi(e1) of the reference: the end-of-increment planes at void ratio e1.

    Fills slip1, deps (the midpoint-quadrature strain increment) and the row W_T1 of
    ``work`` (as far as the planes are evaluated: all of them if OK); returns (reason,
    e_new, max utilisation). ``full=False``: only what e_new needs, the volumetric
    strain (3/l) sum_a w_a d_n,a ((s11) traced: n.s = n.t = 0); deps is not filled."""
    N = normals.shape[0]
    sc, sc_ratio = _end_force_scale(e1, c)
    for a in range(N):
        if not sc * work[W_BN1, a] > 0.0:
            return TENSION, 0.0, 0.0
    tan_p = interlocking_friction(e1, p1, c)
    for k in range(6):
        acc[k] = 0.0
    umax = -np.inf
    tr_acc = 0.0
    for a in range(N):
        fn1 = sc * work[W_BN1, a]
        fs1 = sc * work[W_BS1, a]
        ft1 = sc * work[W_BT1, a]
        T1r = shear_force(fs1, ft1)
        work[W_T1, a] = T1r
        T1 = significant_shear(T1r, fn1)
        u = T1 / (fn1 * tan_p)
        if not u < 1.0:  # (also catches NaN)
            return LIMIT, 0.0, 0.0
        if u > umax:
            umax = u
        ratio1 = scaled_hertz_mindlin_ratio(sc_ratio, work[W_BPOW1, a])
        eq = equilibrium_sliding(T1, fn1, tan_p, plastic_stiffness(ratio1, c))
        sl = slip0[a] if slip0[a] >= eq else eq
        slip1[a] = sl
        # displacement by the midpoint quadrature
        fn0 = work[W_FN0, a]
        fs0 = work[W_FS0, a]
        ft0 = work[W_FT0, a]
        fnq = 0.5 * (fn0 + fn1)
        d_el = elastic_normal_displacement(fn1, ratio1, c) - work[W_DEL0, a]
        if not full:
            Tq = shear_force(0.5 * (fs0 + fs1), 0.5 * (ft0 + ft1))
            tr_acc += w[a] * normal_displacement(fnq, Tq, d_el, sl - slip0[a], c)
            continue
        inv_kt = 1.0 / tangential_stiffness(hertz_mindlin_ratio(fnq, c), c)
        dn, ds, dt = plane_displacement(fnq, 0.5 * (fs0 + fs1), 0.5 * (ft0 + ft1), fs0, ft0,
                                        fs1, ft1, T1r, inv_kt, d_el, sl - slip0[a], c)  # fmt: skip
        add_plane_strain(w[a], normals[a, 0], normals[a, 1], normals[a, 2],
                         dn * normals[a, 0] + ds * s[a, 0] + dt * t[a, 0],
                         dn * normals[a, 1] + ds * s[a, 1] + dt * t[a, 1],
                         dn * normals[a, 2] + ds * s[a, 2] + dt * t[a, 2], acc)  # fmt: skip
    if full:
        strain_of_sum(acc, c, deps)
        tr = deps[0, 0] + deps[1, 1] + deps[2, 2]
    else:
        tr = (3.0 / c[C_L]) * tr_acc
    e_new = (1.0 + e0) * (1.0 - tr) * erosion_factor - 1.0
    return OK, e_new, umax


@_leaf
def _start_quadrature_strain(e1, slip0, slip1, work, normals, s, t, w, c, deps_low, acc):
    """The first-order (start-of-increment quadrature) strain increment of the end state
    at void ratio e1 with sliding slip1, for the error estimate."""
    sc, sc_ratio = _end_force_scale(e1, c)
    for k in range(6):
        acc[k] = 0.0
    for a in range(normals.shape[0]):
        fn1 = sc * work[W_BN1, a]
        fs1 = sc * work[W_BS1, a]
        ft1 = sc * work[W_BT1, a]
        fn0 = work[W_FN0, a]
        fs0 = work[W_FS0, a]
        ft0 = work[W_FT0, a]
        ratio1 = scaled_hertz_mindlin_ratio(sc_ratio, work[W_BPOW1, a])
        inv_kt = 1.0 / tangential_stiffness(work[W_RATIO0, a], c)
        d_el = elastic_normal_displacement(fn1, ratio1, c) - work[W_DEL0, a]
        dn, ds, dt = plane_displacement(fn0, fs0, ft0, fs0, ft0, fs1, ft1,
                                        shear_force(fs1, ft1), inv_kt, d_el,
                                        slip1[a] - slip0[a], c)  # fmt: skip
        add_plane_strain(w[a], normals[a, 0], normals[a, 1], normals[a, 2],
                         dn * normals[a, 0] + ds * s[a, 0] + dt * t[a, 0],
                         dn * normals[a, 1] + ds * s[a, 1] + dt * t[a, 1],
                         dn * normals[a, 2] + ds * s[a, 2] + dt * t[a, 2], acc)  # fmt: skip
    strain_of_sum(acc, c, deps_low)


@_leaf
def _stress_response(sigma0, e0, fe0, slip0, sigma1, fe1, has_guess, e_guess, e_tol, max_iter,
                     start_prepared, work, normals, s, t, w, c, slip1, deps1, deps_low,
                     acc):  # fmt: skip
    """:func:`response_kernel` into slip1, deps1 and deps_low (acc a work array); the start
    rows of ``work`` prepared here unless ``start_prepared``. Returns (reason, e1,
    utilisation, iterations); on failure only the reason is meaningful."""
    p1 = (sigma1[0, 0] + sigma1[1, 1] + sigma1[2, 2]) / 3.0
    if p1 <= 0.0:
        return TENSION, e0, 1.0, 0
    ec1 = critical_void_ratio(p1, c)
    if ec1 <= 0.0:
        return CSL, e0, 1.0, 0
    erosion_factor = (1.0 - fe0) / (1.0 - fe1)
    if not start_prepared:
        _prepare_start(sigma0, e0, normals, s, t, c, work)
    _prepare_end(sigma1, normals, s, t, c, work)

    # secant iteration on r(e) = phi(e) - e, safeguarded by halving towards a good point
    e_a = e_guess if has_guess else (1.0 + e0) * erosion_factor - 1.0
    # (the iteration needs only the volumetric strain: full=False, which fills slip1 only;
    # the accepted trial's end state is evaluated once, at the end)
    why, enew_a, util_a = _end_state(
        e_a, p1, slip0, erosion_factor, e0, work, normals, s, t, w, c, slip1, deps1, acc, False
    )
    if why != OK:
        return why, e0, 1.0, 0
    r_a = enew_a - e_a
    e_b = enew_a
    it = 1
    e_next = 0.0
    while abs(r_a) > e_tol * (1.0 + abs(e_a)) and it < max_iter:
        if e_b <= 0.0:
            return FEEDBACK, e0, 1.0, 0
        why, enew_b, util_b = _end_state(
            e_b, p1, slip0, erosion_factor, e0, work, normals, s, t, w, c, slip1, deps1, acc,
            False,
        )  # fmt: skip
        it += 1
        if why != OK:
            e_b = 0.5 * (e_a + e_b)
            continue
        r_b = enew_b - e_b
        converged = abs(r_b) <= e_tol * (1.0 + abs(e_b))
        if not converged:
            denom = r_b - r_a
            e_next = e_b - r_b * (e_b - e_a) / denom if denom != 0.0 else enew_b
        # a <- b (the last good point)
        e_a, r_a, enew_a, util_a = e_b, r_b, enew_b, util_b
        if converged:
            break
        e_b = e_next
    if abs(r_a) > e_tol * (1.0 + abs(e_a)):
        return FEEDBACK, e0, 1.0, 0
    _why, enew_a, util_a = _end_state(
        e_a, p1, slip0, erosion_factor, e0, work, normals, s, t, w, c, slip1, deps1, acc
    )
    _start_quadrature_strain(e_a, slip0, slip1, work, normals, s, t, w, c, deps_low, acc)
    return OK, enew_a, util_a, it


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
    slip1 = np.empty(N)
    active = np.zeros(N, dtype=np.bool_)
    work = np.empty((N_WORK, N))
    acc = np.empty(6)
    why, e1, util, it = _stress_response(sigma0, e0, fe0, slip0, sigma1, fe1, has_guess, e_guess,
                                         e_tol, max_iter, False, work, normals, s, t, w, c,
                                         slip1, deps, deps_low, acc)  # fmt: skip
    if why != OK:
        return why, e0, deps, deps_low, slip1, active, 1.0, 0
    for a in range(N):
        active[a] = slip1[a] - slip0[a] > 0.0
    return OK, e1, deps, deps_low, slip1, active, util, it


@_leaf
def _response_at_end(sigma1, e1, e0, slip0, erosion_factor, work, normals, s, t, w, c, slip1,
                     deps, acc):  # fmt: skip
    """``model.response_at_void_ratio`` without its first-order check, on a ``work`` whose
    start rows are prepared: the end state at (sigma1, e1). Fills slip1 and deps; returns
    (reason, implied e, utilisation)."""
    p1 = (sigma1[0, 0] + sigma1[1, 1] + sigma1[2, 2]) / 3.0
    if not p1 > 0.0:
        return TENSION, e0, 1.0
    if not critical_void_ratio(p1, c) > 0.0:
        return CSL, e0, 1.0
    if not e1 > 0.0:
        return FEEDBACK, e0, 1.0
    _prepare_end(sigma1, normals, s, t, c, work)
    why, e_new, util = _end_state(
        e1, p1, slip0, erosion_factor, e0, work, normals, s, t, w, c, slip1, deps, acc
    )
    if why != OK:
        return why, e0, 1.0
    return OK, e_new, util


@_jit
def response_at_kernel(normals, s, t, w, c, sigma0, e0, fe0, slip0, sigma1, e1, fe1):
    """``model.response_at_void_ratio``: the increment with the end void ratio taken as
    e1. Returns (reason, implied e, deps, deps_check, slip1, active, utilisation)."""
    N = normals.shape[0]
    deps = np.zeros((3, 3))
    deps_check = np.zeros((3, 3))
    slip1 = np.empty(N)
    active = np.zeros(N, dtype=np.bool_)
    work = np.empty((N_WORK, N))
    acc = np.empty(6)
    _prepare_start(sigma0, e0, normals, s, t, c, work)
    why, e_new, util = _response_at_end(
        sigma1, e1, e0, slip0, (1.0 - fe0) / (1.0 - fe1), work, normals, s, t, w, c, slip1,
        deps, acc,
    )  # fmt: skip
    if why != OK:
        return why, e0, np.zeros((3, 3)), deps_check, slip1, active, 1.0
    _start_quadrature_strain(e1, slip0, slip1, work, normals, s, t, w, c, deps_check, acc)
    for a in range(N):
        active[a] = slip1[a] - slip0[a] > 0.0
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
        kp = plastic_stiffness(hertz_mindlin_ratio(fn[a], c), c)
        out[a] = _on_hardening_curve(shear_force(fs[a], ft[a]), fn[a], kp, slip[a], tan_p, rtol)
    return out


@_leaf
def _on_hardening_curve(T, fn, kp, slip, tan_p, rtol):
    """Whether a plane with shear force T sits on its hardening curve (its sliding is the
    equilibrium one, the inverse of (s6)): loading would make it slide."""
    if not (T > 1e-12 * fn and slip > 0.0):  # round-off shear (isotropic) is no shear
        return False
    return equilibrium_sliding(T, fn, tan_p, kp) >= slip * (1.0 - rtol)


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


@_leaf
def sym_mandel(n0, n1, n2, v0, v1, v2):
    """Mandel 6-vector (a tuple) of sym(n (x) v): the strain of a plane displacement v on
    normal n in (s11) (and, transposed, the traction sigma.n of (s13))."""
    return (
        n0 * v0,
        n1 * v1,
        n2 * v2,
        (n1 * v2 + n2 * v1) * _INV_SQRT2,
        (n0 * v2 + n2 * v0) * _INV_SQRT2,
        (n0 * v1 + n1 * v0) * _INV_SQRT2,
    )


@_leaf
def _tangent_couplings(e, p, c):
    """The scalars of the tangent's couplings at (e, p'): tan(phi_p) (s8), the exponent of
    k_p in f_n (s6), beta = -d ln(xi)/de (s18), d tan(phi_p)/d sigma_kk through e_c
    ((s9b), (s8)) and d tan(phi_p)/de (s8)."""
    tan_p = interlocking_friction(e, p, c)
    ec = critical_void_ratio(p, c)
    n_kp = c[C_N] if c[C_KP_HERTZ] != 0.0 else 0.0
    beta = contact_density_log_slope(e)
    kp_press = tan_p * c[C_M] * (-c[C_LAM] / (p * ec)) / 3.0
    k_e = -tan_p * c[C_M] / e
    return tan_p, n_kp, beta, kp_press, k_e


@_inline
def _tangent_of_rows(normals, s, t, w, c, sigma, e, work, at_end, has_active, active_in, slip,
                     M2, M4, AP, zp, aeM, AM):  # fmt: skip
    """:func:`_tangent_rows`, inlined with the flags as plain bools: one compiled
    specialisation serves the calls with literal flags (each would compile a copy)."""
    _tangent_rows(normals, s, t, w, c, sigma, e, work, np.bool_(at_end), np.bool_(has_active),
                  active_in, slip, M2, M4, AP, zp, aeM, AM)  # fmt: skip


@_leaf
def _tangent_rows(normals, s, t, w, c, sigma, e, work, at_end, has_active, active_in, slip,
                  M2, M4, AP, zp, aeM, AM):  # fmt: skip
    """The tangent's A (Mandel, into AM) and a_e (into aeM) at (sigma, e) (see
    :func:`tangent_kernel`), from the contact forces (s13) and their (s3) factors prepared
    in ``work``: the start rows W_FN0 .. W_RATIO0 (:func:`_prepare_forces`), or with
    ``at_end`` the end rows of an increment (:func:`_prepare_end`) at its end void ratio
    e, as :func:`_end_state` (the same up to the round-off of the factor), with the shear
    forces of the :func:`_end_state` evaluated at e (row W_T1). The planes
    ``active_in`` slide (has_active), or those on their hardening curve (sliding slip).
    M2 .. zp are work arrays: M2 = sum w / k_t n n^T, M4 = sum w (1/k_n - 1/k_t) m m^T,
    AP = sum over sliding planes of w (N Rb)(N Rg)^T, zp = sum w N (Rb h) (the pressure
    coupling, times kp_press); aeM accumulates sum w N dd_de."""
    lc = c[C_L]
    p = (sigma[0, 0] + sigma[1, 1] + sigma[2, 2]) / 3.0
    if at_end:
        scale, ratio_scale = _end_force_scale(e, c)
        r_f, f_scale, r_ratio = W_BN1, scale, W_BPOW1
    else:
        scale = force_scale(contact_density(e, c), c)
        r_f, f_scale, r_ratio, ratio_scale = W_FN0, 1.0, W_RATIO0, 1.0
    tan_p, n_kp, beta, kp_press, k_e = _tangent_couplings(e, p, c)
    M2[:, :] = 0.0
    M4[:, :] = 0.0
    AP[:, :] = 0.0
    zp[:] = 0.0
    aeM[:] = 0.0
    for a in range(normals.shape[0]):
        n0, n1, n2 = normals[a, 0], normals[a, 1], normals[a, 2]
        fn = f_scale * work[r_f, a]
        fs = f_scale * work[r_f + 1, a]
        ft = f_scale * work[r_f + 2, a]
        ratio = scaled_hertz_mindlin_ratio(ratio_scale, work[r_ratio, a])
        T = work[W_T1, a] if at_end else shear_force(fs, ft)
        kn = normal_stiffness(ratio, c)
        kt = tangential_stiffness(ratio, c)
        kp = plastic_stiffness(ratio, c)
        if has_active:
            on = active_in[a]
        else:  # at_yield_kernel
            on = _on_hardening_curve(T, fn, kp, slip[a], tan_p, 1e-9)
        act = on and (T > 1e-12 * fn)
        wa = w[a]
        ikn = 1.0 / kn
        ikt = 1.0 / kt
        # elastic part: moments
        ct = wa * ikt
        M2[0, 0] += ct * n0 * n0
        M2[1, 1] += ct * n1 * n1
        M2[2, 2] += ct * n2 * n2
        M2[0, 1] += ct * n0 * n1
        M2[0, 2] += ct * n0 * n2
        M2[1, 2] += ct * n1 * n2
        m = sym_mandel(n0, n1, n2, n0, n1, n2)
        cn = wa * (ikn - ikt)
        for I in range(6):
            mI = cn * m[I]
            for J in range(I, 6):
                M4[I, J] += mI * m[J]
        # (R Dl R^T) f with f the global contact force: (fn/kn) n + (fs s + ft t)/kt ...
        x0 = fn * ikn
        x1 = fs * ikt
        x2 = ft * ikt
        if act:  # (T > 0 here) the gradient of the equilibrium sliding, inverse of (s6)
            dS_dfn, dS_dT, dS_dtan = equilibrium_sliding_gradient(T, fn, tan_p, kp, n_kp)  # (s6)
            inv_T = 1.0 / T
            b0 = dilatancy(T, fn, c[C_TAN_0])
            b1 = fs * inv_T
            b2 = ft * inv_T
            g0 = dS_dfn
            g1 = dS_dT * b1
            g2 = dS_dT * b2
            # R b and R g (global)
            rb0 = n0 * b0 + s[a, 0] * b1 + t[a, 0] * b2
            rb1 = n1 * b0 + s[a, 1] * b1 + t[a, 1] * b2
            rb2 = n2 * b0 + s[a, 2] * b1 + t[a, 2] * b2
            rg0 = n0 * g0 + s[a, 0] * g1 + t[a, 0] * g2
            rg1 = n1 * g0 + s[a, 1] * g1 + t[a, 1] * g2
            rg2 = n2 * g0 + s[a, 2] * g1 + t[a, 2] * g2
            u = sym_mandel(n0, n1, n2, rb0, rb1, rb2)
            vg = sym_mandel(n0, n1, n2, rg0, rg1, rg2)
            for I in range(6):
                uI = wa * u[I]
                for J in range(6):
                    AP[I, J] += uI * vg[J]
            gf = g0 * fn + g1 * fs + g2 * ft
            x0 += b0 * gf
            x1 += b1 * gf
            x2 += b2 * gf
            hp = wa * dS_dtan * kp_press
            he = wa * dS_dtan * k_e
            for I in range(6):
                zp[I] += hp * u[I]
        else:
            he = 0.0
            u = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        # void-ratio part: dd/de = beta (R Dl R^T) f + (R b) h k_e
        d0 = x0 * n0 + x1 * s[a, 0] + x2 * t[a, 0]
        d1 = x0 * n1 + x1 * s[a, 1] + x2 * t[a, 1]
        d2 = x0 * n2 + x1 * s[a, 2] + x2 * t[a, 2]
        vd = sym_mandel(n0, n1, n2, d0, d1, d2)
        bw = wa * beta
        for I in range(6):
            aeM[I] += bw * vd[I]
        if act:
            for I in range(6):
                aeM[I] += he * u[I]
    # assemble AM = k_s (sum w/k_t P_a + M4 + AP) + (3/l) zp (x) [1 1 1 0 0 0]
    k_s = (3.0 / lc) * scale
    M2[1, 0] = M2[0, 1]
    M2[2, 0] = M2[0, 2]
    M2[2, 1] = M2[1, 2]
    for I in range(6):
        for J in range(I):
            M4[I, J] = M4[J, I]
    for I in range(6):
        i, j = _MI[I], _MJ[I]
        for J in range(6):
            pp, q = _MI[J], _MJ[J]
            # sum_a (w/k_t) P_a from the second moment
            pe = 0.25 * (
                (M2[i, pp] if j == q else 0.0)
                + (M2[i, q] if j == pp else 0.0)
                + (M2[j, pp] if i == q else 0.0)
                + (M2[j, q] if i == pp else 0.0)
            )
            AM[I, J] = k_s * (pe * _MW[I] * _MW[J] + M4[I, J] + AP[I, J])
        for J in range(3):
            AM[I, J] += (3.0 / lc) * zp[I]
    for I in range(6):
        aeM[I] *= 3.0 / lc


@_leaf
def _compliance(AM, aeM, e, fe, C, c_fe):
    """The compliance of the tangent from A and a_e, e eliminated (a rank-one update):
    C = A - (1 + e)/feedback a_e (x) tr(A) (into C), c_fe = (1 + e) a_e / ((1 - fe)
    feedback) (into c_fe); returns feedback = 1 + (1 + e) tr(a_e)."""
    tr_ae = aeM[0] + aeM[1] + aeM[2]
    feedback = 1.0 + (1.0 + e) * tr_ae
    fac = (1.0 + e) / feedback
    for J in range(6):
        tr_A = AM[0, J] + AM[1, J] + AM[2, J]
        for I in range(6):
            C[I, J] = AM[I, J] - fac * (aeM[I] * tr_A)
    for I in range(6):
        c_fe[I] = aeM[I] * (1.0 + e) / ((1.0 - fe) * feedback)
    return feedback


@_jit
def tangent_kernel(normals, s, t, w, c, sigma, e, fe, slip, has_active, active_in):
    """Tangent compliance (s15)-(s16) with the void-ratio and pressure couplings.

    C_ijmp = (9 l / xi) sum_a w_a (k^ep_a)^-1_jp n_i n_m (symmetrised), where
    (k^ep)^-1 = K_e^-1 + b (x) g on sliding planes (b: flow direction with dilatancy (s7),
    g: gradient of the equilibrium sliding, the inverse of (s6)); the couplings of
    tan(phi_p) with p' ((s9b), (s8)) and with e (s8), of xi with e (s18) and of e with
    eps_v and fe are eliminated exactly (a rank-one update). Returns (C (6,6) Mandel,
    c_fe (6,), feedback, A (6,6), a_e (6,)), as ``model.tangent``.

    The same sums as the reference, arranged for speed (:func:`_tangent_of_rows`): with
    N_a the Mandel map v -> sym(n_a (x) v), the plane's global compliance R Dl R^T is
    (1/k_t) I + (1/k_n - 1/k_t) n n^T + (R b)(R g)^T on a sliding plane, so
    sum_a w_a N_a R Dl R^T N_a^T needs only the second moment sum (w/k_t) n n^T, the
    fourth moment sum w (1/k_n - 1/k_t) m m^T (m = N_a n) and one rank-one term per
    sliding plane.
    """
    work = np.empty((N_WORK, normals.shape[0]))
    _prepare_forces(sigma, e, normals, s, t, c, work)
    M2 = np.empty((3, 3))
    M4 = np.empty((6, 6))
    AP = np.empty((6, 6))
    zp = np.empty(6)
    AM = np.empty((6, 6))
    aeM = np.empty(6)
    _tangent_of_rows(normals, s, t, w, c, sigma, e, work, False, has_active, active_in, slip, M2,
                     M4, AP, zp, aeM, AM)  # fmt: skip
    C = np.empty((6, 6))
    c_fe = np.empty(6)
    feedback = _compliance(AM, aeM, e, fe, C, c_fe)
    return C, c_fe, feedback, AM, aeM


# ----------------------------------------------------------------------------------------
# One increment of the material point (MaterialPoint.integrate, Newton loop included)
# ----------------------------------------------------------------------------------------


@_leaf
def to_mandel3(a, out):
    """Symmetric 3x3 -> Mandel 6-vector, as ``tensors.to_mandel`` (a[i, j] * w)."""
    for k in range(6):
        out[k] = a[_MI[k], _MJ[k]] * _MW[k]


@_leaf
def from_mandel3(v, out):
    """Mandel 6-vector -> symmetric 3x3, as ``tensors.from_mandel`` (v / w)."""
    for k in range(6):
        x = v[k] / _MW[k]
        out[_MI[k], _MJ[k]] = x
        out[_MJ[k], _MI[k]] = x


@_leaf
def copy_into(dst, src):
    """dst[...] = src for two C-contiguous arrays of the same shape (without the runtime
    that NumPy's slice assignment needs in Numba)."""
    for i in range(src.size):
        dst.flat[i] = src.flat[i]


@_leaf
def norm_flat(a):
    """Euclidean (Frobenius) norm, summed in index order (``np.linalg.norm``)."""
    acc = 0.0
    for x in a.flat:
        acc += x * x
    return math.sqrt(acc)


@_leaf
def all_finite(a):
    for x in a.flat:
        if not math.isfinite(x):
            return False
    return True


@_leaf
def gauss_solve_multi(M, B, X, m):
    """Solve M X = B (n x n; m right-hand sides, B and X stored row by row as flat
    vectors of n m: B[i m + j] the row i of column j) by Gaussian elimination with partial
    pivoting (the first largest |pivot| of the column, as LAPACK's getrf), overwriting M
    and B. Returns False for an exactly zero pivot (LAPACK's "singular matrix")."""
    n = M.shape[0]
    for k in range(n):
        piv = k
        big = abs(M[k, k])
        for i in range(k + 1, n):
            v = abs(M[i, k])
            if v > big:
                big = v
                piv = i
        if M[piv, k] == 0.0:
            return False
        if piv != k:
            for j in range(n):
                tmp = M[k, j]
                M[k, j] = M[piv, j]
                M[piv, j] = tmp
            for j in range(m):
                tmp = B[k * m + j]
                B[k * m + j] = B[piv * m + j]
                B[piv * m + j] = tmp
        for i in range(k + 1, n):
            f = M[i, k] / M[k, k]
            if f != 0.0:
                for j in range(k + 1, n):
                    M[i, j] -= f * M[k, j]
                for j in range(m):
                    B[i * m + j] -= f * B[k * m + j]
    for col in range(m):
        for i in range(n - 1, -1, -1):
            acc = B[i * m + col]
            for j in range(i + 1, n):
                acc -= M[i, j] * X[j * m + col]
            X[i * m + col] = acc / M[i, i]
    return True


@_leaf
def gauss_solve(M, y, x):
    """Solve M x = y (n x n): :func:`gauss_solve_multi` with one right-hand side,
    overwriting M and y. Returns False for an exactly zero pivot."""
    return gauss_solve_multi(M, y, x, 1)


@_leaf
def _mixed_jacobian(P, Q, A, a_e, k, J):
    """The 7x7 Jacobian of ``MaterialPoint._solve_mixed`` (constraints; e1 - e(eps))."""
    for i in range(6):
        for j in range(6):
            acc = 0.0
            for m in range(6):
                acc += Q[i, m] * A[m, j]
            J[i, j] = P[i, j] + acc
        acc = 0.0
        for m in range(6):
            acc += Q[i, m] * a_e[m]
        J[i, 6] = acc
    for j in range(6):
        J[6, j] = k * (A[0, j] + A[1, j] + A[2, j])
    J[6, 6] = 1.0 + k * (a_e[0] + a_e[1] + a_e[2])


@_leaf
def _constraint_residual(P, Q, r, ds, deps, p0, eps_fe, Rc):
    """``material_point.constraint_residual``; also fills Rc = P ds + Q deps - r."""
    s_sig = norm_flat(ds) + 1e-9 * p0
    s_eps = norm_flat(deps) + eps_fe + 1e-15
    out = -np.inf
    for i in range(6):
        a = 0.0
        b = 0.0
        sp = 0.0
        sq = 0.0
        for j in range(6):
            a += P[i, j] * ds[j]
            b += Q[i, j] * deps[j]
            sp += abs(P[i, j])
            sq += abs(Q[i, j])
        Rc[i] = (a + b) - r[i]
        v = abs(Rc[i]) / (sp * s_sig + sq * s_eps + abs(r[i]))
        if not v <= out:
            out = v
    return out


@_leaf
def _erosion_strain_scale(aeM, k, e0):
    """``material_point.erosion_strain_scale``: |a_e| |k - (1 + e0)|, 0 for d fe = 0."""
    de = k - (1.0 + e0)
    if de == 0.0:
        return 0.0
    return norm_flat(aeM) * abs(de)


@_leaf
def damp_correction(step, ds_it, e_it):
    """Back off half of the last Newton correction (a trial went past a limit of the
    planes): step halved, ds_it -= step[:6]; returns e_it - step[6]."""
    for i in range(7):
        step[i] = 0.5 * step[i]
    for i in range(6):
        ds_it[i] = ds_it[i] - step[i]
    return e_it - step[6]


@_leaf
def newton_stall_count(res_it, best_resid, has_best, stalled):
    """The Newton's stall count (``Settings.newton_stall_window``): back to 0 when the
    residual falls tenfold below the best so far, else one more."""
    if not has_best or res_it < 0.1 * best_resid:
        return 0
    return stalled + 1


@_leaf
def newton_accepts_best(stalled, it, best_resid, stall_window, max_iter, accept):
    """Whether the Newton stops on its best iterate above newton_tol: stalled for
    ``stall_window`` iterations in a row (or at ``max_iter``) with the best residual
    within ``accept`` (``Settings.newton_accept``)."""
    return (stalled >= stall_window or it >= max_iter) and best_resid <= accept


@_leaf
def norm_of_difference(a, b):
    """||a - b|| of two 2-d arrays, summed in index order (``np.linalg.norm(a - b)``)."""
    acc = 0.0
    for i in range(a.shape[0]):
        for j in range(a.shape[1]):
            d = a[i, j] - b[i, j]
            acc += d * d
    return math.sqrt(acc)


@_inline
def _fail(why, e0):
    """The return of :func:`_integrate` for a failed increment (reason ``why``)."""
    return ST_FAILED, why, e0, np.inf, _contract.STEP_FACTOR_FAILED, 0, np.inf, 1.0


class KernelOutcome(NamedTuple):
    """What :func:`integrate_kernel` returns for one increment (SI: stresses in Pa). On
    failure (``status == ST_FAILED``) only ``status`` and ``reason`` are meaningful."""

    status: int  # ST_OK, ST_UNRELIABLE, ST_FAILED
    reason: int  # a code of REASONS
    sigma1: np.ndarray  # (3, 3)
    eps1: np.ndarray  # (3, 3)
    e1: float
    slip1: np.ndarray  # (N,)
    error: float
    step_factor: float
    iterations: int
    residual: float
    dsigma_M: np.ndarray  # (6,) Mandel
    deps_M: np.ndarray  # (6,) Mandel
    utilisation: float


@_jit
def _failed(why, e0, N):
    """The outcome of :func:`integrate_kernel` for a failed increment (reason ``why``)."""
    z6 = np.zeros(6)
    z33 = np.zeros((3, 3))
    f = _contract.STEP_FACTOR_FAILED
    return KernelOutcome(ST_FAILED, why, z33, z33, e0, np.zeros(N), np.inf, f, 0, np.inf, z6,
                         z6, 1.0)  # fmt: skip


# the work arrays of one increment (_workspace, _integrate), by shape: rows of the
# 6-vectors, 6x6 and 3x3 matrices and per-plane vectors
(V6_SIG0, V6_SIGM, V6_ZP, V6_AEM, V6_CFE, V6_RC, V6_DM, V6_DS, V6_BEST_DS, V6_BEST_DM, V6_ACC,
 V6_R) = range(12)  # fmt: skip
N_V6 = V6_R + 1
M66_M4, M66_AP, M66_A, M66_C, M66_P = range(5)
N_M66 = M66_P + 1
M33_M2, M33_SIG, M33_BEST_SIG, M33_DEPS_A, M33_DEPS_B = range(5)
N_M33 = M33_DEPS_B + 1
VN_SLIP_A, VN_SLIP_B = range(2)
N_VN = VN_SLIP_B + 1


@_jit
def _workspace(N):
    """The work arrays of :func:`_integrate` for N planes (the same for any number of its
    calls): (v6, m66, m33, vN, work, active, J, v7)."""
    return (
        np.empty((N_V6, 6)),
        np.empty((N_M66, 6, 6)),
        np.empty((N_M33, 3, 3)),
        np.empty((N_VN, N)),
        np.empty((N_WORK, N)),
        np.empty(N, dtype=np.bool_),
        np.empty((7, 7)),
        np.empty((3, 7)),
    )


@_leaf
def _integrate(normals, s, t, w, c, sigma0, eps0, e0, fe0, slip0, P, Q, r, dfe, stol, eps_abs,
               newton_tol, newton_max_iter, e_tol, e_max_iter, newton_accept, newton_stall, ws,
               sig1, eps1,
               slip1, dsM, depsM):  # fmt: skip
    """:func:`integrate_kernel` with the work arrays ``ws`` (:func:`_workspace`), into
    sig1, eps1, slip1, dsM and depsM. Returns (status, reason, e1, err, factor,
    iterations, residual, utilisation); on failure only status and reason are meaningful
    (the outputs are not)."""
    v6, m66, m33, vN, work, act, J, v7 = ws
    N = normals.shape[0]
    fe1 = fe0 + dfe
    sig0 = v6[V6_SIG0]
    to_mandel3(sigma0, sig0)
    p0 = max((sigma0[0, 0] + sigma0[1, 1] + sigma0[2, 2]) / 3.0, 1.0)
    sigM = v6[V6_SIGM]  # a trial's sig0 + dsigma
    acc = v6[V6_ACC]
    # the tangent's work arrays, A and a_e (:func:`_tangent_of_rows`), C and c_fe
    M2 = m33[M33_M2]
    M4 = m66[M66_M4]
    AP = m66[M66_AP]
    zp = v6[V6_ZP]
    AM = m66[M66_A]
    aeM = v6[V6_AEM]
    CM = m66[M66_C]
    c_fe = v6[V6_CFE]
    # the start of the increment (the same for every trial of the mixed Newton); with a
    # plane in tension, the tangent's (s3) factors, which make it fail (NaN, or a division
    # by zero) as model.tangent
    if not _prepare_start(sigma0, e0, normals, s, t, c, work):
        _prepare_forces(sigma0, e0, normals, s, t, c, work)
    # the initial tangent (A0 = AM, a_e0 = aeM)
    _tangent_of_rows(normals, s, t, w, c, sigma0, e0, work, False, False, act, slip0, M2, M4, AP,
                     zp, aeM, AM)  # fmt: skip
    _compliance(AM, aeM, e0, fe0, CM, c_fe)
    if not all_finite(AM):
        return _fail(SINGULAR, e0)
    stress_driven = True
    for q in Q.flat:
        if q != 0.0:
            stress_driven = False
            break
    it = 0
    resid = 0.0
    deps = m33[M33_DEPS_A]
    deps_chk = m33[M33_DEPS_B]
    if stress_driven:
        Pc = m66[M66_P]
        rc = v6[V6_R]
        copy_into(Pc, P)
        copy_into(rc, r)
        if not gauss_solve(Pc, rc, dsM) or not all_finite(dsM):
            return _fail(NONFINITE, e0)
        if not (all_finite(CM) and all_finite(c_fe)):
            return _fail(NONFINITE, e0)
        tr_pred = 0.0
        for I in range(3):
            row = 0.0
            for col in range(6):
                row += CM[I, col] * dsM[col]
            tr_pred += row + c_fe[I] * dfe
        e_guess = (1.0 + e0) * (1.0 - tr_pred) * (1.0 - fe0) / (1.0 - fe1) - 1.0
        if not math.isfinite(e_guess):
            return _fail(NONFINITE, e0)
        for i in range(6):
            sigM[i] = sig0[i] + dsM[i]
        from_mandel3(sigM, sig1)
        why, e1, util, _it = _stress_response(sigma0, e0, fe0, slip0, sig1, fe1, True, e_guess,
                                              e_tol, e_max_iter, True, work, normals, s, t, w, c,
                                              slip1, deps, deps_chk, acc)  # fmt: skip
        if why != OK:
            return _fail(why, e0)
        to_mandel3(deps, depsM)
    else:
        k = (1.0 + e0) * (1.0 - fe0) / (1.0 - fe1)
        rhs = v7[0]
        x = v7[1]
        step = v7[2]
        if not (all_finite(aeM) and math.isfinite(k)):
            return _fail(NONFINITE, e0)
        eps_fe = _erosion_strain_scale(aeM, k, e0)
        _mixed_jacobian(P, Q, AM, aeM, k, J)
        for i in range(6):
            rhs[i] = r[i]
        rhs[6] = k - 1.0 - e0
        if not gauss_solve(J, rhs, x):
            return _fail(SINGULAR, e0)
        for i in range(7):
            if math.isnan(x[i]):  # LAPACK's invalid -> LinAlgError
                return _fail(SINGULAR, e0)
        ds_it = v6[V6_DS]
        for i in range(6):
            ds_it[i] = x[i]
        e_it = e0 + x[6]
        # a trial's end state goes into the "cur" buffers, the best trial's stays in the
        # "best" ones (swapped when a trial becomes the best)
        deps_cur = deps_chk
        deps_best = deps
        slip_cur = vN[VN_SLIP_A]
        slip_best = vN[VN_SLIP_B]
        has_best = False
        best_resid = np.inf
        best_ds = v6[V6_BEST_DS]
        best_e = e_it
        best_util = 1.0
        best_depsM = v6[V6_BEST_DM]
        best_sig = m33[M33_BEST_SIG]
        stalled = 0
        have_step = False
        step[:] = 0.0
        Rc = v6[V6_RC]
        dM = v6[V6_DM]
        sig_it = m33[M33_SIG]
        # (the first-order check of the error estimate is only needed at the accepted trial)
        erosion_factor = (1.0 - fe0) / (1.0 - fe1)
        work_is_best = False
        while True:
            for i in range(6):
                sigM[i] = sig0[i] + ds_it[i]
            from_mandel3(sigM, sig_it)
            trial_slip = slip_cur
            work_is_best = False  # this trial overwrites the end rows of work
            why, e_impl, util = _response_at_end(
                sig_it, e_it, e0, slip0, erosion_factor, work, normals, s, t, w, c, trial_slip,
                deps_cur, acc,
            )  # fmt: skip
            if why != OK:
                # the trial went past a limit of the planes: damp the last correction
                if not have_step or it >= newton_max_iter:
                    return _fail(why, e0)
                e_it = damp_correction(step, ds_it, e_it)
                it += 1
                continue
            to_mandel3(deps_cur, dM)
            cres = _constraint_residual(P, Q, r, ds_it, dM, p0, eps_fe, Rc)
            Re = e_it - e_impl
            er = abs(Re) / (1.0 + e_it)
            res_it = er if er > cres else cres
            if not math.isfinite(res_it):
                return _fail(NONFINITE, e0)
            stalled = newton_stall_count(res_it, best_resid, has_best, stalled)
            if not has_best or res_it < best_resid:
                has_best = True
                best_resid = res_it
                copy_into(best_ds, ds_it)
                best_e = e_it
                deps_best, deps_cur = deps_cur, deps_best
                slip_best, slip_cur = slip_cur, slip_best
                copy_into(best_sig, sig_it)
                work_is_best = True
                best_util = util
                copy_into(best_depsM, dM)
            if res_it <= newton_tol:
                break
            if newton_accepts_best(stalled, it, best_resid, newton_stall, newton_max_iter,
                                   newton_accept):  # fmt: skip
                break
            if it >= newton_max_iter:
                return _fail(NEWTON, e0)
            for a in range(N):
                act[a] = trial_slip[a] - slip0[a] > 0.0
            # the tangent at the trial (A1 = AM, a_e1 = aeM)
            _tangent_of_rows(normals, s, t, w, c, sig_it, e_it, work, True, True, act,
                             trial_slip, M2, M4, AP, zp, aeM, AM)  # fmt: skip
            _compliance(AM, aeM, e_it, fe1, CM, c_fe)
            if not (all_finite(AM) and all_finite(aeM)):
                return _fail(NONFINITE, e0)
            _mixed_jacobian(P, Q, AM, aeM, k, J)
            for i in range(6):
                rhs[i] = Rc[i]
            rhs[6] = Re
            if not gauss_solve(J, rhs, x):
                return _fail(SINGULAR, e0)
            for i in range(7):
                if math.isnan(x[i]):
                    return _fail(SINGULAR, e0)
            for i in range(7):
                step[i] = -x[i]
            have_step = True
            if not all_finite(step):
                return _fail(NEWTON, e0)
            for i in range(6):
                ds_it[i] = ds_it[i] + step[i]
            e_it = e_it + step[6]
            it += 1
        resid = best_resid
        e1 = best_e
        deps = deps_best
        deps_chk = deps_cur  # (free now)
        copy_into(slip1, slip_best)
        copy_into(dsM, best_ds)
        copy_into(depsM, best_depsM)
        if not work_is_best:  # a later trial overwrote the best one's end rows
            _prepare_end(best_sig, normals, s, t, c, work)
        _start_quadrature_strain(e1, slip0, slip1, work, normals, s, t, w, c, deps_chk, acc)
        util = best_util
        for i in range(6):
            sigM[i] = sig0[i] + dsM[i]
        from_mandel3(sigM, sig1)
    for i in range(3):
        for j in range(3):
            eps1[i, j] = eps0[i, j] + deps[i, j]
    eps_scale = max(norm_flat(eps1), eps_abs)
    err = norm_of_difference(deps, deps_chk) / eps_scale
    factor = _step_factor(err, stol, _contract.STEP_SAFETY, _contract.STEP_FACTOR_MIN,
                          _contract.STEP_FACTOR_MAX)  # fmt: skip
    status = ST_OK if err <= stol else ST_UNRELIABLE
    # integrate_safe: a non-finite end state is a failure
    if not (all_finite(sig1) and all_finite(eps1) and math.isfinite(e1) and all_finite(slip1)):
        return _fail(NONFINITE, e0)
    return status, OK, e1, err, factor, it, resid, util


@_jit
def integrate_kernel(
    normals,
    s,
    t,
    w,
    c,
    sigma0,
    eps0,
    e0,
    fe0,
    slip0,
    P,
    Q,
    r,
    dfe,
    stol,
    eps_abs,
    newton_tol,
    newton_max_iter,
    e_tol,
    e_max_iter,
    newton_accept,
    newton_stall_window,
):
    """``MaterialPoint.integrate_safe`` of one increment ``P d sigma + Q d eps = r``,
    ``d fe = dfe``, step by step as the Python path (the initial tangent; stress-driven:
    P solve and the secant response; otherwise the joint 7x7 Newton on (d sigma, e1) of
    ``_solve_mixed`` with its best / stalled logic and damping of a failed trial), the
    same error estimate and step factor. Where the Python path would raise a
    floating-point error (under ``integrate_safe``'s errstate) or produce a non-finite
    state, the reason is NONFINITE (checked explicitly).

    Returns a :class:`KernelOutcome`; on failure only its status and reason are
    meaningful.
    """
    N = normals.shape[0]
    sig1 = np.empty((3, 3))
    eps1 = np.empty((3, 3))
    slip1 = np.empty(N)
    ds = np.empty(6)
    deps = np.empty(6)
    status, why, e1, err, factor, it, resid, util = _integrate(
        normals, s, t, w, c, sigma0, eps0, e0, fe0, slip0, P, Q, r, dfe, stol, eps_abs,
        newton_tol, newton_max_iter, e_tol, e_max_iter, newton_accept, newton_stall_window,
        _workspace(N), sig1, eps1, slip1, ds, deps,
    )  # fmt: skip
    if status == ST_FAILED:
        return _failed(why, e0, N)
    return KernelOutcome(status, OK, sig1, eps1, e1, slip1, err, factor, it, resid, ds, deps,
                         util)  # fmt: skip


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


def make_integrate(rule: IntegrationRule, constants: ref.Constants):
    """``(state, inc, stol, eps_abs, newton_tol, newton_max_iter, e_tol, e_max_iter,
    newton_accept) -> material_point.Outcome``, the same as ``MaterialPoint.integrate``
    (with ``integrate_safe``'s non-finite checks: reason "nonfinite") in one compiled
    call of :func:`integrate_kernel`."""
    from .contract import Outcome, failed_outcome

    n, s, t, w = _rule_arrays(rule)
    c = pack_constants(constants)

    def integrate(
        state,
        inc,
        stol=1e-4,
        eps_abs=1e-6,
        newton_tol=1e-10,
        newton_max_iter=30,
        e_tol=1e-13,
        e_max_iter=60,
        newton_accept=1e-6,
        newton_stall_window=4,
    ):
        fe1 = state.fe + inc.dfe
        o = integrate_kernel(
            n,
            s,
            t,
            w,
            c,
            _f64(state.sigma),
            _f64(state.eps),
            float(state.e),
            float(state.fe),
            _f64(state.slip),
            _f64(inc.P),
            _f64(inc.Q),
            _f64(inc.r),
            float(inc.dfe),
            float(stol),
            float(eps_abs),
            float(newton_tol),
            int(newton_max_iter),
            float(e_tol),
            int(e_max_iter),
            float(newton_accept),
            int(newton_stall_window),
        )
        if o.status == ST_FAILED:
            return failed_outcome(state, REASONS[o.reason])
        new_state = ref.State(o.sigma1, o.eps1, o.e1, fe1, o.slip1, None)
        return Outcome(
            new_state,
            None,
            STATUSES[o.status],
            "",
            o.error,
            o.step_factor,
            o.iterations,
            o.residual,
            o.dsigma_M,
            o.deps_M,
            o.utilisation,
        )

    return integrate


def make_utilisation(rule: IntegrationRule, constants: ref.Constants):
    """``state -> (N,)`` the same as ``model.plane_utilisation(state, rule, constants)``."""
    n, s, t, _w = _rule_arrays(rule)
    c = pack_constants(constants)

    def utilisation(state):
        return plane_utilisation_kernel(n, s, t, c, _f64(state.sigma), float(state.e))

    return utilisation


def warmup(rule: IntegrationRule | None = None) -> None:
    """Compile (or load from the on-disk cache) what a run needs: the step engine with
    these kernels (:func:`suffusion.engine.run_step`) and the utilisation, by running a
    short step on a tiny rule (the 21-direction one unless given) and the Table 1
    preset. The other kernels (a single increment, the tangent, the responses) compile
    on their first use."""
    import sys

    from . import engine
    from .material import get_preset
    from .material_point import state_vector
    from .plan import make_plan
    from .programme import Settings, Step
    from .rules import get_rule

    if not engine.compiled_cache_exists():
        print(
            "suffusion: compiling the Numba kernels (once after installation or an update, "
            "about a minute; cached for the next runs)",
            file=sys.stderr,
            flush=True,
        )
    rule = rule if rule is not None else get_rule("bazant-oh-21")
    c = ref.Constants.from_material(get_preset("hicher2013_table1"))
    st = ref.initial_state(np.diag([280e3, 280e3, 340e3]), 0.35, 0.0, rule, c)
    make_utilisation(rule, c)(st)
    settings = Settings()
    fs, ints = engine.settings_vectors(settings)
    plan = make_plan(Step("drained_triaxial", until={"eps_a": 1e-4}), settings)
    arrays = (*_rule_arrays(rule), pack_constants(c))
    engine.run_step(arrays, plan, state_vector(st), 1.0, fs, ints, True)
