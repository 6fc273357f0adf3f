"""The standard laboratory charts of a result.

`plot_result` reads a :class:`~suffusion.result.Result` and nothing else. It draws with
matplotlib's Agg canvas (no display needed) unless ``show=True``:

============== =============================================================
q_eps_a        deviatoric stress q against axial strain ε_a
eps_v_eps_a    volumetric strain ε_v against axial strain ε_a
e_ln_p         void ratio e against mean effective stress p′ (log axis)
p_q            stress path q against p′
erosion_eps_fe ε_a and ε_v against the eroded fraction f_e (two panels; only when
               the programme erodes)
============== =============================================================

One line per step, coloured by step (legend "step i: kind"); events are marked: instability
by an open circle, plastic limit by a cross, a target by a small dot (caps by a square,
numerical failures by a triangle). Strains and f_e are shown in per cent, stresses in kPa.
The PNGs carry no software/date metadata, so the same result gives the same bytes.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

__all__ = ["plot_result", "save_figure", "FIGURE_NAMES", "PNG_METADATA"]

FIGURE_NAMES = ("q_eps_a", "eps_v_eps_a", "e_ln_p", "p_q", "erosion_eps_fe")
#: PNG metadata that keeps the bytes reproducible (no "Software" tag, no date).
PNG_METADATA = {"Software": None}

_EVENT_STYLE = {
    "instability": dict(marker="o", markerfacecolor="none", markersize=9, markeredgewidth=1.5),
    "plastic_limit": dict(marker="x", markersize=9, markeredgewidth=2.0),
    "target": dict(marker=".", markersize=5),
    "cap": dict(marker="s", markerfacecolor="none", markersize=8),
    "numerical_failure": dict(marker="^", markersize=8),
}
_EVENT_LABEL = {
    "instability": "instability onset",
    "plastic_limit": "plastic limit",
    "target": "target reached",
    "cap": "cap hit",
    "numerical_failure": "numerical failure",
}

_LABELS = {
    "eps_a": "axial strain $\\varepsilon_a$ (%)",
    "eps_v": "volumetric strain $\\varepsilon_v$ (%, contraction > 0)",
    "q_kPa": "deviatoric stress $q$ (kPa)",
    "p_kPa": "mean effective stress $p'$ (kPa)",
    "e": "void ratio $e$ (-)",
    "fe": "eroded fraction $f_e$ (%)",
}
_PERCENT = ("eps_a", "eps_v", "fe")


def _values(cols: dict, name: str) -> np.ndarray:
    v = np.asarray(cols[name], dtype=float)
    return v * 100.0 if name in _PERCENT else v


def _new_figure(show: bool, ncols: int = 1):
    size = (6.4 * ncols if ncols > 1 else 6.4, 4.8)
    if show:
        import matplotlib.pyplot as plt

        fig = plt.figure(figsize=size)
    else:
        fig = Figure(figsize=size)
        FigureCanvasAgg(fig)
    axes = [fig.add_subplot(1, ncols, i + 1) for i in range(ncols)]
    return fig, axes


def _steps(result) -> list[tuple[int, str]]:
    seen: dict[int, str] = {}
    for r in result.rows:
        if r["step"] > 0 and r["step"] not in seen:
            seen[int(r["step"])] = str(r["kind"])
    return sorted(seen.items())


def _erodes(result) -> bool:
    prog = getattr(result, "programme", None)
    if prog is not None:
        return any(s.kind == "erosion" or (s.kind == "mixed" and s.erosion > 0) for s in prog.steps)
    return any(r["kind"] == "erosion" for r in result.rows)


def _draw(ax, result, steps, xname: str, yname: str, colours, only=None) -> None:
    for i, kind in steps:
        if only is not None and not only(kind):
            continue
        cols = result.step_rows(i)
        ax.plot(
            _values(cols, xname),
            _values(cols, yname),
            color=colours[i],
            linewidth=1.5,
            label=f"step {i}: {kind}",
        )
    marked = set()
    for ev in result.events:
        if ev.kind not in _EVENT_STYLE or ev.step not in colours:
            continue
        if only is not None and not only(str(ev.state.get("kind", ""))):
            continue
        x, y = ev.state.get(xname), ev.state.get(yname)
        if x is None or y is None or not (np.isfinite(x) and np.isfinite(y)):
            continue
        scale_x = 100.0 if xname in _PERCENT else 1.0
        scale_y = 100.0 if yname in _PERCENT else 1.0
        label = _EVENT_LABEL[ev.kind] if ev.kind not in marked else None
        marked.add(ev.kind)
        ax.plot(
            [x * scale_x],
            [y * scale_y],
            linestyle="none",
            color="black" if ev.kind == "target" else colours[ev.step],
            label=label,
            zorder=5,
            **_EVENT_STYLE[ev.kind],
        )
    ax.set_xlabel(_LABELS[xname])
    ax.set_ylabel(_LABELS[yname])
    ax.grid(True, alpha=0.3)


def _finish(fig, axes, title: str) -> None:
    for ax in axes:
        handles, labels = ax.get_legend_handles_labels()
        if handles:
            ax.legend(fontsize="small", loc="best")
    if title:
        fig.suptitle(title, fontsize="medium")
    fig.tight_layout()


def save_figure(fig, path: str | os.PathLike, dpi: int = 120) -> None:
    """Save ``fig`` as a PNG with reproducible bytes (no software tag, no date)."""
    fig.savefig(path, dpi=dpi, format="png", metadata=PNG_METADATA)


def plot_result(result, out_dir: str | os.PathLike | None = None, show: bool = False) -> dict:
    """Draw the standard charts of ``result``; save them as PNGs in ``out_dir`` if given.

    Parameters
    ----------
    result : Result
    out_dir : path, optional
        Folder for ``q_eps_a.png``, ``eps_v_eps_a.png``, ``e_ln_p.png``, ``p_q.png`` and
        (when the programme erodes) ``erosion_eps_fe.png``, at 120 dpi. Created if needed.
    show : bool
        Draw on pyplot figures and call ``plt.show()`` (needs a display); by default the
        figures are drawn on the Agg canvas and never need one.

    Returns
    -------
    dict
        name -> matplotlib Figure.
    """
    import matplotlib as mpl

    steps = _steps(result)
    cycle = mpl.colormaps["tab10"]
    colours = {i: cycle((n % 10) / 10 + 0.05) for n, (i, _k) in enumerate(steps)}
    prog = getattr(result, "programme", None)
    title = prog.material.name if prog is not None and prog.material.name else ""
    figs: dict[str, Figure] = {}

    for name, x, y in (
        ("q_eps_a", "eps_a", "q_kPa"),
        ("eps_v_eps_a", "eps_a", "eps_v"),
        ("e_ln_p", "p_kPa", "e"),
        ("p_q", "p_kPa", "q_kPa"),
    ):
        fig, axes = _new_figure(show)
        _draw(axes[0], result, steps, x, y, colours)
        if name == "e_ln_p":
            axes[0].set_xscale("log")
        _finish(fig, axes, title)
        figs[name] = fig

    if _erodes(result):
        fig, axes = _new_figure(show, ncols=2)

        def erodes(kind):
            return kind in ("erosion", "mixed")

        _draw(axes[0], result, steps, "fe", "eps_a", colours, only=erodes)
        _draw(axes[1], result, steps, "fe", "eps_v", colours, only=erodes)
        _finish(fig, axes, title)
        figs["erosion_eps_fe"] = fig

    if out_dir is not None:
        from .io import _save_figure_atomic, prepare_out_dir

        out = prepare_out_dir(out_dir)
        for name, fig in figs.items():
            _save_figure_atomic(fig, Path(out) / f"{name}.png", 120)
    if show:
        import matplotlib.pyplot as plt

        plt.show()
    return figs
