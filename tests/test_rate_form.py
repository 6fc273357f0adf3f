"""The "rate" consistency switch of model.md against the default "total" form."""

import numpy as np
import pytest

import suffusion as sf
from suffusion import model as M

RULE = sf.get_rule("bazant-oh-37")


def constants(consistency):
    return M.Constants.from_material(
        sf.get_preset("hicher2013_table1").replace(consistency=consistency)
    )


def test_rate_and_total_differ_by_the_f_n_dependence_of_kappa():
    """On a loading increment at fixed end void ratio, the total form slides more than the
    rate form by G d(f_n/k_p) (the total form re-evaluates kappa at the new f_n; the rate
    form keeps kappa as an internal variable), to second order in the increment."""
    sig0 = np.diag([250e3, 250e3, 500e3])
    ct, cr = constants("total"), constants("rate")
    st_t = M.initial_state(sig0, 0.35, 0.0, RULE, ct)
    st_r = M.initial_state(sig0, 0.35, 0.0, RULE, cr)
    assert np.allclose(st_t.slip, st_r.slip)  # the same virgin state
    h = 2e3
    sig1 = sig0 + np.diag([h, h, 3 * h])  # loading: q and p rise
    a = M.response_at_void_ratio(st_t, sig1, 0.35, 0.0, RULE, ct)
    b = M.response_at_void_ratio(st_r, sig1, 0.35, 0.0, RULE, cr)
    f0 = M.contact_forces(sig0, M.contact_density(0.35, ct), RULE, ct)
    f1 = M.contact_forces(sig1, M.contact_density(0.35, ct), RULE, ct)
    tp = M.interlocking_friction(0.35, np.trace(sig1) / 3, ct)
    G1 = M.hardening_measure(M.shear_force(f1[1], f1[2]), f1[0], tp)
    ratio = lambda fn: fn / M.plastic_stiffness(fn, ct)  # noqa: E731
    expected = G1 * (ratio(f1[0]) - ratio(f0[0]))
    load = a.active & b.active
    assert load.sum() > 10
    diff = (a.slip1 - b.slip1)[load]
    np.testing.assert_allclose(diff, expected[load], rtol=2e-2)


@pytest.mark.parametrize("consistency", ["total", "rate"])
def test_both_forms_reach_the_same_critical_state(consistency):
    prog = sf.Programme.from_dict(
        {
            "material": {"preset": "hicher2013_table1", "consistency": consistency},
            "initial": {"p_kPa": 300, "e": 0.45},
            "settings": {"eps_cap": 5.0, "d_eps": 0.02},
            "steps": [{"kind": "drained_triaxial", "until": {"eps_a": 3.0}}],
        }
    )
    r = sf.run(prog)
    assert r.status == "completed"
    assert r["eta"][-1] == pytest.approx(1.2246, abs=1e-3)


def test_rate_form_differs_pre_peak_and_needs_the_reference_backend():
    def du(consistency):
        prog = sf.Programme.from_dict(
            {
                "material": {"preset": "hicher2013_table1", "consistency": consistency},
                "initial": {"p_kPa": 300, "e": 0.3},
                "steps": [
                    {"kind": "drained_triaxial", "until": {"q_kPa": 300}},
                    {"kind": "erosion", "until": {"e": 0.45}},
                    {"kind": "constant_q", "until": {"event": "instability", "p_kPa": 150}},
                ],
            }
        )
        return sf.run(prog).events_of("instability")[0].state["u_kPa"]

    a, b = du("total"), du("rate")
    assert 1.0 < abs(a - b) < 20.0  # they differ, by a few kPa (see docs/hicher2013.md)
    with pytest.raises(sf.SettingsError, match="rate"):
        sf.MaterialPoint(
            sf.get_preset("hicher2013_table1").replace(consistency="rate"), RULE, "fast"
        )
