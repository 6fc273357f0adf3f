"""The catalogue of bad inputs: each through the CLI (exit 2, one line naming the field, no
traceback, nothing written) and through the API (a specific exception type)."""

import tomllib

import pytest

import suffusion as sf
from suffusion.cli import main

HEAD = """
[material]
preset = "hicher2013_table1"
{material}
[initial]
p_kPa = 300
e = 0.3
{initial}
[settings]
{settings}
"""
ISO = '\n[[steps]]\nkind = "isotropic"\nuntil = { p_kPa = 400 }\n'
TRI = '\n[[steps]]\nkind = "drained_triaxial"\nuntil = { q_kPa = 100 }\n'


def prog(steps=ISO, material="", initial="", settings=""):
    return HEAD.format(material=material, initial=initial, settings=settings) + steps


def mixed(rows):
    body = "\n".join(f"[[steps.constraints]]\n{r}" for r in rows)
    return '\n[[steps]]\nkind = "mixed"\nuntil = { time = 1 }\n' + body + "\n"


GOOD_ROWS = [
    "dsigma_11_kPa = 1\nvalue = 0",
    "dsigma_22_kPa = 1\nvalue = 0",
    "deps_33 = 1\nvalue = 0.01",
    "dsigma_23_kPa = 1\nvalue = 0",
    "dsigma_13_kPa = 1\nvalue = 0",
    "dsigma_12_kPa = 1\nvalue = 0",
]

# name: (programme text, API exception, text the one-line message must contain)
CASES = {
    "e0_zero": (prog().replace("e = 0.3", "e = 0"), sf.ProgrammeError, "initial.e"),
    "e0_negative": (prog().replace("e = 0.3", "e = -0.2"), sf.ProgrammeError, "initial.e"),
    "e0_above_e_max": (prog().replace("e = 0.3", "e = 0.65"), sf.ProgrammeError, "e_max"),
    "e0_string": (prog().replace("e = 0.3", 'e = "dense"'), sf.ProgrammeError, "initial.e"),
    "fe0_one": (prog(initial="fe = 1.0"), sf.ProgrammeError, "initial.fe"),
    "fe_target_one": (
        prog('\n[[steps]]\nkind = "erosion"\nuntil = { fe = 1.0 }\n'),
        sf.ProgrammeError,
        "until.fe",
    ),
    "fe_target_below_current": (
        prog('\n[[steps]]\nkind = "erosion"\nuntil = { fe = 0.02 }\n', initial="fe = 0.05"),
        sf.ProgrammeError,
        "until.fe",
    ),
    "phi_mu_zero": (prog(material="phi_mu_deg = 0"), sf.MaterialError, "phi_mu_deg"),
    "phi_mu_90": (prog(material="phi_mu_deg = 90"), sf.MaterialError, "phi_mu_deg"),
    "phi_mu_negative": (prog(material="phi_mu_deg = -5"), sf.MaterialError, "phi_mu_deg"),
    "lambda_zero": (prog(material="lambda_csl = 0"), sf.MaterialError, "lambda_csl"),
    "lambda_negative": (prog(material="lambda_csl = -0.05"), sf.MaterialError, "lambda_csl"),
    "m_negative": (prog(material="m = -0.5"), sf.MaterialError, "m = -0.5"),
    "nan_material": (prog(material="e_ref = nan"), sf.MaterialError, "e_ref"),
    "inf_initial": (prog().replace("p_kPa = 300", "p_kPa = inf"), sf.ProgrammeError, "p_kPa"),
    "nan_target": (
        '\n[[steps]]\nkind = "drained_triaxial"\nuntil = { q_kPa = nan }\n',
        sf.ProgrammeError,
        "until.q_kPa",
    ),
    "inf_setting": (prog(settings="stol = inf"), sf.SettingsError, "settings.stol"),
    "p_zero": (prog().replace("p_kPa = 300", "p_kPa = 0"), sf.ProgrammeError, "p_kPa"),
    "p_target_negative": (
        prog('\n[[steps]]\nkind = "isotropic"\nuntil = { p_kPa = -10 }\n'),
        sf.ProgrammeError,
        "until.p_kPa",
    ),
    "sigma_r_negative": (
        prog().replace("p_kPa = 300", "sigma_a_kPa = 300\nsigma_r_kPa = -5"),
        sf.ProgrammeError,
        "sigma_r_kPa",
    ),
    "tension_mid_run": (
        prog(TRI + '\n[[steps]]\nkind = "constant_q"\nuntil = { p_kPa = 20 }\n'),
        sf.ProgrammeError,
        "tension",
    ),
    "unknown_preset": (
        prog().replace("hicher2013_table1", "hicher2013_tabel1"),
        sf.MaterialError,
        "hicher2013_table1",
    ),
    "unknown_step_kind": (
        '\n[[steps]]\nkind = "erosoin"\nuntil = { fe = 0.1 }\n',
        sf.ProgrammeError,
        "erosion",
    ),
    "misspelt_until_key": (
        prog('\n[[steps]]\nkind = "drained_triaxial"\nuntil = { q_kpa = 100 }\n'),
        sf.ProgrammeError,
        "q_kPa",
    ),
    "misspelt_step_key": (
        prog('\n[[steps]]\nkind = "erosion"\nuntil = { fe = 0.1 }\nincrment = 0.01\n'),
        sf.ProgrammeError,
        "increment",
    ),
    "misspelt_material_field": (prog(material="phi_mu = 28"), sf.MaterialError, "phi_mu_deg"),
    "misspelt_initial_key": (prog(initial="ee = 0.3"), sf.ProgrammeError, "initial.ee"),
    "missing_until": (prog('\n[[steps]]\nkind = "erosion"\n'), sf.ProgrammeError, "until"),
    "missing_initial_e": (prog().replace("e = 0.3", ""), sf.ProgrammeError, "initial.e"),
    "no_steps": (prog(""), sf.ProgrammeError, "steps"),
    "unknown_event": (
        prog('\n[[steps]]\nkind = "erosion"\nuntil = { event = "collapse" }\n'),
        sf.ProgrammeError,
        "event",
    ),
    "unknown_direction": (
        prog(TRI.replace("until", 'direction = "sideways"\nuntil')),
        sf.ProgrammeError,
        "direction",
    ),
    "negative_increment": (
        prog(TRI.replace("until", "increment = -0.001\nuntil")),
        sf.ProgrammeError,
        "increment",
    ),
    "mixed_singular": (
        prog(mixed(GOOD_ROWS[:1] * 2 + GOOD_ROWS[2:])),
        sf.ProgrammeError,
        "singular",
    ),
    "mixed_five_rows": (prog(mixed(GOOD_ROWS[:5])), sf.ProgrammeError, "6 rows"),
    "mixed_unknown_component": (
        prog(mixed(["dsigma_44_kPa = 1\nvalue = 0"] + GOOD_ROWS[1:])),
        sf.ProgrammeError,
        "dsigma_44_kPa",
    ),
    "stol_above_one": (prog(settings="stol = 2.0"), sf.SettingsError, "settings.stol"),
    "unknown_backend": (prog(settings='backend = "gpu"'), sf.SettingsError, "settings.backend"),
    "bool_as_number": (prog(settings="d_eps = true"), sf.SettingsError, "settings.d_eps"),
    "unknown_rule": (prog(settings='rule = "bazant-oh-73"'), sf.RuleError, "bazant-oh-37"),
    "rule_not_unit_vectors": (None, sf.RuleError, "normal"),
    "rule_weights_not_one": (None, sf.RuleError, "weights"),
}

RULE_HEADER = "nx,ny,nz,w_hemisphere_normalized\n"


def _rule_file(tmp_path, case):
    """A 37-direction rule file spoiled one way or the other."""
    rule = sf.get_rule("bazant-oh-37")
    n, w = rule.normals.copy(), rule.weights.copy()
    if case == "rule_not_unit_vectors":
        n[3] *= 1.1
    else:
        w[0] += 0.05
    path = tmp_path / "rule.csv"
    rows = [",".join(f"{x:.12f}" for x in (*n[i], w[i])) for i in range(len(w))]
    path.write_text(RULE_HEADER + "\n".join(rows) + "\n")
    return path


def _text(case, tmp_path):
    text = CASES[case][0]
    if text is None:
        text = prog(settings=f'rule = "{_rule_file(tmp_path, case)}"')
    elif text.startswith("\n[[steps]]"):
        text = prog(text)
    return text


def test_catalogue_is_large():
    assert len(CASES) >= 30


@pytest.mark.parametrize("case", sorted(CASES))
def test_api_raises_specific_error(case, tmp_path):
    text = _text(case, tmp_path)
    exc = CASES[case][1]
    with pytest.raises(exc) as info:
        sf.run(sf.Programme.from_dict(tomllib.loads(text)))
    assert CASES[case][2] in str(info.value)
    assert "\n" not in str(info.value)


@pytest.mark.parametrize("case", sorted(CASES))
def test_cli_exits_2_with_one_line(case, tmp_path, capsys):
    path = tmp_path / "prog.toml"
    path.write_text(_text(case, tmp_path))
    out = tmp_path / "out"
    rc = main(["run", str(path), "--out", str(out), "--no-plots", "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2, err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    assert CASES[case][2] in lines[0]
    assert "Traceback" not in err
    if case != "tension_mid_run":  # a mid-run error keeps the rows computed before it
        assert not (out / "result.csv").exists()
