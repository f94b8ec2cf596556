"""The paper's laws as digital controllers: the lowest sampling rate at which each stays stable on
the paper's manoeuvre, and the tracking error against rate (``flexpin digital``).

Each law runs through :class:`flexpin.DigitalLoop` (zero-order hold, the law's own states by
forward Euler).  The boundary is a bisection in log(rate) on screening runs of the first seconds
of the manoeuvre (an unstable sampled loop runs away within milliseconds), confirmed by a run of
the whole manoeuvre at the rate found; the tracking table runs the whole manoeuvre at every listed
rate the law survives and records where it diverges at the others.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from ..control.digital import DigitalLoop
from ..control.paper_laws import CONTROLLERS
from ..errors import InputError
from ..sim.files import atomic_write_text
from .cases import COORDS, run_case
from .summary import case_summary

#: rates of the tracking table (Hz)
RATES = (20000.0, 10000.0, 5000.0, 2000.0, 1000.0, 500.0, 200.0, 100.0, 50.0)
#: the top of the search (Hz)
HIGHEST = 40000.0


def _run(controller: str, rate: float | None, t_final: float) -> dict:
    """One run of the paper's 15 t case at ``rate`` (None: the continuous law): verdict, where it
    stopped, RMS and largest tip position error."""
    res = run_case(controller, t_final=t_final, digital=None if rate is None else DigitalLoop(rate=rate))
    out = dict(
        controller=controller,
        rate=rate,
        t_final=t_final,
        status=res.status,
        t_end=float(res.t_end),
        message=res.message,
    )
    if res.status == "ok":
        s = case_summary(res)
        pos, mx = s["rms_position"], s["max_position"]
        out["rms_position_m"] = float(math.sqrt(sum(pos[c] ** 2 for c in COORDS[:3])))
        out["max_position_error_m"] = float(max(mx[c] for c in COORDS[:3]))
        out["n_samples"] = int(res.stats.get("n_samples", 0))
    return out


def lowest_stable_rate(
    controller: str, lo: float = 50.0, hi: float = HIGHEST, rel_tol: float = 0.02, t_screen: float = 2.0
) -> tuple[float | None, list[dict]]:
    """The lowest rate (Hz) at which ``controller`` survives the first ``t_screen`` seconds, by
    bisection in log(rate) between ``lo`` and ``hi`` to ``rel_tol``.

    Parameters
    ----------
    controller : {"pd", "fixed", "adaptive"}
    lo, hi : float
        The bracket (Hz); ``hi`` must be stable, else None is returned.
    rel_tol : float
        Relative width of the final bracket.
    t_screen : float
        Length of the screening runs (s).

    Returns
    -------
    (float or None, list of dict)
        The rate (the stable end of the final bracket) and every screening run.
    """
    runs = [_run(controller, hi, t_screen)]
    if runs[-1]["status"] != "ok":
        return None, runs
    runs.append(_run(controller, lo, t_screen))
    if runs[-1]["status"] == "ok":
        return lo, runs
    while hi / lo > 1.0 + rel_tol:
        mid = math.sqrt(lo * hi)
        runs.append(_run(controller, mid, t_screen))
        if runs[-1]["status"] == "ok":
            hi = mid
        else:
            lo = mid
    return hi, runs


def _study_one(controller: str, rates, t_final: float, t_screen: float) -> dict:
    rate, screens = lowest_stable_rate(controller, t_screen=t_screen)
    out = dict(controller=controller, boundary_hz=None, screened_hz=rate, screening=screens, confirmed=None)
    out["tracking"] = []
    if rate is not None:  # the whole manoeuvre from the screened boundary up, by 25 % steps
        out["confirming"] = []
        while True:
            full = _run(controller, rate, t_final)
            out["confirming"].append(full)
            if full["status"] == "ok" or rate * 1.25 > HIGHEST:
                break
            rate *= 1.25
        out["confirmed"] = full
        out["boundary_hz"] = rate if full["status"] == "ok" else None
    b = out["boundary_hz"]
    for r in rates:  # below the boundary the screening run says where it diverges
        out["tracking"].append(_run(controller, r, t_final if (b is not None and r >= b) else t_screen))
    out["continuous"] = _run(controller, None, t_final)
    return out


def digital_rate_study(
    controllers=("pd", "fixed", "adaptive"),
    rates=RATES,
    t_final: float = 30.0,
    t_screen: float = 2.0,
    jobs: int = 2,
) -> dict:
    """The lowest stable rate and the tracking error against rate of each law.

    Parameters
    ----------
    controllers : sequence of {"pd", "fixed", "adaptive"}
    rates : sequence of float
        Rates (Hz) of the tracking table.
    t_final : float
        Length of the whole-manoeuvre runs (s).
    t_screen : float
        Length of the screening runs of the bisection (s).
    jobs : int
        Worker processes (one law each).

    Returns
    -------
    dict
        controller → {boundary_hz, screened_hz, screening (the bisection's runs), confirming (the
        whole-manoeuvre runs from the screened rate up), confirmed (the last of them), tracking,
        continuous}.
    """
    for c in controllers:
        if c not in CONTROLLERS:
            raise InputError(f"controllers: {c!r} is not one of {sorted(CONTROLLERS)}")
    rates = [float(r) for r in rates]
    if not rates or min(rates) <= 0:
        raise InputError("rates: give one or more rates > 0 Hz")
    if jobs <= 1 or len(controllers) == 1:
        return {c: _study_one(c, rates, t_final, t_screen) for c in controllers}
    with ProcessPoolExecutor(max_workers=min(jobs, len(controllers))) as ex:
        futs = {c: ex.submit(_study_one, c, rates, t_final, t_screen) for c in controllers}
        return {c: f.result() for c, f in futs.items()}


def _cell(r: dict) -> str:
    if r["status"] == "ok" and r["t_final"] >= 20.0:
        return f"{r['rms_position_m'] * 1e3:.1f} mm"
    if r["status"] == "ok":
        return f"stable for {r['t_final']:g} s"
    return f"diverges at {r['t_end']:.3g} s"


def section_markdown(study: dict) -> str:
    """The "Digital control" section of report.md: every finding from the runs' numbers."""
    lines = ["## Digital control", ""]
    lines.append(
        "Each law sampled at a fixed rate with a zero-order hold (its own states by forward Euler), on "
        "the paper's 15 t manoeuvre.  The boundary is a bisection on 2 s screening runs, then runs of the "
        "whole manoeuvre from that rate up, in 25 % steps, until one stays stable."
    )
    lines.append("")
    for c, s in study.items():
        b = s["boundary_hz"]
        cont = s["continuous"]
        conf = s["confirmed"]
        if b is None and s.get("screened_hz") is None:
            lines.append(f"- **{c}**: no rate up to {HIGHEST / 1e3:g} kHz survives the screening run.")
            continue
        if b is None:
            lines.append(
                f"- **{c}**: survives the screening run from {s['screened_hz']:,.0f} Hz, but no rate up to "
                f"{conf['rate']:,.0f} Hz kept it stable on the whole manoeuvre (there it diverges at "
                f"{conf['t_end']:.3g} s)."
            )
            continue
        msg = f"- **{c}**: stable from {b:,.0f} Hz (T = {1e6 / b:.0f} µs) on the whole manoeuvre"
        if s.get("screened_hz") is not None and b > 1.01 * s["screened_hz"]:
            msg += f" (the screening run survives from {s['screened_hz']:,.0f} Hz; slower growth shows later)"
        if conf is not None and conf["status"] == "ok" and cont["status"] == "ok":
            ratio = conf["rms_position_m"] / cont["rms_position_m"]
            msg += (
                f"; RMS tip position error there {conf['rms_position_m'] * 1e3:.1f} mm against "
                f"{cont['rms_position_m'] * 1e3:.1f} mm for the continuous law ({ratio:.2f}x)"
            )
        lines.append(msg + ".")
    lines += ["", "RMS tip position error against rate:", ""]
    rates = [r["rate"] for r in next(iter(study.values()))["tracking"]]
    lines.append("| law | continuous | " + " | ".join(f"{r:,.0f} Hz" for r in rates) + " |")
    lines.append("|---|---|" + "---|" * len(rates))
    for c, s in study.items():
        cells = [_cell(s["continuous"])] + [_cell(r) for r in s["tracking"]]
        lines.append(f"| {c} | " + " | ".join(cells) + " |")
    bounds = [s["boundary_hz"] for s in study.values() if s["boundary_hz"] is not None]
    if bounds:
        below = sorted(r for r in rates if r < min(bounds))
        sentence = f"The most demanding law needs {max(bounds):,.0f} Hz"
        if len(below) == 1:
            sentence += f"; none is stable at {below[0]:,.0f} Hz"
        elif below:
            sentence += f"; none is stable at the listed rates from {below[0]:,.0f} to {below[-1]:,.0f} Hz"
        lines += ["", sentence + "."]
    return "\n".join(lines) + "\n"


def write_study(out_dir, study: dict) -> list[str]:
    """Write ``digital.json`` and ``report.md`` (the section) into ``out_dir``; returns the paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / "digital.json", json.dumps(study, indent=1))
    atomic_write_text(
        out / "report.md", "# flexpin: the paper's laws as digital controllers\n\n" + section_markdown(study)
    )
    return [str(out / "digital.json"), str(out / "report.md")]


def _cli_digital(args) -> int:
    controllers = [c.strip() for c in args.controllers.split(",") if c.strip()]
    rates = [float(r) for r in args.rates.split(",")] if args.rates else list(RATES)
    t0 = time.perf_counter()
    study = digital_rate_study(controllers, rates, t_final=args.t_final, t_screen=args.t_screen, jobs=args.jobs)
    files = write_study(args.out, study)
    for c, s in study.items():
        b = s["boundary_hz"]
        print(f"{c:9s}: lowest stable rate {'none found' if b is None else f'{b:,.0f} Hz'}")
    print(f"flexpin digital: {len(files)} files in {args.out} ({time.perf_counter() - t0:.0f} s)")
    return 0


def add_cli(sub) -> None:
    """Register ``flexpin digital``."""
    p = sub.add_parser(
        "digital",
        help="the paper's laws as digital controllers: lowest stable rate, tracking error against rate",
        description="Runs PD, fixed-parameter and adaptive control on the paper's 15 t manoeuvre sampled "
        "at fixed rates (zero-order hold): a bisection for each law's lowest stable rate, confirmed on "
        "the whole manoeuvre, and the RMS tip error at each rate; writes report.md and digital.json. "
        "The laws' fast pole (their (1 - mu) J^T K_d J theta_dot term, near -1.6e4 1/s) sets the "
        "boundary, so the stable runs sample at ~10 kHz: several minutes on two cores.",
        epilog="example:\n  flexpin digital --out digital --controllers pd,fixed --t-final 30",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--controllers", default="pd,fixed,adaptive", help="comma-separated laws (default all three)")
    p.add_argument("--rates", default=None, help=f"comma-separated rates in Hz of the table (default {RATES})")
    p.add_argument("--t-final", type=float, default=30.0, help="length of the whole-manoeuvre runs (s)")
    p.add_argument("--t-screen", type=float, default=2.0, help="length of the bisection's screening runs (s)")
    p.add_argument("--jobs", type=int, default=2, help="worker processes (default 2)")
    p.set_defaults(func=_cli_digital)
