"""Uplift (blow-out) of the cover on the landside ground: the closed-form check.

A low-permeability cover over a confined, pervious layer is lifted where the water pressure
at its base exceeds its total weight (the vertical equilibrium of the cover, its strength
neglected). On the landside ground (downstream of the dike's toe, where the cover carries no
dike) the factor of safety is

    FS = (gamma_cover t + gamma_w d_w) / (gamma_w (h - y_base))                       (1)

with t the cover thickness, y_base = -t the elevation of its base, h the total head there
(datum y = 0, the ground surface) and d_w the depth of water standing on the ground (the tail
water). It reaches 1 at the same head as the levee underseepage analysis's form
FS = i_c / i = gamma'_cover t / (gamma_w h_0), h_0 = h - d_w the excess head at the base
(US Army Corps of Engineers 2000, EM 1110-2-1913 *Design and Construction of Levees*,
Appendix B): the head at which the effective vertical stress at the top of the pervious
layer vanishes. It uses the seepage's heads only (no mechanics), so its level
converges with the seepage mesh, which a finite-element failure at a Gauss point of a
cohesionless sand under the cover does not (docs/dike.md, *The classical check: uplift of
the cover*, and *How far the levels are mesh-converged*).
"""

from __future__ import annotations

import numpy as np

from .seepage import GAMMA_W_KN_M3

__all__ = ["uplift_safety_factor", "landside_uplift"]


def uplift_safety_factor(
    gamma_cover_kN_m3: float, thickness_m: float, head_m, tailwater_m: float = 0.0
) -> np.ndarray:
    """Eq. (1) of the module docstring: the cover's weight (and the tail water's) over the
    water pressure at its base, for the total head(s) `head_m` at the base (y = -t)."""
    h = np.asarray(head_m, float)
    weight = gamma_cover_kN_m3 * thickness_m + GAMMA_W_KN_M3 * max(tailwater_m, 0.0)
    return weight / (GAMMA_W_KN_M3 * (h + thickness_m))


def landside_uplift(seep, head_dofs, geometry, gamma_cover_kN_m3: float, tailwater_m: float):
    """Smallest uplift factor of safety on the cover's base downstream of the dike's toe,
    from the nodal heads of the seepage (P2: vertices and edge midpoints on y = -t).

    Returns (FS_min, x_m where it is reached)."""
    g = geometry
    x = seep.basis.doflocs
    on = (np.abs(x[1] + g.cover_thickness_m) < 1e-9) & (x[0] >= g.x_toe_downstream - 1e-9)
    fs = uplift_safety_factor(gamma_cover_kN_m3, g.cover_thickness_m, head_dofs[on], tailwater_m)
    i = int(np.argmin(fs))
    return float(fs[i]), float(x[0, on][i])
