"""Tensor helpers: Mandel 6-vectors, invariants and triaxial quantities.

Mandel order is (11, 22, 33, 23, 13, 12) with a factor sqrt(2) on the shear
components, so that ``a_M . b_M == a : b`` for symmetric tensors and the
second-order work is a plain dot product. The axial direction of a triaxial
specimen is axis 3 (index 2); the radial directions are axes 1 and 2.
"""

from __future__ import annotations

import numpy as np

SQRT2 = float(np.sqrt(2.0))
_IDX = ((0, 0), (1, 1), (2, 2), (1, 2), (0, 2), (0, 1))
_W = np.array([1.0, 1.0, 1.0, SQRT2, SQRT2, SQRT2])
AXIAL = 2
ISO_M = np.array([1.0, 1.0, 1.0, 0.0, 0.0, 0.0])


def to_mandel(a: np.ndarray) -> np.ndarray:
    """Symmetric 3x3 tensor -> Mandel 6-vector."""
    return np.array([a[i, j] for i, j in _IDX]) * _W


def from_mandel(v: np.ndarray) -> np.ndarray:
    """Mandel 6-vector -> symmetric 3x3 tensor."""
    a = np.empty((3, 3))
    for k, (i, j) in enumerate(_IDX):
        a[i, j] = a[j, i] = v[k] / _W[k]
    return a


def tensor4_to_mandel(c: np.ndarray) -> np.ndarray:
    """Fourth-order tensor with minor symmetries -> 6x6 Mandel matrix."""
    m = np.empty((6, 6))
    for a, (i, j) in enumerate(_IDX):
        for b, (k, l) in enumerate(_IDX):
            m[a, b] = c[i, j, k, l] * _W[a] * _W[b]
    return m


def mean_stress(s: np.ndarray) -> float:
    """p = tr(s)/3 of a 3x3 tensor."""
    return float(np.trace(s)) / 3.0


def triaxial_quantities(sigma: np.ndarray, eps: np.ndarray) -> dict[str, float]:
    """Axial/radial stresses and strains, p', q, eta, eps_v, eps_d (compression positive).

    Radial values are the mean of axes 1 and 2: p' = (s_a + 2 s_r)/3, q = s_a - s_r,
    eps_v = eps_a + 2 eps_r, eps_d = 2 (eps_a - eps_r)/3.
    """
    sa = float(sigma[AXIAL, AXIAL])
    sr = 0.5 * float(sigma[0, 0] + sigma[1, 1])
    ea = float(eps[AXIAL, AXIAL])
    er = 0.5 * float(eps[0, 0] + eps[1, 1])
    p = mean_stress(sigma)
    q = sa - sr
    return {
        "sigma_a": sa,
        "sigma_r": sr,
        "p": p,
        "q": q,
        "eta": q / p if p > 0 else float("nan"),
        "eps_a": ea,
        "eps_r": er,
        "eps_v": float(np.trace(eps)),
        "eps_d": 2.0 * (ea - er) / 3.0,
    }


def rotation_matrix(axis: np.ndarray, angle: float) -> np.ndarray:
    """Proper rotation by ``angle`` (rad) about ``axis`` (Rodrigues)."""
    k = np.asarray(axis, dtype=float)
    k = k / np.linalg.norm(k)
    kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + np.sin(angle) * kx + (1.0 - np.cos(angle)) * (kx @ kx)
