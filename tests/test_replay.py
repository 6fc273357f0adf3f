"""A numerical failure writes its partial result and a reproducer that `replay` re-runs."""

import json

from suffusion import cli, replay

BAD = """
[material]
preset = "hicher2013_table1"
[initial]
p_kPa = 300
e = 0.3
[settings]
newton_max_iter = 1    # too few iterations: the strain-driven increments cannot converge
h_min = 0.001
[[steps]]
kind = "drained_triaxial"
until = { eps_a = 0.05 }
"""


def test_numerical_failure_writes_reproducer_and_replay_reruns_it(tmp_path, capsys):
    prog = tmp_path / "bad.toml"
    prog.write_text(BAD)
    out = tmp_path / "out"
    assert cli.main(["run", str(prog), "--out", str(out), "--no-plots", "--quiet"]) == 1
    ev = json.loads((out / "events.json").read_text())
    assert ev["status"] == "failed"
    assert ev["events"][-1]["kind"] == "numerical_failure"
    assert (out / "result.csv").read_text().count("\n") >= 2  # header + initial row at least
    rep = out / "reproducer.json"
    d = json.loads(rep.read_text())
    assert d["format"] == replay.FORMAT and d["reason"] == "newton"
    assert cli.main(["replay", str(rep)]) == 1  # fails the same way
    d["settings"]["newton_max_iter"] = 30
    fixed = tmp_path / "fixed.json"
    fixed.write_text(json.dumps(d))
    assert cli.main(["replay", str(fixed)]) == 0
    assert cli.main(["replay", str(tmp_path / "missing.json")]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
