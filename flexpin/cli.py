"""The ``flexpin`` command.  Each subcommand lives in the module that does the work; this file
only assembles them.  Exit codes: 0 ok, 1 a run was unstable/diverged, 2 bad input.
"""
from __future__ import annotations

import argparse
import gc
import json
import sys

from .errors import FlexpinError

EXIT_OK, EXIT_UNSTABLE, EXIT_BAD_INPUT = 0, 1, 2


def _table2(args) -> int:
    from .arm import srms
    from .trajectory import TABLE2_PAPER, CycloidalTrajectory, table2

    arm = srms(flexible=False)
    vals = table2(CycloidalTrajectory.paper(arm.rigid))
    if args.json:
        print(json.dumps({k: {"paper": TABLE2_PAPER[k][0], "model": vals[k], "unit": TABLE2_PAPER[k][1]}
                          for k in vals}, indent=2))
        return EXIT_OK
    print("Table 2: maximum absolute values of the prescribed trajectory")
    print(f"{'quantity':>10} {'paper':>9} {'flexpin':>10}  unit")
    for k, v in vals.items():
        p, unit = TABLE2_PAPER[k]
        print(f"{'|' + k + '|':>10} {p:>9g} {v:>10.4f}  {unit}")
    return EXIT_OK


def _compile(args) -> int:
    from . import _aot

    def log(msg: str) -> None:
        print(f"flexpin compile: {msg}", file=sys.stderr)

    if not _aot.enabled():
        print("flexpin compile: FLEXPIN_AOT=0 is set: the ahead-of-time kernels are off", file=sys.stderr)
        return EXIT_BAD_INPUT
    if _aot.ready() and not args.force:
        print(f"flexpin compile: up to date: {_aot.module_path()}")
        return EXIT_OK
    if _aot._State.error:
        log(f"the module in place does not load ({_aot._State.error}): rebuilding")
    try:
        path = _aot.locked_build(log, announce="recording the paper's runs, then compiling their "
                                                           "kernels ahead of time (about 40 s; the first use "
                                                           "of numba adds 2-3 min)")
    except _aot.BuildError as exc:
        log(str(exc))
        return EXIT_UNSTABLE
    except _aot._Terminated:
        log("terminated")
        return 143
    if path is None:
        return EXIT_UNSTABLE
    print(path)
    return EXIT_OK


#: commands after which a missing ahead-of-time module is built (once; see flexpin._aot)
_BUILDS_AOT = ("run", "reproduce")


def _after_command(args, code: int) -> int:
    """Build the ahead-of-time module after a ``run`` or ``reproduce`` when it is missing; the
    command's exit code, or 130/143 when the build was interrupted."""
    if getattr(args, "command", None) not in _BUILDS_AOT or getattr(args, "_stub", False) or getattr(args, "view", False):
        return code
    from . import _aot

    def log(msg: str) -> None:
        print(f"flexpin: {msg}", file=sys.stderr)

    try:
        _aot.ensure_built(log)
    except _aot.BuildError as exc:
        log(f"{exc} (not retried after later commands; `flexpin compile` retries)")
    except KeyboardInterrupt:   # the command's own work is done and written
        log("ahead-of-time build interrupted (it is tried again after the next run)")
        return 130
    except _aot._Terminated:
        log("ahead-of-time build terminated (it is tried again after the next run)")
        return 143
    except Exception as exc:   # noqa: BLE001  (the command succeeded: never a traceback for this extra)
        log(f"ahead-of-time build failed ({type(exc).__name__}: {exc})")
    return code


def _not_implemented(name: str, module: str):
    def run(args) -> int:
        print(f"flexpin {name}: not implemented yet (flexpin.{module} is not part of this build)", file=sys.stderr)
        return EXIT_BAD_INPUT

    return run


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every subcommand registered."""
    p = argparse.ArgumentParser(prog="flexpin", description=__doc__.split("\n")[0])
    sub = p.add_subparsers(dest="command", required=True)
    t2 = sub.add_parser("table2", help="print the paper's Table 2 beside the model's values")
    t2.add_argument("--json", action="store_true", help="machine-readable output")
    t2.set_defaults(func=_table2)
    cp = sub.add_parser("compile", help="compile the kernels ahead of time (fast start-up of later commands)")
    cp.add_argument("--force", action="store_true", help="rebuild even when up to date")
    cp.set_defaults(func=_compile)
    # subcommands owned by other modules: each module's add_cli(sub) registers its own
    import importlib

    planned = {"experiment": ("reproduce",), "scenario": ("run", "check"), "viz": ("view",)}
    for mod, commands in planned.items():
        try:
            m = importlib.import_module(f"flexpin.{mod}")
        except ImportError as exc:  # a module not written yet must not break the others
            if f"flexpin.{mod}" not in str(exc):
                raise
            for name in commands:
                sp = sub.add_parser(name, help="not implemented yet")
                sp.set_defaults(func=_not_implemented(name, mod), _stub=True)
            continue
        if hasattr(m, "add_cli"):
            m.add_cli(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``flexpin`` console script."""
    parser = build_parser()
    args, extra = parser.parse_known_args(argv)
    if extra and not getattr(args, "_stub", False):
        parser.error(f"unrecognized arguments: {' '.join(extra)}")
    try:
        code = int(args.func(args) or 0)
        if code in (EXIT_OK, EXIT_UNSTABLE):
            code = _after_command(args, code)
        return code
    except FlexpinError as exc:
        print(f"flexpin: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("flexpin: interrupted", file=sys.stderr)
        return 130


def console() -> int:
    """The ``flexpin`` console script: :func:`main` in a process that exits after it.

    The objects of the imports (~26 000: numpy, Pinocchio, flexpin) and, at the end, those of
    the command are moved out of the garbage collector's reach (``gc.freeze``): its passes
    over them are wasted in a process that exits after the command (the exit of a
    ``flexpin run`` took 35 ms, 14 ms frozen).  atexit handlers and ``weakref.finalize``
    callbacks still run."""
    gc.freeze()
    code = main()
    gc.freeze()
    return code


if __name__ == "__main__":
    sys.exit(console())
