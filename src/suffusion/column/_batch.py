"""The compiled loop of the fast mechanics backend: every Gauss point of the column in one
call, each a mixed oedometric increment of :func:`suffusion.kernels.integrate_kernel`.

Kept in its own file so that Numba's on-disk cache of it is keyed on this source only.
"""

from __future__ import annotations

import numba
import numpy as np

from ..contract import ST_FAILED
from ..kernels import REASONS, integrate_kernel

__all__ = ["REASONS", "oedometric_batch"]


@numba.njit(cache=True, nogil=True)
def oedometric_batch(
    normals,
    s,
    t,
    w,
    c,
    sigma,
    eps,
    e,
    fe,
    slip,
    P,
    Q,
    dsv,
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
    """Per point k the increment ``P d sigma + Q d eps = r``, r zero but ``r[2] = dsv[k]``,
    and ``d fe = dfe[k]`` (P, Q: the oedometric rows, ``mechanics._oedometric_rows``:
    ``d sigma_33`` prescribed, ``d eps_11 = d eps_22 = 0``, no shear stress). Returns the
    new (sigma, eps, e, slip), status (0 ok, 1 unreliable, 2 failed), reason code, the
    Mandel increments (d sigma, d eps), utilisation, the kernel's step factor; a failed
    point keeps its state."""
    n = e.shape[0]
    sig1 = sigma.copy()
    eps1 = eps.copy()
    e1 = e.copy()
    slip1 = slip.copy()
    status = np.zeros(n, dtype=np.int64)
    why = np.zeros(n, dtype=np.int64)
    ds = np.zeros((n, 6))
    de = np.zeros((n, 6))
    util = np.zeros(n)
    factor = np.zeros(n)
    for k in range(n):
        r = np.zeros(6)
        r[2] = dsv[k]
        o = integrate_kernel(
            normals,
            s,
            t,
            w,
            c,
            sigma[k],
            eps[k],
            e[k],
            fe[k],
            slip[k],
            P,
            Q,
            r,
            dfe[k],
            stol,
            eps_abs,
            newton_tol,
            newton_max_iter,
            e_tol,
            e_max_iter,
            newton_accept,
            newton_stall_window,
        )
        status[k] = o.status
        why[k] = o.reason
        factor[k] = o.step_factor
        if o.status != ST_FAILED:
            sig1[k] = o.sigma1
            eps1[k] = o.eps1
            e1[k] = o.e1
            slip1[k] = o.slip1
            ds[k] = o.dsigma_M
            de[k] = o.deps_M
            util[k] = o.utilisation
    return sig1, eps1, e1, slip1, status, why, ds, de, util, factor
