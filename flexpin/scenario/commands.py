"""``flexpin run`` and ``flexpin check``: scenario files (or the flags alone) on the command line."""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from typing import Any


from .. import viz
from ..errors import FlexpinError, InputError, SimulationDiverged
from . import validate as V
from .interrupts import SIGNAL_EXIT
from ..viz import meshcat_server
from .load import load_scenario, packaged_scenarios, scenario_from_dict
from .checks import check_scenario, output_dir
from .runner import RunInterrupted, run
from .schema import CONTROLLERS, Scenario


# ============================================================================ command line
def _flag_overrides(args) -> dict:
    o: dict[str, Any] = {}
    if getattr(args, "controller", None):
        o["controller"] = {"kind": args.controller}
    if getattr(args, "payload_mass", None) is not None:
        o["payload"] = {"mass": args.payload_mass}
    if getattr(args, "t_final", None) is not None:
        o["t_final"] = args.t_final
    return o


def scenario_from_args(args) -> Scenario:
    """The Scenario of ``flexpin run``/``check`` arguments: the file (if any) with the flags
    merged over it, or — without a file — the paper's defaults with the flags."""
    o = _flag_overrides(args)
    if args.scenario:
        sc = load_scenario(args.scenario, o)
        changed = [f for f, k in (("--controller", "controller"), ("--payload-mass", "payload")) if k in o]
        if sc.cases and changed:
            raise InputError(
                f"{changed[0]}: not allowed with a sweep scenario (its cases would keep their "
                f"names but not their meaning); edit the [[cases]] instead"
            )
        if changed:  # the file's name no longer says what runs: name the result after the run
            name = f"{sc.name}_{sc.controller.kind}_{sc.payload.mass:g}kg".replace("+", "")
            sc = replace(sc, name=name, output=replace(sc.output, name=None))
        return sc
    if "controller" not in o:
        raise InputError("scenario: give a SCENARIO.toml or --controller {pd,fixed,adaptive}")
    mass = 15000.0 if args.payload_mass is None else args.payload_mass
    o["name"] = f"{args.controller}_{mass:g}kg".replace("+", "")  # as flexpin.experiment.case_name
    return scenario_from_dict(o, source=None)


def _status_line(res, files) -> str:
    name = (res.meta or {}).get("name", "run")
    where = f" -> {', '.join(str(f) for f in files)}" if files else ""
    if res.status == "ok":
        return f"{name}: ok, t = {res.t_end:g} s{where}"
    kept = f"data up to t = {res.t_end:.4g} s kept" + (f" in {', '.join(str(f) for f in files)}" if files else "")
    if res.status == "diverged":
        return f"{name}: UNSTABLE ({V.one_line(res.message)}); {kept}"
    return f"{name}: FAILED ({V.one_line(res.message)}; last good time t = {res.t_end:.4g} s); {kept}"


def _viewer_ports() -> tuple[int, int]:
    """(first port, how many are tried) of the viewer's live server."""
    return int(meshcat_server.DEFAULT_PORT), int(meshcat_server.PORT_TRIES)


def _view(results, arms, port, hold) -> None:
    """Play each result in meshcat (one server per result) until Ctrl-C or ``hold`` seconds."""
    views = []
    try:
        for res, arm in zip(results, arms):
            live = viz.play(res, arm=arm, port=port, title=str((res.meta or {}).get("name", "")))
            views.append(live)
            server = getattr(live, "server", None)
            if server is not None and getattr(server, "moved", False):
                print(f"port {server.requested_port} is in use; using {server.port}", file=sys.stderr)
            print(f"view {(res.meta or {}).get('name', '')}: open {live.url}", flush=True)
        print("Ctrl-C to stop the viewer" if hold is None else f"serving for {hold:g} s", file=sys.stderr, flush=True)
        try:
            if hold is not None:
                time.sleep(hold)
            else:
                while True:
                    time.sleep(3600)
        except KeyboardInterrupt:
            pass
    finally:
        for live in views:
            live.close()


def _cmd_run(args) -> int:
    try:
        sc = scenario_from_args(args)
        if args.view:
            first, tries = _viewer_ports()
            V.check_port_free(first if args.port is None else args.port, "--port", tries=tries)
        d = output_dir(sc, args.out)
        if d is None:
            raise InputError('output.dir: not set: give --out DIR or [output] dir = "..." in the scenario')
        prepared = check_scenario(sc, args.out)
    except FlexpinError as exc:
        print(f"flexpin: error: {V.one_line(exc)}", file=sys.stderr)
        return 2
    if not args.quiet:
        for c in sc.expand():
            print(f"running {c.summary()}", file=sys.stderr)
    try:
        out = run(sc, out=d, progress=not args.quiet, prepared=prepared)
    except RunInterrupted as exc:
        print(f"flexpin: {exc}", file=sys.stderr)
        return SIGNAL_EXIT.get(exc.signum, 130)
    except SimulationDiverged as exc:  # a run_case that raises instead of returning status "diverged"
        print(
            f"flexpin: UNSTABLE: {V.one_line(exc)} (t = {exc.t:.4g} s; no data returned, nothing written)",
            file=sys.stderr,
        )
        return 1
    except FlexpinError as exc:
        print(f"flexpin: error: {V.one_line(exc)}", file=sys.stderr)
        return 2
    results = out if isinstance(out, list) else [out]
    code = 0
    for res in results:
        name = (res.meta or {}).get("name", "run")
        files = sorted(d.glob(f"{name}.npz")) + sorted(d.glob(f"{name}_*.csv"))
        print(_status_line(res, files))
        if res.status != "ok":
            code = 1
    if args.view:
        try:
            _view(results, [p.arm for p in prepared], args.port, args.hold)
        except (FlexpinError, OSError, RuntimeError) as exc:
            print(f"flexpin: error: --view: {V.one_line(exc)} (the result files were written to {d})", file=sys.stderr)
            return 2
        except KeyboardInterrupt:
            pass
    return code


def _cmd_check(args) -> int:
    try:
        sc = scenario_from_args(args)
        check_scenario(sc, args.out)
    except FlexpinError as exc:
        print(f"flexpin: error: {V.one_line(exc)}", file=sys.stderr)
        return 2
    n = len(sc.expand())
    print(f"{sc.source or sc.name}: ok ({n} case{'s' if n != 1 else ''}; nothing run)")
    for c in sc.expand():
        print(f"  {c.summary()}")
    return 0


def _positive_float(s: str) -> float:
    try:
        return float(s)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {s!r}") from None


def _add_overrides(p: argparse.ArgumentParser) -> None:
    p.add_argument("--controller", choices=CONTROLLERS, help="control law (overrides [controller] kind)")
    p.add_argument(
        "--payload-mass",
        type=_positive_float,
        metavar="M",
        help="payload mass in kg: the paper's payload scaled linearly (overrides [payload])",
    )
    p.add_argument("--t-final", type=_positive_float, metavar="T", help="end time in s (overrides t_final)")
    p.add_argument("--out", metavar="DIR", help="output folder (overrides [output] dir)")


def add_cli(subparsers) -> None:
    """Register ``flexpin run`` and ``flexpin check``."""
    r = subparsers.add_parser(
        "run",
        help="run a scenario file, or one controller on the paper's manoeuvre",
        description="Run SCENARIO.toml (a file, or a packaged name: "
        + ", ".join(packaged_scenarios())
        + "), or with --controller the paper's run with that controller. Flags override the file. "
        "Exit 0 ok, 1 unstable/failed run (data kept), 2 bad input (nothing written), "
        "130/143 interrupted.",
        epilog="examples:\n  flexpin run --controller adaptive --out out        # the paper's adaptive run\n"
        "  flexpin run paper.toml --payload-mass 1500 --out out\n"
        "  flexpin run my.toml --view                          # then animate it in meshcat",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    r.add_argument("scenario", nargs="?", metavar="SCENARIO.toml")
    _add_overrides(r)
    r.add_argument("--quiet", action="store_true", help="no progress bar")
    r.add_argument("--view", action="store_true", help="animate the result in meshcat after the run")
    r.add_argument(
        "--port",
        type=int,
        metavar="PORT",
        help="first meshcat web port tried by --view (default 7000; a busy one moves on to the next)",
    )
    r.add_argument(
        "--hold",
        type=float,
        metavar="SECONDS",
        help="with --view: serve for this long, then exit (default: until Ctrl-C)",
    )
    r.set_defaults(func=_cmd_run)
    c = subparsers.add_parser(
        "check",
        help="validate a scenario file without running it",
        description="Every check of `flexpin run` (file, keys, values, URDF, names, "
        "singular paths, output folder) without simulating or writing.",
        epilog="example:\n  flexpin check my.toml --out out",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    c.add_argument("scenario", nargs="?", metavar="SCENARIO.toml")
    _add_overrides(c)
    c.set_defaults(func=_cmd_check)
