"""``python benchmarks/suite.py [--json FILE] [--quick]``: benchmark the two backends.

Run from a checkout with the package importable (``pip install -e .`` or
``PYTHONPATH=src``); ``bash benchmarks/run.sh`` writes ``benchmarks/results.json``.

Measures (issue 6):

1. one tangent evaluation (37 directions) and one stress-increment response, fast vs
   reference (``timeit``, best of several repeats after a warm-up);
2. one drained triaxial test (Table 1, e0 = 0.30, 300 kPa, to eps_a = 20 %, default
   settings), wall time fast vs reference, with its increments and substeps;
3. throughput of a batch of erosion tests with :func:`suffusion.batch.run_batch`
   (1 worker and all cores), each batch in a fresh subprocess so that its peak resident
   memory is its own; N tests (not the 10 000 of the issue: see ``--batch-n``), with the
   projection to 10 000;
4. ``suffusion reproduce hicher2013`` total wall time (a subprocess), warm
   (``reproduce_s``) and from an empty Numba cache (``cold_reproduce_s``: compilation
   included);
5. cold start (empty Numba cache: first import + compilation) and warm start of
   ``suffusion run`` on a small programme (subprocesses: ``cold_run_s``, ``warm_run_s``).

The results are compared with the issue's targets. ``--profile`` writes a cProfile of
the fast-backend triaxial instead.

Timings on a shared machine are noisy: compare ratios measured within one run.
"""

from __future__ import annotations

import argparse
import cProfile
import io
import json
import math
import os
import platform
import pstats
import resource
import subprocess
import sys
import tempfile
import time
import timeit
from pathlib import Path

import numpy as np

KPA = 1.0e3
N_FULL = 10_000  # the batch size of the issue
N_WARM = 3  # warm `suffusion run` starts timed after the cold one (the best is reported)

#: the issue's targets: key -> (measured key, bound kind, bound, text)
TARGETS = {
    "fast_vs_reference_triaxial": (
        "triaxial_speedup",
        ">=",
        100.0,
        "fast >= 100x the reference on the same programme at the same tolerance",
    ),
    "fast_vs_reference_tangent": (
        "tangent_speedup",
        ">=",
        100.0,
        "fast >= 100x the reference (one tangent evaluation, through the Python API)",
    ),
    "fast_vs_reference_tangent_kernel": (
        "tangent_kernel_speedup",
        ">=",
        100.0,
        "fast >= 100x the reference (one tangent evaluation, the compiled kernel alone)",
    ),
    "triaxial_warm_ms": (
        "triaxial_fast_ms",
        "<=",
        20.0,
        "one drained triaxial to 20 % in <= 20 ms warm (fast backend)",
    ),
    "erosion_10000_s": (
        "batch_projected_10000_s_all",
        "<=",
        10.0,
        "10 000 erosion tests in <= 10 s on the 2 cores (projected from N tests)",
    ),
    "warm_run_s": (
        "warm_run_s",
        "<=",
        1.5,
        "warm `suffusion run` of a small programme <= 1.5 s end to end (fast backend)",
    ),
    "warm_run_plots_s": (
        "warm_run_plots_s",
        "<=",
        1.5,
        "warm `suffusion run` with its charts <= 1.5 s end to end (benchmarks/warm_run_plots.py)",
    ),
    "cold_reproduce_s": (
        "cold_reproduce_s",
        "<=",
        30.0,
        "first `suffusion reproduce hicher2013` from an empty Numba cache <= 30 s",
    ),
    "cold_run_s": (
        "cold_run_s",
        "<=",
        15.0,
        "first `suffusion run` from an empty Numba cache <= 15 s",
    ),
    "batch_peak_rss_mb": (
        "batch_peak_rss_projected_10000_mb",
        "<=",
        1024.0,
        "peak resident memory of the 10 000-test batch <= 1 GiB (projected from N tests)",
    ),
}

#: keys every JSON output has (the test checks them)
REQUIRED_KEYS = (
    "tangent_fast_us",
    "tangent_reference_us",
    "tangent_speedup",
    "response_fast_us",
    "response_reference_us",
    "response_speedup",
    "triaxial_fast_ms",
    "triaxial_reference_ms",
    "triaxial_speedup",
    "triaxial_increments",
    "triaxial_substeps",
    "batch_tests_per_s_1",
    "batch_tests_per_s_all",
    "batch_n_tests",
    "batch_peak_rss_mb",
    "state_bytes_per_point",
    "reproduce_s",
    "cold_run_s",
    "warm_run_s",
    "cold_reproduce_s",
    "machine",
    "targets",
)


# ----------------------------------------------------------------------------------------
# Programmes
# ----------------------------------------------------------------------------------------


def triaxial_programme(backend: str):
    """Table 1, e0 = 0.30, p' = 300 kPa, drained triaxial to eps_a = 20 %, defaults."""
    from suffusion.programme import Programme

    return Programme.from_dict(
        {
            "material": {"preset": "hicher2013_table1"},
            "initial": {"p_kPa": 300.0, "e": 0.30},
            "settings": {"backend": backend},
            "steps": [{"kind": "drained_triaxial", "until": {"eps_a": 0.20}}],
        }
    )


def erosion_programmes(n: int, seed: int = 2013, backend: str = "fast"):
    """n erosion tests: isotropic start at 300 kPa, e0 ~ U[0.30, 0.45], drained shear to
    eta ~ U[0.2, 1.0] (or the plastic limit), then erosion to fe = 0.15 or the plastic
    limit; Table 1 material, default settings. Deterministic for a given seed."""
    from suffusion.programme import Programme

    rng = np.random.default_rng(seed)
    e0 = rng.uniform(0.30, 0.45, n)
    eta = rng.uniform(0.2, 1.0, n)
    out = []
    for i in range(n):
        out.append(
            Programme.from_dict(
                {
                    "material": {"preset": "hicher2013_table1"},
                    "initial": {"p_kPa": 300.0, "e": float(e0[i])},
                    "settings": {"backend": backend},
                    "steps": [
                        {
                            "kind": "drained_triaxial",
                            "until": {"eta": float(eta[i]), "event": "plastic_limit"},
                        },
                        {"kind": "erosion", "until": {"fe": 0.15, "event": "plastic_limit"}},
                    ],
                }
            )
        )
    return out


# ----------------------------------------------------------------------------------------
# Machine
# ----------------------------------------------------------------------------------------


def _cpuinfo() -> dict:
    info = {"model": platform.processor() or platform.machine(), "mhz": None, "flags": []}
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return info
    for line in text.splitlines():
        key, _, val = line.partition(":")
        key, val = key.strip(), val.strip()
        if key == "model name" and info["model"] in (None, "", platform.machine()):
            info["model"] = val
        elif key == "cpu MHz" and info["mhz"] is None:
            try:
                info["mhz"] = float(val)
            except ValueError:
                pass
        elif key == "flags" and not info["flags"]:
            info["flags"] = val.split()
    return info


def machine_info() -> dict:
    import numba

    cpu = _cpuinfo()
    flags = set(cpu["flags"])
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        cores = os.cpu_count() or 1
    return {
        "cpu_model": cpu["model"],
        "cpu_mhz": cpu["mhz"],
        "cores": cores,
        "cpu_count": os.cpu_count(),
        "simd": sorted(f for f in flags if f in ("sse2", "avx", "avx2", "fma", "avx512f")),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "numba": numba.__version__,
        "platform": platform.platform(),
        "loadavg_1min_at_start": os.getloadavg()[0] if hasattr(os, "getloadavg") else None,
    }


def _best_us(fn, repeats: int, number: int) -> float:
    fn()  # warm-up
    times = timeit.repeat(fn, repeat=repeats, number=number)
    return min(times) / number * 1e6


def sheared_state(mp):
    """A state on the way to the peak (q = 450 kPa at p' = 450 kPa, e = 0.30), with the
    planes' sliding at equilibrium, so that the tangent has active (sliding) planes."""
    sigma = np.diag([300.0, 300.0, 750.0]) * KPA
    return mp.initial_state(sigma, 0.30, 0.0)


def measure_kernels(repeats: int, number_fast: int, number_ref: int) -> dict:
    from suffusion import kernels
    from suffusion.material import get_preset
    from suffusion.material_point import PointSI

    mat = get_preset("hicher2013_table1")
    fast = PointSI(mat, "bazant-oh-37", "fast")
    refm = PointSI(mat, "bazant-oh-37", "reference")
    st = sheared_state(refm)
    n_planes = int(fast.rule.n_directions)
    active = np.asarray(kernels.at_yield_kernel(*_kargs_yield(fast, st)))
    out = {"tangent_planes": n_planes, "tangent_active_planes": int(active.sum())}
    out["tangent_fast_us"] = _best_us(lambda: fast.tangent(st, None), repeats, number_fast)
    out["tangent_reference_us"] = _best_us(lambda: refm.tangent(st, None), repeats, number_ref)
    # the compiled kernel alone, without the wrapper's packing
    n, s, t, w = kernels._rule_arrays(fast.rule)
    c = kernels.pack_constants(fast.constants)
    none = np.zeros(n_planes, dtype=np.bool_)
    sig, slip = np.ascontiguousarray(st.sigma), np.ascontiguousarray(st.slip)

    # the kernels' own costs: called in a compiled loop (no Python dispatch, no boxing)
    loop = _kernel_loop()
    m = max(number_fast, 100)
    sig1 = np.ascontiguousarray(st.sigma * 1.001)
    act = np.ascontiguousarray(active)
    P = np.zeros((6, 6))
    Q = np.zeros((6, 6))
    r = np.zeros(6)
    P[0, 0] = P[1, 1] = P[3, 3] = P[4, 4] = P[5, 5] = 1.0
    Q[2, 2] = 1.0
    r[2] = 2e-5  # d eps_a = 2e-5 at constant lateral stress
    Ps, Qs, rs = np.eye(6), np.zeros((6, 6)), np.zeros(6)
    rs[2] = 1e3  # d sigma_a = 1 kPa
    breakdown = {}
    for k, name in enumerate(KERNEL_BREAKDOWN):
        a = (P, Q, r) if k == 4 else (Ps, Qs, rs)
        args = (k, n, s, t, w, c, sig, sig1, st.e, slip, none if k == 0 else act) + a
        loop(*args, 2)  # compile / load
        breakdown[name] = _best_us(lambda args=args: loop(*args, m), repeats, 1) / m
    out["kernel_breakdown_us"] = breakdown
    out["kernel_breakdown_note"] = (
        "each kernel called m times in a compiled loop at the benchmark's sheared state: "
        + "; ".join(f"{name}: code {k} of bench._kernel_loop" for k, name in
                    enumerate(KERNEL_BREAKDOWN))
    )  # fmt: skip
    out["tangent_fast_kernel_us"] = breakdown["tangent"]
    out["tangent_speedup"] = out["tangent_reference_us"] / out["tangent_fast_us"]
    out["tangent_kernel_speedup"] = out["tangent_reference_us"] / breakdown["tangent"]
    # one stress-driven increment response (the inner void-ratio fixed point)
    sig1 = st.sigma * 1.001
    e_guess = st.e * (1 - 1e-4)

    def resp_fast():
        r = fast._response(st, sig1, 0.0, e_guess, 1e-13, 60)
        assert r.ok, r.reason

    def resp_ref():
        r = refm._response(st, sig1, 0.0, e_guess, 1e-13, 60)
        assert r.ok, r.reason

    out["response_fast_us"] = _best_us(resp_fast, repeats, number_fast)
    out["response_reference_us"] = _best_us(resp_ref, repeats, number_ref)
    out["response_speedup"] = out["response_reference_us"] / out["response_fast_us"]
    # state of one material point
    ref_st = st
    nbytes = (
        ref_st.sigma.nbytes
        + ref_st.eps.nbytes
        + ref_st.slip.nbytes
        + np.float64(ref_st.e).nbytes
        + np.float64(ref_st.fe).nbytes
    )
    out["state_bytes_per_point"] = int(nbytes)
    out["state_bytes_per_point_note"] = (
        f"sigma {ref_st.sigma.nbytes} + eps {ref_st.eps.nbytes} + slip {ref_st.slip.nbytes} "
        "(37 planes) + e 8 + fe 8 bytes of float64 data (ndarray.nbytes); the Python "
        "objects around them (a frozen dataclass and three ndarrays) add ~0.5 kB"
    )
    return out


def _kernel_loop():
    """A compiled loop of m calls of one kernel (timed without Python's call overhead):
    0 the tangent (active planes found), 1 the tangent (active planes given), 2 the
    response at a given end void ratio, 3 the stress-driven response (its void-ratio
    iteration), 4 a strain-controlled (drained triaxial) increment, 5 a stress-driven
    increment (``integrate_kernel``, each with its error estimate)."""
    import numba

    from suffusion import kernels as K

    @numba.njit(cache=True)
    def loop(k, n, s, t, w, c, sig, sig1, e, slip, act, P, Q, r, m):
        acc = 0.0
        eps = np.zeros((3, 3))
        for _ in range(m):
            if k == 0:
                acc += K.tangent_kernel(n, s, t, w, c, sig, e, 0.0, slip, False, act)[2]
            elif k == 1:
                acc += K.tangent_kernel(n, s, t, w, c, sig, e, 0.0, slip, True, act)[2]
            elif k == 2:
                acc += K.response_at_kernel(n, s, t, w, c, sig, e, 0.0, slip, sig1, e, 0.0)[1]
            elif k == 3:
                acc += K.response_kernel(
                    n, s, t, w, c, sig, e, 0.0, slip, sig1, 0.0, False, 0.0, 1e-13, 60
                )[1]
            else:
                acc += K.integrate_kernel(
                    n, s, t, w, c, sig, eps, e, 0.0, slip, P, Q, r, 0.0, 1e-4, 1e-5, 1e-10, 30,
                    1e-13, 60, 1e-6, 4,
                ).e1  # fmt: skip
        return acc

    return loop


#: what the compiled loop of :func:`_kernel_loop` times, by its code
KERNEL_BREAKDOWN = (
    "tangent",
    "tangent_active_given",
    "response_at_void_ratio",
    "stress_response",
    "increment_drained_triaxial",
    "increment_stress_driven",
)


def _kargs_yield(mp, st):
    from suffusion import kernels

    n, s, t, _w = kernels._rule_arrays(mp.rule)
    c = kernels.pack_constants(mp.constants)
    return (n, s, t, c, np.ascontiguousarray(st.sigma), st.e, np.ascontiguousarray(st.slip), 1e-9)


def _substeps(result) -> int:
    return int(sum(d.get("substeps", 0) for d in result.diagnostics))


def _triaxial_compiled_ms(repeats: int) -> float:
    """Best time of the compiled calls (``engine.run_step``, one per step) the fast
    backend's run_programme makes for the benchmark triaxial, without the result built
    from them in Python."""
    from suffusion.engine import run_step, settings_vectors
    from suffusion.material_point import PointSI, state_vector
    from suffusion.plan import make_plan

    prog = triaxial_programme("fast")
    mp = PointSI(prog.material, prog.settings.rule, "fast")
    ini = prog.initial
    x0 = state_vector(mp.initial_state(ini.stress_tensor, ini.e, ini.fe))
    fs, ints = settings_vectors(prog.settings)
    plans = [make_plan(st, prog.settings) for st in prog.steps]
    arrays = mp.rule_arrays()

    def once():
        x, h = x0, 1.0
        for plan in plans:
            o = run_step(arrays, plan, x, h, fs, ints, True)
            x, h = o.x, o.h

    once()  # warm-up
    best = math.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        once()
        best = min(best, time.perf_counter() - t0)
    return best * 1e3


def measure_triaxial(repeats_fast: int, repeats_ref: int) -> dict:
    from suffusion.driver import run_programme

    out = {}
    for backend, reps in (("fast", repeats_fast), ("reference", repeats_ref)):
        prog = triaxial_programme(backend)
        res = run_programme(prog)  # warm-up (compilation, caches)
        best = math.inf
        for _ in range(reps):
            t0 = time.perf_counter()
            res = run_programme(prog)
            best = min(best, time.perf_counter() - t0)
        out[f"triaxial_{backend}_ms"] = best * 1e3
        out[f"triaxial_{backend}_status"] = res.status
        out[f"triaxial_{backend}_increments"] = len(res.rows) - 1
        out[f"triaxial_{backend}_substeps"] = _substeps(res)
        out[f"triaxial_{backend}_newton_iterations"] = int(
            sum(d.get("iterations", 0) for d in res.diagnostics)
        )
        out[f"triaxial_{backend}_rejected"] = int(
            sum(d.get("rejected", 0) for d in res.diagnostics)
        )
    out["triaxial_speedup"] = out["triaxial_reference_ms"] / out["triaxial_fast_ms"]
    # the same fast run split: its one compiled call, the rest is Python (set-up, rows)
    out["triaxial_fast_compiled_ms"] = _triaxial_compiled_ms(repeats_fast)
    out["triaxial_fast_python_ms"] = out["triaxial_fast_ms"] - out["triaxial_fast_compiled_ms"]
    out["triaxial_increments"] = out["triaxial_fast_increments"]
    out["triaxial_substeps"] = out["triaxial_fast_substeps"]
    out["triaxial_us_per_substep_fast"] = out["triaxial_fast_ms"] * 1e3 / out["triaxial_substeps"]
    return out


def _rss_now_kb() -> float:
    try:
        pages = int(Path("/proc/self/statm").read_text().split()[1])
        return pages * os.sysconf("SC_PAGE_SIZE") / 1024.0
    except (OSError, ValueError, IndexError):  # pragma: no cover - not Linux
        return float("nan")


def _rss_projection(out: dict, child: dict, n: int, mb: float) -> None:
    """The batch's peak RSS (the larger of the 1-worker and all-core runs), the resident
    growth per test of ``child`` (a batch run's report) and the projection to 10 000."""
    out["batch_peak_rss_mb"] = max(out["batch_peak_rss_1_mb"], out["batch_peak_rss_all_mb"])
    grow_kb = max(0.0, (child["rss_after_kb"] - child["rss_before_kb"]) / n)
    out["batch_rss_growth_per_test_kb"] = grow_kb
    out["batch_peak_rss_projected_10000_mb"] = out["batch_peak_rss_mb"] + (
        (N_FULL - n) * grow_kb * mb if n < N_FULL else 0.0
    )


def _batch_child(n: int, workers: int, seed: int) -> dict:
    """Runs in a fresh interpreter: one batch, its time and its memory."""
    from suffusion import kernels
    from suffusion.batch import run_batch

    kernels.warmup()
    progs = erosion_programmes(n, seed)
    rss0 = _rss_now_kb()
    t0 = time.perf_counter()
    results = run_batch(progs, workers=workers)
    dt = time.perf_counter() - t0
    rss1 = _rss_now_kb()
    statuses: dict[str, int] = {}
    for r in results:
        statuses[r.status] = statuses.get(r.status, 0) + 1
    self_kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    child_kb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    return {
        "n": n,
        "workers": workers,
        "seconds": dt,
        "statuses": statuses,
        "rows": int(sum(len(r.rows) for r in results)),
        "substeps": int(sum(_substeps(r) for r in results)),
        "rss_before_kb": rss0,
        "rss_after_kb": rss1,
        "maxrss_self_kb": self_kb,
        "maxrss_children_kb": child_kb,
    }


def _batch_child_compact(n: int, threads: int, seed: int) -> dict:
    """Runs in a fresh interpreter: one compiled batch (batch_fast), its time and memory."""
    from suffusion.batch_fast import run_batch_compact

    progs = erosion_programmes(n, seed)
    run_batch_compact(progs[:2], threads=threads)  # load the compiled kernels from the cache
    rss0 = _rss_now_kb()
    t0 = time.perf_counter()
    res = run_batch_compact(progs, threads=threads)
    dt = time.perf_counter() - t0
    rss1 = _rss_now_kb()
    return {
        "n": n,
        "workers": threads,
        "seconds": dt,
        "statuses": res.status_counts(),
        "substeps": int(res.n_substeps.sum()),
        "result_bytes": res.nbytes,
        "rss_before_kb": rss0,
        "rss_after_kb": rss1,
        "maxrss_self_kb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss,
    }


def measure_batch_compact(n: int, seed: int) -> dict:
    """The compiled batch path (suffusion.batch_fast.run_batch_compact), 1 thread and
    all cores, each in a fresh subprocess (its ru_maxrss is the whole batch's peak)."""
    from suffusion.batch import default_workers

    w_all = default_workers()
    one = _run_batch_subprocess(n, 1, seed, compact=True)
    allc = _run_batch_subprocess(n, w_all, seed, compact=True) if w_all > 1 else one
    mb = 1.0 / 1024.0
    out = {
        "batch_path": "compact (suffusion.batch_fast.run_batch_compact)",
        "batch_compact_n_tests": n,
        **_batch_throughput(one, allc, n, w_all),
        "batch_us_per_substep_1": one["seconds"] / one["substeps"] * 1e6,
        "batch_result_bytes_per_test": one["result_bytes"] / n,
        "batch_peak_rss_all_mb": allc["maxrss_self_kb"] * mb,
    }
    _rss_projection(out, allc, n, mb)
    out["batch_peak_rss_note"] = (
        "compact path: one process, numba threads; ru_maxrss RUSAGE_SELF of the batch "
        "process (fresh subprocess); the 10 000 projection adds (10 000 - N) x the "
        "resident growth per test (/proc statm)."
    )
    return out


def _batch_throughput(one: dict, allc: dict, n: int, w_all: int) -> dict:
    """The keys both batch paths report from their 1-worker and all-cores child runs."""
    return {
        "batch_seconds_1": one["seconds"],
        "batch_seconds_all": allc["seconds"],
        "batch_tests_per_s_1": n / one["seconds"],
        "batch_tests_per_s_all": n / allc["seconds"],
        "batch_parallel_efficiency": one["seconds"] / (allc["seconds"] * w_all),
        "batch_statuses": one["statuses"],
        "batch_substeps_per_test": one["substeps"] / n,
        "batch_projected_10000_s_1": N_FULL * one["seconds"] / n,
        "batch_projected_10000_s_all": N_FULL * allc["seconds"] / n,
        "batch_peak_rss_1_mb": one["maxrss_self_kb"] * 1.0 / 1024.0,
    }


def _run_batch_subprocess(n: int, workers: int, seed: int, compact: bool = False) -> dict:
    cmd = [sys.executable, str(Path(__file__).resolve()), "--_batch-child", str(n), str(workers)]
    cmd += ["--seed", str(seed)] + (["--_compact"] if compact else [])
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        raise RuntimeError(f"batch subprocess failed: {proc.stderr.strip()[-2000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def measure_batch(n: int, seed: int) -> dict:
    from suffusion.batch import default_workers

    w_all = default_workers()
    one = _run_batch_subprocess(n, 1, seed)
    allc = _run_batch_subprocess(n, w_all, seed) if w_all > 1 else dict(one, workers=1)
    mb = 1.0 / 1024.0
    out = {
        "batch_n_tests": n,
        "batch_seed": seed,
        "batch_workers_all": w_all,
        **_batch_throughput(one, allc, n, w_all),
        "batch_rows_per_test": one["rows"] / n,
        "batch_peak_rss_all_parent_mb": allc["maxrss_self_kb"] * mb,
        "batch_peak_rss_all_worker_mb": allc["maxrss_children_kb"] * mb,
    }
    # all cores: the parent's peak plus every worker at the largest worker's peak
    # (ru_maxrss of RUSAGE_CHILDREN is the largest child's, not a sum): an upper bound of
    # the simultaneous total
    peak_all = (allc["maxrss_self_kb"] + w_all * allc["maxrss_children_kb"]) * mb
    out["batch_peak_rss_all_mb"] = peak_all if w_all > 1 else out["batch_peak_rss_1_mb"]
    _rss_projection(out, one, n, mb)
    out["batch_peak_rss_note"] = (
        "resource.getrusage ru_maxrss, each batch in a fresh subprocess: workers=1 -> "
        "RUSAGE_SELF of that process; all cores -> RUSAGE_SELF (parent, holds the results) "
        "+ workers x RUSAGE_CHILDREN (the largest worker), an upper bound. The 10 000 "
        "projection adds (10 000 - N) x the resident growth per held result (/proc statm)."
    )
    return out


def _time_subprocess(cmd, env=None, cwd=None) -> float:
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=cwd, check=False)
    dt = time.perf_counter() - t0
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed ({proc.returncode}): {proc.stderr[-2000:]}")
    return dt


def measure_reproduce() -> dict:
    """``suffusion reproduce hicher2013``: from an empty Numba cache (cold_reproduce_s,
    compilation included), then again on that cache (reproduce_s)."""
    out = {}
    with tempfile.TemporaryDirectory(prefix="suffusion-bench-cache-") as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        for key in ("cold_reproduce_s", "reproduce_s"):
            with tempfile.TemporaryDirectory(prefix="suffusion-bench-") as tmp:
                cmd = [sys.executable, "-m", "suffusion", "reproduce", "hicher2013", "--out", tmp]
                out[key] = _time_subprocess(cmd, env=env)
    return out


def measure_compile() -> dict:
    """What a cold fast run compiles (``benchmarks/compile_profile.py`` in a subprocess,
    an empty Numba cache): the compile CPU time, the compilations and the functions."""
    script = Path(__file__).resolve().parent / "compile_profile.py"
    with tempfile.TemporaryDirectory(prefix="suffusion-bench-") as tmp:
        path = Path(tmp) / "compile.json"
        cmd = [sys.executable, str(script), "--json", str(path), "--top", "10"]
        _time_subprocess(cmd, env=dict(os.environ))
        res = json.loads(path.read_text())
    keep = ("compile_cpu_s", "n_compilations", "n_functions", "specialised", "top")
    return {f"cold_compile_{k}": res[k] for k in keep}


def measure_cold() -> dict:
    """Only the cold-start keys (``--cold``): cold / warm ``suffusion run`` (both
    backends), cold / warm ``suffusion reproduce hicher2013`` and the compile breakdown."""
    res: dict = {"mode": "cold", "machine": machine_info()}
    res.update(measure_startup())
    res.update(measure_reproduce())
    res.update(measure_compile())
    if hasattr(os, "getloadavg"):
        res["machine"]["loadavg_1min_at_end"] = os.getloadavg()[0]
    return res


def _find_example() -> Path:
    here = Path(__file__).resolve()
    for base in (Path.cwd(), *here.parents):
        p = base / "examples" / "programmes" / "drained_triaxial.toml"
        if p.is_file():
            return p
    raise FileNotFoundError("examples/programmes/drained_triaxial.toml")


_BREAKDOWN = """
import json, time
t0 = time.perf_counter()
import numpy
t1 = time.perf_counter()
import numba
t2 = time.perf_counter()
import suffusion, suffusion.io, suffusion.kernels
import sys, dataclasses
prog = suffusion.load_programme(sys.argv[1])
prog = dataclasses.replace(prog, settings=dataclasses.replace(prog.settings, backend="fast"))
t3 = time.perf_counter()
suffusion.run(prog)
t4 = time.perf_counter()
suffusion.run(prog)
t5 = time.perf_counter()
print(json.dumps({"import_numpy_s": t1 - t0, "import_numba_s": t2 - t1,
                  "import_suffusion_s": t3 - t2, "first_run_s": t4 - t3,
                  "second_run_s": t5 - t4, "kernel_cache_load_s": (t4 - t3) - (t5 - t4)}))
"""


def _startup_breakdown(env, prog) -> dict:
    """Where a warm start of the fast backend goes (same, warm, Numba cache dir): the
    imports, the first run in the process (loading the cached kernels) and a second run."""
    cmd = [sys.executable, "-c", _BREAKDOWN, str(prog)]
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, check=False)
    if proc.returncode != 0:
        return {}
    return {f"warm_{k}": v for k, v in json.loads(proc.stdout.strip().splitlines()[-1]).items()}


def measure_warm_run_plots() -> dict:
    """The keys of benchmarks/warm_run_plots.py (``warm_run_plots_s`` and the rest), run
    as a subprocess: its one JSON line."""
    script = Path(__file__).resolve().parent / "warm_run_plots.py"
    out = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def measure_startup() -> dict:
    prog = _find_example()
    out = {"startup_programme": str(prog.name)}
    for label, backend in (("", "fast"), ("_default", None)):
        with tempfile.TemporaryDirectory(prefix="suffusion-bench-cache-") as cache:
            env = dict(os.environ, NUMBA_CACHE_DIR=cache)
            times = []
            for _ in range(1 + N_WARM):
                with tempfile.TemporaryDirectory(prefix="suffusion-bench-out-") as od:
                    cmd = [sys.executable, "-m", "suffusion", "run", str(prog), "--out", od]
                    cmd += ["--no-plots", "--quiet"]
                    if backend:
                        cmd += ["--backend", backend]
                    times.append(_time_subprocess(cmd, env=env))
            if backend == "fast":
                out.update(_startup_breakdown(env, prog))
        out[f"cold_run{label}_s"] = times[0]
        out[f"warm_run{label}_s"] = min(times[1:])
        out[f"warm_runs{label}_s"] = times[1:]
    with tempfile.TemporaryDirectory(prefix="suffusion-bench-cache-") as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        out["import_s"] = _time_subprocess([sys.executable, "-c", "import suffusion"], env=env)
    out["startup_note"] = (
        f"python -m suffusion run {prog.name} --no-plots --quiet --backend fast; cold: a fresh "
        "empty NUMBA_CACHE_DIR (first import + compilation of the kernels), warm: the next "
        f"runs on the same cache dir, the best of {N_WARM} (warm_runs*_s: each). *_default_s: "
        "the same without --backend (settings.backend = reference). Python bytecode "
        "caches are warm in both."
    )
    return out


def profile_triaxial(path: Path | None, top: int = 20) -> dict:
    """cProfile of the fast-backend triaxial (warm); top entries by cumulative time."""
    from suffusion.driver import run_programme

    prog = triaxial_programme("fast")
    run_programme(prog)  # warm-up
    pr = cProfile.Profile()
    pr.enable()
    res = run_programme(prog)
    pr.disable()
    buf = io.StringIO()
    st = pstats.Stats(pr, stream=buf)
    st.sort_stats("cumulative").print_stats(top)
    cum = buf.getvalue()
    buf2 = io.StringIO()
    st2 = pstats.Stats(pr, stream=buf2)
    st2.sort_stats("tottime").print_stats(top)
    tot = buf2.getvalue()
    # own time by function, to say what bounds the run
    own = sorted(
        ((v[2], f"{Path(k[0]).name}:{k[1]}({k[2]})", v[1]) for k, v in st.stats.items()),
        reverse=True,
    )
    total = sum(v[2] for v in st.stats.values())
    if path is not None:
        header = (
            "cProfile of one drained triaxial test (Table 1, e0 = 0.30, p' = 300 kPa, to "
            f"eps_a = 20 %, backend fast, warm): {len(res.rows) - 1} increments, "
            f"{_substeps(res)} substeps. Generated by `suffusion bench --profile`.\n"
            "Profiling overhead inflates the many small Python calls.\n\n"
            f"== top {top} by cumulative time ==\n"
        )
        text = header + cum + f"\n== top {top} by own (total) time ==\n" + tot
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    # compiled code called from Python: the kernels' wrappers' kernels, and the compiled
    # driver of batch_fast (its history path runs the whole programme in one call)
    kern = sum(
        v[2]
        for k, v in st.stats.items()
        if (Path(k[0]).name == "kernels.py" and k[2].endswith("_kernel"))
        or (Path(k[0]).name == "batch_fast.py" and k[2] == "_run_point")
    )
    return {
        "profile_total_s": total,
        "profile_kernel_share": kern / total if total > 0 else None,
        "profile_kernel_share_note": (
            "share of the profiled fast triaxial spent inside compiled code (own time of "
            "kernels.*_kernel and of batch_fast._run_point, the compiled driver that runs "
            "this programme in one call); the rest is Python: building the result's rows "
            "from the compiled history (result.row_from_values, plain float arithmetic)"
        ),
        "profile_top_own": [
            {"function": name, "own_s": round(t, 4), "share": round(t / total, 3), "calls": n}
            for t, name, n in own[:10]
        ],
    }


# ----------------------------------------------------------------------------------------
# Targets, table
# ----------------------------------------------------------------------------------------


def evaluate_targets(res: dict) -> dict:
    out = {}
    for name, (key, kind, bound, text) in TARGETS.items():
        v = res.get(key)
        if v is None or not np.isfinite(v):
            out[name] = {"target": text, "bound": bound, "kind": kind, "measured_key": key}
            out[name].update(measured=None, met=None, factor=None)
            continue
        met = v >= bound if kind == ">=" else v <= bound
        # factor > 1: how many times better than the bound; < 1: missed by 1/factor
        factor = v / bound if kind == ">=" else bound / v
        out[name] = {
            "target": text,
            "bound": bound,
            "kind": kind,
            "measured_key": key,
            "measured": v,
            "met": bool(met),
            "factor": factor,
        }
    return out


def _fmt(v, unit="") -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        if not math.isfinite(v):
            return str(v)
        a = abs(v)
        s = f"{v:.3g}" if a < 1000 else f"{v:,.0f}"
        return s + unit
    return f"{v}{unit}"


def print_table(res: dict, stream=None) -> None:
    w = (stream or sys.stdout).write
    m = res["machine"]
    w(
        f"suffusion bench ({res['mode']}) on {m['cpu_model']}, {m['cores']} cores, "
        f"{_fmt(m['cpu_mhz'])} MHz; python {m['python']}, numpy {m['numpy']}, "
        f"numba {m['numba']}; load average {_fmt(m.get('loadavg_1min_at_start'))} at start\n\n"
    )
    rows = [
        (
            "tangent, 37 directions [us]",
            res["tangent_fast_us"],
            res["tangent_reference_us"],
            res["tangent_speedup"],
        ),
        (
            "  (compiled kernel alone) [us]",
            res["tangent_fast_kernel_us"],
            res["tangent_reference_us"],
            res["tangent_kernel_speedup"],
        ),
        (
            "stress-increment response [us]",
            res["response_fast_us"],
            res["response_reference_us"],
            res["response_speedup"],
        ),
        (
            "drained triaxial to 20 % [ms]",
            res["triaxial_fast_ms"],
            res["triaxial_reference_ms"],
            res["triaxial_speedup"],
        ),
    ]
    w(f"{'measurement':<34}{'fast':>12}{'reference':>12}{'ratio':>10}\n")
    for name, f, r, q in rows:
        w(f"{name:<34}{_fmt(f):>12}{_fmt(r):>12}{_fmt(q):>10}\n")
    w(
        f"  triaxial: {res['triaxial_increments']} increments, {res['triaxial_substeps']} "
        f"substeps, {res['triaxial_fast_newton_iterations']} Newton iterations (fast); "
        f"{_fmt(res['triaxial_us_per_substep_fast'])} us per substep; of the fast run, the "
        f"compiled call {_fmt(res['triaxial_fast_compiled_ms'])} ms, Python (set-up, rows) "
        f"{_fmt(res['triaxial_fast_python_ms'])} ms\n\n"
    )
    n = res["batch_n_tests"]
    w(
        f"erosion batch: N = {n} tests (NOT the 10 000 of the issue; --batch-n to change), "
        f"statuses {res['batch_statuses']}\n"
    )
    w(
        f"  compiled batch path (batch_fast, N = {res.get('batch_compact_n_tests', n)}); "
        f"the Python driver per programme: {_fmt(res.get('batch_tests_per_s_1_python'))} "
        f"tests/s on 1 worker, {_fmt(res.get('batch_tests_per_s_all_python'))} on all\n"
    )
    w(
        f"  1 worker : {_fmt(res['batch_tests_per_s_1'])} tests/s "
        f"({_fmt(res['batch_seconds_1'])} s) -> 10 000 tests in "
        f"{_fmt(res['batch_projected_10000_s_1'])} s (projected)\n"
    )
    w(
        f"  {res['batch_workers_all']} workers: {_fmt(res['batch_tests_per_s_all'])} tests/s "
        f"({_fmt(res['batch_seconds_all'])} s) -> 10 000 tests in "
        f"{_fmt(res['batch_projected_10000_s_all'])} s (projected); parallel efficiency "
        f"{_fmt(res['batch_parallel_efficiency'])}\n"
    )
    w(
        f"  peak RSS {_fmt(res['batch_peak_rss_mb'])} MB for N = {n} (ru_maxrss: RUSAGE_SELF "
        f"of the batch process + workers x RUSAGE_CHILDREN), projected "
        f"{_fmt(res['batch_peak_rss_projected_10000_mb'])} MB for 10 000 "
        f"({_fmt(res['batch_rss_growth_per_test_kb'])} kB held per result); state "
        f"{res['state_bytes_per_point']} bytes per material point\n\n"
    )
    w(
        f"reproduce hicher2013: {_fmt(res['reproduce_s'], ' s')} "
        f"(from an empty Numba cache: {_fmt(res['cold_reproduce_s'], ' s')})\n"
    )
    w(
        f"suffusion run (fast backend): cold {_fmt(res['cold_run_s'], ' s')}, warm "
        f"{_fmt(res['warm_run_s'], ' s')}; default backend: cold "
        f"{_fmt(res.get('cold_run_default_s'), ' s')}, warm "
        f"{_fmt(res.get('warm_run_default_s'), ' s')}\n"
    )
    if res.get("warm_kernel_cache_load_s") is not None:
        w(
            f"  warm start, fast backend: import numpy {_fmt(res['warm_import_numpy_s'], ' s')}, "
            f"numba {_fmt(res['warm_import_numba_s'], ' s')}, suffusion "
            f"{_fmt(res['warm_import_suffusion_s'], ' s')}; first run in the process "
            f"{_fmt(res['warm_first_run_s'], ' s')}, second "
            f"{_fmt(res['warm_second_run_s'], ' s')} (difference: loading the cached "
            f"kernels {_fmt(res['warm_kernel_cache_load_s'], ' s')})\n"
        )
    kb = res.get("kernel_breakdown_us") or {}
    if kb:
        w(
            "kernels alone (compiled loop, us): "
            + ", ".join(f"{k} {_fmt(v)}" for k, v in kb.items())
            + "\n\n"
        )
    w("targets (issue 6):\n")
    for name, t in res["targets"].items():
        if t["met"] is None:
            verdict = "not measured"
        elif t["met"]:
            verdict = f"MET    ({_fmt(t['factor'])}x within the bound)"
        else:
            verdict = f"MISSED (by {_fmt(1.0 / t['factor'])}x)"
        w(
            f"  {name:<28} {t['kind']} {_fmt(t['bound']):>6}  measured "
            f"{_fmt(t['measured']):>8}  {verdict}\n"
        )
    w("\nTimings on a shared machine are noisy: quote the ratios of one run.\n")


# ----------------------------------------------------------------------------------------
# Entry point
# ----------------------------------------------------------------------------------------


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="suffusion bench",
        description="Benchmark the reference (NumPy) and fast (Numba) backends against the "
        "targets of issue 6; prints a table and optionally writes JSON.",
    )
    ap.add_argument("--json", metavar="FILE", help="write the results as JSON to FILE")
    ap.add_argument(
        "--quick",
        action="store_true",
        help="fewer repeats, N = 40 batch tests, no reproduce run (reproduce_s = null)",
    )
    ap.add_argument(
        "--batch-n", type=int, default=None, help="erosion tests per batch (default 200)"
    )
    ap.add_argument("--seed", type=int, default=2013, help="seed of the erosion batch")
    ap.add_argument(
        "--profile",
        nargs="?",
        const="benchmarks/profile_triaxial_fast.txt",
        default=None,
        metavar="FILE",
        help="only profile the fast-backend triaxial (cProfile, top 20 cumulative) into "
        "FILE (default benchmarks/profile_triaxial_fast.txt)",
    )
    ap.add_argument(
        "--cold",
        action="store_true",
        help="only the cold-start keys (cold_run_s, cold_reproduce_s, ..., the compile "
        "breakdown of benchmarks/compile_profile.py), printed as JSON",
    )
    ap.add_argument("--smoke", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--_batch-child", nargs=2, type=int, metavar=("N", "W"), help=argparse.SUPPRESS)
    ap.add_argument("--_compact", action="store_true", help=argparse.SUPPRESS)
    return ap


def run_bench(
    quick: bool = False, smoke: bool = False, batch_n: int | None = None, seed: int = 2013
) -> dict:
    from suffusion import kernels
    from suffusion.rules import get_rule

    mode = "smoke" if smoke else ("quick" if quick else "full")
    if smoke:
        repeats, nf, nr, rf, rr, n = 1, 20, 2, 1, 1, 4
    elif quick:
        repeats, nf, nr, rf, rr, n = 3, 200, 20, 2, 1, 40
    else:
        repeats, nf, nr, rf, rr, n = 7, 1000, 50, 5, 2, 200
    if batch_n is not None:
        n = batch_n
    t_start = time.perf_counter()
    res: dict = {"mode": mode, "suffusion_bench_version": 1}
    res["machine"] = machine_info()
    t0 = time.perf_counter()
    kernels.warmup(get_rule("bazant-oh-37"))
    res["warmup_in_process_s"] = time.perf_counter() - t0
    res.update(measure_kernels(repeats, nf, nr))
    res.update(measure_triaxial(rf, rr))
    # the Python driver per programme in a process pool (kept measurable: *_python keys)
    py = measure_batch(n, seed)
    res.update(py)
    for k in ("batch_tests_per_s_1", "batch_tests_per_s_all", "batch_seconds_1",
              "batch_seconds_all", "batch_projected_10000_s_1", "batch_projected_10000_s_all",
              "batch_parallel_efficiency", "batch_peak_rss_mb",
              "batch_peak_rss_projected_10000_mb", "batch_substeps_per_test"):  # fmt: skip
        res[k + "_python"] = py[k]
    res["batch_tests_per_s_all_python"] = py["batch_tests_per_s_all"]
    # the headline batch keys: the compiled batch path (batch_fast), N_compact tests
    res.update(measure_batch_compact(max(n, 5 * n if not smoke else n), seed))
    if quick or smoke:
        res["reproduce_s"] = res["cold_reproduce_s"] = None
    else:
        res.update(measure_reproduce())
        res.update(measure_compile())
    if smoke:
        for k in ("cold_run_s", "warm_run_s", "cold_run_default_s", "warm_run_default_s",
                  "warm_run_plots_s"):  # fmt: skip
            res[k] = None
    else:
        res.update(measure_startup())
        res.update(measure_warm_run_plots())
    res.update(profile_triaxial(None))
    res["targets"] = evaluate_targets(res)
    res["bench_wall_s"] = time.perf_counter() - t_start
    if hasattr(os, "getloadavg"):
        res["machine"]["loadavg_1min_at_end"] = os.getloadavg()[0]
    return res


def _jsonable(x):
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (np.floating, float)):
        v = float(x)
        return v if math.isfinite(v) else None
    if isinstance(x, np.bool_):
        return bool(x)
    return x


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    if args._batch_child is not None:
        n, w = args._batch_child
        child = _batch_child_compact if args._compact else _batch_child
        print(json.dumps(child(n, w, args.seed)))
        return 0
    if args.json is not None and (not args.json.strip() or Path(args.json).is_dir()):
        # checked before the benchmark runs (minutes), not after
        print(f"error: --json = {args.json!r} is not allowed: a file name", file=sys.stderr)
        return 2
    if args.batch_n is not None and args.batch_n < 1:
        print("suffusion bench: --batch-n must be >= 1", file=sys.stderr)
        return 2
    if args.profile is not None:
        from suffusion import kernels

        kernels.warmup()
        path = Path(args.profile)
        info = profile_triaxial(path)
        sys.stdout.write(path.read_text())
        print(f"\nwrote {path} (profile of {info['profile_total_s']:.3f} s)")
        return 0
    if args.cold:
        res = _jsonable(measure_cold())
        print(json.dumps(res, indent=1, allow_nan=False))
        return 0
    res = _jsonable(run_bench(args.quick, args.smoke, args.batch_n, args.seed))
    print_table(res)
    if args.json:
        from suffusion.result import atomic_write_text

        p = Path(args.json)
        try:
            p.parent.mkdir(parents=True, exist_ok=True)
            # a complete file or the previous one, never a half-written one
            text = json.dumps(res, indent=2, sort_keys=False, allow_nan=False) + "\n"
            atomic_write_text(p, text)
        except OSError as exc:
            why = " ".join(str(exc.strerror or exc).split())
            print(f"error: could not write {p}: {why}; the file is left as it was", file=sys.stderr)
            return 1
        print(f"wrote {p}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
