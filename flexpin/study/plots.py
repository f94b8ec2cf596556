"""The default plots of a sweep, written beside its table: a histogram of the RMS tip errors, the
verdict against each swept parameter and, for a two-parameter grid, a stability map.
matplotlib is imported on first use (as :mod:`flexpin.experiment.plots`)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..experiment.cases import COORDS, POS_UNITS

__all__ = ["sweep_plots"]

_COLORS = {"stable": "tab:green", "unstable": "tab:red", "failed": "tab:gray"}


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _numeric(df, col: str) -> bool:
    from pandas.api.types import is_numeric_dtype

    return col in df.columns and is_numeric_dtype(df[col]) and not df[col].dtype == bool


def _value_column(df, p) -> str:
    """The column to plot a parameter against: its applied value when there is one."""
    fld = p.field
    if p.scale or fld.endswith("stiffness"):
        return p.column
    return fld if fld in df.columns else p.column


def sweep_plots(df, spec, out) -> list[Path]:
    """Write ``rms_hist.png``, ``verdict_<field>.png`` per parameter and, for a grid of two
    numeric parameters, ``stability_map.png`` into ``out``; returns their paths."""
    plt = _plt()
    out = Path(out)
    files = []
    stable = df[df["verdict"] == "stable"]
    fig, axs = plt.subplots(2, 3, figsize=(11, 6), constrained_layout=True)
    for ax, c, u in zip(axs.flat, COORDS, POS_UNITS):
        v = stable[f"rms_{c}"].to_numpy(dtype=float)
        v = v[np.isfinite(v)]
        if len(v):
            ax.hist(v, bins=min(30, max(5, len(v) // 4)), color="tab:blue")
        ax.set_xlabel(f"RMS error {c} ({u})")
        ax.set_ylabel("runs")
    n_bad = int((df["verdict"] != "stable").sum())
    fig.suptitle(f"RMS tip errors of the {len(stable)} stable runs ({n_bad} unstable or failed not shown)")
    files.append(out / "rms_hist.png")
    fig.savefig(files[-1], dpi=110)
    plt.close(fig)
    for p in spec.parameters:
        col = _value_column(df, p)
        if col not in df.columns:
            continue
        fig, ax = plt.subplots(figsize=(7, 4), constrained_layout=True)
        cases = list(dict.fromkeys(df["case"]))
        markers = "osD^v<>ph*"
        for j, case in enumerate(cases):
            sub = df[df["case"] == case]
            for verdict, color in _COLORS.items():
                m = (sub["verdict"] == verdict).to_numpy()
                if m.any():
                    label = verdict if len(cases) == 1 else f"{case}: {verdict}"
                    y = sub["rms_position"].to_numpy(dtype=float)[m]
                    ax.scatter(
                        sub[col].to_numpy()[m],
                        y,
                        c=color,
                        marker=markers[j % len(markers)],
                        s=24,
                        alpha=0.75,
                        label=label,
                    )
        ax.set_xlabel(col)
        ax.set_ylabel("RMS position error norm (m)")
        ax.set_yscale("log")
        if _numeric(df, col) and (df[col] > 0).all() and df[col].max() / df[col].min() > 20:
            ax.set_xscale("log")
        ax.set_title(f"verdict against {col} (unstable runs: RMS up to the divergence)")
        ax.legend(loc="best", fontsize=8)
        files.append(out / f"verdict_{_safe(col)}.png")
        fig.savefig(files[-1], dpi=110)
        plt.close(fig)
    if spec.mode == "grid" and len(spec.parameters) == 2:
        f = _stability_map(plt, df, spec, out)
        if f is not None:
            files.append(f)
    return files


def _safe(s: str) -> str:
    return "".join(ch if ch.isalnum() or ch in "._-" else "_" for ch in s)


def _stability_map(plt, df, spec, out: Path):
    a, b = (p.column for p in spec.parameters)
    va, vb = list(spec.parameters[0].values), list(spec.parameters[1].values)
    for case in dict.fromkeys(df["case"]):
        sub = df[df["case"] == case]
        grid = np.full((len(vb), len(va)), np.nan)
        rms = np.full_like(grid, np.nan)
        for _, r in sub.iterrows():
            if r[a] in va and r[b] in vb:
                i, j = vb.index(r[b]), va.index(r[a])
                grid[i, j] = 1.0 if r["verdict"] == "stable" else 0.0
                rms[i, j] = r["rms_position"]
        fig, ax = plt.subplots(figsize=(1.2 * len(va) + 3, 0.8 * len(vb) + 2), constrained_layout=True)
        from matplotlib.colors import ListedColormap

        ax.imshow(grid, cmap=ListedColormap(["tab:red", "tab:green"]), vmin=0, vmax=1, origin="lower", aspect="auto")
        for i in range(len(vb)):
            for j in range(len(va)):
                if np.isfinite(rms[i, j]):
                    ax.text(j, i, f"{rms[i, j]:.3g} m", ha="center", va="center", fontsize=8)
        ax.set_xticks(range(len(va)), [str(v) for v in va])
        ax.set_yticks(range(len(vb)), [str(v) for v in vb])
        ax.set_xlabel(a)
        ax.set_ylabel(b)
        ax.set_title(f"{case}: stable (green) / unstable (red), RMS position error norm")
        path = out / ("stability_map.png" if df["case"].nunique() == 1 else f"stability_map_{_safe(case)}.png")
        fig.savefig(path, dpi=110)
        plt.close(fig)
    return path
