"""``flexpin view``: the command line of :mod:`flexpin.viz.viewer` (one run) and
:mod:`flexpin.viz.multi` (several runs in one scene)."""

from __future__ import annotations

import sys
from pathlib import Path

from ..errors import EXIT_OK
from .multi import view_many_cli
from .frames import DEFAULT_FPS, DEFAULT_SEGMENTS, _result
from .viewer import export_html, play, serve

__all__ = ["add_cli"]


def _view(args) -> int:
    if len(args.result) > 1:
        return view_many_cli(args)
    args.result = args.result[0]
    res, _ = _result(args.result)
    if res.status != "ok":
        print(
            f"flexpin view: note: the run is {res.status} at t = {res.t_end:.4g} s; drawing the data up to there",
            file=sys.stderr,
        )
    if args.html:
        out = export_html(
            res,
            args.html,
            fps=args.fps,
            magnification=args.magnification,
            n_segments=args.segments,
            speed=args.speed,
            title=Path(args.result).stem,
            strain=args.strain,
        )
        print(
            f"wrote {out['path']} ({out['bytes'] / 1e6:.2f} MB, {out['frames']} keyframes at "
            f"{out['fps']:g}/s, deflections ×{out['magnification']:g}, plays {out['duration']:.2f} s)"
        )
        return EXIT_OK
    live = play(
        res,
        speed=args.speed,
        port=args.port,
        fps=args.fps,
        magnification=args.magnification,
        n_segments=args.segments,
        open_browser=args.open,
        title=Path(args.result).stem,
    )
    serve(
        live,
        f"plays {live.info.duration:.2f} s at {args.speed:g}×, deflections ×{live.info.magnification:g}",
        args.hold,
    )
    return EXIT_OK


def add_cli(subparsers) -> None:
    """Register ``flexpin view``.

    Parameters
    ----------
    subparsers : argparse._SubParsersAction
        From ``ArgumentParser.add_subparsers``.
    """
    p = subparsers.add_parser(
        "view",
        help="play result files in meshcat (live, or --html for a file)",
        description="Play a run (or several in one scene) in meshcat: a live server on "
        "127.0.0.1 (default) or one self-contained HTML file (--html).",
    )
    p.add_argument("result", nargs="+", help="result file(s) (.npz) written by flexpin; several: one scene")
    p.add_argument(
        "--layout",
        choices=("offset", "overlay"),
        default="offset",
        help="several runs: side by side (offset, default) or on one base, the others transparent",
    )
    p.add_argument("--html", metavar="OUT", help="write a self-contained HTML replay instead of serving")
    p.add_argument("--speed", type=float, default=1.0, help="playback speed, × real time (default 1)")
    p.add_argument("--port", type=int, default=None, help="first web port to try (default 7000; busy → next)")
    p.add_argument(
        "--fps", type=float, default=DEFAULT_FPS, help=f"keyframes per simulated second (default {DEFAULT_FPS:g})"
    )
    p.add_argument(
        "--magnification",
        type=float,
        default=None,
        help="elastic deflection magnification (default: chosen so bending is visible)",
    )
    p.add_argument(
        "--segments",
        type=int,
        default=DEFAULT_SEGMENTS,
        help=f"cylinder segments per flexible boom (default {DEFAULT_SEGMENTS})",
    )
    p.add_argument(
        "--strain",
        action="store_true",
        help="colour the booms by bending moment |M| = EI |w''| (fixed scale; legend in --html pages)",
    )
    p.add_argument("--open", action="store_true", help="also open the page in the default browser")
    p.add_argument(
        "--hold",
        type=float,
        default=None,
        metavar="SECONDS",
        help="serve for this long, then exit (default: until Ctrl-C)",
    )
    p.set_defaults(func=_view)
