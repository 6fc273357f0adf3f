"""The compiled driver (run_programme with the fast backend: the whole programme in one
call of batch_fast._run_point) against the Python loop: the same Result, bit for bit."""

from __future__ import annotations

import warnings

import pytest

import suffusion as sf
import suffusion.driver as drv
from suffusion import batch_fast as bf
from suffusion.driver import run_programme
from suffusion.material_point import MaterialPoint
from suffusion.replay import reproducer_dict
from suffusion.result import COLUMNS
from suffusion.tensors import rotation_matrix


def _prog(steps, e0=0.3, p0=300.0, initial=None, **settings):
    return sf.Programme.from_dict(
        {
            "material": {"preset": "hicher2013_table1"},
            "initial": initial or {"p_kPa": p0, "e": e0},
            "settings": {"backend": "fast", "rule": "bazant-oh-21", **settings},
            "steps": steps,
        }
    )


DR, CQ, ISO, ER = "drained_triaxial", "constant_q", "isotropic", "erosion"


def _dr_instability(e0, inc):
    until = {"eps_a": 0.3, "event": "instability"}
    return _prog([{"kind": DR, "increment": inc, "until": until}], e0=e0)


CASES = {
    # isotropic: the driving p' (loading, unloading), e, eps_v, a direction
    "iso_p": _prog([{"kind": ISO, "until": {"p_kPa": 400}}]),
    "iso_unload": _prog([{"kind": ISO, "until": {"p_kPa": 150}}]),
    "iso_e": _prog([{"kind": ISO, "until": {"e": 0.295}}]),
    "iso_eps_v": _prog([{"kind": ISO, "until": {"eps_v": 0.002, "p_kPa": 900}}]),
    "iso_unloading_eps_v": _prog(
        [{"kind": ISO, "direction": "unloading", "until": {"eps_v": -0.0005}}]
    ),
    "iso_tension": _prog(  # stress-driven plastic limit: tension
        [{"kind": ISO, "direction": "unloading", "increment": 50.0, "until": {"e": 0.1}}]
    ),
    # drained triaxial: the driving eps_a and every other target, extension
    "dr_eps_a": _prog([{"kind": DR, "until": {"eps_a": 0.05}}], e0=0.35),
    "dr_q": _prog([{"kind": DR, "until": {"q_kPa": 300}}]),
    "dr_eta": _prog([{"kind": DR, "until": {"eta": 0.8}}]),
    "dr_eps_v": _prog([{"kind": DR, "until": {"eps_v": 0.002}}], e0=0.4),
    "dr_p": _prog([{"kind": DR, "until": {"p_kPa": 350}}]),
    "dr_e": _prog([{"kind": DR, "until": {"e": 0.302}}]),
    "dr_extension": _prog([{"kind": DR, "until": {"eps_a": -0.01}}]),
    "dr_extension_q": _prog([{"kind": DR, "direction": "extension", "until": {"q_kPa": -100}}]),
    # strain-driven plastic limit (q stops rising): not told to stop, told to stop
    "dr_limit": _prog([{"kind": DR, "until": {"q_kPa": 5000}}]),
    "dr_limit_event": _prog([{"kind": DR, "until": {"event": "plastic_limit"}}], e0=0.4),
    # instability stops; the onset in the previous increment (its row removed)
    "dr_instability_a": _dr_instability(0.38, 0.015),
    "dr_instability_b": _dr_instability(0.4, 0.015),
    "dr_instability_c": _dr_instability(0.4, 0.02),
    # constant q: instability (stop, no stop), every target, increase, plastic limit
    "cq_instability": _prog(
        [
            {"kind": DR, "until": {"q_kPa": 300}},
            {"kind": ER, "until": {"e": 0.45}},
            {"kind": CQ, "until": {"event": "instability", "p_kPa": 150}},
        ]
    ),
    "cq_instability_no_stop": _prog(
        [
            {"kind": ISO, "until": {"p_kPa": 350}},
            {"kind": DR, "until": {"q_kPa": 300}},
            {"kind": ER, "until": {"e": 0.45, "eps_a": 0.05}},
            {"kind": CQ, "until": {"p_kPa": 150}, "increment": 5.0},
        ]
    ),
    "cq_targets": _prog(
        [
            {"kind": DR, "until": {"q_kPa": 100}},
            {"kind": CQ, "until": {"eps_a": 0.0005, "p_kPa": 100}},
            {"kind": CQ, "until": {"eps_v": -0.001, "p_kPa": 100}},
            {"kind": CQ, "until": {"u_kPa": 20}},
            {"kind": CQ, "direction": "increase", "until": {"e": 0.3005, "p_kPa": 400}},
            {"kind": CQ, "direction": "increase", "until": {"p_kPa": 420}},
        ]
    ),
    "cq_limit": _prog(
        [{"kind": DR, "until": {"q_kPa": 300}}, {"kind": CQ, "until": {"p_kPa": 160}}], e0=0.35
    ),
    "cq_anisotropic_start": _prog(
        [{"kind": CQ, "direction": "decrease", "until": {"event": "instability"}}],
        initial={"sigma_a_kPa": 500, "sigma_r_kPa": 250, "e": 0.4},
    ),
    # erosion: the driving fe and every other target; to failure; the caps
    "er_targets": _prog(
        [
            {"kind": DR, "until": {"q_kPa": 200}},
            {"kind": ER, "until": {"fe": 0.05}},
            {"kind": ER, "until": {"eps_a": 0.004, "fe": 0.3}},
            {"kind": ER, "until": {"eps_v": 0.008, "fe": 0.4}},
            {"kind": ER, "until": {"e": 1.2, "fe": 0.5}},
            {"kind": ER, "until": {"fe": 0.55}},
        ]
    ),
    "er_failure": _prog(
        [
            {"kind": DR, "until": {"eta": 1.5, "event": "plastic_limit"}},
            {"kind": ER, "until": {"fe": 0.3}},
        ]
    ),
    "er_failure_event": _prog(
        [
            {"kind": DR, "until": {"eta": 1.5, "event": "plastic_limit"}},
            {"kind": ER, "until": {"fe": 0.3, "event": "plastic_limit"}},
            {"kind": ISO, "until": {"p_kPa": 700}},
        ]
    ),
    "er_limit_stall_then_cap": _prog(
        [
            {"kind": DR, "until": {"eta": 1.6, "event": "plastic_limit"}},
            {"kind": ER, "until": {"fe": 0.15}},
        ],
        e0=0.44,
    ),
    "er_isotropic_limit": _prog([{"kind": ER, "until": {"eps_v": 0.4}, "increment": 0.02}]),
    "cap_fe": _prog(
        [{"kind": ER, "until": {"eps_v": 0.4}, "increment": 0.002}],
        initial={"p_kPa": 100, "e": 0.3, "fe": 0.989},
    ),
    "cap_increments": _prog([{"kind": DR, "until": {"eps_a": 0.1}, "max_increments": 7}]),
    "cap_eps": _prog([{"kind": DR, "until": {"eps_a": 0.1}}], eps_cap=0.01),
    # targets met at the start of a step
    "zero_start": _prog(
        [
            {"kind": ISO, "until": {"p_kPa": 300}},
            {"kind": DR, "until": {"q_kPa": 0.0, "eps_a": 0.01}},
            {"kind": DR, "until": {"eps_a": 0.01}},
        ]
    ),
    # a numerical failure (result.failure, the reproducer)
    "numerical_failure": _prog([{"kind": DR, "until": {"eps_a": 0.05}}], max_substeps=2, stol=1e-9),
}

#: steps that cannot be set up: ProgrammeError (with the partial result after the first)
ERRORS = {
    "initial_beyond_limit": _prog(
        [{"kind": ISO, "until": {"p_kPa": 310}}],
        initial={"sigma_a_kPa": 2000, "sigma_r_kPa": 100, "e": 0.45},
    ),
    "ambiguous_direction": _prog(
        [
            {"kind": ISO, "until": {"p_kPa": 310}},
            {"kind": DR, "until": {"eps_a": 0.01, "q_kPa": -50}},
        ]
    ),
    "tension_target": _prog(
        [{"kind": DR, "until": {"q_kPa": 300}}, {"kind": CQ, "until": {"p_kPa": 50}}]
    ),
}


def _signature(res: sf.Result):
    """Everything a Result holds, exactly (repr keeps every bit of a float)."""
    ids = {id(r): i for i, r in enumerate(res.rows)}
    return {
        "rows": repr([[r[k] for k in COLUMNS] for r in res.rows]),
        "csv": res.to_csv_text(),
        "events": [(e.kind, e.step, e.message, repr(e.state)) for e in res.events],
        # an event's row is the very row of the table where the Python loop's is
        "event_rows": [ids.get(id(e.state)) for e in res.events],
        "diagnostics": repr(res.diagnostics),
        "status": res.status,
        "events_dict": res.events_dict(),
        "failure": reproducer_dict(res) if res.failure is not None else None,
    }


def _assert_same(a: sf.Result, b: sf.Result):
    sa, sb = _signature(a), _signature(b)
    for key in sa:
        assert sa[key] == sb[key], key


@pytest.mark.parametrize("name", list(CASES))
def test_compiled_equals_python_loop(name):
    p = CASES[name]
    assert drv._compiled_supported(p, MaterialPoint(p.material, p.settings.rule, "fast"))
    a = run_programme(p, _compiled=True)
    b = run_programme(p, _compiled=False)
    _assert_same(a, b)
    assert "nan" not in a.to_csv_text().lower()


def test_csv_bytes_equal(tmp_path):
    p = CASES["cq_instability_no_stop"]
    run_programme(p).to_csv(tmp_path / "a.csv")
    run_programme(p, _compiled=False).to_csv(tmp_path / "b.csv")
    assert (tmp_path / "a.csv").read_bytes() == (tmp_path / "b.csv").read_bytes()


def test_every_path_of_the_history_is_exercised():
    """The cases reach every event and operation the compiled history records."""
    seen = set()
    for p in CASES.values():
        mp = MaterialPoint(p.material, p.settings.rule, "fast")
        st = mp.initial_state(p.initial.stress_tensor, p.initial.e, p.initial.fe)
        h = bf.run_history(p, mp.rule, mp.constants, st)
        for op in h.ops:
            if op[bf.X_CODE] == bf.OP_EVENT:
                seen.add(("event", int(op[bf.X_EVENT])))
                if op[bf.X_EVENT] == bf.EV_LIMIT_FAIL:
                    seen.add(("limit reason", int(op[bf.X_DETAIL])))
            else:
                seen.add(("op", int(op[bf.X_CODE])))
    events = {("event", ev) for ev in range(9)}
    ops = {("op", op) for op in (bf.OP_ROW, bf.OP_POP, bf.OP_END)}
    from suffusion.kernels import FEEDBACK, LIMIT, TENSION

    assert events | ops <= seen, sorted(events | ops - seen)
    # tension ends a stress-driven step only; a limit of the planes any step
    assert ("limit reason", TENSION) in seen
    assert {("limit reason", LIMIT), ("limit reason", FEEDBACK)} & seen


def test_every_target_is_reached():
    """Each supported kind reaches a target on each of its variables in some case."""
    hit = set()
    for p in CASES.values():
        for ev in run_programme(p).events:
            if ev.kind == "target":
                hit.add((p.steps[ev.step - 1].kind, ev.message.split(" = ")[0]))
    want = {(kind, key) for kind, keys in bf.SUPPORTED_UNTIL.items() for key in keys}
    assert want <= hit, sorted(want - hit)


@pytest.mark.parametrize("name", list(ERRORS))
def test_programme_errors_are_the_same(name):
    p = ERRORS[name]
    caught = []
    for compiled in (True, False):
        with pytest.raises(sf.ProgrammeError) as info:
            run_programme(p, _compiled=compiled)
        caught.append(info.value)
    a, b = caught
    assert str(a) == str(b)
    assert a.field == b.field
    pa, pb = getattr(a, "partial_result", None), getattr(b, "partial_result", None)
    assert (pa is None) == (pb is None)
    if pa is not None:
        _assert_same(pa, pb)
        assert pa.status == "running"


def test_a_non_finite_row_is_a_numerical_failure_on_both_paths(monkeypatch):
    """Rows past eps_a = 1 % get a NaN utilisation (the same rows on both paths): the run
    ends at the first one, as a numerical failure, with the same partial result."""
    real = drv.row_from_values

    def poisoned(*args, **kw):
        row = real(*args, **kw)
        if row["eps_a"] > 0.01:
            row["utilisation"] = float("nan")
        return row

    monkeypatch.setattr(drv, "row_from_values", poisoned)
    for name in ("dr_eps_a", "cq_instability_no_stop", "dr_q"):
        p = CASES[name]
        a = run_programme(p, _compiled=True)
        b = run_programme(p, _compiled=False)
        _assert_same(a, b)
        if name != "dr_q":
            assert a.status == "failed" and a.events[-1].kind == "numerical_failure"
            assert a.diagnostics[-1]["outcome"] == "failed"
        assert "nan" not in a.to_csv_text().lower()


def test_the_compiled_path_is_the_default_for_supported_programmes(monkeypatch):
    calls = []
    real = bf.run_history

    def counted(*args):
        calls.append(1)
        return real(*args)

    monkeypatch.setattr(bf, "run_history", counted)
    run_programme(CASES["dr_q"])
    assert calls == [1]
    run_programme(CASES["dr_q"], _compiled=False)
    assert calls == [1]


@pytest.mark.parametrize(
    "steps, settings",
    [
        ([{"kind": "undrained_triaxial", "until": {"eps_a": 0.01}}], {}),
        ([{"kind": "oedometer", "until": {"eps_a": 0.005}}], {}),
        ([{"kind": DR, "until": {"eps_a": 0.01}}], {"backend": "reference"}),
    ],
)
def test_unsupported_programmes_run_in_the_python_loop(monkeypatch, steps, settings):
    def boom(*args):
        raise AssertionError("the compiled path was used")

    p = _prog(steps, **settings)
    mp = MaterialPoint(p.material, p.settings.rule, p.settings.backend)
    assert not drv._compiled_supported(p, mp)
    monkeypatch.setattr(bf, "run_history", boom)
    r = run_programme(p)
    assert r.status == "completed" and len(r) > 1
    with pytest.raises(ValueError, match="_compiled=True"):
        run_programme(p, _compiled=True)


def test_material_point_argument_gives_rule_and_constants():
    p = CASES["dr_eps_a"]
    rot = sf.get_rule("bazant-oh-21").rotated(rotation_matrix([1.0, 2.0, 0.5], 0.7))
    other = p.material.replace(phi_mu_deg=p.material.phi_mu_deg + 2.0)
    default = run_programme(p).to_csv_text()
    for mp in (
        MaterialPoint(p.material, rot, "fast"),
        MaterialPoint(other, "bazant-oh-21", "fast"),
    ):
        a = run_programme(p, mp=mp)
        b = run_programme(p, mp=mp, _compiled=False)
        _assert_same(a, b)
        assert a.to_csv_text() != default


def test_progress_at_the_start_and_end_of_each_step():
    p = CASES["cq_instability"]
    seen = []
    run_programme(p, progress=seen.append)
    assert seen == sorted(seen) and seen[0] == 0.0 and seen[-1] == 1.0
    assert {1 / 3, 2 / 3} <= set(seen)


def test_deterministic():
    p = CASES["cq_instability_no_stop"]
    a, b = run_programme(p), run_programme(p)
    _assert_same(a, b)


def test_a_disagreeing_history_falls_back_to_the_python_loop(monkeypatch):
    """Never expected; if the history disagreed with the Python set-up of a step, the
    default reruns in Python (with a warning), _compiled=True raises."""
    real = bf.run_history

    def corrupt(*args):
        h = real(*args)
        h.outcome[0] = bf.O_INVALID
        return h

    monkeypatch.setattr(bf, "run_history", corrupt)
    p = CASES["dr_q"]
    with pytest.warns(RuntimeWarning, match="rerun in Python"):
        a = run_programme(p)
    _assert_same(a, run_programme(p, _compiled=False))
    with pytest.raises(drv._Mismatch):
        run_programme(p, _compiled=True)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        monkeypatch.undo()
        run_programme(p)
