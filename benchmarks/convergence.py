"""Convergence of the error-controlled substepping: error against a tight reference as the
tolerance stol tightens (dense drained triaxial, Table 1, to eps_a = 8 %, past the peak).

Run: ``python benchmarks/convergence.py`` (about a minute; the reference uses stol = 1e-8).
"""

import time

import numpy as np

import suffusion as sf


def run(stol, backend="fast"):
    prog = sf.Programme.from_dict(
        {
            "material": {"preset": "hicher2013_table1"},
            "initial": {"p_kPa": 300, "e": 0.3},
            "settings": {"stol": stol, "backend": backend},
            "steps": [{"kind": "drained_triaxial", "until": {"eps_a": 0.08}}],
        }
    )
    t0 = time.perf_counter()
    r = sf.run(prog)
    return r, time.perf_counter() - t0


def main():
    ref, _ = run(1e-8)
    print("stol     err_q/q_max  err_eps_v/max|eps_v|  substeps")
    for stol in (1e-2, 1e-3, 1e-4, 1e-5, 1e-6):
        r, t = run(stol)
        eq = np.max(np.abs(r["q_kPa"] - ref["q_kPa"])) / ref["q_kPa"].max()
        ev = np.max(np.abs(r["eps_v"] - ref["eps_v"])) / np.abs(ref["eps_v"]).max()
        print(f"{stol:<8.0e} {eq:<12.2e} {ev:<21.2e} {r.diagnostics[0]['substeps']}")


if __name__ == "__main__":
    main()
