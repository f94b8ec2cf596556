"""The paper's Figures 4–8 from result files (matplotlib, Agg canvas, no pyplot state).

* Fig. 4 / 5 — tip position / rate tracking errors, PD law.
* Fig. 6 / 7 — tip position / rate tracking errors, fixed-parameter and adaptive laws.
* Fig. 8 — payload parameter estimates of the adaptive law (true values dashed).
* sweep — the adaptive law's tip position errors for the payload sweep (15 000, 1 500, 375 kg).

Every function takes :class:`flexpin.Result` objects made by :func:`flexpin.experiment.run_case`
(``extra`` has tip_error, tip_rate_error, a_hat) and returns a ``matplotlib.figure.Figure``;
:func:`save_figure` writes a PNG atomically.
"""

from __future__ import annotations

import io
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..errors import InputError
from ..model.payload import PARAM_NAMES
from ..sim.files import atomic_write_bytes

if TYPE_CHECKING:  # (annotations only: matplotlib is imported on first use, _matplotlib)
    from matplotlib.figure import Figure

__all__ = [
    "error_figure",
    "comparison_figure",
    "estimates_figure",
    "sweep_figure",
    "save_figure",
    "paper_figure",
    "paper_figure_runs",
    "paper_figures",
]

_POS = (("x", "y", "z"), ("ψ1", "ψ2", "ψ3"))
_COLORS = ("tab:blue", "tab:orange", "tab:green")


def _errors(res, kind: str) -> np.ndarray:
    key = "tip_error" if kind == "position" else "tip_rate_error"
    ex = getattr(res, "extra", None) or {}
    if key not in ex:
        raise InputError(f"result: has no {key} (not made by flexpin.experiment.run_case)")
    return np.asarray(ex[key], dtype=float).reshape(-1, 6)


def _units(kind: str) -> tuple[str, str]:
    return ("m", "rad") if kind == "position" else ("m/s", "rad/s")


def _label(res) -> str:
    m = res.meta or {}
    lab = {"pd": "PD law", "fixed": "fixed parameters", "adaptive": "adaptive"}.get(
        m.get("controller"), str(m.get("controller"))
    )
    mass = (m.get("payload") or {}).get("m_t")
    s = f"{lab}, m_t = {mass:g} kg" if mass is not None else lab
    if res.status != "ok":
        s += f" — {res.status} at t = {res.t_end:.3g} s"
    return s


def _plot_errors(axes, res, kind: str, title: str | None = None):
    e = _errors(res, kind)
    t = np.asarray(res.t)[: len(e)]
    u = _units(kind)
    sym = "ρ̃" if kind == "position" else "dρ̃/dt"
    for row, (ax, names) in enumerate(zip(axes, _POS)):
        for k, (nm, col) in enumerate(zip(names, _COLORS)):
            lab = f"{nm} error" if kind == "position" else f"d{nm}/dt error"
            ax.plot(t, e[:, 3 * row + k], color=col, lw=1.2, label=lab)
        ax.axhline(0.0, color="0.6", lw=0.6)
        ax.set_ylabel(f"{'position' if row == 0 else 'attitude'} {sym} ({u[row]})")
        ax.grid(True, lw=0.3, alpha=0.6)
        ax.legend(loc="upper right", fontsize=8, ncol=3)
        if res.status != "ok":
            ax.axvline(res.t_end, color="red", lw=0.8, ls="--")
    axes[-1].set_xlabel("time t (s)")
    if title:
        axes[0].set_title(title, fontsize=10)


def _matplotlib():
    """(Figure, FigureCanvasAgg): matplotlib on first use (deferred for start-up time: its import costs
    ~0.45 s, which every ``flexpin`` command paid when this module imported it at the top)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    return Figure, FigureCanvasAgg


def error_figure(res, kind: str = "position", title: str | None = None) -> Figure:
    """Tip position (``kind="position"``) or rate (``"rate"``) tracking errors of one run."""
    if kind not in ("position", "rate"):
        raise InputError(f"kind: must be 'position' or 'rate', got {kind!r}")
    Figure, FigureCanvasAgg = _matplotlib()
    fig = Figure(figsize=(8, 6), constrained_layout=True)
    FigureCanvasAgg(fig)
    axes = fig.subplots(2, 1, sharex=True)
    _plot_errors(axes, res, kind, title or f"Tip {kind} tracking errors ({_label(res)})")
    return fig


def comparison_figure(results: list, kind: str = "position", title: str | None = None) -> Figure:
    """Side-by-side tracking errors of several runs (Figs. 6–7: fixed and adaptive), shared y per row."""
    if not results:
        raise InputError("results: nothing to plot")
    Figure, FigureCanvasAgg = _matplotlib()
    fig = Figure(figsize=(5.5 * len(results), 6), constrained_layout=True)
    FigureCanvasAgg(fig)
    axes = fig.subplots(2, len(results), sharex=True, sharey="row", squeeze=False)
    for j, r in enumerate(results):
        _plot_errors(axes[:, j], r, kind, _label(r))
        if j:
            for ax in axes[:, j]:
                ax.set_ylabel("")
    if title:
        fig.suptitle(title)
    return fig


def estimates_figure(res, title: str | None = None) -> Figure:
    """Fig. 8: â(t) of the adaptive law — mass, first moment, inertia — with the true values dashed."""
    ex = getattr(res, "extra", None) or {}
    if "a_hat" not in ex:
        raise InputError("result: has no a_hat (not an adaptive run of flexpin.experiment.run_case)")
    a = np.asarray(ex["a_hat"], dtype=float).reshape(-1, 10)
    t = np.asarray(res.t)[: len(a)]
    true = (res.meta or {}).get("payload") or {}
    Figure, FigureCanvasAgg = _matplotlib()
    fig = Figure(figsize=(8, 8), constrained_layout=True)
    FigureCanvasAgg(fig)
    axes = fig.subplots(3, 1, sharex=True)
    groups = (
        ((0,), "mass m̂_t (kg)"),
        ((1, 2, 3), "first moment ĉ_t (kg m)"),
        (tuple(range(4, 10)), "inertia Ĵ_t (kg m²)"),
    )
    cmap = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown")
    for ax, (idx, lab) in zip(axes, groups):
        for k, i in enumerate(idx):
            col = cmap[k % len(cmap)]
            ax.plot(t, a[:, i], color=col, lw=1.2, label=f"{PARAM_NAMES[i]} estimate")
            if PARAM_NAMES[i] in true:
                ax.axhline(true[PARAM_NAMES[i]], color=col, lw=0.9, ls="--")
        ax.set_ylabel(lab)
        ax.grid(True, lw=0.3, alpha=0.6)
        ax.legend(loc="best", fontsize=8, ncol=3)
        if res.status != "ok":
            ax.axvline(res.t_end, color="red", lw=0.8, ls="--")
    axes[-1].set_xlabel("time t (s)")
    axes[0].set_title(title or f"Payload parameter estimates ({_label(res)}; dashed: true values)", fontsize=10)
    return fig


def sweep_figure(results: list, title: str | None = None) -> Figure:
    """Payload sweep: |position error| and |attitude error| of the adaptive law per payload mass."""
    if not results:
        raise InputError("results: nothing to plot")
    Figure, FigureCanvasAgg = _matplotlib()
    fig = Figure(figsize=(8, 6), constrained_layout=True)
    FigureCanvasAgg(fig)
    axes = fig.subplots(2, 1, sharex=True)
    for r in results:
        e = _errors(r, "position")
        t = np.asarray(r.t)[: len(e)]
        (ln,) = axes[0].semilogy(t, np.maximum(np.linalg.norm(e[:, :3], axis=1), 1e-12), lw=1.2, label=_label(r))
        axes[1].semilogy(t, np.maximum(np.linalg.norm(e[:, 3:], axis=1), 1e-12), lw=1.2, color=ln.get_color())
        if r.status != "ok":
            for ax in axes:
                ax.axvline(r.t_end, color=ln.get_color(), lw=0.8, ls="--")
    for ax in axes:
        lo, hi = ax.get_ylim()
        ax.set_ylim(max(lo, hi * 1e-5), hi)
    axes[0].set_ylabel("|position error| (m)")
    axes[1].set_ylabel("|attitude error| (rad)")
    axes[1].set_xlabel("time t (s)")
    for ax in axes:
        ax.grid(True, which="both", lw=0.3, alpha=0.6)
    axes[0].legend(loc="best", fontsize=8)
    axes[0].set_title(title or "Adaptive law: payload sweep (dashed: divergence detected)", fontsize=10)
    return fig


def save_figure(fig: Figure, path) -> Path:
    """Write a figure as PNG (atomic)."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    return atomic_write_bytes(path, buf.getvalue())


#: The figures of :func:`paper_figures`: key → (file name, the runs it shows, how it is drawn).
_PAPER_FIGURES = {
    "fig4": (
        "fig4_pd_position_errors.png",
        ("pd_15000kg",),
        lambda r: error_figure(r[0], "position", "Fig. 4: tip position tracking errors (PD law)"),
    ),
    "fig5": (
        "fig5_pd_rate_errors.png",
        ("pd_15000kg",),
        lambda r: error_figure(r[0], "rate", "Fig. 5: tip rate tracking errors (PD law)"),
    ),
    "fig6": (
        "fig6_position_errors.png",
        ("fixed_15000kg", "adaptive_15000kg"),
        lambda r: comparison_figure(r, "position", "Fig. 6: tip position tracking errors"),
    ),
    "fig7": (
        "fig7_rate_errors.png",
        ("fixed_15000kg", "adaptive_15000kg"),
        lambda r: comparison_figure(r, "rate", "Fig. 7: tip rate tracking errors"),
    ),
    "fig8": (
        "fig8_parameter_estimates.png",
        ("adaptive_15000kg",),
        lambda r: estimates_figure(
            r[0], "Fig. 8: payload parameter estimates (adaptive, 15 000 kg; dashed: true values)"
        ),
    ),
    "sweep": ("fig_sweep_adaptive.png", ("adaptive_15000kg", "adaptive_1500kg", "adaptive_375kg"), sweep_figure),
}


def paper_figure_runs(key: str, available) -> list[str]:
    """The runs (of ``available`` names) that figure ``key`` of :func:`paper_figures` shows; empty
    when it has nothing to show (Figs. 4, 5 and 8 need their one run, 6, 7 and the sweep any of theirs)."""
    _, names, _ = _PAPER_FIGURES[key]
    have = [n for n in names if n in available]
    return have if (len(names) > 1 and have) or len(have) == len(names) else []


def paper_figure(key: str, results: dict, out_dir) -> Path:
    """Draw and write figure ``key`` of :func:`paper_figures` from ``results`` (name → Result)."""
    if key not in _PAPER_FIGURES:
        raise InputError(f"figure: must be one of {sorted(_PAPER_FIGURES)}, got {key!r}")
    fname, names, draw = _PAPER_FIGURES[key]
    runs = [results[n] for n in paper_figure_runs(key, [k for k, v in results.items() if v is not None])]
    if not runs:
        raise InputError(f"results: figure {key} needs the run(s) {', '.join(names)}, got {sorted(results)}")
    return save_figure(draw(runs), Path(out_dir) / fname)


def paper_figures(results: dict, out_dir) -> dict:
    """Figs. 4–8 (+ the sweep figure) for the runs of :func:`flexpin.experiment.reproduction`.

    Parameters
    ----------
    results : dict[str, Result]
        Keyed by the names of :data:`flexpin.experiment.PAPER_CASES`; figures whose runs are
        missing are skipped.
    out_dir : path

    Returns
    -------
    dict[str, Path]
        Figure key → PNG written.
    """
    have = [k for k, v in results.items() if v is not None]
    return {key: paper_figure(key, results, out_dir) for key in _PAPER_FIGURES if paper_figure_runs(key, have)}
