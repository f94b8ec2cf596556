"""The ``flexpin`` command: one subcommand per job, each implemented in the layer that does it.

Exit codes (:mod:`flexpin.errors`): 0 ok, 1 a run was unstable/diverged, 2 bad input.
"""

from __future__ import annotations

import argparse
import gc
import json
import sys
import time

from ._kernels._cache import clear_cache
from .control.trajectory import TABLE2_PAPER, CycloidalTrajectory, table2
from .errors import EXIT_BAD_INPUT, EXIT_OK, EXIT_UNSTABLE, FlexpinError
from .experiment import add_cli as add_experiment_cli
from .experiment.digital_rates import add_cli as add_digital_cli
from .experiment.warmup import compile_kernels
from .model.presets import srms
from .scenario import add_cli as add_scenario_cli
from .scenario.analysis_commands import add_cli as add_analysis_cli
from .study.commands import add_cli as add_study_cli
from .viz import add_cli as add_viz_cli

__all__ = ["main", "console", "build_parser", "EXIT_OK", "EXIT_UNSTABLE", "EXIT_BAD_INPUT"]

_RAW = argparse.RawDescriptionHelpFormatter


def _table2(args) -> int:
    arm = srms(flexible=False)
    vals = table2(CycloidalTrajectory.paper(arm.rigid))
    if args.json:
        print(
            json.dumps(
                {k: {"paper": TABLE2_PAPER[k][0], "model": vals[k], "unit": TABLE2_PAPER[k][1]} for k in vals}, indent=2
            )
        )
        return EXIT_OK
    print("Table 2: maximum absolute values of the prescribed trajectory")
    print(f"{'quantity':>10} {'paper':>9} {'flexpin':>10}  unit")
    for k, v in vals.items():
        p, unit = TABLE2_PAPER[k]
        print(f"{'|' + k + '|':>10} {p:>9g} {v:>10.4f}  {unit}")
    return EXIT_OK


def _compile(args) -> int:
    """Compile the kernels now (numba's on-disk cache), split between two processes as a first
    ``flexpin reproduce`` does (:func:`flexpin.experiment.warmup.compile_kernels`, which the
    editable install also runs), so that the first real command does not wait for them."""
    if args.force:
        removed = clear_cache()
        print(f"flexpin compile: cleared {removed} cached kernel files", file=sys.stderr)
    t0 = time.perf_counter()
    plant, step = compile_kernels()
    print(
        f"flexpin compile: the kernels are in numba's cache after {time.perf_counter() - t0:.1f} s "
        f"(the two halves {plant:.1f} s and {step:.1f} s; a second or two when they were already)"
    )
    return EXIT_OK


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every subcommand registered."""
    p = argparse.ArgumentParser(
        prog="flexpin",
        description="Simulate and control flexible-link manipulators carrying large, uncertain payloads "
        "(Damaren 1996, the Space Shuttle arm with a 15 t payload).",
        epilog="examples:\n"
        "  flexpin reproduce --out results                     # the paper's section 4, figures, report\n"
        "  flexpin run --controller adaptive --out out         # one run\n"
        "  flexpin view out/adaptive_15000kg.npz --html r.html # its 3-D replay\n"
        "\nexit codes: 0 ok, 1 a run was unstable/diverged, 2 bad input; "
        "`flexpin COMMAND --help` for each command.",
        formatter_class=_RAW,
    )
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    t2 = sub.add_parser(
        "table2",
        help="print the paper's Table 2 beside the model's values",
        description="The maximum absolute values of the paper's prescribed trajectory (Table 2) "
        "beside those of flexpin's SRMS model.",
        epilog="example:\n  flexpin table2 --json",
        formatter_class=_RAW,
    )
    t2.add_argument("--json", action="store_true", help="machine-readable output")
    t2.set_defaults(func=_table2)
    cp = sub.add_parser(
        "compile",
        help="compile the numba kernels now (later commands start without waiting)",
        description="Compiles flexpin's kernels into numba's on-disk cache, split between two "
        "processes (an editable install already did, unless FLEXPIN_COMPILE_AT_INSTALL=0). Any "
        "command compiles what it needs on first use anyway; this only moves the wait.",
        epilog="example:\n  flexpin compile --force",
        formatter_class=_RAW,
    )
    cp.add_argument("--force", action="store_true", help="clear the cached kernels first and compile them again")
    cp.set_defaults(func=_compile)
    add_experiment_cli(sub)
    add_digital_cli(sub)
    add_scenario_cli(sub)
    add_viz_cli(sub)
    add_analysis_cli(sub)
    add_study_cli(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    """Run one ``flexpin`` subcommand.

    Parameters
    ----------
    argv : list of str, optional
        The arguments (default: ``sys.argv[1:]``).

    Returns
    -------
    int
        The exit code: 0 ok, 1 unstable/diverged run, 2 bad input, 130/143 interrupted.
    """
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except FlexpinError as exc:
        print(f"flexpin: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("flexpin: interrupted", file=sys.stderr)
        return 130


def console() -> int:
    """The ``flexpin`` console script: :func:`main` in a process that exits after it.

    Returns
    -------
    int
        :func:`main`'s exit code.

    Notes
    -----
    The objects of the imports (~26 000: numpy, Pinocchio, flexpin) and, at the end, those of
    the command are moved out of the garbage collector's reach (``gc.freeze``): its passes
    over them are wasted in a process that exits after the command (the exit of a
    ``flexpin run`` took 35 ms, 14 ms frozen).  atexit handlers and ``weakref.finalize``
    callbacks still run.
    """
    gc.freeze()
    code = main()
    gc.freeze()
    return code


if __name__ == "__main__":
    sys.exit(console())
