"""``flexpin modes`` and ``flexpin passivity``: the linear analysis from the command line.

Temporary home (moved at merge); registered through :func:`add_cli`.  Exit codes as the other
commands: 0 ok, 2 bad input (one line naming the field).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from ..analysis.modal import modes
from ..analysis.positive_real import mu_star, passivity
from ..errors import InputError
from ..experiment.passivity_report import plot_modes, plot_nu
from ..model.presets import arm_from_description
from .load import load_scenario
from .checks import prepare


def _setup(args):
    """(arm, trajectory, label) of the scenario (the packaged "paper" one by default)."""

    prep = prepare(load_scenario(args.scenario or "paper"))[0]
    arm, traj = prep.arm, prep.trajectory
    if args.payload_mass is not None:
        m = args.payload_mass
        if not (np.isfinite(m) and m > 0):
            raise InputError(f"--payload-mass: must be a finite number > 0 kg, got {m!r}")
        d = arm.describe()
        pl = arm.payload.scaled(m) if arm.payload is not None else None
        if pl is None:
            raise InputError("--payload-mass: the scenario's arm carries no payload to scale")
        d["payload"] = dict(
            mass=pl.mass,
            first_moment=pl.first_moment.tolist(),
            inertia=pl.inertia.tolist(),
            length=pl.length,
            radius=pl.radius,
        )
        arm = arm_from_description(d)
    return arm, traj


def _path_configs(arm, traj, k: int = 21) -> tuple[np.ndarray, list[np.ndarray]]:
    T = float(getattr(traj, "T", 20.0))
    ts = np.linspace(0.0, T, k)
    qs = [np.r_[traj.joint(t)[0], np.zeros(arm.n_modes)] for t in ts]
    return ts, qs


def _out_dir(args) -> Path:
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    return out


def _modes(args) -> int:

    arm, traj = _setup(args)
    _, qs = _path_configs(arm, traj)
    md = modes(arm, qs[-1], args.joints)
    path = _out_dir(args) / "modes.png"
    plot_modes(arm, traj, args.joints, path)
    rows = md.table()
    if args.json:
        print(
            json.dumps(
                dict(
                    joints=args.joints,
                    payload_mass=None if arm.payload is None else arm.payload.mass,
                    configuration="theta(T)",
                    modes=rows,
                    plot=str(path),
                ),
                indent=2,
            )
        )
        return 0
    mass = "none" if arm.payload is None else f"{arm.payload.mass:g} kg"
    print(f"Modes at theta(T), joints {args.joints}, payload {mass}")
    print(f"{'mode':>4} {'rad/s':>11} {'Hz':>10}  {'link':<8} dominant coordinate")
    for r in rows:
        print(f"{r['mode']:>4} {r['rad_s']:>11.4f} {r['hz']:>10.4f}  {r['link']:<8} {r['dominant']}")
    print(f"plot: {path}")
    return 0


def _passivity(args) -> int:

    arm, traj = _setup(args)
    mu = args.mu
    if not (np.isfinite(mu) and 0.0 <= mu <= 1.0):
        raise InputError(f"--mu: must lie in [0, 1], got {mu!r}")
    ts, qs = _path_configs(arm, traj)
    res = [passivity(arm, q, mu) for q in qs]
    worst = int(np.argmin([r.index for r in res]))
    ms = [mu_star(arm, q)[0] for q in qs]
    path = _out_dir(args) / "passivity.png"
    plot_nu(res[worst], path, f"t = {ts[worst]:.1f} s")
    r = res[worst]
    if args.json:
        print(
            json.dumps(
                dict(
                    mu=mu,
                    passive=all(x.passive for x in res),
                    index=r.index,
                    worst_t=float(ts[worst]),
                    violations=r.violations,
                    mu_star_min=float(np.nanmin(ms)),
                    damping_ratio=r.damping_ratio,
                    index_along_path=[x.index for x in res],
                    t=ts.tolist(),
                    plot=str(path),
                ),
                indent=2,
            )
        )
        return 0
    verdict = "passive" if all(x.passive for x in res) else "NOT passive"
    print(f"J_theta^-T tau -> rho_dot_mu, mu = {mu:g}, {len(ts)} configurations of the path: {verdict}")
    print(f"passivity index (min over omega of lambda_min(G+G^H)/(2|G|)): worst {r.index:.3e} at t = {ts[worst]:.1f} s")
    for b in r.violations[:8]:
        print(
            f"  violated {b['omega_lo']:.4g}-{b['omega_hi']:.4g} rad/s, worst {b['nu_worst']:.3e} at "
            f"{b['omega_worst']:.4g} rad/s (elastic mode {b['mode']}, {b['mode_rad_s']:.4g} rad/s)"
        )
    print(f"largest passive mu along the path: {np.nanmin(ms):.4g} (evaluated with modal damping {r.damping_ratio:g})")
    print(f"plot: {path}")
    return 0


def add_cli(subparsers) -> None:
    """Register ``modes`` and ``passivity`` on the ``flexpin`` parser's subparsers."""
    for name, fn, hlp in (
        ("modes", _modes, "natural frequencies of the linearised arm"),
        ("passivity", _passivity, "passivity certificate of the mu-tip map"),
    ):
        example = (
            "flexpin modes --payload-mass 1500 --joints locked"
            if name == "modes"
            else "flexpin passivity --mu 0.5 --payload-mass 375 --json"
        )
        p = subparsers.add_parser(
            name,
            help=hlp,
            description=hlp[0].upper() + hlp[1:] + " at the paper's "
            "configuration (or a scenario's), with a plot written beside the table.",
            epilog=f"example:\n  {example}",
            formatter_class=argparse.RawDescriptionHelpFormatter,
        )
        p.add_argument("scenario", nargs="?", default=None, help="scenario TOML (the paper's by default)")
        p.add_argument("--payload-mass", type=float, default=None, help="scale the payload to this mass (kg)")
        p.add_argument("--json", action="store_true", help="machine-readable output")
        p.add_argument("--out", default=".", help="folder for the plot (default: the current one)")
        if name == "modes":
            p.add_argument("--joints", choices=("free", "locked"), default="free")
        else:
            p.add_argument("--mu", type=float, default=0.99)
        p.set_defaults(func=fn)
