"""The "Passivity and modes" section of the report, generated from measured numbers.

:func:`passivity_and_modes_section` computes everything (:mod:`flexpin.analysis`), writes its
figures into the output folder and returns the markdown; every sentence is formatted from the
numbers it just computed.  The plots of ``flexpin modes`` and ``flexpin passivity`` are here too.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..analysis.closed_loop import ClosedLoopEigenvalues, closed_loop_eigenvalues, path_state
from ..analysis.linearisation import linearize
from ..analysis.modal import RIGID_TOL, modes
from ..analysis.positive_real import mu_star, passivity, transfer
from ..control import PaperGains
from ..control.trajectory import CycloidalTrajectory
from ..errors import InputError
from ..model.payload import Payload
from ..model.presets import arm_from_description, srms
from .plots import _matplotlib

#: the paper's payload sweep (kg)
MASSES = (15000.0, 1500.0, 375.0)
#: the tolerance of the "practical" μ (normalised index ≥ −PRACTICAL_TOL: passive to within 0.1 %)
PRACTICAL_TOL = 1e-3
#: |Re λ| (1/s) up to which a frozen closed-loop eigenvalue counts as marginal (rounding of an exact 0)
MARGINAL = 1e-6
#: configurations θ_d(t) along the manoeuvre in the report (t evenly spaced over [0, T]; see
#: :func:`passivity_and_modes_section` for what changes against 21)
N_CONFIGS = 7
#: relative tolerance of the μ* searches of the report (:func:`flexpin.analysis.mu_star` ``rtol``)
MU_RTOL = 1e-3
#: the figures the section writes (modes, μ* along the path, ν(ω) at θ(T), closed-loop real parts)
FIGURES = ("analysis_modes.png", "analysis_passivity.png", "analysis_nu.png", "analysis_closed_loop.png")
#: the closed loops of the report: key, law, μ, â (None: the true parameters)
LAWS = (
    ("fixed_0.99", "fixed", 0.99, None),
    ("fixed_1", "fixed", 1.0, None),
    ("adaptive_a", "adaptive", 0.99, None),
    ("adaptive_0", "adaptive", 0.99, np.zeros(10)),
)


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
    Figure = _matplotlib()[0]
    fig = Figure(figsize=(10, 4), layout="constrained")
    a1, a2 = fig.subplots(1, 2)
    a1.semilogy(ts, W)
    a1.set_xlabel("t (s) along the manoeuvre")
    a1.set_ylabel("rad/s")
    a1.set_title(f"elastic frequencies, joints {joints}")
    masses = np.logspace(2, np.log10(3e4), 12) if masses is None else np.asarray(masses, dtype=float)
    Wm = frequencies_against_mass(arm, np.r_[traj.joint(T)[0], np.zeros(arm.n_modes)], masses, joints, n_modes)
    a2.loglog(masses, Wm)
    a2.set_xlabel("payload mass (kg)")
    a2.set_title("at θ(T)")
    if path is not None:
        fig.savefig(path, dpi=110)
    return fig


def frequencies_against_mass(arm, q, masses, joints: str = "free", n_modes: int = 8) -> np.ndarray:
    """Elastic natural frequencies at q with the arm's payload scaled to each mass (``Payload.scaled``).

    M(q) is linear in the payload's inertial parameters (the payload is one more rigid body of the
    composite-inertia sum) and ``Payload.scaled`` scales them all with the mass, so
    M(q; m) = M₀(q) + (m / m_p) (M(q; m_p) − M₀(q)) exactly, with M₀ the arm without payload: one more
    arm is built instead of one per mass.  The frequencies are those of :func:`flexpin.analysis.modes`
    (same generalised eigenproblem and rigid-mode threshold).

    Parameters
    ----------
    arm : FlexibleArm
    q : array_like (nq,)
    masses : array_like
        Payload masses (kg); the payload is ``arm.payload`` (``Payload.paper()`` when it has none).
    joints : {"free", "locked"}
    n_modes : int
        Elastic modes returned.

    Returns
    -------
    ndarray (len(masses), n_modes)
        rad/s (NaN where the arm has fewer modes).
    """
    base = arm.payload or Payload.paper()
    d = arm.describe()
    d["payload"] = (
        None
        if arm.payload is not None
        else dict(mass=base.mass, first_moment=base.first_moment.tolist(), inertia=base.inertia.tolist())
    )
    other = arm_from_description(d)
    M_a, M_b = arm.mass_matrix(q), other.mass_matrix(q)
    M_none, M_base = (M_b, M_a) if arm.payload is not None else (M_a, M_b)
    sel = np.arange(arm.nq) if joints == "free" else np.arange(arm.n_joints, arm.nq)
    K = arm.stiffness[np.ix_(sel, sel)]
    from scipy.linalg import eigh  # (deferred for start-up time: scipy.linalg costs ~0.3 s to import)

    out = np.full((len(masses), n_modes), np.nan)
    for i, m in enumerate(np.asarray(masses, dtype=float)):
        M = (M_none + (m / base.mass) * (M_base - M_none))[np.ix_(sel, sel)]
        lam = eigh(K, 0.5 * (M + M.T), eigvals_only=True)
        lam = np.sort(np.where(lam <= RIGID_TOL * max(float(np.abs(lam).max()), 1e-300), 0.0, lam))
        w = np.sqrt(lam[int(np.sum(lam == 0.0)) :])[:n_modes]
        out[i, : w.size] = w
    return out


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

    Figure = _matplotlib()[0]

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


def measure_mass(mass: float, n_configs: int = N_CONFIGS, rtol: float = MU_RTOL) -> dict:
    """The numbers of the section for one payload mass.

    Everything that depends only on a configuration is computed once there and shared: the modes
    (for the transfer, the clamping measure and the frequencies), the transfer G(jω) (affine in μ:
    the indices at μ = 0.99 and 0.5 and both μ* searches), the reference state on the path (all
    four closed loops and the open loop), the gains (per μ).

    Parameters
    ----------
    mass : float
        Payload mass (kg), the paper's payload scaled.
    n_configs : int
        Configurations θ_d(t), t evenly spaced over [0, T].
    rtol : float
        Relative tolerance of the μ* searches.

    Returns
    -------
    dict
        ``t``, ``n_rigid``, ``w1`` (first elastic rad/s at θ(T)), ``clamp`` (tip motion / joint-induced
        tip motion of the first six elastic modes at θ(T)), ``mu_star``, ``mu_practical``,
        ``index99``, ``index50`` (one per configuration), ``mu_star_fine`` (ζ_ev = 0.001 at θ(T)),
        ``nu_end`` (the :class:`~flexpin.analysis.positive_real.PassivityResult` at θ(T), μ = 0.99),
        ``cl`` (:class:`~flexpin.analysis.closed_loop.ClosedLoopEigenvalues` by law) and
        ``open_loop`` (largest Re λ of the uncontrolled arm about the reference).
    """
    arm = _arm(mass)
    traj = CycloidalTrajectory.paper(arm.rigid)
    ts = np.linspace(0.0, traj.T, int(n_configs))
    ms, mp, i99, i50 = (np.empty(ts.size) for _ in range(4))
    for i, t in enumerate(ts):
        q = np.r_[traj.joint(t)[0], np.zeros(arm.n_modes)]
        md = modes(arm, q)
        tf = transfer(arm, q, joints_modes=md)
        r99 = passivity(arm, q, 0.99, transfer=tf)
        i99[i], i50[i] = r99.index, passivity(arm, q, 0.5, transfer=tf).index
        ms[i] = mu_star(arm, q, transfer=tf, rtol=rtol)[0]
        # "passive to within 0.1 %": the largest μ with a normalised index ≥ −1e-3
        mp[i] = mu_star(arm, q, tol=PRACTICAL_TOL, transfer=tf, rtol=rtol)[0]
    # the last configuration is θ(T): its modes, transfer and certificate at μ = 0.99 are the loop's last
    clamp = []
    Jt, Je = arm.tip_jacobians(q)
    for a in range(md.n_rigid, min(md.n_rigid + 6, arm.nq)):
        phi = md.shapes[:, a]
        c = Jt @ phi[:6]
        clamp.append(float(np.linalg.norm(c + Je @ phi[6:]) / np.linalg.norm(c)))
    ms_fine = mu_star(arm, q, transfer=transfer(arm, q, damping_ratio=0.001, joints_modes=md), rtol=rtol)[0]
    states = [path_state(arm, traj, t) for t in ts]
    gains = {}
    cl = {}
    for key, law, mu, ah in LAWS:
        g = gains.get(mu) or gains.setdefault(mu, PaperGains.design(arm.payload, traj, mu=mu))
        cl[key] = closed_loop_eigenvalues(arm, law, mu, ts, trajectory=traj, a_hat=ah, gains=g, states=states)
    open_loop = np.array([linearize(arm, q_, v_, qdd=a_).eigenvalues().real.max() for q_, v_, a_ in states])
    return dict(
        open_loop=open_loop,
        t=ts,
        n_rigid=md.n_rigid,
        w1=float(md.frequencies[md.n_rigid]),
        clamp=clamp,
        mu_star=ms,
        mu_star_fine=ms_fine,
        mu_practical=mp,
        index99=i99,
        index50=i50,
        cl=cl,
        nu_end=r99,
        rtol=float(rtol),
    )


def measure(masses=MASSES, n_configs: int = N_CONFIGS, rtol: float = MU_RTOL) -> dict:
    """All the numbers of the section (:func:`measure_mass` for each mass).

    Parameters
    ----------
    masses : sequence of float
        Payload masses (kg).
    n_configs : int
        Configurations along the manoeuvre.
    rtol : float
        Relative tolerance of the μ* searches.

    Returns
    -------
    dict
        Mass → :func:`measure_mass`.
    """
    return {float(m): measure_mass(float(m), n_configs, rtol) for m in masses}


def passivity_and_modes_section(
    out_dir, masses=MASSES, n_configs: int = N_CONFIGS, rtol: float = MU_RTOL, data: dict | None = None
) -> str:
    """Compute the linear analysis of the paper's manoeuvre and return its markdown section.

    Every sentence is formatted from the numbers just measured (no fixed conclusion).

    Cost.  The first version took ≈ 80 s (21 configurations, 40-step bisections over a Python
    loop of frequencies, every quantity on its own linearisation).  Now each configuration is
    linearised once (:func:`measure_mass`), G(jω) is one stacked solve and affine in μ, the μ*
    searches check verdicts only where they can still fail, to ``rtol`` = 1e-3 of μ*, and 7
    configurations are used: ≈ 1.2 s of measurement and ≈ 2.5–3 s of figures in one process,
    2–3.5 s added to ``flexpin reproduce`` with two workers (its tasks run among the simulations;
    fastest of 3 on two cores).

    Accuracy, measured against 21 configurations (t every 1 s instead of every 3.33 s), 15 000 /
    1 500 / 375 kg.  Unchanged: the modes and clamping at θ(T), μ* at θ(T) with ζ_ev = 0.001, the
    largest μ* along the path (6.4e-3 / 1.41e-3 / 9.19e-4), the practical μ (index ≥ −1e-3) on the
    whole path 0.274 → 0.273 / 0.127 / 0.0906, the worst index at μ = 0.5 (−3.12e-3 → −3.13e-3 at
    15 t), the closed-loop values at rest
    and the signs (fixed μ = 1 positive at every time, the other laws positive somewhere along the
    path, negative at rest).  Moved: the smallest μ* along the path 3.6e-4 → 4.72e-4 (15 t; it lies
    between two of the 7 samples), 4.8e-4 → 4.95e-4, 4.48e-4 unchanged; the worst index at
    μ = 0.99 −0.45 → −0.455 (the 7 samples are not a subset of the 21); the peaks of the largest
    closed-loop real part, which are narrow in t, are under-sampled: fixed μ = 0.99 7.6 → 6.73 /
    0.69 → 0.669 / 0.163, adaptive â = 0 6.04 → 5.17 / 0.592 → 0.582 / 0.442 → 0.102, the smallest
    for fixed μ = 1 1.4 → 2.3 (15 t), the uncontrolled arm's largest 1.98 → 1.82 (15 t); the counts
    "positive at k of n times" are per sample (9 of 21 → 2 of 7 for fixed μ = 0.99, 15 t).  The
    rtol of the μ* searches changes no printed digit (21 configurations, 40 plain bisection steps
    against rtol = 1e-3: the same section).  Pass ``n_configs=21`` for the finer sampling.

    Parameters
    ----------
    out_dir : path-like
        Folder for the figures (:data:`FIGURES`).
    masses : tuple of float
        Payload masses (kg).
    n_configs : int
        Configurations θ_d(t) along the manoeuvre (t evenly spaced over [0, T]).
    rtol : float
        Relative tolerance of the μ* searches (:func:`flexpin.analysis.mu_star`).
    data : dict, optional
        :func:`measure` output, if already computed (e.g. in worker processes); then ``masses``,
        ``n_configs`` and ``rtol`` are ignored.

    Returns
    -------
    str
        The markdown of the "Passivity and modes" section.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    data = measure(masses, n_configs, rtol) if data is None else data
    for name in FIGURES:
        write_figure(name, out, data)
    return section_markdown(data)


def write_figure(name: str, out_dir, data: dict | None = None) -> Path:
    """Draw one of the section's :data:`FIGURES` (each can go to its own worker process).

    Parameters
    ----------
    name : str
        One of :data:`FIGURES`.
    out_dir : path-like
        Folder (exists).
    data : dict, optional
        :func:`measure` output; ``analysis_modes.png`` needs only the first mass (``MASSES[0]`` when
        ``data`` is None), the others need it.

    Returns
    -------
    Path
        The PNG written.
    """
    path = Path(out_dir) / name
    if name == FIGURES[0]:
        arm0 = _arm(next(iter(data)) if data else MASSES[0])
        plot_modes(arm0, CycloidalTrajectory.paper(arm0.rigid), "free", path)
    elif name == FIGURES[1]:
        Figure = _matplotlib()[0]
        fig = Figure(figsize=(8, 4), layout="constrained")
        ax = fig.add_subplot()
        for m, d in data.items():
            ax.plot(d["t"], d["mu_star"], marker=".", label=f"{m:g} kg")
        ax.set_yscale("log")
        ax.set_xlabel("t (s), configuration θ_d(t)")
        ax.set_ylabel("μ* (largest passive μ)")
        ax.legend()
        fig.savefig(path, dpi=110)
    elif name == FIGURES[2]:
        m0 = next(iter(data))
        plot_nu(data[m0]["nu_end"], path, f"θ(T), {m0:g} kg")
    elif name == FIGURES[3]:
        plot_max_real([c for d in data.values() for c in d["cl"].values()], path)
    else:
        raise InputError(f"write_figure: unknown figure {name!r}; expected one of {FIGURES}")
    return path


def summary_numbers(data: dict) -> dict:
    """The section's numbers as plain lists (for ``summary.json``).

    Parameters
    ----------
    data : dict
        Mass → :func:`measure_mass`.

    Returns
    -------
    dict
        ``masses`` and, per mass (key ``f"{mass:g}"``), the :func:`measure_mass` numbers with
        ``cl`` reduced to the largest real part per law and time, ``nu_end`` to its index.
    """
    out = {"masses": [float(m) for m in data]}
    for m, d in data.items():
        e = {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in d.items() if k not in ("cl", "nu_end")}
        e["cl_max_real"] = {k: c.max_real.tolist() for k, c in d["cl"].items()}
        e["index99_end"] = float(d["nu_end"].index)
        out[f"{m:g}"] = e
    return out


def section_markdown(data: dict) -> str:
    """The markdown of the section from :func:`measure` output, every number formatted from it.

    Parameters
    ----------
    data : dict
        Mass → :func:`measure_mass`.

    Returns
    -------
    str
    """
    masses = list(data)
    d0 = data[masses[0]]
    ts = d0["t"]
    L = [
        "## Passivity and modes",
        "",
        f"Linear analysis (`flexpin.analysis`) of the truth model about the paper's manoeuvre at {ts.size} "
        f"configurations θ_d(t), t = {ts[0]:g} … {ts[-1]:g} s every {ts[1] - ts[0] if ts.size > 1 else 0:.3g} s, "
        f"μ* searched to {d0.get('rtol', MU_RTOL):g} of itself.  Skip it with `flexpin reproduce --no-analysis`.",
        "",
    ]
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
    L += [""] + [f"![{alt}]({f})" for alt, f in zip(("frequencies", "mu*", "nu", "closed loop"), FIGURES)] + [""]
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

    Figure = _matplotlib()[0]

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
