"""The ``flexpin`` command.  Each subcommand lives in the module that does the work; this file
only assembles them.  Exit codes: 0 ok, 1 a run was unstable/diverged, 2 bad input.
"""
from __future__ import annotations

import argparse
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
        return int(args.func(args) or 0)
    except FlexpinError as exc:
        print(f"flexpin: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("flexpin: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
