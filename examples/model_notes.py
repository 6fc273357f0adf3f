"""Numbers behind docs/model-notes.md: where docs/model.md's statements were checked.

Run: ``python examples/model_notes.py`` (prints every number that page quotes).
"""

import numpy as np

import suffusion as sf
from suffusion import model as M
from suffusion.reproduce.hicher2013 import rule_critical_ratio

MAT = sf.get_preset("hicher2013_table1")
C = M.Constants.from_material(MAT)
RULE = sf.get_rule("bazant-oh-37")


def elastic_moduli(e, p=300e3):
    """Closed forms of model.md at void ratio e (xi from (s18)), MPa."""
    xi = M.contact_density(e, C)
    fn = 3 * C.l**2 / xi * p
    kn, kt = M.hertz_mindlin_stiffness(fn, C)
    a = kt / kn
    K = xi * kn / (9 * C.l)
    G = 5 * xi * kn / (6 * C.l) * a / (2 * a + 3)
    E = 9 * K * G / (3 * K + G)
    return xi, K / 1e6, G / 1e6, E / 1e6


def virgin_shear_modulus(e, p=300e3):
    """Shear modulus of the first shear increment from an isotropic state (planes slide at
    once: (s6) starts with slope k_p), MPa."""
    st = M.initial_state(np.eye(3) * p, e, 0.0, RULE, C)
    tau = 1.0
    d = np.zeros((3, 3))
    d[0, 1] = d[1, 0] = tau
    r = M.stress_increment_response(st, st.sigma + d, 0.0, RULE, C)
    return tau / (2 * r.deps[0, 1]) / 1e6


def du(consistency, q, e_target):
    prog = sf.Programme.from_dict(
        {
            "material": {"preset": "hicher2013_table1", "consistency": consistency},
            "initial": {"p_kPa": 300, "e": 0.3},
            "steps": [
                {"kind": "drained_triaxial", "until": {"q_kPa": q}},
                {"kind": "erosion", "until": {"e": e_target}},
                {"kind": "constant_q", "until": {"event": "instability", "p_kPa": q / 3 + 20}},
            ],
        }
    )
    ev = sf.run(prog).events_of("instability")
    return ev[0].state["u_kPa"] + 0.0 if ev else float("nan")  # (+0.0: no "-0.0")


def main():
    for e in (0.30, 0.45):
        xi, K, G, E = elastic_moduli(e)
        print(f"e = {e:.2f}: xi = {xi:.2f}, K = {K:.1f} MPa, G = {G:.1f} MPa, E = {E:.1f} MPa")
        g0 = virgin_shear_modulus(e)
        print(f"   virgin-loading shear modulus from isotropic 300 kPa: {g0:.1f} MPa")
    print(f"critical q/p' of the 37-direction rule, Table 1: {rule_critical_ratio():.4f}")
    for q, e_t in ((300, 0.45), (300, 0.55), (400, 0.45), (400, 0.55)):
        a, b = du("total", q, e_t), du("rate", q, e_t)
        print(f"du at instability, q = {q}, e = {e_t}: total {a:.1f} kPa, rate {b:.1f} kPa")


if __name__ == "__main__":
    main()
