"""Benchmark ``dike_s``: the example scenario (>= 5 000 elements) through its whole history.

    nice -n 10 env PYTHONPATH=src python benchmarks/dike.py [SCENARIO.toml] [--out DIR]
    nice -n 10 env PYTHONPATH=src python benchmarks/dike.py [SCENARIO.toml] --iteration-cost

Prints one JSON object: ``dike_s`` (wall time of the run, mesh and outputs excluded), the
split between material integration, assembly, linear solves, the stability check and the
seepage, the number of steps and of Newton iterations, iterations per step, the mesh size,
and the status of the run. With ``--out DIR`` the run's files are also written (their time is
reported apart, ``outputs_s``, not in ``dike_s``). Standalone (not a test: timings are never
asserted).
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))


def iteration_cost(path: str) -> dict:
    """The cost of one Newton iteration of the scenario's mesh at its K0 state (a strain
    increment of 1e-5 at every point): one material integration of all points, one assembly,
    one linear solve, one stability check by shift-invert, the setup of the per-step check
    (:class:`~suffusion.dike.stability.Stability`, once a run) and one warm-started estimate
    of it; wall and CPU (process) seconds of each."""
    import numpy as np

    from suffusion.dike.geometry import REGIONS, build_mesh
    from suffusion.dike.laws import make_law, oedometric_k0
    from suffusion.dike.mechanics import Mechanics, factorize
    from suffusion.dike.seepage import GAMMA_W_KN_M3
    from suffusion.dike.stability import Stability, smallest_eigenvalue

    sc = load_scenario_(path)
    laws = [make_law(r, sc.materials[r]) for r in REGIONS]
    gam = [
        sc.materials[r].get("gamma_kN_m3", sc.materials[r].get("gamma_sat_kN_m3")) for r in REGIONS
    ]
    mech = Mechanics(build_mesh(sc.geometry), laws, gam)
    y = mech.xy_pts[1][mech.foundation_pts].reshape(-1, mech.nq)
    e0 = [sc.materials[r].get("e0", 0.5) for r in REGIONS]
    mech.initial_states_k0(e0, [0.0] * 3, -GAMMA_W_KN_M3 * y, [oedometric_k0(w) for w in laws])
    deps = np.zeros((mech.npts, 3, 3))
    deps[:, 1, 1] = 1e-5
    out = {"elements": int(mech.nel), "dofs": int(mech.basis.N), "points": int(mech.npts)}

    def timed(name, f):
        w, c = time.perf_counter(), time.process_time()
        r = f()
        out[name + "_wall_s"] = round(time.perf_counter() - w, 3)
        out[name + "_cpu_s"] = round(time.process_time() - c, 3)
        return r

    ups = timed("material", lambda: mech.integrate(mech.states, deps, np.zeros(mech.npts)))
    K = timed(
        "assembly", lambda: mech.tangent_matrix(mech.gather(ups, "tangent_kPa", (3, 3, 3, 3)))
    )
    Kf = K[mech.free][:, mech.free]
    timed("linear_solve", lambda: factorize(Kf).solve(np.ones(Kf.shape[0])))
    timed("stability_shift_invert", lambda: smallest_eigenvalue(Kf, 1.0))
    stab = timed("stability_setup", lambda: Stability(Kf))
    timed("stability_warm_estimate", lambda: stab(Kf))
    return out


def load_scenario_(path):
    from suffusion.dike import load_scenario

    return load_scenario(path)


def main(argv: list[str]) -> int:
    from suffusion.dike import load_scenario, run_scenario

    if "--iteration-cost" in argv:
        argv = [a for a in argv if a != "--iteration-cost"]
        path = argv[0] if argv else str(ROOT / "examples" / "dike" / "flood_eroded.toml")
        res = iteration_cost(path)
        res["load_average_1min"] = round(os.getloadavg()[0], 2)
        print(json.dumps(res, indent=1))
        return 0
    out_dir = None
    if "--out" in argv:
        k = argv.index("--out")
        out_dir = argv[k + 1]
        argv = argv[:k] + argv[k + 2 :]
    path = argv[0] if argv else str(ROOT / "examples" / "dike" / "flood_eroded.toml")
    sc = load_scenario(path)
    # warm the compiled kernels of the points once (the Numba cache; not part of dike_s)
    from suffusion.dike.laws import make_law

    for spec in sc.materials.values():
        law = make_law("warm", spec)
        if law.kind == "chang_hicher":
            law.k0()
    load0 = os.getloadavg()
    t0, c0 = time.perf_counter(), time.process_time()
    res = run_scenario(sc)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    t = res.timings
    t_out = 0.0
    if out_dir is not None:
        from suffusion.dike.output import write_outputs

        t1 = time.perf_counter()
        write_outputs(res, out_dir)
        t_out = time.perf_counter() - t1
    out = {
        "dike_s": round(wall, 2),
        "dike_cpu_s": round(cpu, 2),
        "scenario": os.path.relpath(path, ROOT),
        "status": res.status,
        "elements": t["elements"],
        "dofs": t["dofs"],
        "points": int(res.mech.npts),
        "steps": t["steps"],
        "newton_iterations": t["newton_iterations"],
        "newton_iterations_per_step": round(t["newton_iterations"] / max(t["steps"], 1), 2),
        "newton_iterations_abandoned": t["newton_iterations_abandoned"],
        "material_s": round(t["material_s"], 2),
        "assembly_s": round(t["assembly_s"], 2),
        "linear_solve_s": round(t["solve_s"], 2),
        "stability_s": round(t["stability_s"], 2),
        "eigen_estimates": t.get("eigen_estimates", 0),
        "eigen_shift_invert": t.get("eigen_shift_invert", 0),
        "newton_iterations_by_step": [r["newton_iterations"] for r in res.rows],
        "newton_iterations_abandoned_by_step": [r["newton_iterations_abandoned"] for r in res.rows],
        "seepage_s": round(t["seepage_s"], 2),
        "outputs_s": round(t_out, 2),
        "events": [
            {
                k: e.get(k)
                for k in (
                    "event",
                    "phase",
                    "level_upstream_m",
                    "x_m",
                    "y_m",
                    "region",
                    "pore_pressure_rise_at_location_kPa",
                )
            }
            for e in res.events
        ],
        "cpu_count": os.cpu_count(),
        "load_average_1min": [round(load0[0], 2), round(os.getloadavg()[0], 2)],
    }
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
