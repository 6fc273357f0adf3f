"""The dike on scikit-fem: patch test, seepage, gravity/K0, Newton, mesh convergence, the
scenario, the CLI. Small meshes; every expected value has an independent reason."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("skfem")
pytest.importorskip("meshio")

from suffusion.dike import geometry as geo  # noqa: E402
from suffusion.dike.laws import DruckerPrager, Elastic, oedometric_k0  # noqa: E402
from suffusion.dike.mechanics import Mechanics, StepInfo  # noqa: E402
from suffusion.dike.seepage import GAMMA_W_KN_M3, Seepage  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples" / "dike"


def _sand_dp():
    return DruckerPrager(
        6e4, 0.25, interlocking_preset="hicher2013_table1", cohesion_kPa=1.0, beta=0.0
    )


def _rect_mech(law, nx=4, ny=3, width=4.0, depth=3.0, gamma=20.0):
    dm = geo.rectangle_mesh(width, depth, nx, ny)
    return Mechanics(dm, [law, law, law], [gamma] * 3)


# --------------------------------------------------------------------------- patch test
_DP_ASSOCIATED = DruckerPrager(
    6e4, 0.25, interlocking_preset="hicher2013_table1", cohesion_kPa=1.0, beta=1.0
)


@pytest.mark.parametrize("law", [Elastic(3e4, 0.3), _DP_ASSOCIATED], ids=["elastic", "dp"])
def test_patch_homogeneous_strain_reproduces_the_point_response(law):
    """Boundary displacements of a homogeneous strain path; interior solved by Newton from
    zero. Every Gauss point must carry the stress of one point integrated on the same path.
    (Associated flow, beta = 1: the boundary-value problem has a unique solution. With
    beta = 0 it loses uniqueness on the cone, and Newton started from zero in the interior
    may find a bifurcated, non-homogeneous branch - a property of the law, not of the mesh.)"""
    mech = _rect_mech(law)
    b = mech.basis
    bnd = b.get_dofs().all()
    mech.set_fixed(bnd)
    s0 = np.diag([60.0, 100.0, 60.0])
    mech.states = [law.initial_states(np.repeat(s0[None], len(i), 0), 0.32) for i in mech.groups]
    ref = law.initial_states(s0[None], 0.32)
    # plane-strain biaxial compression: eps_yy up, eps_xx down (compression positive)
    deps = np.zeros((3, 3))
    deps[1, 1], deps[0, 0], deps[0, 1] = 2e-3, -1.5e-3, 0.4e-3
    deps[1, 0] = deps[0, 1]
    x = b.doflocs
    u = np.zeros(b.N)
    comp = np.zeros(b.N, int)
    comp[b.nodal_dofs[1]] = 1
    comp[b.facet_dofs[1]] = 1
    plastic_seen = False
    for k in range(6):
        # u_fe = eps_fe . x with eps_fe = -deps (tension positive on the FE side)
        target = -(deps[comp, 0] * x[0] + deps[comp, 1] * x[1]) * (k + 1)
        du0 = np.zeros(b.N)
        du0[bnd] = target[bnd] - u[bnd]
        info = StepInfo()
        ok, du, ups, hist = mech.newton(
            mech.states, np.zeros(b.N), np.zeros(mech.npts), info, du0=du0
        )
        assert ok
        mech.states = [up.states for up in ups]
        u = u + du
        upd = law.integrate(ref, deps[None])
        ref = upd.states
        plastic_seen |= bool(np.any(upd.plastic)) if upd.plastic is not None else False
        s = mech.stress()
        # to 1e-7 of the stress (the Newton tolerance is 1e-8 of the load)
        tol = 1e-7 * np.abs(ref.stress).max()
        np.testing.assert_allclose(s, np.repeat(ref.stress, mech.npts, 0), rtol=0, atol=tol)
    if law.kind == "drucker_prager":
        assert plastic_seen  # the path did reach the cone


# --------------------------------------------------------------------------- seepage
def test_seepage_rectangle_closed_form_and_conservation():
    """Two horizontal layers between two heads: h linear in x, Q = (k1 d1 + k2 d2) dh / L;
    inflow = outflow to round-off."""
    L, D = 20.0, 6.0
    dm = geo.rectangle_mesh(L, D, 10, 6)
    from skfem import MeshTri

    m = MeshTri(dm.p, dm.t)
    elems = np.arange(m.t.shape[1])
    s = Seepage(m, elems, lambda x: x[0] < 1e-9, lambda x: x[0] > L - 1e-9)
    yc = m.p[1, m.t].mean(axis=0)
    k1, k2, d1 = 1e-4, 3e-6, 2.0  # layer 1: y > -2
    kel = np.where(yc > -d1, k1, k2)
    nq = s.basis.dx.shape[1]
    fl = s.solve(np.repeat(kel[:, None], nq, 1), 5.0, 1.0)
    xh = s.basis.doflocs[0]
    np.testing.assert_allclose(fl.head, 5.0 - 4.0 * xh / L, atol=1e-10)
    q = (k1 * d1 + k2 * (D - d1)) * 4.0 / L
    assert fl.inflow_m3_s == pytest.approx(q, rel=1e-10)
    assert abs(fl.inflow_m3_s - fl.outflow_m3_s) <= 1e-12 * q


def test_seepage_of_the_dike_conserves_mass():
    g = geo.Geometry(dx_m=3.0, dy_m=1.5)
    mech = Mechanics(geo.build_mesh(g), [Elastic(1e4, 0.3)] * 3, [18, 18, 20])
    s = Seepage.for_dike(mech.mesh, mech.foundation, g)
    yc = mech.mesh.p[1, mech.mesh.t[:, mech.foundation]].mean(axis=0)
    k = np.where(yc > -g.cover_thickness_m, 1e-8, 1e-4)[:, None] * np.ones((1, mech.nq))
    fl = s.solve(k, 4.0, 0.0)
    assert fl.inflow_m3_s > 0
    assert fl.inflow_m3_s == pytest.approx(fl.outflow_m3_s, rel=1e-10)
    assert fl.head.min() >= -1e-9 and fl.head.max() <= 4.0 + 1e-9  # maximum principle


def test_landside_uplift_against_the_confined_closed_form():
    """A nearly impermeable cover over a confined sand between the river channel (x_u) and
    the polder channel (x_d): the head at the cover's base is linear,
    h = L (x_d - x) / (x_d - x_u), so the uplift factor of safety on the landside ground is
    smallest at the toe, gamma_c t / (gamma_w (h_toe + t)), and it is 1 at the flood level
    L1 = (x_d - x_u) / (x_d - x_toe) (gamma_c t / gamma_w - t) (4.40 m for the example's
    geometry, 40 m + 80 m of foundation, toe at 20 m, 3 m of cover at 17 kN/m3)."""
    from suffusion.dike.uplift import landside_uplift, uplift_safety_factor

    g = geo.Geometry(
        dx_m=4.0, dy_m=1.0, dy_sand_m=2.5, upstream_extent_m=40.0, downstream_extent_m=80.0
    )
    mech = Mechanics(geo.build_mesh(g), [Elastic(1e4, 0.3)] * 3, [18, 17, 21])
    s = Seepage.for_dike(mech.mesh, mech.foundation, g)
    yc = mech.mesh.p[1, mech.mesh.t[:, mech.foundation]].mean(axis=0)
    k = np.where(yc > -g.cover_thickness_m, 1e-12, 1e-4)[:, None] * np.ones((1, mech.nq))
    t, gc, xu, xd, xt = 3.0, 17.0, -40.0, 80.0, g.x_toe_downstream
    level1 = (xd - xu) / (xd - xt) * (gc * t / GAMMA_W_KN_M3 - t)
    assert level1 == pytest.approx(4.40, abs=0.005)
    for level in (3.0, level1, 5.0):
        fl = s.solve(k, level, 0.0)
        fs, x = landside_uplift(s, fl.head, g, gc, 0.0)
        h_toe = level * (xd - xt) / (xd - xu)
        assert fs == pytest.approx(gc * t / (GAMMA_W_KN_M3 * (h_toe + t)), rel=1e-4)
        assert x == pytest.approx(xt)
    assert fs < 1.0
    # standing tail water adds its weight: the same head with 1 m of water on the ground
    assert uplift_safety_factor(gc, t, 2.0, 1.0) == pytest.approx(
        (gc * t + GAMMA_W_KN_M3) / (GAMMA_W_KN_M3 * 5.0)
    )


# --------------------------------------------------------------------------- gravity
@pytest.mark.parametrize("law", [Elastic(2e4, 0.3), _sand_dp()], ids=["elastic", "dp"])
def test_level_foundation_under_self_weight(law):
    """Gravity switched on from zero stress on a level layer under hydrostatic water
    (table at the surface): sigma'_v = gamma' z and sigma'_h = K0 sigma'_v with the law's own
    oedometric K0 (= nu / (1 - nu) while elastic)."""
    gamma = 20.0
    mech = _rect_mech(law, nx=3, ny=6, width=3.0, depth=6.0, gamma=gamma)
    mech.foundation = np.arange(mech.nel)
    n = mech.npts
    mech.states = [law.initial_states(np.zeros((n, 3, 3)), 0.32)]
    mech.groups = [np.arange(n)]
    mech.laws = [law]
    y = mech.xy_pts[1].reshape(mech.nel, mech.nq)
    p = -GAMMA_W_KN_M3 * y
    f = mech.external_load(p, 0.0, 0.0, dike_factor=0.0)
    u, info = mech.advance(np.zeros(mech.basis.N), np.zeros(mech.basis.N), f, np.zeros(n))
    assert info.converged
    s = mech.stress()
    sv = (gamma - GAMMA_W_KN_M3) * (-mech.xy_pts[1])
    np.testing.assert_allclose(s[:, 1, 1], sv, rtol=1e-8, atol=1e-8)
    k0 = oedometric_k0(law)
    assert k0 == pytest.approx(0.3 / 0.7 if law.kind == "elastic" else 0.25 / 0.75, rel=1e-10)
    np.testing.assert_allclose(s[:, 0, 0], k0 * sv, rtol=1e-8, atol=1e-8)
    np.testing.assert_allclose(s[:, 2, 2], k0 * sv, rtol=1e-8, atol=1e-8)


def test_k0_procedure_is_in_equilibrium():
    g = geo.Geometry(dx_m=3.0, dy_m=1.5)
    laws = [Elastic(2e4, 0.3), Elastic(1e4, 0.3), _sand_dp()]
    mech = Mechanics(geo.build_mesh(g), laws, [18.0, 17.0, 21.0])
    y = mech.xy_pts[1][mech.foundation_pts].reshape(-1, mech.nq)
    p = -GAMMA_W_KN_M3 * y
    mech.initial_states_k0([0.5, 0.9, 0.3], [0.0] * 3, p, [oedometric_k0(w) for w in laws])
    f = mech.external_load(p, 0.0, 0.0, dike_factor=0.0)
    R, _ = mech.residual(mech.states, np.zeros(mech.basis.N), f, np.zeros(mech.npts))
    assert np.linalg.norm(R[mech.free]) <= 1e-10 * mech.scale


# --------------------------------------------------------------------------- Newton
def _plastic_dike(sand=None):
    g = geo.Geometry(dx_m=3.0, dy_m=1.5, height_m=6.0, slope_downstream=2.0)
    weak = DruckerPrager(2e4, 0.3, phi_deg=22.0, cohesion_kPa=2.0, beta=0.2)
    cover = DruckerPrager(1e4, 0.3, phi_deg=20.0, cohesion_kPa=3.0, beta=0.2)
    laws = [weak, cover, sand if sand is not None else _sand_dp()]
    mech = Mechanics(geo.build_mesh(g), laws, [18.0, 17.0, 21.0])
    y = mech.xy_pts[1][mech.foundation_pts].reshape(-1, mech.nq)
    p = -GAMMA_W_KN_M3 * y
    mech.initial_states_k0([0.5, 0.9, 0.3], [0.0] * 3, p, [oedometric_k0(w) for w in laws])
    f0 = mech.external_load(p, 0.0, 0.0, dike_factor=0.0)
    f1 = mech.external_load(p, 0.0, 0.0, dike_factor=1.0)
    return mech, f0, f1


def test_tangent_matches_finite_differences_of_the_residual():
    mech, f0, f1 = _plastic_dike()
    rng = np.random.default_rng(3)
    # a displacement increment that puts many points on the cone
    ok, du, ups, _ = mech.newton(mech.states, f1, np.zeros(mech.npts), StepInfo())
    assert ok
    plastic = np.concatenate([up.plastic for up in ups])
    assert plastic.sum() > 10
    K = mech.tangent_matrix(mech.gather(ups, "tangent_kPa", (3, 3, 3, 3)))
    v = np.zeros(mech.basis.N)
    v[mech.free] = rng.normal(size=len(mech.free))
    v *= 1e-3 * np.abs(du).max() / np.abs(v).max()
    h = 1e-3
    Rp, _ = mech.residual(mech.states, du + h * v, f1, np.zeros(mech.npts))
    Rm, _ = mech.residual(mech.states, du - h * v, f1, np.zeros(mech.npts))
    fd = (Rp - Rm)[mech.free] / (2 * h)
    an = (K @ v)[mech.free]
    assert np.linalg.norm(fd - an) <= 1e-4 * np.linalg.norm(an)
    # and scikit-fem's own BilinearForm gives the same matrix
    K2 = mech.tangent_matrix_skfem(mech.gather(ups, "tangent_kPa", (3, 3, 3, 3)))
    assert abs(K - K2).max() <= 1e-9 * abs(K).max()


def _assert_quadratic(hist, below, C):
    """Near the solution (relative residual < ``below``), r_{k+1} <= C r_k^2."""
    assert len(hist) >= 3, hist
    r = np.array(hist)
    pairs = [(a, b) for a, b in zip(r[:-1], r[1:], strict=True) if a < below and b > 1e-15]
    assert pairs, hist
    for a, b in pairs:
        assert b <= C * a * a, hist


def test_newton_converges_quadratically():
    mech, f0, f1 = _plastic_dike()
    ok, du, ups, hist = mech.newton(mech.states, f1, np.zeros(mech.npts), StepInfo())
    assert ok, hist
    # C of order one in these relative norms
    _assert_quadratic(hist, 1e-2, 50.0)


def test_newton_converges_quadratically_with_the_chang_hicher_sand():
    """The same with the sand as the contact-plane model through suffusion.points (one
    substep per increment, as the dike uses it): its tangent is the algorithmic one
    (docs/points.md), so Newton is quadratic near the solution here too."""
    from suffusion.dike.laws import ChangHicher

    mech, f0, f1 = _plastic_dike(ChangHicher())
    ok, du, ups, hist = mech.newton(mech.states, f1, np.zeros(mech.npts), StepInfo())
    assert ok, hist
    # the constant is the problem's (here about 45 at the last pair, 2 before it); 200 still
    # separates quadratic from linear convergence: at r_k ~ 5e-7 it allows a reduction by no
    # less than 1e4, which no iteration with a non-algorithmic tangent makes
    _assert_quadratic(hist, 1e-3, 200.0)


def test_newton_stall_rule_spares_converging_attempts_and_stops_cycling_ones():
    from hypothesis import given, settings
    from hypothesis import strategies as st

    from suffusion.dike.mechanics import NewtonSettings, _stalled

    w = NewtonSettings().stall_iterations
    # quadratic convergence (the Drucker-Prager test above) never stalls
    quad = [1e-1]
    while quad[-1] > 1e-14:
        quad.append(quad[-1] ** 2)
        assert not _stalled(quad, w)
    # a real cycle (the eroded example's flood step on the small mesh): with a window of six
    # the best of the last six iterations is not below half the best before them; with the
    # default window (longer) the same residuals are not yet a stall
    cycle = [4.0e-3, 9.4e-4, 5.7e-4, 4.9e-4, 3.4e-4, 3.2e-4, 1.3e-3, 6.1e-4, 5.4e-4, 4.6e-4,
             3.0e-4, 2.8e-4, 1.3e-3]  # fmt: skip
    flags = [_stalled(cycle[: k + 1], 6) for k in range(len(cycle))]
    assert flags[-1] and not any(flags[:7])
    assert w > 6 and not _stalled(cycle, w)
    assert _stalled(cycle + [2.9e-4] * (w - 1), w)
    assert not _stalled(cycle, 0)  # window 0: the rule is off

    @settings(max_examples=200, deadline=None)
    @given(
        st.floats(1e-6, 1.0),
        st.floats(0.01, 0.85),
        st.integers(1, 24),
        st.lists(st.floats(0.0, 1.0), min_size=24, max_size=24),
    )
    def linear(r0, rate, n, noise):
        # a residual falling at least by `rate` per iteration halves within six iterations
        # (0.85**6 < 0.5), so within the window: however it wobbles below that envelope, the
        # attempt goes on
        h = [r0]
        for k in range(n):
            h.append(r0 * rate ** (k + 1) * (0.5 + 0.5 * noise[k]) ** (k == n - 1))
        assert not _stalled(h, w)

    @settings(max_examples=200, deadline=None)
    @given(st.lists(st.floats(1e-6, 1.0), min_size=2, max_size=12), st.floats(1.0, 10.0))
    def cycling(head, over):
        # a window of iterations none of which gets below half the best before them: stalled
        best = min(head)
        assert _stalled(head + [0.5 * best * over * (1 + 1e-9)] * w, w)

    linear()
    cycling()


def _fake_newton(mech, ok_up_to):
    """A stand-in for Mechanics.newton that converges when the sub-increment fraction (read
    off the erosion increment, dfe_total = 1) is at most ``ok_up_to``; records each attempt."""
    from types import SimpleNamespace

    tried = []

    def newton(states, f, dfe, info, du0=None, stall=True):
        s = float(dfe[0])
        tried.append((s, stall))
        ok = s <= ok_up_to + 1e-12
        return ok, np.zeros(1), [SimpleNamespace(states=states[0])], [1.0, 0.0 if ok else 0.5]

    mech.newton = newton
    return tried


def test_cutback_halves_regrows_and_spares_the_last_attempt_from_the_stall_rule():
    from suffusion.dike.mechanics import NewtonSettings

    mech = Mechanics.__new__(Mechanics)
    mech.settings = NewtonSettings()
    mech.states = [None]
    z, one = np.zeros(1), np.ones(1)
    tried = _fake_newton(mech, 0.25)
    u, info = mech.advance(z, z, one, one)
    sizes = [s for s, _ in tried]
    # halved on failure, doubled after a success, the last one clipped to what is left
    assert sizes == [1.0, 0.5, 0.25, 0.5, 0.25, 0.5, 0.25, 0.25]
    accepted = [s for s in sizes if s <= 0.25]
    assert info.converged and info.cutbacks == len(sizes) - len(accepted)
    assert sum(accepted) == pytest.approx(1.0)
    # nothing converges: halved to the floor, and only the last attempt may not stall
    tried = _fake_newton(mech, 0.0)
    u, info = mech.advance(z, z, one, one)
    floor = mech.settings.min_step_fraction
    assert not info.converged and info.done == 0.0
    assert [s for s, _ in tried] == [2.0**-k for k in range(int(round(-np.log2(floor))) + 1)]
    assert [st for _, st in tried] == [True] * (len(tried) - 1) + [False]


# --------------------------------------------------------------------------- mesh convergence
def test_crest_settlement_converges_with_the_mesh():
    """Elastic dike built on an elastic foundation: the crest settlement on three meshes
    (h, h/2, h/4); the differences fall. P2 would give a factor 4 per halving on a smooth
    problem; the re-entrant corners at the toes and the stiffness jumps between the layers
    make the rate lower (about h^0.8 measured), so the test asks for a factor 1.25."""
    s = []
    for h in (4.0, 2.0, 1.0):
        g = geo.Geometry(dx_m=h, dy_m=h / 2, upstream_extent_m=50.0, downstream_extent_m=50.0)
        laws = [Elastic(2e4, 0.3), Elastic(1e4, 0.3), Elastic(6e4, 0.25)]
        mech = Mechanics(geo.build_mesh(g), laws, [18.0, 17.0, 21.0])
        y = mech.xy_pts[1][mech.foundation_pts].reshape(-1, mech.nq)
        p = -GAMMA_W_KN_M3 * y
        mech.initial_states_k0([0.5, 0.9, 0.3], [0.0] * 3, p, [oedometric_k0(w) for w in laws])
        f0 = mech.external_load(p, 0.0, 0.0, dike_factor=0.0)
        f1 = mech.external_load(p, 0.0, 0.0, dike_factor=1.0)
        u, info = mech.advance(np.zeros(mech.basis.N), f0, f1, np.zeros(mech.npts))
        crest = mech.basis.get_dofs(lambda x, H=g.height_m: np.abs(x[1] - H) < 1e-9).all("u^2")
        s.append(-u[crest].mean())
    d1, d2 = abs(s[0] - s[1]), abs(s[1] - s[2])
    assert s[2] > 0
    assert d2 < 0.8 * d1, s
    assert d2 < 0.005 * s[2], s


# --------------------------------------------------------------------------- Chang-Hicher
def test_patch_chang_hicher_matches_the_element_driver():
    """The Chang-Hicher model at the Gauss points (suffusion.points) under a homogeneous
    plane-strain path reproduces the single material point of the element test
    (suffusion.MaterialPoint, strain-driven increments) to 1e-6 of the stress."""
    pytest.importorskip("suffusion.points")
    import suffusion as sf
    from suffusion.dike.laws import ChangHicher

    law = ChangHicher("hicher2013_table1")
    mech = _rect_mech(law, nx=2, ny=1, width=2.0, depth=1.0)
    b = mech.basis
    bnd = b.get_dofs().all()
    mech.set_fixed(bnd)
    s0 = np.diag([80.0, 120.0, 80.0])
    mech.states = [law.initial_states(np.repeat(s0[None], len(i), 0), 0.30) for i in mech.groups]
    mp = sf.MaterialPoint(law.material, backend="fast")
    st = mp.initial_state(s0, 0.30)  # kPa, as suffusion.points
    deps = np.zeros((3, 3))
    deps[1, 1], deps[0, 0], deps[0, 1] = 4e-4, -1.0e-4, 0.5e-4
    deps[1, 0] = deps[0, 1]
    x = b.doflocs
    comp = np.zeros(b.N, int)
    comp[b.nodal_dofs[1]] = 1
    comp[b.facet_dofs[1]] = 1
    u = np.zeros(b.N)
    rng = np.random.default_rng(7)
    for k in range(4):
        target = -(deps[comp, 0] * x[0] + deps[comp, 1] * x[1]) * (k + 1)
        # the homogeneous field, its interior perturbed (1 % of the increment): Newton with
        # the points' tangent must come back to it
        du0 = target - u
        inner = np.setdiff1d(np.arange(b.N), bnd)
        du0[inner] *= 1.0 + 0.01 * rng.standard_normal(len(inner))
        ok, du, ups, hist = mech.newton(
            mech.states, np.zeros(b.N), np.zeros(mech.npts), StepInfo(), du0=du0
        )
        assert ok, hist
        assert len(hist) > 1
        mech.states = [up.states for up in ups]
        u = u + du
        out = mp.integrate(st, sf.Increment.strain(deps))
        assert out.status != "failed"
        st = out.state
        s_ref = st.sigma_kPa
        tol = 1e-6 * np.abs(s_ref).max()
        np.testing.assert_allclose(mech.stress(), np.repeat(s_ref[None], mech.npts, 0), atol=tol)
    assert not np.allclose(s_ref, s0)  # the path went somewhere


# --------------------------------------------------------------------------- CLI and scenario
def test_cli_bad_input_is_one_line_exit_2(tmp_path, capsys):
    from suffusion.cli import main

    bad = tmp_path / "bad.toml"
    text = (
        (EXAMPLES / "flood_intact.toml")
        .read_text()
        .replace("slope_upstream = 2.5", "slope_upstream = -1")
    )
    bad.write_text(text)
    rc = main(["dike", str(bad), "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2
    assert len(err) == 1 and err[0].startswith("error: geometry.slope_upstream")
    rc = main(
        [
            "dike",
            str(EXAMPLES / "flood_intact.toml"),
            "--out",
            str(tmp_path / "o"),
            "--set",
            "flood.peak_level_m=99",
        ]
    )
    assert rc == 2
    assert "flood.peak_level_m" in capsys.readouterr().err


# the examples on a small mesh (480 elements), their flood in steps of 0.3 m up to 5.0 m.
# On this mesh the eroded foundation loses Hill's condition by the last step (the smallest
# eigenvalue of the symmetric tangent turns negative) while the intact one keeps it, for both
# values of the low-stress setting (the apparent cohesion of the cover and of the dike body);
# docs/dike.md gives the margins (the intact one's own limit is one to two steps higher).
# The coarse mesh carries more than the example's own (on which the eroded foundation fails
# below the examples' 4.2 m peak and the intact one holds it, docs/dike.md): its flood goes
# on to 5.0 m, between the two cases' limits on this mesh.
SMALL = {
    "geometry.dx_m": 4.0,
    "geometry.dy_m": 1.0,
    "geometry.dy_sand_m": 2.5,
    "erosion.steps": 3,
    "flood.peak_level_m": 5.0,
}


def _sets(d):
    out = []
    for k, v in d.items():
        out += ["--set", f"{k}={v}"]
    return out


@pytest.mark.slow
@pytest.mark.parametrize("cohesion_kPa", [5.0, 10.0])
def test_scenario_intact_stable_eroded_fails(tmp_path, cohesion_kPa):
    """The headline on a small mesh, for two values of the low-stress setting (the apparent
    cohesion of the cover and the dike): the same flood; the intact foundation stays in
    equilibrium, the eroded one loses it (event diffuse_failure), files written without
    NaN."""
    from suffusion.cli import main

    sets = _sets(
        {
            **SMALL,
            "materials.cover.cohesion_kPa": cohesion_kPa,
            "materials.dike.cohesion_kPa": cohesion_kPa,
        }
    )

    rc_i = main(
        [
            "dike",
            str(EXAMPLES / "flood_intact.toml"),
            "--out",
            str(tmp_path / "i"),
            "--no-plots",
            "--quiet",
            *sets,
        ]
    )
    rc_e = main(
        [
            "dike",
            str(EXAMPLES / "flood_eroded.toml"),
            "--out",
            str(tmp_path / "e"),
            "--quiet",
            *sets,
        ]
    )
    ev_i = json.loads((tmp_path / "i" / "events.json").read_text())
    ev_e = json.loads((tmp_path / "e" / "events.json").read_text())
    assert rc_i == 0 and ev_i["status"] == "completed", ev_i["events"]
    assert rc_e == 3 and ev_e["status"] == "diffuse_failure"
    fail = [e for e in ev_e["events"] if e["event"] == "diffuse_failure"][0]
    assert fail["phase"] == "flood"
    # where: the sand has points with d2W <= 0, and the failure (the peak of the critical
    # mode, or the points without equilibrium) is at the downstream toe (x_toe = 20 m), in
    # the sand or in the cover just above it
    assert fail["d2W_negative_fraction_sand"] > 0
    assert fail["region"] in ("sand", "cover") and abs(fail["x_m"] - 20.0) < 10.0
    import csv
    import math

    for d in ("i", "e"):
        for row in csv.DictReader((tmp_path / d / "history.csv").open()):
            for k, v in row.items():
                if k != "phase" and v != "":
                    assert math.isfinite(float(v)), (k, v)
    assert (tmp_path / "e" / "fields" / "fields.pvd").exists()
    assert (tmp_path / "e" / "fields" / "fields.xdmf").exists()
    assert list((tmp_path / "e").glob("maps_*_failure.png"))
    assert (tmp_path / "e" / "history.png").exists()
    # the eroded sand is looser and has lost mass
    rows = list(csv.DictReader((tmp_path / "e" / "history.csv").open()))
    assert float(rows[-1]["eroded_mass_kg_per_m"]) > 0
    assert float(rows[-1]["e_max_sand"]) > 0.4
    # the flood lifts the ground at the downstream toe
    assert float(rows[-1]["toe_heave_m"]) > float(rows[-8]["toe_heave_m"])
    # the cover's uplift (suffusion.dike.uplift, on the seepage's heads), in both cases: at
    # the level of the confined layer's closed form, the head at the toe linear between the
    # river (x_u) and the polder channel (x_d): L1 = t_w + (gamma_c t / gamma_w - t)
    # (x_d - x_u) / (x_d - x_toe) (the cover's k is 1e-4 of the sand's: 0.05 m allowed)
    from suffusion.dike import load_scenario

    sc = load_scenario(EXAMPLES / "flood_intact.toml", SMALL)
    g, t, tw = sc.geometry, sc.geometry.cover_thickness_m, sc.water["tailwater_m"]
    gc = sc.materials["cover"]["gamma_sat_kN_m3"]
    xu, xd = -g.upstream_extent_m, g.downstream_extent_m
    level1 = tw + (gc * t / GAMMA_W_KN_M3 - t) * (xd - xu) / (xd - g.x_toe_downstream)
    for ev in (ev_i, ev_e):
        up = [e for e in ev["events"] if e["event"] == "cover_uplift"]
        assert len(up) == 1 and up[0]["uplift_fs"] <= 1.0
        assert up[0]["level_upstream_m"] == pytest.approx(level1, abs=0.05)
        assert up[0]["x_m"] == pytest.approx(g.x_toe_downstream)


# --------------------------------------------------------------------------- erosion
def test_erosion_follows_the_closed_form_of_the_residual_fines_law():
    """The dike's erosion step with the column's law (suffusion.kinetics): at a fixed flux
    and a residual fines content f_inf that the gradient makes constant (alpha_i |i| >> 1),
    (1 - n)(1 + e) = 1 and f_c (1 - f_e) = f_c0 - f_e turn df_e/dt into the linear
    df_e/dt = lambda |q| [(f_c0 - f_inf) - (1 - f_inf) f_e], whose solution is
    f_e = f_e_inf (1 - exp(-lambda |q| (1 - f_inf) t)), f_e_inf = (f_c0 - f_inf)/(1 - f_inf)."""
    from suffusion.dike.erosion import advance
    from suffusion.kinetics import ResidualFines

    lam, fc0, finf, q = 0.5, 0.25, 0.16, 2e-6
    law = ResidualFines(lambda_e_1_m=lam, fc_min=finf, alpha_i=1e4)
    t = np.array([1e5, 1e6, 5e6])
    fe = np.array(
        [
            advance(
                law,
                np.zeros(1),
                np.array([0.3]),
                np.array([q]),
                np.array([0.02]),
                np.array([50.0]),
                fc0=fc0,
                rho_s=2650.0,
                dt_s=float(ti),
                substeps=1000,
            )[0]
            for ti in t
        ]
    )
    fe_inf = (fc0 - finf) / (1.0 - finf)
    exact = fe_inf * (1.0 - np.exp(-lam * q * (1.0 - finf) * t))
    np.testing.assert_allclose(fe, exact, rtol=2e-3)
    # no erosion without flow, none below the residual fines content
    assert (
        advance(
            law,
            np.zeros(1),
            np.array([0.3]),
            np.zeros(1),
            np.zeros(1),
            np.ones(1),
            fc0=fc0,
            rho_s=2650.0,
            dt_s=1e6,
        )[0]
        == 0.0
    )
    assert advance(
        law,
        np.array([fe_inf]),
        np.array([0.4]),
        np.array([q]),
        np.array([0.02]),
        np.ones(1),
        fc0=fc0,
        rho_s=2650.0,
        dt_s=1e6,
    )[0] == pytest.approx(fe_inf)


def test_erosion_table_takes_the_column_laws(tmp_path):
    """[erosion] names a law of suffusion.kinetics with its parameters, as the column file
    does; a bad law or parameter is an InputError naming the field."""
    from suffusion.dike import load_scenario
    from suffusion.errors import InputError
    from suffusion.kinetics import EnergyMarot, ResidualFines

    f = EXAMPLES / "flood_eroded.toml"
    sc = load_scenario(f)
    assert isinstance(sc.erosion_law(), ResidualFines)
    assert sc.erosion_law().lambda_e_1_m == sc.raw["erosion"]["lambda_e_1_m"]
    sc2 = load_scenario(
        f,
        {"erosion": {"law": "marot2016", "I_alpha": 4.0, "years": 1.0}},
    )
    assert isinstance(sc2.erosion_law(), EnergyMarot) and sc2.erosion_law().I_alpha == 4.0
    with pytest.raises(InputError, match="erosion.law"):
        load_scenario(f, {"erosion.law": "no_such_law"})
    with pytest.raises(InputError, match="erosion.lambda_per_m"):
        load_scenario(f, {"erosion.lambda_per_m": 1.0})
    with pytest.raises(InputError, match="erosion.lambda_e_1_m"):
        load_scenario(f, {"erosion.lambda_e_1_m": -1.0})


# --------------------------------------------------------------------------- zero increment
def test_chang_hicher_takes_a_zero_increment_as_it_is():
    """A zero strain increment without erosion leaves a Chang-Hicher point where it is (no
    stand-in increment): the stress unchanged to round-off, not failed, a finite tangent."""
    from suffusion.dike.laws import ChangHicher

    law = ChangHicher()
    st = law.initial_states(np.diag([60.0, 100.0, 60.0])[None].repeat(2, 0), 0.3)
    up = law.integrate(st, np.zeros((2, 3, 3)), np.zeros(2))
    assert not np.any(up.status == "failed"), up.status
    np.testing.assert_allclose(up.stress_kPa, st.stress_kPa, atol=1e-9)
    assert np.all(np.isfinite(up.tangent_kPa)) and up.tangent_kPa[:, 1, 1, 1, 1].min() > 0


# --------------------------------------------------------------------------- stability
def test_stability_estimate_matches_the_dense_eigenvalue():
    """The per-step check (warm LOBPCG, shift-invert near zero) against the dense smallest
    eigenvalue of the symmetric tangent (scipy.linalg.eigh): a softened sand (another
    eigenvector than the warm start's), then that tangent shifted near and below zero."""
    from scipy.linalg import eigh
    from scipy.sparse import identity

    from suffusion.dike.stability import Stability

    def stiffness(E_sand):
        g = geo.Geometry(dx_m=12.0, dy_m=3.0, dy_sand_m=6.0)
        laws = [Elastic(2e4, 0.3), Elastic(1e4, 0.3), Elastic(E_sand, 0.25)]
        mech = Mechanics(geo.build_mesh(g), laws, [18.0, 17.0, 21.0])
        D = np.zeros((mech.npts, 3, 3, 3, 3))
        for idx, law in zip(mech.groups, mech.laws, strict=True):
            D[idx] = _elastic_tangent(law)
        return mech.tangent_matrix(D)[mech.free][:, mech.free]

    def lowest(K):
        return float(eigh(K.toarray(), eigvals_only=True, subset_by_index=[0, 0])[0])

    K, K2 = stiffness(6e4), stiffness(1.5e4)
    stab = Stability(K)
    lam0, lam2 = lowest(K), lowest(K2)
    assert stab.lam_ref == pytest.approx(lam0, rel=1e-6)
    assert lam2 / lam0 > 0.3  # the first case is one for the estimate alone
    for shift in (0.0, lam2 - 0.1 * lam0, lam2 + 0.2 * lam0):
        Kt = (K2 - shift * identity(K2.shape[0])).tocsr()
        ref = (lam2 - shift) / lam0
        lam, vec = stab(Kt)
        assert lam == pytest.approx(ref, rel=0.02, abs=1e-6), (shift, lam, ref)
        assert (lam <= 0) == (ref <= 0)
    assert stab.exact_solves == 2  # only the two near or below zero went to shift-invert


def _elastic_tangent(law):
    up = law.integrate(law.initial_states(np.zeros((1, 3, 3)), 0.5), np.zeros((1, 3, 3)))
    return up.tangent_kPa[0]


# --------------------------------------------------------------------------- XDMF
def test_a_step_that_changes_nothing_keeps_the_stability_verdict(tmp_path):
    """Erosion that has reached its residual fines content moves the structure by round-off
    only: its state is the same, so its second-order work map and smallest eigenvalue must
    be those of the last step that moved it (before, the tangent along a round-off
    increment, each sliding plane loading or unloading by the sign of the noise, moved the
    d2W <= 0 fraction from 0.17 to 0.48 here, and on the example's mesh turned the eigenvalue
    from 0.81 to -0.41: a diffuse failure at constant load, water level and fines)."""
    import csv

    from suffusion.dike import load_scenario, run

    ov = {
        "geometry.dx_m": 8.0,
        "geometry.dy_m": 2.0,
        "geometry.dy_sand_m": 5.0,
        "flood.peak_level_m": 2.5,
        "flood.steps": 1,
        "construction.steps": 1,
    }
    res = run(load_scenario(EXAMPLES / "flood_eroded.toml", ov), tmp_path, plots=False)
    assert res.status == "completed"
    rows = list(csv.DictReader((tmp_path / "history.csv").open()))
    u = [float(r["crest_settlement_m"]) for r in rows]
    scale = max(abs(b - a) for a, b in zip(u, u[1:], strict=False))
    still = [
        k
        for k in range(1, len(rows))
        if rows[k]["phase"] == "erosion" and abs(u[k] - u[k - 1]) < 1e-6 * scale
    ]
    assert len(still) >= 3  # the late erosion steps (fe at its residual) move nothing
    for k in still:
        a, b = rows[k - 1], rows[k]
        assert float(b["lambda_min_norm"]) == pytest.approx(float(a["lambda_min_norm"]), abs=1e-3)
        for key in ("d2W_negative_fraction", "d2W_negative_fraction_sand"):
            assert float(b[key]) == pytest.approx(float(a[key]), abs=0.01), (k, key)
    assert [int(rows[k]["stationary"]) for k in still] == [1] * len(still)
    assert int(rows[-1]["stationary"]) == 0  # the flood step loads the structure


def test_fields_xdmf_time_series_reads_back(tmp_path):
    """A run's fields/fields.xdmf is a time series meshio reads back (TimeSeriesReader):
    the times of the snapshots and, at each, the same displacement as its VTU."""
    import meshio
    from meshio.xdmf import TimeSeriesReader

    from suffusion.dike import load_scenario, run

    ov = {
        "geometry.dx_m": 8.0,
        "geometry.dy_m": 2.0,
        "geometry.dy_sand_m": 5.0,
        "erosion.years": 0.0,
        "flood.steps": 2,
        "construction.steps": 1,
        "output.map_days": [1.0],
        "materials.sand": {
            "law": "elastic",
            "E_kPa": 6e4,
            "nu": 0.25,
            "gamma_sat_kN_m3": 21.0,
            "k_m_s": 1e-4,
            "e0": 0.3,
        },
    }
    sc = load_scenario(EXAMPLES / "flood_intact.toml", ov)
    res = run(sc, tmp_path, plots=False)
    assert res.status == "completed"
    r = TimeSeriesReader(str(tmp_path / "fields" / "fields.xdmf"))
    pts, cells = r.read_points_cells()
    assert r.num_steps == len(res.snapshots) == 2
    for k, snap in enumerate(res.snapshots):
        t, pd, cd = r.read_data(k)
        assert t == pytest.approx(snap.time_s)
        vtu = meshio.read(tmp_path / "fields" / f"step_{snap.step:04d}.vtu")
        np.testing.assert_allclose(pd["u_m"], vtu.point_data["u_m"], rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(cd["fe"][0], vtu.cell_data["fe"][0])
    assert np.abs(pd["u_m"]).max() > 0
    assert len(pts) == res.mech.mesh.nvertices and cells[0].data.shape[0] == res.mech.nel
