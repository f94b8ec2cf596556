"""``flexpin sweep`` and ``flexpin study``."""

from __future__ import annotations

import argparse
import sys

from ..errors import FlexpinError
from ..scenario import validate as V
from ..scenario.interrupts import SIGNAL_EXIT
from .sweeping import SweepIncomplete, SweepInterrupted, sweep

__all__ = ["add_cli"]


def _positive_int(s: str) -> int:
    try:
        return int(s)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {s!r}") from None


def _positive_float(s: str) -> float:
    try:
        return float(s)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {s!r}") from None


def _summary_line(res) -> str:
    t = res.table
    n = len(t)
    stable = int((t["verdict"] == "stable").sum()) if n else 0
    line = (
        f"{n} run{'s' if n != 1 else ''} ({len(res.ran)} run now on {res.backend}, {res.wall_s:.1f} s): "
        f"{stable} stable, {n - stable} unstable or failed -> {res.out / 'runs.parquet'}, {res.out / 'runs.csv'}"
    )
    for case, b in res.search.items():
        if b.get("found"):
            line += (
                f"\n{case}: {b['field']} boundary between {b['stable']:.6g} (stable) and {b['unstable']:.6g} (unstable)"
            )
        else:
            line += f"\n{case}: no boundary found ({b.get('reason')})"
    return line


def _cmd_sweep(args) -> int:
    try:
        res = sweep(
            args.scenario,
            args.out,
            workers=args.workers,
            scheduler=args.scheduler,
            runs=args.runs,
            t_final=args.t_final,
            resume=args.resume,
            progress=not args.quiet,
        )
    except SweepInterrupted as exc:
        print(f"flexpin: {exc}", file=sys.stderr)
        return SIGNAL_EXIT.get(exc.signum, 130)
    except SweepIncomplete as exc:
        print(f"flexpin: {exc}", file=sys.stderr)
        return 1
    except FlexpinError as exc:
        print(f"flexpin: error: {V.one_line(exc)}", file=sys.stderr)
        return 2
    print(_summary_line(res))
    return 0


def _cmd_study(args) -> int:
    from .studies import STUDIES, run_studies

    only = None
    if args.only:
        only = [s.strip() for s in args.only.split(",") if s.strip()]
        bad = [s for s in only if s not in STUDIES]
        if bad:
            print(f"flexpin: error: --only: unknown study {bad[0]!r}; studies: {', '.join(STUDIES)}", file=sys.stderr)
            return 2
    try:
        rep = run_studies(
            args.out,
            only=only,
            workers=args.workers,
            scheduler=args.scheduler,
            runs=args.runs,
            t_final=args.t_final,
            resume=args.resume,
            progress=not args.quiet,
        )
    except SweepInterrupted as exc:
        print(f"flexpin: {exc}", file=sys.stderr)
        return SIGNAL_EXIT.get(exc.signum, 130)
    except SweepIncomplete as exc:
        print(f"flexpin: {exc}", file=sys.stderr)
        return 1
    except FlexpinError as exc:
        print(f"flexpin: error: {V.one_line(exc)}", file=sys.stderr)
        return 2
    print(f"studies written: {rep}")
    return 0


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", required=True, metavar="DIR", help="the sweep folder (records, table, plots)")
    p.add_argument("--workers", type=_positive_int, metavar="N", help="local processes (default: all cores)")
    p.add_argument("--scheduler", metavar="ADDRESS", help="run on a Dask cluster, e.g. tcp://host:8786")
    p.add_argument("--runs", type=_positive_int, metavar="N", help="keep the first N draws (same seeds)")
    p.add_argument("--t-final", type=_positive_float, metavar="T", help="end time of every run, s")
    p.add_argument("--resume", action="store_true", help="run only the runs missing in DIR")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def add_cli(subparsers) -> None:
    """Register ``flexpin sweep`` and ``flexpin study``."""
    s = subparsers.add_parser(
        "sweep",
        help="run a scenario's [sweep]: a grid, a Monte-Carlo or a bisection search",
        description="Run every run of SCENARIO.toml's [sweep] table (a file, or a packaged name: "
        "payload-montecarlo, payload-boundary, boom-stiffness) on a local process pool or a Dask "
        "cluster; DIR gets one record per run as it finishes, then runs.parquet, runs.csv and plots. "
        "Exit 0 done, 1 runs lost with their workers (finished ones kept), 2 bad input (nothing run), "
        "130/143 interrupted (finished runs kept; --resume runs the rest).",
        epilog="examples:\n  flexpin sweep payload-montecarlo --out mc --runs 50\n"
        "  flexpin sweep payload-boundary --out pb --scheduler tcp://10.0.0.5:8786\n"
        "  flexpin sweep my.toml --out s --resume           # after a Ctrl-C",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    s.add_argument("scenario", metavar="SCENARIO.toml")
    _common(s)
    s.set_defaults(func=_cmd_sweep)
    st = subparsers.add_parser(
        "study",
        help="the uncertain-payload studies: stability boundary, boom stiffness, payload Monte-Carlo",
        description="Run the packaged studies (payload-boundary, boom-stiffness, payload-montecarlo) "
        "into DIR/<study>/ and write DIR/report.md, whose findings are computed from the runs.",
        epilog="example:\n  flexpin study --out studies --only boundary,stiffness",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    _common(st)
    st.add_argument("--only", metavar="LIST", help="comma-separated: boundary, stiffness, montecarlo")
    st.set_defaults(func=_cmd_study)
