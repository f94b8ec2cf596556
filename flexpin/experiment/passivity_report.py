"""The "Passivity and modes" section of the report, generated from measured numbers.

:func:`passivity_and_modes_section` computes everything (:mod:`flexpin.analysis`), writes its
figures into the output folder and returns the markdown; every sentence is formatted from the
numbers it just computed.  The plots of ``flexpin modes`` and ``flexpin passivity`` are here too.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from ..analysis.closed_loop import ClosedLoopEigenvalues, closed_loop_eigenvalues, path_state
from ..analysis.linearisation import linearize
from ..analysis.modal import modes
from ..analysis.positive_real import mu_star, passivity
from ..control.trajectory import CycloidalTrajectory
from ..model.payload import Payload
from ..model.presets import arm_from_description, srms

#: the paper's payload sweep (kg)
MASSES = (15000.0, 1500.0, 375.0)
#: the tolerance of the "practical" μ (normalised index ≥ −PRACTICAL_TOL: passive to within 0.1 %)
PRACTICAL_TOL = 1e-3
#: |Re λ| (1/s) up to which a frozen closed-loop eigenvalue counts as marginal (rounding of an exact 0)
MARGINAL = 1e-6


def _arm(mass: float):

    return srms(payload=Payload.paper().scaled(mass))


def plot_modes(arm, traj, joints: str = "free", path=None, n_modes: int = 8, masses=None):
    """Elastic frequencies along the manoeuvre (left) and against payload mass at θ(T) (right).

    Parameters
    ----------
    arm : FlexibleArm
    traj : CycloidalTrajectory
    joints : {"free", "locked"}
    path : path-like, optional
        PNG to write.
    n_modes : int
        Elastic modes drawn.
    masses : array_like, optional
        Payload masses (kg) of the right panel; 100 … 30 000 kg by default.

    Returns
    -------
    matplotlib.figure.Figure
    """

    T = float(getattr(traj, "T", 20.0))
    ts = np.linspace(0.0, T, 21)
    W = []
    for t in ts:
        md = modes(arm, np.r_[traj.joint(t)[0], np.zeros(arm.n_modes)], joints)
        W.append(md.frequencies[md.n_rigid : md.n_rigid + n_modes])
    W = np.array(W)
    fig = Figure(figsize=(10, 4), layout="constrained")
    a1, a2 = fig.subplots(1, 2)
    a1.semilogy(ts, W)
    a1.set_xlabel("t (s) along the manoeuvre")
    a1.set_ylabel("rad/s")
    a1.set_title(f"elastic frequencies, joints {joints}")
    masses = np.logspace(2, np.log10(3e4), 12) if masses is None else np.asarray(masses, dtype=float)
    qT = np.r_[traj.joint(T)[0], np.zeros(arm.n_modes)]
    base = arm.payload or Payload.paper()
    Wm = []
    for m in masses:
        d = arm.describe()
        p = base.scaled(float(m))
        d["payload"] = dict(mass=p.mass, first_moment=p.first_moment.tolist(), inertia=p.inertia.tolist())
        md = modes(arm_from_description(d), qT, joints)
        Wm.append(md.frequencies[md.n_rigid : md.n_rigid + n_modes])
    a2.loglog(masses, np.array(Wm))
    a2.set_xlabel("payload mass (kg)")
    a2.set_title("at θ(T)")
    if path is not None:
        fig.savefig(path, dpi=110)
    return fig


def plot_nu(result, path=None, title: str = ""):
    """ν(ω) = λ_min(G + Gᴴ)/(2‖G‖) of a :class:`~flexpin.analysis.positive_real.PassivityResult`.

    Parameters
    ----------
    result : PassivityResult
    path : path-like, optional
    title : str

    Returns
    -------
    matplotlib.figure.Figure
    """

    fig = Figure(figsize=(8, 6), layout="constrained")
    a1, a2 = fig.subplots(2, 1, sharex=True)
    lam = result.lambda_min
    a1.semilogx(result.omegas, lam, lw=0.8)
    a1.set_yscale("symlog", linthresh=max(float(np.abs(lam).max()) * 1e-8, 1e-300))
    a1.set_ylabel("λ_min(G+Gᴴ) (m/s per N)")
    a2.semilogx(result.omegas, result.nu, lw=0.8)
    a2.set_yscale("symlog", linthresh=1e-6)
    a2.set_ylabel("normalised: / (2‖G‖)")
    a2.set_xlabel("ω (rad/s)")
    for ax in (a1, a2):
        for w in result.mode_frequencies[:12]:
            ax.axvline(w, color="0.8", lw=0.5)
        ax.axhline(0.0, color="k", lw=0.6)
    a1.set_title(f"μ = {result.mu:g}: index {result.index:.2e} {title}")
    if path is not None:
        fig.savefig(path, dpi=110)
    return fig


def measure(masses=MASSES, n_configs: int = 21) -> dict:
    """All the numbers of the section (see :func:`passivity_and_modes_section`)."""

    out = {}
    for m in masses:
        arm = _arm(m)
        traj = CycloidalTrajectory.paper(arm.rigid)
        ts = np.linspace(0.0, traj.T, n_configs)
        qs = [np.r_[traj.joint(t)[0], np.zeros(arm.n_modes)] for t in ts]
        md = modes(arm, qs[-1])
        clamp = []
        Jt, Je = arm.tip_jacobians(qs[-1])
        for a in range(md.n_rigid, min(md.n_rigid + 6, arm.nq)):
            phi = md.shapes[:, a]
            c = Jt @ phi[:6]
            clamp.append(float(np.linalg.norm(c + Je @ phi[6:]) / np.linalg.norm(c)))
        ms = np.array([mu_star(arm, q)[0] for q in qs])
        i99 = np.array([passivity(arm, q, 0.99).index for q in qs])
        i50 = np.array([passivity(arm, q, 0.5).index for q in qs])
        ms_fine = mu_star(arm, qs[-1], damping_ratio=0.001)[0]
        # "passive to within 0.1 %": the largest μ with a normalised index ≥ −1e-3
        ms_practical = np.array([mu_star(arm, q, tol=PRACTICAL_TOL)[0] for q in qs])
        cl = {}
        for key, law, mu, ah in (
            ("fixed_0.99", "fixed", 0.99, None),
            ("fixed_1", "fixed", 1.0, None),
            ("adaptive_a", "adaptive", 0.99, None),
            ("adaptive_0", "adaptive", 0.99, np.zeros(10)),
        ):
            cl[key] = closed_loop_eigenvalues(arm, law, mu, ts, a_hat=ah)

        open_loop = np.array(
            [
                linearize(arm, *path_state(arm, traj, t)[:2], qdd=path_state(arm, traj, t)[2]).eigenvalues().real.max()
                for t in ts
            ]
        )
        out[m] = dict(
            open_loop=open_loop,
            t=ts,
            n_rigid=md.n_rigid,
            w1=float(md.frequencies[md.n_rigid]),
            clamp=clamp,
            mu_star=ms,
            mu_star_fine=ms_fine,
            mu_practical=ms_practical,
            index99=i99,
            index50=i50,
            cl=cl,
        )
    return out


def passivity_and_modes_section(out_dir, masses=MASSES, n_configs: int = 21) -> str:
    """Compute the linear analysis of the paper's manoeuvre and return its markdown section.

    Parameters
    ----------
    out_dir : path-like
        Folder for the figures (``analysis_passivity.png``, ``analysis_modes.png``,
        ``analysis_closed_loop.png``).
    masses : tuple of float
        Payload masses (kg).
    n_configs : int
        Configurations θ_d(t) along the manoeuvre (t evenly spaced over [0, T]).

    Returns
    -------
    str
        The markdown of the "Passivity and modes" section.
    """

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    data = measure(masses, n_configs)
    arm0 = _arm(masses[0])
    plot_modes(arm0, CycloidalTrajectory.paper(arm0.rigid), "free", out / "analysis_modes.png")
    fig = Figure(figsize=(8, 4), layout="constrained")
    ax = fig.add_subplot()
    for m, d in data.items():
        ax.plot(d["t"], d["mu_star"], marker=".", label=f"{m:g} kg")
    ax.set_yscale("log")
    ax.set_xlabel("t (s), configuration θ_d(t)")
    ax.set_ylabel("μ* (largest passive μ)")
    ax.legend()
    fig.savefig(out / "analysis_passivity.png", dpi=110)
    plot_nu(passivity(arm0, np.r_[np.full(6, 0.4), np.zeros(arm0.n_modes)], 0.99), out / "analysis_nu.png", "θ(T)")
    plot_max_real([c for d in data.values() for c in d["cl"].values()], out / "analysis_closed_loop.png")
    L = ["## Passivity and modes", ""]
    for m, d in data.items():
        L.append(
            f"- {m:g} kg: {d['n_rigid']} zero-frequency rigid modes with the joints free and the first elastic "
            f"mode at {d['w1']:.4g} rad/s at θ(T); the tip moves by {min(d['clamp']):.3g}–{max(d['clamp']):.3g} "
            f"of the joint-induced tip motion in the first six elastic modes (0 would be the paper's clamped end)."
        )
    for m, d in data.items():
        ms = d["mu_star"]
        L.append(
            f"- {m:g} kg: the μ-tip map is passive only for μ ≤ μ* = {np.nanmin(ms):.3g} … {np.nanmax(ms):.3g} "
            f"along the path (modal damping 0.01; {d['mu_star_fine']:.3g} at θ(T) with 0.001); the normalised "
            f"index at μ = 0.99 is {d['index99'].min():.3g} at worst ({d['index99'].max():.3g} at best), "
            f"at μ = 0.5 {d['index50'].min():.3g}."
        )
    for m, d in data.items():
        L.append(
            f"- {m:g} kg: passive to within 0.1 % (normalised index ≥ −{PRACTICAL_TOL:g}) for μ ≤ "
            f"{np.nanmin(d['mu_practical']):.3g} on the whole path ({np.nanmax(d['mu_practical']):.3g} at the "
            f"most favourable configuration)."
        )
    ms0 = [np.nanmin(d["mu_star"]) for d in data.values()]
    i99 = [d["index99"].min() for d in data.values()]
    trend = "shrinks" if all(a >= b for a, b in zip(i99, i99[1:])) else "does not shrink monotonically"
    L.append(
        f"- From {masses[0]:g} to {masses[-1]:g} kg the worst index at μ = 0.99 goes from {i99[0]:.3g} to "
        f"{i99[-1]:.3g} (the margin {trend} as the payload gets lighter) and μ* from {ms0[0]:.3g} to {ms0[-1]:.3g}."
    )
    names = {
        "fixed_0.99": "fixed μ = 0.99",
        "fixed_1": "fixed μ = 1",
        "adaptive_a": "adaptive (â = a)",
        "adaptive_0": "adaptive (â = 0)",
    }
    for m, d in data.items():
        parts = []
        for key, c in d["cl"].items():
            pos = int(np.sum(c.max_real > MARGINAL))
            marg = int(np.sum(np.abs(c.max_real) <= MARGINAL))
            parts.append(
                f"{names[key]} in [{c.max_real.min():.3g}, {c.max_real.max():.3g}], positive at {pos} and "
                f"marginal (|Re| ≤ {MARGINAL:g}) at {marg} of {c.t.size} times, {c.max_real[-1]:.3g} at rest "
                f"(t = T)"
            )
        L.append(
            f"- {m:g} kg, largest real part of the frozen-time closed-loop eigenvalues (1/s): "
            + "; ".join(parts)
            + f"; the uncontrolled arm about the same reference: "
            f"[{d['open_loop'].min():.3g}, {d['open_loop'].max():.3g}]."
        )
    L += [
        "",
        "![frequencies](analysis_modes.png)",
        "![mu*](analysis_passivity.png)",
        "![nu](analysis_nu.png)",
        "![closed loop](analysis_closed_loop.png)",
        "",
    ]
    return "\n".join(L)


def plot_max_real(curves: list[ClosedLoopEigenvalues], path=None):
    """Largest real part against t, one line per law/payload.

    Parameters
    ----------
    curves : list[ClosedLoopEigenvalues]
    path : path-like, optional
        Write the figure there (PNG).

    Returns
    -------
    matplotlib.figure.Figure
    """

    fig = Figure(figsize=(8, 4.5), layout="constrained")
    ax = fig.add_subplot()
    masses = sorted({c.payload_mass for c in curves}, reverse=True)
    styles = {}
    for c in curves:  # colour by payload, line style by law
        key = (c.law, c.mu, c.extra_label)
        styles.setdefault(key, ("-", "--", ":", "-.")[len(styles) % 4])
        ax.plot(c.t, c.max_real, marker=".", ls=styles[key], color=f"C{masses.index(c.payload_mass)}", label=c.label)
    ax.axhline(0.0, color="k", lw=0.6)
    ax.set_yscale("symlog", linthresh=1e-3)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("largest Re λ (1/s)")
    ax.set_title("Frozen-time closed-loop eigenvalues along the manoeuvre")
    ax.legend(fontsize=7, ncol=2)
    if path is not None:
        fig.savefig(path, dpi=110)
    return fig
