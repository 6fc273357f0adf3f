"""A dike scenario: input tables, the time loop and its result.

Stages, in this order (docs/dike.md states the assumptions):

1. K0 procedure for the level foundation under hydrostatic pore pressure (water table at the
   ground surface): sigma'_v = sum of buoyant weights above, sigma'_h = K0 sigma'_v with the
   K0 of each law's own oedometric path (:func:`suffusion.dike.laws.oedometric_k0`).
2. Construction: the dike's weight switched on in ``construction.steps`` increments (the
   body is meshed from the start, at zero stress).
3. Normal water level: the upstream head raised to ``water.normal_level_m`` with the steady
   seepage it drives. Displacements are reported from the end of this stage (set to zero).
4. Years of suffusion at normal water level (``erosion.years``, 0 for the intact case): at
   each step the flow gives the flux and gradient at the sand points, the kinetics
   (:mod:`suffusion.dike.erosion`) the rise of f_e, Kozeny-Carman the new k, the new flow
   the pore pressures; the mechanics follows at constant water levels (staggered scheme).
5. The flood: the upstream level raised linearly from the normal level to
   ``flood.peak_level_m`` over ``flood.rise_days`` in ``flood.steps`` steps, then held for
   ``flood.hold_days`` in ``flood.hold_steps`` steps. The erosion is stopped during the
   flood unless ``flood.erosion = true`` (days against the years of the kinetics: the same
   flood meets each foundation as it is when the flood begins).

After every step: the second-order work map, the area fraction where it is <= 0, and the
smallest eigenvalue of the symmetric part of the tangent stiffness. The event
``diffuse_failure`` is raised (and the run stops, its history kept) when that eigenvalue is
<= 0 or when no equilibrium is found above the cut-back floor. Every step also gives the
closed-form uplift factor of safety of the cover on the landside ground
(:mod:`suffusion.dike.uplift`, on the seepage's heads): its first step <= 1 is the event
``cover_uplift``, reported, not a stop.
"""

from __future__ import annotations

import dataclasses
import math
import time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InputError, check_range
from ..kinetics import ErosionLaw, law_from_dict, porosity
from . import erosion as _erosion
from .geometry import REGIONS, Geometry, build_mesh
from .laws import make_law, oedometric_k0, state_stress, void_ratio
from .mechanics import Mechanics, NewtonSettings, StepInfo
from .seepage import GAMMA_W_KN_M3, Seepage, kozeny_carman
from .stability import Stability, negative_fraction, second_order_work
from .uplift import landside_uplift

__all__ = ["ScenarioError", "Scenario", "DikeResult", "load_scenario", "run_scenario"]

DAY_S = 86400.0
YEAR_S = 365.25 * DAY_S
PHASES = ("construction", "normal", "erosion", "flood")


class ScenarioError(InputError):
    """A dike scenario entry that is not allowed."""


@dataclass(frozen=True)
class Scenario:
    """A validated scenario (the TOML file's tables)."""

    geometry: Geometry
    materials: dict
    water: dict
    erosion: dict
    flood: dict
    construction: dict
    settings: dict
    output: dict
    raw: dict = field(repr=False, default_factory=dict)

    @classmethod
    def from_dict(cls, d: dict) -> Scenario:
        known = {
            "geometry",
            "materials",
            "water",
            "erosion",
            "flood",
            "construction",
            "settings",
            "output",
            "title",
        }
        for k in d:
            if k not in known:
                raise ScenarioError(k, "a table", f"one of {', '.join(sorted(known))}")
        gtab = dict(d.get("geometry", {}))
        gfields = {f.name for f in dataclasses.fields(Geometry)}
        for k in gtab:
            if k not in gfields:
                raise ScenarioError(
                    f"geometry.{k}", gtab[k], f"one of {', '.join(sorted(gfields))}"
                )
        geometry = Geometry(**gtab)
        mats = d.get("materials", {})
        for r in REGIONS:
            if r not in mats:
                raise ScenarioError(f"materials.{r}", None, "a table (law and parameters)")
        for k in mats:
            if k not in REGIONS:
                raise ScenarioError(f"materials.{k}", "a table", f"one of {', '.join(REGIONS)}")
        water = _table(d, "water", {"normal_level_m": 2.0, "tailwater_m": 0.0})
        erosion = _erosion_table(d.get("erosion", {}))
        flood = _table(
            d,
            "flood",
            {
                "peak_level_m": 5.0,
                "rise_days": 2.0,
                "steps": 20,
                "hold_days": 0.0,
                "hold_steps": 0,
                "erosion": False,
            },
        )
        construction = _table(d, "construction", {"steps": 4})
        nfields = {f.name: f.default for f in dataclasses.fields(NewtonSettings)}
        settings = _table(
            d,
            "settings",
            {**nfields, "stability_every": 1, "eigen_check": True, "stationary_rel": 1e-6},
        )
        output = _table(d, "output", {"map_days": [], "fields": True, "plots": True})
        sc = cls(geometry, mats, water, erosion, flood, construction, settings, output, d)
        sc._check()
        return sc

    def _check(self):
        g = self.geometry
        w = self.water
        check_range(
            "water.normal_level_m",
            w["normal_level_m"],
            0.0,
            g.height_m,
            False,
            True,
            unit="m (above the ground, below the crest)",
            exc=ScenarioError,
        )
        check_range(
            "water.tailwater_m",
            w["tailwater_m"],
            0.0,
            w["normal_level_m"],
            False,
            False,
            unit="m",
            exc=ScenarioError,
        )
        check_range(
            "flood.peak_level_m",
            self.flood["peak_level_m"],
            w["normal_level_m"],
            g.height_m,
            False,
            False,
            unit="m (normal level to crest)",
            exc=ScenarioError,
        )
        check_range("flood.rise_days", self.flood["rise_days"], 0.0, None, exc=ScenarioError)
        check_range("flood.hold_days", self.flood["hold_days"], 0.0, None, False, exc=ScenarioError)
        check_range("erosion.years", self.erosion["years"], 0.0, None, False, exc=ScenarioError)
        sand = self.materials["sand"]
        check_range(
            "materials.sand.fines_content",
            sand.get("fines_content", 0.25),
            0.0,
            1.0,
            False,
            True,
            exc=ScenarioError,
        )
        check_range(
            "materials.sand.grain_density_kg_m3",
            sand.get("grain_density_kg_m3", 2650.0),
            1000.0,
            10000.0,
            unit="kg/m^3",
            exc=ScenarioError,
        )
        for tab, key, lo in (
            (self.erosion, "steps", 1),
            (self.erosion, "substeps", 1),
            (self.flood, "steps", 1),
            (self.flood, "hold_steps", 0),
            (self.construction, "steps", 1),
            (self.settings, "max_iterations", 1),
            (self.settings, "stability_every", 1),
        ):
            v = tab[key]
            if isinstance(v, bool) or not isinstance(v, int) or v < lo:
                raise ScenarioError(key, v, f"an integer >= {lo}")
        for r in REGIONS:
            spec = self.materials[r]
            gk = "gamma_kN_m3" if r == "dike" else "gamma_sat_kN_m3"
            check_range(f"materials.{r}.{gk}", spec.get(gk), 0.0, None, exc=ScenarioError)
            if r != "dike":
                check_range(f"materials.{r}.k_m_s", spec.get("k_m_s"), 0.0, None, exc=ScenarioError)
                check_range(f"materials.{r}.e0", spec.get("e0"), 0.0, None, exc=ScenarioError)
                if spec[gk] <= GAMMA_W_KN_M3:
                    raise ScenarioError(
                        f"materials.{r}.{gk}",
                        spec[gk],
                        f"must exceed the unit weight of water, {GAMMA_W_KN_M3}",
                    )
        check_range(
            "settings.stationary_rel",
            self.settings["stationary_rel"],
            0.0,
            1.0,
            reason="(a step whose largest displacement increment is at most this fraction of "
            "the largest so far is stationary: see docs/dike.md)",
            exc=ScenarioError,
        )
        self.erosion_law()
        NewtonSettings(**self.newton_args())
        if not isinstance(self.output["map_days"], list):
            raise ScenarioError("output.map_days", self.output["map_days"], "a list of days")

    def erosion_law(self) -> ErosionLaw:
        """The law of ``[erosion]`` (the column's names and parameters)."""
        return law_from_dict({k: v for k, v in self.erosion.items() if k not in _EROSION_OWN})

    def sand_soil(self) -> tuple[float, float]:
        """(initial fines content, grain density kg/m^3) of ``[materials.sand]``."""
        s = self.materials["sand"]
        return float(s.get("fines_content", 0.25)), float(s.get("grain_density_kg_m3", 2650.0))

    def newton_args(self) -> dict:
        return {f.name: self.settings[f.name] for f in dataclasses.fields(NewtonSettings)}


#: the keys of ``[erosion]`` that are the dike's (the others are the law's, as in the column)
_EROSION_OWN = {"years": 0.0, "steps": 10, "substeps": 50}


def _erosion_table(tab) -> dict:
    if not isinstance(tab, dict):
        raise ScenarioError("erosion", tab, "a table")
    out = {**_EROSION_OWN, "law": "residual_fines", **tab}
    law_from_dict({k: v for k, v in out.items() if k not in _EROSION_OWN})
    return out


def _table(d: dict, name: str, defaults: dict) -> dict:
    tab = d.get(name, {})
    if not isinstance(tab, dict):
        raise ScenarioError(name, tab, "a table")
    for k in tab:
        if k not in defaults:
            raise ScenarioError(f"{name}.{k}", tab[k], f"one of {', '.join(sorted(defaults))}")
    return {**defaults, **tab}


def set_value(d: dict, dotted: str, value) -> None:
    """Set ``d[a][b][c] = value`` for ``dotted = "a.b.c"`` (the CLI's --set)."""
    keys = dotted.split(".")
    cur = d
    for k in keys[:-1]:
        cur = cur.setdefault(k, {})
        if not isinstance(cur, dict):
            raise ScenarioError(dotted, value, "a key of a table of the scenario")
    cur[keys[-1]] = value


def load_scenario(path, overrides: dict | None = None) -> Scenario:
    """Read a scenario TOML file (``overrides``: dotted keys -> values, applied on top)."""
    p = Path(path)
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ScenarioError(str(p), None, "an existing scenario file (.toml)") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ScenarioError(str(p), str(exc), "a readable UTF-8 TOML file") from None
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(str(p), " ".join(str(exc).split()), "valid TOML") from None
    for k, v in (overrides or {}).items():
        set_value(data, k, v)
    return Scenario.from_dict(data)


@dataclass
class Snapshot:
    """Fields of one step kept for maps and VTU output."""

    step: int
    time_s: float
    label: str
    u: np.ndarray
    fe: np.ndarray
    e: np.ndarray
    d2w: np.ndarray
    head: np.ndarray
    dp: np.ndarray


@dataclass
class DikeResult:
    """History rows, events, per-step diagnostics, kept snapshots and the model objects."""

    rows: list
    events: list
    diagnostics: list
    snapshots: list
    mech: Mechanics
    seep: Seepage
    scenario: Scenario
    status: str = "completed"
    timings: dict = field(default_factory=dict)


def _p_found(mech: Mechanics, flow) -> np.ndarray:
    y = mech.xy_pts[1][mech.foundation_pts].reshape(flow.head_pts.shape)
    return GAMMA_W_KN_M3 * (flow.head_pts - y)


def run_scenario(sc: Scenario, progress=None) -> DikeResult:
    """Run the stages of the module docstring; a structure that fails is a result."""
    t_start = time.perf_counter()
    g = sc.geometry
    dmesh = build_mesh(g)
    laws, gam, e0s = [], [], []
    for r in REGIONS:
        spec = sc.materials[r]
        laws.append(make_law(r, spec))
        gam.append(spec["gamma_kN_m3"] if r == "dike" else spec["gamma_sat_kN_m3"])
        e0s.append(spec.get("e0", 0.5))
    mech = Mechanics(dmesh, laws, gam, NewtonSettings(**sc.newton_args()))
    seep = Seepage.for_dike(mech.mesh, mech.foundation, g)
    law_er = sc.erosion_law()
    fc0, rho_s = sc.sand_soil()
    nq = mech.nq
    found_pts = mech.foundation_pts
    sand = mech.groups[2]
    # sand points among the foundation points (the seepage arrays are foundation-ordered)
    pos_in_found = np.full(mech.npts, -1)
    pos_in_found[found_pts] = np.arange(len(found_pts))
    sand_f = pos_in_found[sand]
    k0_pts = np.zeros(mech.npts)
    for r in (1, 2):
        k0_pts[mech.groups[r]] = sc.materials[REGIONS[r]]["k_m_s"]
    e_init = np.zeros(mech.npts)
    for r in range(3):
        e_init[mech.groups[r]] = e0s[r]
    n0 = porosity(e_init)
    tw = sc.water["tailwater_m"]

    def k_field(fe_pts):
        e = void_ratio(e_init, 0.0, fe_pts, 0.0)  # erosion at no strain, for k only
        k = kozeny_carman(porosity(e), n0, k0_pts)
        return k[found_pts].reshape(-1, nq)

    # 1. K0 procedure
    fe_pts = np.zeros(mech.npts)
    flow = seep.solve(k_field(fe_pts), tw, tw)
    p_hydro = GAMMA_W_KN_M3 * (tw - mech.xy_pts[1][found_pts].reshape(-1, nq))
    k0s = [oedometric_k0(law) for law in laws]
    mech.initial_states_k0(e0s, [0.0] * 3, p_hydro, k0s)
    u = np.zeros(mech.basis.N)
    f_cur = mech.external_load(p_hydro, tw, tw, dike_factor=0.0)
    p_flood0 = None
    # the eigenvalue check and its reference
    stab = None
    eig_on = bool(sc.settings["eigen_check"])
    if eig_on:
        # the reference: the tangent stiffness of the initial (K0) state
        ups0 = mech.integrate(mech.states, np.zeros((mech.npts, 3, 3)), np.zeros(mech.npts))
        Kel = mech.tangent_matrix(mech.gather(ups0, "tangent_kPa", (3, 3, 3, 3)))
        stab = Stability(Kel[mech.free][:, mech.free])
    res = DikeResult([], [], [], [], mech, seep, sc)
    res.timings = {
        "material_s": 0.0,
        "assembly_s": 0.0,
        "solve_s": 0.0,
        "stability_s": 0.0,
        "seepage_s": 0.0,
    }
    u_ref = np.zeros_like(u)
    crest = mech.basis.get_dofs(lambda x: np.abs(x[1] - g.height_m) < 1e-9).all("u^2")
    # the vertical displacement dof of the mesh vertex at the downstream toe (get_dofs with
    # a function selects facets by their midpoints, which would miss a single vertex)
    vtx = int(np.argmin((mech.mesh.p[0] - g.x_toe_downstream) ** 2 + mech.mesh.p[1] ** 2))
    toe = mech.basis.nodal_dofs[1, [vtx]]
    mass0 = rho_s * mech.weights / (1.0 + e_init)

    # the schedule of steps: (phase, time_s, level_up, dike_factor, erosion dt_s)
    sched = []
    ncon = sc.construction["steps"]
    for i in range(ncon):
        sched.append(("construction", 0.0, tw, (i + 1) / ncon, 0.0))
    hn = sc.water["normal_level_m"]
    sched.append(("normal", 0.0, hn, 1.0, 0.0))
    years = float(sc.erosion["years"])
    t = 0.0
    if years > 0:
        ne = sc.erosion["steps"]
        dt = years * YEAR_S / ne
        for _ in range(ne):
            t += dt
            sched.append(("erosion", t, hn, 1.0, dt))
    fl = sc.flood
    nf = fl["steps"]
    dt = fl["rise_days"] * DAY_S / nf
    for i in range(nf):
        t += dt
        sched.append(("flood", t, hn + (fl["peak_level_m"] - hn) * (i + 1) / nf, 1.0, dt))
    if fl["hold_steps"] > 0:
        dt = fl["hold_days"] * DAY_S / fl["hold_steps"]
        for _ in range(fl["hold_steps"]):
            t += dt
            sched.append(("flood", t, fl["peak_level_m"], 1.0, dt))
    map_days = sorted(float(x) for x in sc.output["map_days"])
    p_prev = p_hydro
    sig_flood0 = None
    level_prev, time_prev = tw, 0.0
    neg_onset = False
    gamma_cover = float(sc.materials["cover"]["gamma_sat_kN_m3"])
    # a stationary step (the largest displacement increment at most stationary_rel of the
    # largest of the run so far: erosion that has reached its residual fines, a hold at
    # constant level) carries the last loading step's d2W map and eigenvalue: the state is
    # the same, and the tangent along a round-off increment is not defined (each sliding
    # plane loads or unloads by the sign of the noise)
    du_scale, carried = 0.0, None
    fs_prev = None

    for step, (phase, time_s, level, dike_factor, dt_s) in enumerate(sched, start=1):
        ts = time.perf_counter()
        eps_pts = np.zeros((mech.npts, 3, 3))
        for idx, st in zip(mech.groups, mech.states, strict=True):
            eps_pts[idx] = st.eps
        fe_new = fe_pts.copy()
        if dt_s > 0 and (phase == "erosion" or sc.flood["erosion"]):
            # flux and gradient of the flow at the start of the step, at the sand points
            gr = flow.grad_pts.reshape(2, -1)[:, sand_f]
            kf = k_field(fe_pts).reshape(-1)[sand_f]
            grad = np.sqrt((gr**2).sum(axis=0))
            st = mech.states[2]
            p_eff = np.trace(state_stress(st), axis1=1, axis2=2) / 3.0
            fe_new[sand] = _erosion.advance(
                law_er,
                st.fe,
                st.e,
                kf * grad,
                grad,
                p_eff,
                fc0=fc0,
                rho_s=rho_s,
                dt_s=dt_s,
                substeps=sc.erosion["substeps"],
            )
        flow = seep.solve(k_field(fe_new), level, tw)
        res.timings["seepage_s"] += time.perf_counter() - ts
        p_f = _p_found(mech, flow)
        fs_up, x_up = landside_uplift(seep, flow.head, g, gamma_cover, tw)
        if phase == "flood" and p_flood0 is None:
            p_flood0 = p_prev
            sig_flood0 = mech.stress()
        f_end = mech.external_load(p_f, level, tw, dike_factor=dike_factor)
        sig0 = mech.stress()
        info = StepInfo()
        u_start = u.copy()
        u, info = mech.advance(u, f_cur, f_end, fe_new - fe_pts, info)
        res.timings["material_s"] += info.t_material
        res.timings["assembly_s"] += info.t_assembly
        res.timings["solve_s"] += info.t_solve
        eps1 = np.zeros((mech.npts, 3, 3))
        for idx, st in zip(mech.groups, mech.states, strict=True):
            eps1[idx] = st.eps
        failed_eq = not info.converged
        if failed_eq:
            ups, du = mech.last_failed
            sig1 = mech.gather(ups, "stress_kPa", (3, 3))
            eps1 = eps_pts + mech.strain(du)
            fe_now = fe_pts + (fe_new - fe_pts)  # the target of the failed increment
        else:
            sig1 = mech.stress()
            fe_now = fe_new
            f_cur = f_end
        du_max = float(np.abs(u - u_start).max())
        stationary = (
            not failed_eq
            and carried is not None
            and du_max <= sc.settings["stationary_rel"] * du_scale
        )
        du_scale = max(du_scale, du_max)
        if stationary:
            d2w, frac_all, frac_sand, lam, vec = carried
        else:
            d2w = second_order_work(sig1 - sig0, eps1 - eps_pts)
            frac_all = negative_fraction(d2w, mech.weights)
            frac_sand = negative_fraction(d2w, mech.weights, mech.region_pts == 2)
            lam = float("nan")
            vec = None
            tstab = time.perf_counter()
            if (
                eig_on
                and not failed_eq
                and (step % sc.settings["stability_every"] == 0 or phase == "flood")
            ):
                K = mech.tangent_matrix(mech.gather(mech.last_updates, "tangent_kPa", (3, 3, 3, 3)))
                lam, vec = stab(K[mech.free][:, mech.free])
            res.timings["stability_s"] += time.perf_counter() - tstab
            if not failed_eq:
                carried = (d2w, frac_all, frac_sand, lam, vec)
        if phase == "normal":
            u_ref = u.copy()
        du_rep = u - u_ref
        dp = np.zeros(mech.npts)
        if p_flood0 is not None:
            dp[found_pts] = (p_f - p_flood0).reshape(-1)
        fe_pts = fe_now
        e_now = np.zeros(mech.npts)
        for idx, st in zip(mech.groups, mech.states, strict=True):
            e_now[idx] = st.e
        # where the step's strain concentrated in the d2W <= 0 zone of the sand
        neg = (d2w <= 0.0) & (mech.region_pts == 2)
        row = {
            "step": step,
            "phase": phase,
            "time_s": time_s,
            "time_days": time_s / DAY_S,
            "level_upstream_m": level,
            "crest_settlement_m": float(-du_rep[crest].mean()),
            "toe_heave_m": float(du_rep[toe].mean()) if len(toe) else 0.0,
            "discharge_m3_s_per_m": flow.outflow_m3_s,
            "inflow_m3_s_per_m": flow.inflow_m3_s,
            "eroded_mass_kg_per_m": float((mass0 * fe_pts).sum()),
            "fe_max": float(fe_pts.max()),
            "e_max_sand": float(e_now[sand].max()),
            "pore_pressure_rise_max_kPa": float(dp[sand].max()),
            "uplift_fs_min": fs_up,
            "newton_iterations": int(sum(info.iterations)),
            "residual_final": float(info.residuals[-1][-1]) if info.residuals else 0.0,
            "cutbacks": info.cutbacks,
            "newton_iterations_abandoned": info.iterations_abandoned,
            "d2W_negative_fraction": frac_all,
            "d2W_negative_fraction_sand": frac_sand,
            "lambda_min_norm": lam if math.isfinite(lam) else "",
            "converged": int(info.converged),
            "stationary": int(stationary),
        }
        res.rows.append(row)
        res.diagnostics.append(
            {
                "step": step,
                "phase": phase,
                "iterations": info.iterations,
                "residual_norms": info.residuals,
                "cutbacks": info.cutbacks,
                "iterations_abandoned": info.iterations_abandoned,
            }
        )
        label = None
        if not neg_onset and frac_sand > 0 and phase in ("erosion", "flood"):
            neg_onset = True
            i = int(np.argmin(np.where(mech.region_pts == 2, d2w, np.inf)))
            res.events.append(
                _event(
                    "d2W_negative_in_sand",
                    step,
                    row,
                    mech,
                    i,
                    "first step with d2W <= 0 at a sand point",
                )
            )
        if fs_up <= 1.0 and (fs_prev is None or fs_prev > 1.0):
            # the closed-form uplift of the cover on the landside ground (suffusion.dike.uplift):
            # reported, not a stop; the level where FS = 1, linear in FS between two steps
            ev = _event(
                "cover_uplift",
                step,
                row,
                mech,
                0,
                f"uplift factor of safety of the cover on the landside ground {fs_up:.3g} <= 1 "
                "(closed form on the seepage's heads; the level where it is 1 interpolated)",
            )
            w = 1.0 if fs_prev is None else (fs_prev - 1.0) / (fs_prev - fs_up)
            ev["level_upstream_m"] = level_prev + w * (level - level_prev)
            ev["time_s"] = time_prev + w * (time_s - time_prev)
            ev["time_days"] = ev["time_s"] / DAY_S
            ev.update(x_m=x_up, y_m=-g.cover_thickness_m, region="cover", uplift_fs=fs_up)
            res.events.append(ev)
        fs_prev = fs_up
        fail = failed_eq or (math.isfinite(lam) and lam <= 0.0)
        if phase == "erosion" and step == len(sched) - nf - fl["hold_steps"] and not fail:
            label = "end_of_erosion"
        if fail:
            failed_pts = np.zeros(mech.npts, bool)
            if failed_eq:
                why = "no equilibrium found above the cut-back floor"
                ups_f, _ = mech.last_failed
                for idx, up in zip(mech.groups, ups_f, strict=True):
                    failed_pts[idx] = np.asarray(up.status) == "failed"
                if failed_pts.any():
                    why += f" ({int(failed_pts.sum())} points without equilibrium)"
                    cand = np.flatnonzero(failed_pts)
                    i = int(cand[np.argmin(d2w[cand])])
                elif neg.any():
                    i = int(np.argmin(np.where(neg, d2w, np.inf)))
                else:
                    i = int(np.argmin(d2w))
            else:
                why = "smallest eigenvalue of the symmetric tangent <= 0 (Hill's condition lost)"
                nod = np.abs(vec).reshape(-1)
                dof = mech.free[int(np.argmax(nod))]
                xy = mech.basis.doflocs[:, dof]
                i = int(np.argmin(((mech.xy_pts.T - xy) ** 2).sum(axis=1)))
            ev = _event("diffuse_failure", step, row, mech, i, why)
            if failed_eq:
                # the level reached: the last accepted fraction of the failed increment
                ev["level_upstream_m"] = level_prev + info.done * (level - level_prev)
                ev["time_s"] = time_prev + info.done * (time_s - time_prev)
                ev["time_days"] = ev["time_s"] / DAY_S
            zone = failed_pts if failed_pts.any() else neg
            if zone.any():
                xy = mech.xy_pts[:, zone]
                ev["zone_x_m"] = [float(xy[0].min()), float(xy[0].max())]
                ev["zone_y_m"] = [float(xy[1].min()), float(xy[1].max())]
                ev["zone"] = "points without equilibrium" if failed_pts.any() else "d2W <= 0"
            ev["pore_pressure_rise_at_location_kPa"] = float(dp[i])
            s_i = sig0[i] if sig_flood0 is None else sig_flood0[i]
            ev["p_eff_before_flood_at_location_kPa"] = float(np.trace(s_i) / 3.0)
            ev["q_before_flood_at_location_kPa"] = _q(s_i)
            ev["p_eff_at_location_kPa"] = float(np.trace(sig1[i]) / 3.0)
            ev["fe_at_location"] = float(fe_pts[i])
            ev["e_at_location"] = float(e_now[i])
            res.events.append(ev)
            res.status = "diffuse_failure"
            label = "failure"
        elif step == len(sched):
            label = "end"
        elif any(
            abs(time_s / DAY_S - d) < 1e-9
            or (res.rows[-2]["time_days"] < d <= time_s / DAY_S if len(res.rows) > 1 else False)
            for d in map_days
        ):
            label = f"day_{time_s / DAY_S:.6g}"
        if label is not None:
            res.snapshots.append(
                Snapshot(
                    step,
                    time_s,
                    label,
                    du_rep.copy(),
                    fe_pts.copy(),
                    e_now,
                    d2w,
                    flow.head.copy(),
                    dp,
                )
            )
        p_prev = p_f
        level_prev, time_prev = level, time_s
        if progress is not None:
            progress(step / len(sched))
        if fail:
            break
    res.timings["total_s"] = time.perf_counter() - t_start
    res.timings["steps"] = len(res.rows)
    res.timings["newton_iterations"] = int(sum(r["newton_iterations"] for r in res.rows))
    res.timings["newton_iterations_abandoned"] = int(
        sum(r["newton_iterations_abandoned"] for r in res.rows)
    )
    if stab is not None:
        res.timings["eigen_estimates"] = stab.estimates
        res.timings["eigen_shift_invert"] = stab.exact_solves
    res.timings["elements"] = int(mech.nel)
    res.timings["dofs"] = int(mech.basis.N)
    return res


def _q(s) -> float:
    """Von Mises deviatoric stress sqrt(3/2 s:s) (kPa) of a 3x3 stress."""
    d = s - np.trace(s) / 3.0 * np.eye(3)
    return float(np.sqrt(1.5 * np.sum(d * d)))


def _event(kind, step, row, mech, i, message) -> dict:
    x, y = mech.xy_pts[:, i]
    return {
        "event": kind,
        "message": message,
        "step": step,
        "phase": row["phase"],
        "time_s": row["time_s"],
        "time_days": row["time_days"],
        "level_upstream_m": row["level_upstream_m"],
        "x_m": float(x),
        "y_m": float(y),
        "region": REGIONS[int(mech.region_pts[i])],
        "pore_pressure_rise_max_kPa": row["pore_pressure_rise_max_kPa"],
        "d2W_negative_fraction_sand": row["d2W_negative_fraction_sand"],
    }
