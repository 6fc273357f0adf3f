"""Calibration: fit material parameters to measured triaxial tests by bounded least squares.

Data format
-----------
One CSV file per test. The first line that is not a ``#`` comment is the header; columns carry
their unit in the name (compression positive, effective stresses):

=========== ======== ==================================================================
column      required meaning
=========== ======== ==================================================================
``eps_a``   yes      axial strain (fraction); strictly increasing (compression)
``q_kPa``   yes      deviator stress q = sigma_a - sigma_r, kPa
``eps_v``   no       volumetric strain (fraction, > 0 contraction); drained tests
``u_kPa``   no       rise of pore pressure since the start of shearing, kPa; undrained tests
``p_kPa``   no       mean effective stress, kPa (fitted only with a weight ``p`` > 0)
=========== ======== ==================================================================

Stresses may also be given in ``_MPa`` or ``_Pa`` and strains in percent (``eps_a_pct``); they
are converted. Other columns (``e``, ``sigma_a_kPa``, ...) are ignored. A stress column without
a unit (``q``, ``p``, ``u``, ``sigma_r``, ...) is an error, as are NaN, fewer than 5 points and
a strain column that is not strictly increasing.

Per-test metadata (``kind``: ``drained_triaxial`` or ``undrained_triaxial``; ``sigma_r_kPa`` or
``p0_kPa``: the isotropic effective stress at the start of shearing, kPa; ``e0``: the void ratio
then) comes from, in order (the sources are merged; a value given twice must agree):

1. ``#`` comment lines at the top of the CSV: ``# kind = drained_triaxial``,
   ``# sigma_r_kPa = 100``, ``# e0 = 0.55``;
2. a sidecar JSON ``<file>.json`` (``test.csv.json`` or ``test.json``) with those keys;
3. a ``README.json`` in the same folder with ``{"tests": {"<file name>": {...}}}`` (the layout of
   the shipped DEM data, ``data/dem/README.json``).

A drained test is simulated with the radial stress held at sigma_r (``drained_triaxial``); an
undrained one at zero volume change with u = (q - q0)/3 - (p' - p'0) (constant total radial
stress). Both start from the isotropic state p' = sigma_r (= p0) at e = e0.

Fit
---
`calibrate` minimises the sum of squared residuals of every test and measured quantity. The
residuals of one curve are (model - data) / scale * weight / sqrt(n), with scale = the test's
max |q| for q, max(max |eps_v|, 1e-3) for eps_v, max(max |u|, 1 kPa) for u and max p' for p',
and n the number of points of that test: every curve counts equally, whatever its length.
The free parameters are mapped onto [0, 1] inside their bounds (logarithmically for the
stiffness-like ones), fitted from several starting points (the preset values and a seeded
Latin hypercube), and the best fit is kept. Standard errors come from the Jacobian at the
optimum: cov = s² (JᵀJ)⁻¹ with s² = SSR / (N - P). They measure how well the data determine a
parameter *if the model were exact and the misfit independent noise*; for a model error
(systematic misfit) they are optimistic.

Command line::

    suffusion calibrate DATA... --fit phi_mu_deg,m,e_ref --preset NAME --out DIR
        [--fix name=value,...] [--bounds name=lo:hi,...] [--weights q=1,eps_v=1,u=1]
        [--starts N] [--seed S] [--backend reference|fast]

writes ``DIR/material.toml`` (a ``[material]`` table for ``suffusion run``), ``report.csv``,
``parameters.csv``, ``correlation.csv``, ``fit_<test>.png`` and ``summary.json``. Exit code 0
on success, 2 for bad input, 1 for a failure.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import difflib
import json
import math
import sys
import time
import warnings as _warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import InputError, SuffusionError
from .material import Material, get_preset

__all__ = [
    "CalibrationError",
    "CalibrationResult",
    "DEFAULT_BOUNDS",
    "FITTABLE",
    "TriaxialTest",
    "calibrate",
    "load_test",
    "load_tests",
    "main",
    "simulate_test",
]

KINDS = ("drained_triaxial", "undrained_triaxial")

#: default bounds (lo, hi) of the fittable parameters, user units
DEFAULT_BOUNDS: dict[str, tuple[float, float]] = {
    "phi_mu_deg": (10.0, 45.0),
    "phi_0_deg": (10.0, 45.0),
    "m": (0.0, 6.0),
    "e_ref": (0.3, 1.5),
    "lambda_csl": (0.005, 0.3),
    "p_ref_kPa": (1.0, 1000.0),
    "kp0_kn0_ratio": (0.05, 20.0),
    "k_n0_N_per_mm": (1e3, 1e6),
    "kt_kn_ratio": (0.05, 1.0),
    "n_exp": (0.0, 0.9),
    "xi_ref": (0.5, 50.0),
    "e_xi": (0.2, 1.5),
    "G_g_GPa": (1.0, 100.0),
    "l_mm": (0.01, 10.0),
}
#: the parameters `calibrate` can fit
FITTABLE = tuple(DEFAULT_BOUNDS)
#: fitted on a log scale (they act through ratios)
LOG_SCALED = frozenset({"kp0_kn0_ratio", "k_n0_N_per_mm", "xi_ref", "G_g_GPa", "l_mm", "p_ref_kPa"})

QUANTITIES = ("q", "eps_v", "u", "p")
COLUMN_OF = {"q": "q_kPa", "eps_v": "eps_v", "u": "u_kPa", "p": "p_kPa"}
DEFAULT_WEIGHTS = {"q": 1.0, "eps_v": 1.0, "u": 1.0, "p": 0.0}
EPS_V_FLOOR = 1e-3
U_FLOOR_KPA = 1.0

_STRESS_NAMES = ("q", "p", "u", "sigma_a", "sigma_r", "sigma_1", "sigma_3", "p0", "sigma3")
_STRAIN_NAMES = ("eps_a", "eps_v", "eps_r", "eps_d")
_STRESS_UNITS = {"kPa": 1.0, "MPa": 1e3, "Pa": 1e-3}
_STRAIN_UNITS = {"": 1.0, "pct": 1e-2, "percent": 1e-2}
_META_KEYS = ("kind", "sigma_r_kPa", "p0_kPa", "e0", "name")


class CalibrationError(InputError):
    """Bad calibration input: data file, metadata, parameter names, bounds or weights."""


# ---------------------------------------------------------------------------------------------
# Data


@dataclass
class TriaxialTest:
    """One measured test: metadata and the measured columns (user units, numpy arrays)."""

    name: str
    kind: str
    e0: float
    p0_kPa: float
    eps_a: np.ndarray
    q_kPa: np.ndarray
    eps_v: np.ndarray | None = None
    u_kPa: np.ndarray | None = None
    p_kPa: np.ndarray | None = None
    source: str = ""
    ignored_columns: tuple[str, ...] = ()

    def __post_init__(self):
        where = self.source or self.name
        if self.kind not in KINDS:
            close = difflib.get_close_matches(str(self.kind), KINDS, n=1, cutoff=0.4)
            raise CalibrationError(
                f"{where}: kind",
                self.kind,
                "must be 'drained_triaxial' or 'undrained_triaxial'",
                f"did you mean {close[0]!r}?" if close else None,
            )
        for key in ("e0", "p0_kPa"):
            v = getattr(self, key)
            if not isinstance(v, int | float) or isinstance(v, bool) or not math.isfinite(v):
                raise CalibrationError(f"{where}: {key}", v, "must be a finite number")
            if v <= 0:
                raise CalibrationError(f"{where}: {key}", v, "must be > 0")
            setattr(self, key, float(v))
        self.eps_a = np.asarray(self.eps_a, dtype=float)
        self.q_kPa = np.asarray(self.q_kPa, dtype=float)
        n = len(self.eps_a)
        for col in ("eps_v", "u_kPa", "p_kPa"):
            if getattr(self, col) is not None:
                setattr(self, col, np.asarray(getattr(self, col), dtype=float))
        for col in ("eps_a", "q_kPa", "eps_v", "u_kPa", "p_kPa"):
            a = getattr(self, col)
            if a is None:
                continue
            if a.ndim != 1 or len(a) != n:
                raise CalibrationError(f"{where}: {col}", len(a), f"must have {n} values")
            bad = np.flatnonzero(~np.isfinite(a))
            if bad.size:
                raise CalibrationError(
                    f"{where}: {col}",
                    "NaN",
                    f"must be finite numbers (first bad value at data row {bad[0] + 1})",
                )
        if n < 5:
            raise CalibrationError(f"{where}: points", n, "at least 5 data points are needed")
        d = np.diff(self.eps_a)
        if np.any(d <= 0):
            i = int(np.flatnonzero(d <= 0)[0])
            raise CalibrationError(
                f"{where}: eps_a",
                f"{self.eps_a[i]:g} then {self.eps_a[i + 1]:g} (data rows {i + 1}, {i + 2})",
                "must be strictly increasing (monotonic compression loading)",
                "split cyclic or unloading tests into monotonic branches, and remove repeats",
            )
        if self.eps_a[0] < 0:
            raise CalibrationError(f"{where}: eps_a", self.eps_a[0], "must start at >= 0")

    @property
    def n(self) -> int:
        return len(self.eps_a)

    def measured(self) -> dict[str, np.ndarray]:
        """The measured quantities present, keyed by "q", "eps_v", "u", "p"."""
        out = {}
        for qn in QUANTITIES:
            a = getattr(self, COLUMN_OF[qn])
            if a is not None:
                out[qn] = a
        return out


def _parse_value(text: str):
    t = text.strip().strip('"').strip("'")
    try:
        return float(t)
    except ValueError:
        return t


def _column_factor(name: str, where: str) -> tuple[str, float] | None:
    """Canonical column name and unit factor, None for an ignored column; raise if no unit."""
    low = name.strip()
    for base in _STRESS_NAMES:
        if low == base or low.lower() == base:
            raise CalibrationError(
                f"{where}: column {name!r}",
                name,
                "a stress column needs its unit in the name",
                f"expected '{base}_kPa' (or _MPa, _Pa)",
            )
        for unit, f in _STRESS_UNITS.items():
            if low == f"{base}_{unit}":
                return f"{base}_kPa", f
    for base in _STRAIN_NAMES:
        for unit, f in _STRAIN_UNITS.items():
            if low == (f"{base}_{unit}" if unit else base):
                return base, f
    return None


def _metadata_from_json(path: Path, where: str) -> dict:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as exc:
        raise CalibrationError(
            f"{where}: metadata", str(path), f"unreadable JSON ({exc})"
        ) from None


def _merge_meta(meta: dict, new: Mapping, origin: str, where: str) -> None:
    for k, v in new.items():
        if k not in _META_KEYS:
            continue
        if k in meta and meta[k][0] != v:
            raise CalibrationError(
                f"{where}: {k}",
                v,
                f"conflicts with {k} = {meta[k][0]!r} from {meta[k][1]}",
            )
        meta.setdefault(k, (v, origin))


def load_test(path: str | Path, name: str | None = None) -> TriaxialTest:
    """Read one test: a CSV with units in the header and metadata (see the module docstring).

    Raises
    ------
    CalibrationError
        Missing file, header, units, columns or metadata; NaN; too few points; eps_a not
        strictly increasing.
    """
    path = Path(path)
    where = str(path)
    if not path.is_file():
        raise CalibrationError("data", where, "must be an existing CSV file")
    try:
        lines = path.read_text(encoding="utf-8-sig").splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise CalibrationError("data", where, f"unreadable ({exc})") from None
    meta: dict[str, tuple] = {}
    body = []
    comments = {}
    for line in lines:
        s = line.strip()
        if not s:
            continue
        if s.startswith("#"):
            txt = s.lstrip("#").strip()
            for sep in ("=", ":"):
                if sep in txt:
                    k, v = txt.split(sep, 1)
                    if k.strip() in _META_KEYS:
                        comments[k.strip()] = _parse_value(v)
                    break
            continue
        body.append(line)
    _merge_meta(meta, comments, "the CSV comments", where)
    for side in (Path(str(path) + ".json"), path.with_suffix(".json")):
        if side.is_file() and side != path:
            _merge_meta(meta, _metadata_from_json(side, where), side.name, where)
    readme = path.parent / "README.json"
    if readme.is_file():
        d = _metadata_from_json(readme, where)
        tests = d.get("tests", {}) if isinstance(d, dict) else {}
        if isinstance(tests, dict) and isinstance(tests.get(path.name), dict):
            _merge_meta(meta, tests[path.name], "README.json", where)
    if not body:
        raise CalibrationError(f"{where}: header", None, "the file has no header and no data")
    header = [h.strip() for h in next(csv.reader([body[0]]))]
    if all(_is_number(h) for h in header):
        raise CalibrationError(
            f"{where}: header",
            body[0][:60],
            "the first line that is not a # comment must name the columns",
            "e.g. eps_a,q_kPa,eps_v",
        )
    cols: dict[str, tuple[int, float]] = {}
    ignored = []
    for i, h in enumerate(header):
        got = _column_factor(h, where)
        if got is None:
            ignored.append(h)
            continue
        canon, f = got
        if canon in cols:
            raise CalibrationError(f"{where}: column {h!r}", h, f"duplicates column {canon}")
        cols[canon] = (i, f)
    for req in ("eps_a", "q_kPa"):
        if req not in cols:
            raise CalibrationError(
                f"{where}: columns",
                ",".join(header),
                f"a column {req!r} is required (units in the names: eps_a, q_kPa, "
                "optional eps_v, u_kPa, p_kPa)",
            )
    rows = list(csv.reader(body[1:]))
    data = {c: [] for c in cols}
    for r_i, row in enumerate(rows, start=1):
        if not any(x.strip() for x in row):
            continue
        if len(row) < len(header):
            raise CalibrationError(
                f"{where}: data row {r_i}", ",".join(row), f"must have {len(header)} values"
            )
        for c, (i, f) in cols.items():
            t = row[i].strip()
            try:
                v = float(t) if t else math.nan
            except ValueError:
                raise CalibrationError(
                    f"{where}: data row {r_i}, column {header[i]}", t, "must be a number"
                ) from None
            data[c].append(v * f)
    missing = [k for k in ("kind", "e0") if k not in meta]
    if "sigma_r_kPa" not in meta and "p0_kPa" not in meta:
        missing.append("sigma_r_kPa (or p0_kPa)")
    if missing:
        raise CalibrationError(
            f"{where}: metadata",
            None,
            "missing " + ", ".join(missing),
            "add lines '# kind = drained_triaxial', '# sigma_r_kPa = 100', '# e0 = 0.55' at the "
            "top of the CSV, or a sidecar <file>.json with those keys",
        )
    p0 = meta["p0_kPa"][0] if "p0_kPa" in meta else meta["sigma_r_kPa"][0]
    if "p0_kPa" in meta and "sigma_r_kPa" in meta and meta["p0_kPa"][0] != meta["sigma_r_kPa"][0]:
        raise CalibrationError(
            f"{where}: p0_kPa",
            meta["p0_kPa"][0],
            f"must equal sigma_r_kPa = {meta['sigma_r_kPa'][0]} (isotropic start) or be omitted",
        )
    arr = {c: np.array(v, dtype=float) for c, v in data.items()}
    tname = name or (meta["name"][0] if "name" in meta else path.stem)
    return TriaxialTest(
        name=str(tname),
        kind=meta["kind"][0],
        e0=meta["e0"][0],
        p0_kPa=p0,
        eps_a=arr["eps_a"],
        q_kPa=arr["q_kPa"],
        eps_v=arr.get("eps_v"),
        u_kPa=arr.get("u_kPa"),
        p_kPa=arr.get("p_kPa"),
        source=where,
        ignored_columns=tuple(ignored),
    )


def _is_number(s: str) -> bool:
    try:
        float(s)
    except ValueError:
        return False
    return True


def load_tests(paths: Sequence[str | Path]) -> list[TriaxialTest]:
    """`load_test` for each path (a folder stands for its ``*.csv`` files); unique names."""
    out = []
    for p in paths:
        p = Path(p)
        files = sorted(p.glob("*.csv")) if p.is_dir() else [p]
        if p.is_dir() and not files:
            raise CalibrationError("data", str(p), "a folder given as data must hold *.csv files")
        out.extend(load_test(f) for f in files)
    if not out:
        raise CalibrationError("data", list(paths), "at least one test file")
    seen: dict[str, int] = {}
    for t in out:
        if t.name in seen:
            seen[t.name] += 1
            t.name = f"{t.name}_{seen[t.name]}"
        else:
            seen[t.name] = 1
    return out


# ---------------------------------------------------------------------------------------------
# Simulation


@dataclass
class SimSettings:
    """Numerics of the simulations of a calibration."""

    backend: str = "reference"
    stol: float = 1e-3
    increment: float = 0.005
    #: finer output increment up to `fine_until` (the small-strain part of the curve)
    fine_increment: float = 0.001
    fine_until: float = 0.01
    rule: str | None = None


@dataclass
class Simulation:
    """Model curves of one test at the data points, and how far the run got."""

    eps_a: np.ndarray
    values: dict[str, np.ndarray]
    reached_eps_a: float
    status: str
    message: str = ""


def _programme_dict(test: TriaxialTest, material: Material, sim: SimSettings) -> dict:
    # end on a whole number of output increments at or beyond the last data point (a tiny
    # last increment is avoided)
    x_last = float(test.eps_a[-1])
    settings = {"stol": sim.stol, "backend": sim.backend}
    if sim.rule:
        settings["rule"] = sim.rule
    steps = []
    if sim.fine_until > 0 and x_last > sim.fine_until * 1.5:
        n_inc = math.ceil((x_last - sim.fine_until) / sim.increment - 1e-6)
        eps_end = sim.fine_until + max(n_inc, 1) * sim.increment
        steps.append(
            {"kind": test.kind, "until": {"eps_a": sim.fine_until}, "increment": sim.fine_increment}
        )
        steps.append({"kind": test.kind, "until": {"eps_a": eps_end}, "increment": sim.increment})
    else:
        inc = min(sim.fine_increment, x_last / 10)
        eps_end = inc * max(math.ceil(x_last / inc - 1e-6), 1)
        steps.append({"kind": test.kind, "until": {"eps_a": eps_end}, "increment": inc})
    mat = material.to_dict()
    if test.e0 > mat["e_max"]:
        mat["e_max"] = test.e0  # e_max only bounds the initial void ratio accepted
    return {
        "material": mat,
        "initial": {"p_kPa": test.p0_kPa, "e": test.e0},
        "settings": settings,
        "steps": steps,
    }


def simulate_test(test: TriaxialTest, material: Material, sim: SimSettings | None = None):
    """Simulate `test` with `material`; the model's q, eps_v, u, p' at the data's eps_a.

    If the run stops before the last data point (plastic limit, numerical failure), the last
    simulated values are held beyond it and ``reached_eps_a`` says where it stopped.
    """
    from .driver import run_programme
    from .programme import Programme

    sim = sim or SimSettings()
    prog = Programme.from_dict(_programme_dict(test, material, sim))
    status, message = "completed", ""
    try:
        r = run_programme(prog)
        status = r.status
        if r.events and r.events[-1].kind != "target":
            message = r.events[-1].message
        ea, q, ev, p = r["eps_a"], r["q_kPa"], r["eps_v"], r["p_kPa"]
    except SuffusionError as exc:
        status, message = "failed", str(exc)
        ea, q, ev, p = (np.zeros(1),) * 4
    except FloatingPointError as exc:
        status, message = "failed", str(exc)
        ea, q, ev, p = (np.zeros(1),) * 4
    if len(ea) == 0:
        ea, q, ev, p = (np.zeros(1),) * 4
    # keep a strictly increasing eps_a (event rows may repeat a strain)
    keep = np.concatenate([[True], np.diff(ea) > 1e-14])
    ea, q, ev, p = ea[keep], q[keep], ev[keep], p[keep]
    if test.kind == "undrained_triaxial":
        u = (q - q[0]) / 3.0 - (p - p[0])
    else:
        u = np.zeros_like(q)
    x = test.eps_a
    vals = {
        "q": np.interp(x, ea, q),
        "eps_v": np.interp(x, ea, ev),
        "u": np.interp(x, ea, u),
        "p": np.interp(x, ea, p),
    }
    if status == "failed" and len(ea) == 1:
        vals["p"] = np.full_like(x, test.p0_kPa)
    return Simulation(x, vals, float(ea[-1]), status, message)


# ---------------------------------------------------------------------------------------------
# Parameters


def _suggest_param(name: str) -> str:
    fields = [f.name for f in dataclasses.fields(Material)]
    close = difflib.get_close_matches(name, list(FITTABLE) + fields, n=1, cutoff=0.4)
    aliases = {"lambda": "lambda_csl", "phi_mu": "phi_mu_deg", "phi": "phi_mu_deg",
               "kn0": "k_n0_N_per_mm", "k_n0": "k_n0_N_per_mm", "kp0": "kp0_kn0_ratio",
               "xi": "xi_ref", "phi_0": "phi_0_deg", "n": "n_exp"}  # fmt: skip
    if name in aliases:
        return f"did you mean {aliases[name]!r}?"
    return f"did you mean {close[0]!r}?" if close else "fittable: " + ", ".join(FITTABLE)


def _check_fit_names(fit: Sequence[str]) -> list[str]:
    if isinstance(fit, str):
        fit = [s for s in fit.split(",") if s.strip()]
    names = [s.strip() for s in fit]
    if not names:
        raise CalibrationError("fit", list(fit), "at least one parameter to fit")
    for n in names:
        if n not in FITTABLE:
            material_fields = [f.name for f in dataclasses.fields(Material)]
            allowed = (
                "is a material constant that cannot be fitted; fittable: " + ", ".join(FITTABLE)
                if n in material_fields
                else "unknown parameter; fittable: " + ", ".join(FITTABLE)
            )
            raise CalibrationError("fit", n, allowed, _suggest_param(n))
    if len(set(names)) != len(names):
        raise CalibrationError("fit", names, "each parameter once")
    return names


def _check_bounds(names, bounds, base: Material) -> dict[str, tuple[float, float]]:
    out = {}
    bounds = dict(bounds or {})
    for k in bounds:
        if k not in names:
            raise CalibrationError(
                f"bounds.{k}", bounds[k], "bounds only for fitted parameters: " + ", ".join(names)
            )
    for n in names:
        lo, hi = bounds.get(n, DEFAULT_BOUNDS[n])
        try:
            lo, hi = float(lo), float(hi)
        except (TypeError, ValueError):
            raise CalibrationError(f"bounds.{n}", (lo, hi), "two numbers lo < hi") from None
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise CalibrationError(f"bounds.{n}", (lo, hi), "two finite numbers with lo < hi")
        if n in LOG_SCALED and lo <= 0:
            raise CalibrationError(f"bounds.{n}", (lo, hi), "lo > 0 (fitted on a log scale)")
        # the material's own range: try both ends
        for v in (lo, hi):
            try:
                base.replace(**{n: v})
            except InputError as exc:
                raise CalibrationError(
                    f"bounds.{n}", (lo, hi), f"inside the parameter's range ({exc})"
                ) from None
        out[n] = (lo, hi)
    return out


class _Mapping:
    """Parameters <-> z in [0, 1]^P (log scale for LOG_SCALED)."""

    def __init__(self, names, bounds):
        self.names = list(names)
        self.lo = np.array([bounds[n][0] for n in names])
        self.hi = np.array([bounds[n][1] for n in names])
        self.log = np.array([n in LOG_SCALED for n in names])

    def to_z(self, v):
        v = np.asarray(v, float)
        with np.errstate(all="ignore"):
            z = np.where(
                self.log,
                (np.log(np.maximum(v, 1e-300)) - np.log(self.lo))
                / (np.log(self.hi) - np.log(self.lo)),
                (v - self.lo) / (self.hi - self.lo),
            )
        return np.clip(z, 0.0, 1.0)

    def to_v(self, z):
        z = np.asarray(z, float)
        with np.errstate(all="ignore"):
            return np.where(
                self.log,
                np.exp(np.log(self.lo) + z * (np.log(self.hi) - np.log(self.lo))),
                self.lo + z * (self.hi - self.lo),
            )

    def dv_dz(self, z):
        v = self.to_v(z)
        with np.errstate(all="ignore"):
            return np.where(self.log, v * (np.log(self.hi) - np.log(self.lo)), self.hi - self.lo)


# ---------------------------------------------------------------------------------------------
# Result


@dataclass
class CalibrationResult:
    """Outcome of `calibrate`.

    material : the fitted `Material` (fixed parameters from the preset and `fixed`).
    names, values : fitted parameters and their values (user units).
    std_errors : standard errors (nan when JᵀJ is singular); bounds: (lo, hi) per name.
    correlation : P x P correlation matrix of the estimates.
    residual_norm : sqrt of the sum of squared (normalised, weighted) residuals.
    rms : residual_norm / sqrt(number of residuals).
    per_test : per test name: residual norm and its parts per quantity.
    curves : per test name: eps_a and data/fit arrays per quantity.
    warnings : identifiability and fit warnings (plain sentences).
    starts : per start: initial and final values, cost, nfev.
    """

    material: Material
    names: list[str]
    values: np.ndarray
    std_errors: np.ndarray
    correlation: np.ndarray
    bounds: dict[str, tuple[float, float]]
    residual_norm: float
    rms: float
    n_residuals: int
    per_test: dict[str, dict[str, float]]
    curves: dict[str, dict[str, np.ndarray]]
    warnings: list[str]
    starts: list[dict]
    nfev: int
    runtime_s: float
    condition_number: float
    tests: list[TriaxialTest] = field(repr=False, default_factory=list)

    @property
    def parameters(self) -> dict[str, float]:
        return dict(zip(self.names, map(float, self.values), strict=True))

    @property
    def standard_errors(self) -> dict[str, float]:
        return dict(zip(self.names, map(float, self.std_errors), strict=True))

    def to_toml(self) -> str:
        """The fitted material as a ``[material]`` TOML table (read by ``suffusion run``)."""
        return self.material.to_toml()

    def summary(self) -> str:
        lines = [f"residual norm {self.residual_norm:.5g} (rms {self.rms:.4g}, "
                 f"{self.n_residuals} residuals, {self.nfev} evaluations, "
                 f"{self.runtime_s:.1f} s)"]  # fmt: skip
        for n, v, s in zip(self.names, self.values, self.std_errors, strict=True):
            rel = f" ({100 * s / abs(v):.1f} %)" if np.isfinite(s) and v != 0 else ""
            lines.append(f"  {n} = {v:.6g} ± {s:.3g}{rel}")
        for t, d in self.per_test.items():
            parts = ", ".join(f"{k} {v:.4g}" for k, v in d.items() if k != "norm")
            lines.append(f"  test {t}: residual norm {d['norm']:.4g} ({parts})")
        return "\n".join(lines)

    def to_dict(self) -> dict:
        return {
            "parameters": self.parameters,
            "std_errors": {k: (v if math.isfinite(v) else None) for k, v in
                           self.standard_errors.items()},
            "bounds": {k: list(v) for k, v in self.bounds.items()},
            "correlation": [[float(x) for x in row] for row in self.correlation],
            "residual_norm": self.residual_norm,
            "rms": self.rms,
            "n_residuals": self.n_residuals,
            "per_test": self.per_test,
            "warnings": self.warnings,
            "starts": self.starts,
            "nfev": self.nfev,
            "runtime_s": self.runtime_s,
            "condition_number": self.condition_number,
        }  # fmt: skip

    def write(self, out_dir: str | Path, plots: bool = True) -> list[Path]:
        """Write material.toml, parameters.csv, correlation.csv, report.csv, summary.json and
        (if `plots`) fit_<test>.png into `out_dir`; returns the paths."""
        from .result import atomic_write_text

        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        paths = []
        p = out / "material.toml"
        atomic_write_text(p, self.to_toml())
        paths.append(p)
        rows = ["name,value,std_error,lower,upper"]
        for n, v, s in zip(self.names, self.values, self.std_errors, strict=True):
            lo, hi = self.bounds[n]
            rows.append(f"{n},{v:.10g},{s:.6g},{lo:.10g},{hi:.10g}")
        p = out / "parameters.csv"
        atomic_write_text(p, "\n".join(rows) + "\n")
        paths.append(p)
        rows = ["name," + ",".join(self.names)]
        for n, row in zip(self.names, self.correlation, strict=True):
            rows.append(n + "," + ",".join(f"{x:.6g}" for x in row))
        p = out / "correlation.csv"
        atomic_write_text(p, "\n".join(rows) + "\n")
        paths.append(p)
        rows = ["test,eps_a,quantity,data,fit,residual"]
        for t, c in self.curves.items():
            for qn in QUANTITIES:
                if f"{qn}_data" not in c:
                    continue
                for x, d, f, r in zip(
                    c["eps_a"], c[f"{qn}_data"], c[f"{qn}_fit"], c[f"{qn}_res"], strict=True
                ):
                    rows.append(f"{t},{x:.8g},{COLUMN_OF[qn]},{d:.8g},{f:.8g},{r:.6g}")
        p = out / "report.csv"
        atomic_write_text(p, "\n".join(rows) + "\n")
        paths.append(p)
        p = out / "summary.json"
        atomic_write_text(p, json.dumps(self.to_dict(), indent=1) + "\n")
        paths.append(p)
        if plots:
            paths.extend(self.plot(out))
        return paths

    def plot(self, out_dir: str | Path) -> list[Path]:
        """fit_<test>.png per test: q–eps_a and eps_v–eps_a (drained) or u–eps_a (undrained)."""
        import matplotlib

        matplotlib.use("Agg", force=False)
        import matplotlib.pyplot as plt

        paths = []
        for t, c in self.curves.items():
            second = "eps_v" if "eps_v_data" in c else "u" if "u_data" in c else None
            ncol = 2 if second else 1
            fig, axes = plt.subplots(1, ncol, figsize=(5.2 * ncol, 4.0), squeeze=False)
            x = c["eps_a"] * 100
            ax = axes[0, 0]
            ax.plot(x, c["q_data"], ".", ms=3, color="0.4", label="data")
            ax.plot(x, c["q_fit"], "-", color="C0", lw=1.6, label="fit")
            ax.set_xlabel("axial strain ε_a (%)")
            ax.set_ylabel("deviator stress q (kPa)")
            ax.legend(frameon=False)
            ax.set_title(t)
            if second:
                ax = axes[0, 1]
                scale = 100 if second == "eps_v" else 1
                ax.plot(x, c[f"{second}_data"] * scale, ".", ms=3, color="0.4", label="data")
                ax.plot(x, c[f"{second}_fit"] * scale, "-", color="C1", lw=1.6, label="fit")
                ax.set_xlabel("axial strain ε_a (%)")
                ax.set_ylabel(
                    "volumetric strain ε_v (%, + contraction)"
                    if second == "eps_v"
                    else "pore-pressure rise u (kPa)"
                )
                ax.legend(frameon=False)
            fig.tight_layout()
            p = Path(out_dir) / f"fit_{_safe(t)}.png"
            fig.savefig(p, dpi=120)
            plt.close(fig)
            paths.append(p)
        return paths


def _safe(name: str) -> str:
    return "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in name)


# ---------------------------------------------------------------------------------------------
# Fit


def _scales(test: TriaxialTest) -> dict[str, float]:
    m = test.measured()
    s = {"q": max(float(np.max(np.abs(test.q_kPa))), 1e-9)}
    if "eps_v" in m:
        s["eps_v"] = max(float(np.max(np.abs(m["eps_v"]))), EPS_V_FLOOR)
    if "u" in m:
        s["u"] = max(float(np.max(np.abs(m["u"]))), U_FLOOR_KPA)
    if "p" in m:
        s["p"] = max(float(np.max(np.abs(m["p"]))), 1e-9)
    return s


def _check_weights(weights) -> dict[str, float]:
    w = dict(DEFAULT_WEIGHTS)
    for k, v in dict(weights or {}).items():
        if k not in QUANTITIES:
            close = difflib.get_close_matches(str(k), QUANTITIES, n=1)
            raise CalibrationError(
                f"weights.{k}",
                v,
                "a weight of q, eps_v, u or p",
                f"did you mean {close[0]!r}?" if close else None,
            )
        try:
            x = float(v)
        except (TypeError, ValueError):
            raise CalibrationError(f"weights.{k}", v, "a number >= 0") from None
        if not math.isfinite(x) or x < 0:
            raise CalibrationError(f"weights.{k}", v, "a number >= 0")
        w[k] = x
    if w["q"] == 0 and w["eps_v"] == 0 and w["u"] == 0 and w["p"] == 0:
        raise CalibrationError("weights", w, "at least one weight > 0")
    return w


class _Problem:
    def __init__(self, tests, names, mapping, base, tie_phi0, weights, sim):
        self.tests = tests
        self.names = names
        self.map = mapping
        self.base = base
        self.tie_phi0 = tie_phi0
        self.w = weights
        self.sim = sim
        self.scales = [_scales(t) for t in tests]
        self.nfev = 0
        self.blocks = []  # (test index, quantity) in the residual order
        for i, t in enumerate(tests):
            for qn in t.measured():
                if self.w[qn] > 0:
                    self.blocks.append((i, qn))
        self.n_res = sum(tests[i].n for i, _ in self.blocks)

    def material(self, v) -> Material:
        kw = dict(zip(self.names, map(float, v), strict=True))
        if self.tie_phi0 and "phi_mu_deg" in kw:
            kw["phi_0_deg"] = kw["phi_mu_deg"]
        return self.base.replace(**kw)

    def simulate(self, v, sim=None):
        mat = self.material(v)
        return [simulate_test(t, mat, sim or self.sim) for t in self.tests]

    def residuals_from(self, sims) -> np.ndarray:
        parts = []
        for i, qn in self.blocks:
            t = self.tests[i]
            d = t.measured()[qn]
            parts.append(
                (sims[i].values[qn] - d) / self.scales[i][qn] * self.w[qn] / math.sqrt(t.n)
            )
        return np.concatenate(parts) if parts else np.zeros(0)

    def fun(self, z, sim=None):
        self.nfev += 1
        return self.residuals_from(self.simulate(self.map.to_v(z), sim))


def _start_points(mapping: _Mapping, z0: np.ndarray, starts: int, seed: int) -> np.ndarray:
    pts = [np.clip(z0, 0.02, 0.98)]
    if starts > 1:
        from scipy.stats import qmc

        lhs = qmc.LatinHypercube(d=len(z0), seed=seed).random(starts - 1)
        pts.extend(0.05 + 0.9 * lhs)
    return np.array(pts)


def _fd_jacobian(prob: _Problem, z: np.ndarray, h: float, sim) -> tuple[np.ndarray, np.ndarray]:
    """Central-difference Jacobian in z (one-sided at the bounds) and the residuals at z."""
    r0 = prob.fun(z, sim)
    J = np.empty((len(r0), len(z)))
    for j in range(len(z)):
        zp, zm = z.copy(), z.copy()
        hp = min(h, 1.0 - z[j])
        hm = min(h, z[j])
        zp[j] += hp
        zm[j] -= hm
        if hp > 0 and hm > 0:
            J[:, j] = (prob.fun(zp, sim) - prob.fun(zm, sim)) / (hp + hm)
        elif hp > 0:
            J[:, j] = (prob.fun(zp, sim) - r0) / hp
        else:
            J[:, j] = (r0 - prob.fun(zm, sim)) / hm
    return J, r0


def calibrate(
    tests: Sequence[TriaxialTest | str | Path],
    fit: Sequence[str] | str,
    preset: str | Material = "hicher2013_table1",
    fixed: Mapping[str, float] | None = None,
    weights: Mapping[str, float] | None = None,
    bounds: Mapping[str, tuple[float, float]] | None = None,
    starts: int = 4,
    backend: str = "reference",
    progress: Callable[[dict], None] | None = None,
    *,
    seed: int = 0,
    stol: float = 1e-3,
    increment: float = 0.005,
    final_stol: float | None = 1e-4,
    diff_step: float = 0.01,
    max_nfev: int | None = None,
    tie_phi0: bool = True,
    rule: str | None = None,
    fine_until: float = 0.01,
    fine_increment: float = 0.001,
) -> CalibrationResult:
    """Fit the parameters `fit` of a material to measured triaxial tests.

    Parameters
    ----------
    tests : `TriaxialTest` objects or CSV paths (see the module docstring for the format).
    fit : parameter names (`FITTABLE`), a list or a comma-separated string.
    preset : preset name or `Material` giving every parameter not fitted.
    fixed : parameter values overriding the preset (not fitted).
    weights : weights of the residuals of q, eps_v, u (default 1 each) and p (default 0).
    bounds : ``{name: (lo, hi)}`` overriding `DEFAULT_BOUNDS`.
    starts : number of starting points: the preset's values plus ``starts - 1`` from a Latin
        hypercube seeded with `seed` (deterministic).
    backend : "reference" or "fast".
    progress : called with a dict (``stage``, ``start``, ``starts``, ``nfev``, ``cost``,
        ``best_cost``, ``values``) after each start and during the final evaluation.
    stol, increment : substep tolerance and output increment of eps_a during the fit (the
        model is interpolated linearly at the data points).
    fine_until, fine_increment : the output increment is `fine_increment` up to eps_a =
        `fine_until` (the stiff small-strain part of the curves); 0 to switch off.
    final_stol : tighter tolerance for the final residuals and the Jacobian of the standard
        errors (None: use `stol`).
    diff_step : finite-difference step in the normalised parameter (fraction of the bounds).
    max_nfev : cap on iterations per start, as SciPy's ``max_nfev`` (function evaluations
        without those of the finite-difference Jacobian; default 25).
    tie_phi0 : set phi_0_deg = phi_mu_deg when phi_mu_deg is fitted and phi_0_deg neither
        fitted nor fixed (the paper's choice).

    Raises
    ------
    CalibrationError
        Bad data, parameter names, bounds, weights or settings.
    """
    from scipy.optimize import least_squares

    t_start = time.perf_counter()
    tests = [t if isinstance(t, TriaxialTest) else load_test(t) for t in tests]
    if not tests:
        raise CalibrationError("tests", [], "at least one test")
    names = _check_fit_names(fit)
    if isinstance(preset, Material):
        base = preset
    else:
        try:
            base = get_preset(preset)
        except InputError as exc:
            raise CalibrationError("preset", preset, exc.allowed, exc.hint) from None
    fixed = dict(fixed or {})
    for k in fixed:
        if k in names:
            raise CalibrationError(f"fixed.{k}", fixed[k], "not also in the fitted parameters")
    try:
        base = base.replace(**fixed) if fixed else base
    except InputError as exc:
        raise CalibrationError(exc.field, exc.value, exc.allowed, exc.hint) from None
    tie = tie_phi0 and "phi_mu_deg" in names and "phi_0_deg" not in names
    tie = tie and "phi_0_deg" not in fixed
    bnds = _check_bounds(names, bounds, base)
    w = _check_weights(weights)
    if not isinstance(starts, int) or isinstance(starts, bool) or starts < 1:
        raise CalibrationError("starts", starts, "an integer >= 1")
    if backend not in ("reference", "fast"):
        raise CalibrationError("backend", backend, "'reference' or 'fast'")
    for k, v in (("stol", stol), ("increment", increment), ("diff_step", diff_step)):
        if not (isinstance(v, int | float) and 0 < v < 1):
            raise CalibrationError(k, v, "a number in (0, 1)")
    sim = SimSettings(
        backend=backend,
        stol=stol,
        increment=increment,
        fine_increment=fine_increment,
        fine_until=fine_until,
        rule=rule,
    )
    mapping = _Mapping(names, bnds)
    prob = _Problem(tests, names, mapping, base, tie, w, sim)
    if prob.n_res <= len(names):
        raise CalibrationError(
            "fit", names, f"fewer parameters than residuals ({prob.n_res} residuals)"
        )
    nfev_cap = max_nfev or 25
    z0 = mapping.to_z([getattr(base, n) for n in names])
    pts = _start_points(mapping, z0, starts, seed)

    def report(d):
        if progress is not None:
            progress(d)

    best = None
    start_log = []
    for k, zs in enumerate(pts):
        n0 = prob.nfev
        with np.errstate(all="ignore"):
            sol = least_squares(
                prob.fun,
                zs,
                bounds=(np.zeros(len(names)), np.ones(len(names))),
                method="trf",
                x_scale=1.0,
                diff_step=diff_step,
                max_nfev=nfev_cap,
                xtol=1e-6,
                ftol=1e-8,
                gtol=1e-8,
            )
        entry = {
            "start": k,
            "initial": dict(zip(names, map(float, mapping.to_v(zs)), strict=True)),
            "final": dict(zip(names, map(float, mapping.to_v(sol.x)), strict=True)),
            "cost": float(2 * sol.cost),
            "nfev": prob.nfev - n0,
            "status": int(sol.status),
        }
        start_log.append(entry)
        if best is None or sol.cost < best.cost:
            best = sol
        report(
            {
                "stage": "start",
                "start": k + 1,
                "starts": len(pts),
                "nfev": prob.nfev,
                "cost": entry["cost"],
                "best_cost": float(2 * best.cost),
                "values": entry["final"],
            }
        )
    zb = best.x
    fin = dataclasses.replace(sim, stol=final_stol) if final_stol else sim
    report({"stage": "final", "start": len(pts), "starts": len(pts), "nfev": prob.nfev,
            "cost": float(2 * best.cost), "best_cost": float(2 * best.cost),
            "values": dict(zip(names, map(float, mapping.to_v(zb)), strict=True))})  # fmt: skip
    J, r = _fd_jacobian(prob, zb, diff_step, fin)
    values = mapping.to_v(zb)
    ssr = float(r @ r)
    N, P = len(r), len(names)
    s2 = ssr / max(N - P, 1)
    JTJ = J.T @ J
    warn: list[str] = []
    D = mapping.dv_dz(zb)
    diag = np.sqrt(np.diag(JTJ))
    with np.errstate(all="ignore"):
        Js = JTJ / np.outer(diag, diag)
    ok = np.all(diag > 0) and np.all(np.isfinite(Js))
    cond = float(np.linalg.cond(Js)) if ok else math.inf
    if ok and cond < 1e12:
        cov_z = s2 * np.linalg.inv(JTJ)
        cov = cov_z * np.outer(D, D)
        se = np.sqrt(np.maximum(np.diag(cov), 0.0))
        with np.errstate(all="ignore"):
            corr = cov / np.outer(se, se)
        corr = np.where(np.isfinite(corr), corr, 0.0)
    else:
        se = np.full(P, math.nan)
        corr = np.full((P, P), math.nan)
    if not ok:
        dead = [n for n, dj in zip(names, diag, strict=True) if not dj > 0]
        warn.append(
            "The residuals do not change with " + ", ".join(dead) + " at the fitted point "
            "(zero Jacobian column): the data carry no information on it (or it sits where the "
            "model does not depend on it); fix it instead of fitting it."
        )
    elif cond > 1e8:
        lam, vec = np.linalg.eigh(Js)
        v = vec[:, 0]
        combo = " + ".join(f"{c:.2f}·{n}" for c, n in zip(v, names, strict=True) if abs(c) > 0.2)
        warn.append(
            f"JᵀJ is near-singular (condition number {cond:.2g} after scaling): the data "
            f"determine only some combinations of the parameters; the least-determined direction "
            f"is {combo} (normalised parameters). Fix one of these parameters."
        )
    for n, v, s in zip(names, values, se, strict=True):
        if np.isfinite(s) and v != 0 and s / abs(v) > 0.5:
            warn.append(
                f"{n} = {v:.4g} ± {s:.3g}: relative standard error {100 * s / abs(v):.0f} % > "
                "50 %; it is poorly determined by these data."
            )
    for i in range(P):
        for j in range(i + 1, P):
            if np.isfinite(corr[i, j]) and abs(corr[i, j]) > 0.95:
                warn.append(
                    f"{names[i]} and {names[j]} are correlated ({corr[i, j]:+.3f}): the data "
                    "determine a combination of the two rather than each; fix one of them."
                )
    p0s = sorted({round(t.p0_kPa, 6) for t in tests})
    if len(p0s) < 2:
        for n in ("lambda_csl", "p_ref_kPa"):
            if n in names:
                warn.append(
                    f"{n} is not identifiable from tests at a single confining stress "
                    f"(all start at p' = {p0s[0]:g} kPa): the critical states they reach lie at "
                    "about one mean stress, so they fix only one point of the critical state "
                    "line e_c = e_ref - lambda ln(p'/p_ref) and the slope trades off against "
                    "e_ref. Fix it (e.g. from tests at other confining stresses) or add such "
                    "tests."
                )
    for n, zj in zip(names, zb, strict=True):
        if zj <= 1e-4 or zj >= 1 - 1e-4:
            lo, hi = bnds[n]
            side = "lower" if zj <= 1e-4 else "upper"
            warn.append(
                f"{n} ended at its {side} bound ({lo:g}, {hi:g}); the optimum may lie outside "
                "the bounds, and its standard error is not meaningful."
            )
    mat = prob.material(values)
    sims = prob.simulate(values, fin)
    curves: dict[str, dict[str, np.ndarray]] = {}
    per_test: dict[str, dict[str, float]] = {}
    for i, (t, s) in enumerate(zip(tests, sims, strict=True)):
        if s.reached_eps_a < t.eps_a[-1] * 0.999:
            warn.append(
                f"The simulation of test {t.name} stopped at eps_a = {s.reached_eps_a:.4g} "
                f"({s.status}: {s.message or 'see the driver events'}) before the last data "
                f"point at {t.eps_a[-1]:.4g}; the model values are held constant beyond it."
            )
        c = {"eps_a": t.eps_a}
        d = {}
        tot = 0.0
        for qn, data in t.measured().items():
            c[f"{qn}_data"] = data
            c[f"{qn}_fit"] = s.values[qn]
            res = (s.values[qn] - data) / prob.scales[i][qn] * w[qn] / math.sqrt(t.n)
            c[f"{qn}_res"] = res
            if w[qn] > 0:
                d[qn] = float(np.sqrt(res @ res))
                tot += float(res @ res)
        d["norm"] = math.sqrt(tot)
        curves[t.name] = c
        per_test[t.name] = d
    rnorm = math.sqrt(sum(d["norm"] ** 2 for d in per_test.values()))
    for msg in warn:
        _warnings.warn(msg, CalibrationWarning, stacklevel=2)
    # the fitted set is a new parameter set: say so in its name, citation and notes
    fitted = ", ".join(f"{n} = {v:.6g}" for n, v in zip(names, values, strict=True))
    mat = mat.replace(
        name=f"calibrated_{mat.name}",
        citation=f"Fitted by suffusion calibrate to {', '.join(t.name for t in tests)}; "
        f"the other constants from {mat.name}: {mat.citation}",
        notes=f"Fitted: {fitted} (residual norm {rnorm:.4g}). {mat.notes}",
    )
    return CalibrationResult(
        material=mat,
        names=names,
        values=values,
        std_errors=se,
        correlation=corr,
        bounds=bnds,
        residual_norm=rnorm,
        rms=rnorm / math.sqrt(max(N, 1)),
        n_residuals=N,
        per_test=per_test,
        curves=curves,
        warnings=warn,
        starts=start_log,
        nfev=prob.nfev,
        runtime_s=time.perf_counter() - t_start,
        condition_number=cond,
        tests=list(tests),
    )


class CalibrationWarning(UserWarning):
    """An identifiability or fit-quality warning of `calibrate`."""


# ---------------------------------------------------------------------------------------------
# Command line


def _pairs(text: str, what: str) -> dict[str, str]:
    out = {}
    for item in (s.strip() for s in text.split(",")):
        if not item:
            continue
        if "=" not in item:
            raise CalibrationError(what, item, "name=value pairs separated by commas")
        k, v = item.split("=", 1)
        out[k.strip()] = v.strip()
    return out


def _num(what: str, v: str) -> float:
    try:
        return float(v)
    except ValueError:
        raise CalibrationError(what, v, "a number") from None


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="suffusion calibrate",
        description="Fit material parameters to triaxial tests (CSV with units in the header "
        "and kind, sigma_r_kPa or p0_kPa, e0 as '# key = value' lines or a sidecar JSON).",
    )
    p.add_argument("data", nargs="+", help="test CSV files (or folders of them)")
    p.add_argument("--fit", required=True, help="comma-separated parameters, e.g. phi_mu_deg,m")
    p.add_argument("--preset", default="hicher2013_table1", help="preset for the others")
    p.add_argument("--fix", default="", help="name=value,... overriding the preset")
    p.add_argument("--bounds", default="", help="name=lo:hi,... overriding the defaults")
    p.add_argument("--weights", default="", help="q=1,eps_v=1,u=1[,p=0]")
    p.add_argument("--starts", type=int, default=4, help="number of starting points (4)")
    p.add_argument("--seed", type=int, default=0, help="seed of the starting points (0)")
    p.add_argument("--backend", default="reference", choices=("reference", "fast"))
    p.add_argument("--stol", type=float, default=1e-3, help="substep tolerance of the fit")
    p.add_argument("--final-stol", type=float, default=1e-4, help="for the standard errors")
    p.add_argument("--increment", type=float, default=0.005, help="output increment of eps_a")
    p.add_argument("--max-nfev", type=int, default=None, help="evaluations per start")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """``suffusion calibrate``: exit 0 on success, 2 for bad input, 1 for a failure."""
    parser = _parser()
    try:
        args = parser.parse_args(list(argv) if argv is not None else None)
    except SystemExit as exc:
        return int(exc.code or 0)
    try:
        fixed = {k: _num(f"--fix {k}", v) for k, v in _pairs(args.fix, "--fix").items()}
        bounds = {}
        for k, v in _pairs(args.bounds, "--bounds").items():
            if ":" not in v:
                raise CalibrationError(f"--bounds {k}", v, "lo:hi")
            lo, hi = v.split(":", 1)
            bounds[k] = (_num(f"--bounds {k}", lo), _num(f"--bounds {k}", hi))
        weights = {
            k: _num(f"--weights {k}", v) for k, v in _pairs(args.weights, "--weights").items()
        }
        tests = load_tests(args.data)

        def progress(d):
            if args.quiet:
                return
            vals = ", ".join(f"{k}={v:.4g}" for k, v in d["values"].items())
            if d["stage"] == "start":
                print(
                    f"start {d['start']}/{d['starts']}: cost {d['cost']:.5g} "
                    f"(best {d['best_cost']:.5g}, {d['nfev']} evaluations) {vals}",
                    file=sys.stderr,
                    flush=True,
                )
            else:
                print(f"final evaluation at {vals}", file=sys.stderr, flush=True)

        with _warnings.catch_warnings():
            _warnings.simplefilter("ignore", CalibrationWarning)
            res = calibrate(
                tests,
                args.fit,
                preset=args.preset,
                fixed=fixed,
                weights=weights,
                bounds=bounds,
                starts=args.starts,
                backend=args.backend,
                progress=progress,
                seed=args.seed,
                stol=args.stol,
                final_stol=args.final_stol,
                increment=args.increment,
                max_nfev=args.max_nfev,
            )
        res.write(args.out, plots=not args.no_plots)
    except InputError as exc:
        print(f"suffusion calibrate: error: {exc}", file=sys.stderr)
        return 2
    except Exception as exc:  # noqa: BLE001 - report any failure as exit 1
        print(f"suffusion calibrate: failed: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 1
    print(res.summary())
    for msg in res.warnings:
        print(f"warning: {msg}")
    print(f"wrote {Path(args.out) / 'material.toml'} and the report files")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
