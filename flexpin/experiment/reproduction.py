"""The whole §4: :func:`reproduce` (the three laws at 15 000 kg, the adaptive payload sweep
{15 000, 1 500, 375} kg and the diagnostics, in parallel processes; files, ``summary.json``,
Figs. 4–8 and ``report.md`` with its "Passivity and modes" section, the linear analysis of
:mod:`.passivity_report`) and ``flexpin reproduce --out DIR``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..sim.files import _jsonable, atomic_write_text
from ..sim.result import load_result
from ..viz.report_html import write_report_html
from . import passivity_report, plots, report
from .cases import COORDS, PAPER_CASES, _positive, _tqdm, run_case, write_case
from .diagnostics import DIAGNOSTICS, feedforward_wrench_error, run_diagnostic, static_tip_compliance
from .summary import case_summary, summarize
from .warmup import compile_in_two, step_loop_cached

__all__ = ["reproduce", "add_cli", "unstable_unexpected"]

# ============================================================================ reproduce
#: relative cost of the runs of :func:`reproduce` (wall s at rtol 1e-6, this machine), to
#: schedule the longest first; unknown names count 1
_COST_HINT = {
    "fixed_eq30_as_printed": 2.6,
    "fixed_true_jacobian": 2.6,
    "adaptive_375kg": 1.6,
    "pd_15000kg": 1.0,
    "adaptive_15000kg": 0.8,
    "fixed_15000kg": 0.7,
    "adaptive_1500kg": 0.5,
    "fixed_rigid_arm": 0.1,
}
#: the same for the analysis tasks (one payload mass of :func:`passivity_report.measure_mass`, the
#: modes figure, which needs no measurement)
_ANALYSIS_COST = {"measure": 0.9, "figure": 1.0}


def _worker(name: str, controller: str, mass: float, t_final: float, out_dir: str, queue=None) -> dict:
    """Run and write one case or diagnostic (in a worker process); returns its summary."""
    last = [0.0]

    def cb(t):
        if queue is not None and t - last[0] >= 0.05:
            queue.put((name, float(t)))
            last[0] = float(t)

    if controller == "diagnostic":
        res = run_diagnostic(name, t_final=t_final, progress_callback=cb)
    else:
        res = run_case(controller, payload_mass=mass, t_final=t_final, name=name, progress_callback=cb)
    files = write_case(res, out_dir, ("diag_" if controller == "diagnostic" else "") + name)
    if queue is not None:
        queue.put((name, float(t_final)))
    summ = case_summary(res)
    if controller == "diagnostic":
        summ["description"] = DIAGNOSTICS[name]
    return dict(name=name, files=files, summary=summ, diagnostic=controller == "diagnostic")


def _figure_worker(key: str, npz: dict, out_dir: str) -> str:
    """Draw figure ``key`` of :func:`flexpin.experiment.plots.paper_figures` from its runs' result files
    (in a worker process of :func:`reproduce`); returns the PNG's path."""

    return str(plots.paper_figure(key, {n: load_result(p) for n, p in npz.items()}, out_dir))


def _analysis_worker(kind: str, arg, out_dir: str):
    """One analysis task of :func:`reproduce` (in a worker process): ``("measure", mass)`` → the
    numbers of one payload, ``("figure", (name, data))`` → the path of one of the section's figures."""

    if kind == "measure":
        return passivity_report.measure_mass(arg, passivity_report.N_CONFIGS)
    name, data = arg
    return str(passivity_report.write_figure(name, out_dir, data))


def _summary_parts(outs: list, diagnostics: bool) -> tuple[dict, dict]:
    """(the paper cases' results by name, the summary without files and timings) of the worker
    outputs of :func:`reproduce`."""

    results = {o["name"]: load_result(o["files"]["npz"]) for o in outs if not o["diagnostic"]}
    summary = summarize(results)
    if diagnostics:
        summary["diagnostics"] = {o["name"]: o["summary"] for o in outs if o["diagnostic"]}
        summary["static_tip_compliance_theta0"] = static_tip_compliance()
        if "fixed_15000kg" in results:
            summary["feedforward_wrench_error"] = feedforward_wrench_error(results["fixed_15000kg"])
    return results, summary


def reproduce(
    out_dir,
    *,
    t_final: float = 30.0,
    jobs: int = 2,
    progress: bool = True,
    cases=PAPER_CASES,
    diagnostics: bool = True,
    analysis: bool = True,
) -> dict:
    """The paper's §4 end to end: runs, files, summary.json, Figs. 4–8 and report.md.

    Parameters
    ----------
    out_dir : path
        Output folder (created).
    t_final : float
        End of every run (s).
    jobs : int
        Worker processes (independent cases run in parallel; 1 = in this process).
    progress : bool
        tqdm bar of the total simulated time.
    cases : sequence of (name, controller, payload mass)
        :data:`PAPER_CASES` by default.
    diagnostics : bool
        Also run :data:`DIAGNOSTICS` (files ``diag_*``), used by the report's explanation.
    analysis : bool
        Add the "Passivity and modes" section to report.md (:mod:`.passivity_report`: modes,
        passivity indices, μ*, frozen-time closed-loop eigenvalues for 15 000 / 1 500 / 375 kg; its
        figures ``analysis_*.png`` beside report.md); 2–3.5 s more with two workers, its tasks
        scheduled among the runs', ≈ 4 s more with one.

    Returns
    -------
    dict
        The summary (also written to ``summary.json``) with ``files`` (every file written) and
        ``wall_s``.
    """
    import concurrent.futures as cf

    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise InputError(f"--out: {out} exists and is not a folder")
    t_final = _positive(t_final, "--t-final", "seconds", "s")
    if not isinstance(jobs, (int, np.integer)) or jobs < 1:
        raise InputError(f"--jobs: must be an integer >= 1, got {jobs!r}")
    out.mkdir(parents=True, exist_ok=True)
    wall0 = time.perf_counter()
    tasks = list(cases)
    if diagnostics:
        tasks += [(k, "diagnostic", 15000.0) for k in DIAGNOSTICS]
    listed = {c[0]: i for i, c in enumerate(tasks)}
    # longest first (measured wall times), so that the two workers finish together
    tasks.sort(key=lambda c: -_COST_HINT.get(c[0], 1.0))
    done_t = {c[0]: 0.0 for c in tasks}
    state = {"bar": None, "drawn": 0.0}

    def make_bar():
        if progress:
            tqdm = _tqdm()
            state["bar"] = tqdm(
                total=round(len(tasks) * t_final, 3),
                desc="reproduce",
                unit="s",
                bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.1f}/{total:.1f} sim-s "
                "[{elapsed}<{remaining}]{postfix}",
            )

    def advance(name, t):
        bar = state["bar"]
        t = min(float(t), t_final)
        if t > done_t[name]:
            done_t[name] = t
            if bar is not None:
                bar.n = min(round(sum(done_t.values()), 3), bar.total)
                bar.set_postfix_str(name, refresh=False)
                # redraw at most 4 times a second (and at the end): refresh() bypasses tqdm's own
                # rate limit, and the workers report every 1 % of each run
                now = time.monotonic()
                if now - state["drawn"] >= 0.25 or bar.n >= bar.total:
                    state["drawn"] = now
                    bar.refresh()

    outs, fig_futs = [], None
    try:
        if jobs == 1:

            class _Q:
                def put(self, item):
                    advance(*item)

            make_bar()
            for name, ctl, m in tasks:
                outs.append(_worker(name, ctl, m, t_final, str(out), _Q()))
        else:
            import multiprocessing as mp

            # fork (Linux): workers inherit the imported modules, and no __main__ guard is needed;
            # everything is forked before the progress bar (and its thread) exists
            method = "fork" if "fork" in mp.get_all_start_methods() else "spawn"
            ctx = mp.get_context(method)
            mgr = ctx.Manager()
            ex = cf.ProcessPoolExecutor(max_workers=int(jobs), mp_context=ctx)
            try:
                q = mgr.Queue()
                # the analysis' measurements (one task per payload) and its modes figure are independent
                # of the runs: scheduled among them, longest first (the cases' hints are for 30 s runs)
                subs = [(_COST_HINT.get(c[0], 1.0) * t_final / 30.0, "case", c) for c in tasks]
                an_subs = []
                if analysis:
                    an_subs += [(_ANALYSIS_COST["measure"], "measure", m) for m in passivity_report.MASSES]
                    an_subs += [(_ANALYSIS_COST["figure"], "figure", (passivity_report.FIGURES[0], None))]
                futs, an_futs = [], {}
                if not step_loop_cached():  # a first use: the kernels compiled in both processes at once
                    print(
                        "flexpin: compiling the kernels in two processes (first use only; about a minute on 2 cores)",
                        file=sys.stderr,
                        flush=True,
                    )
                    halves = compile_in_two(ex, mgr, wait=False)
                    # the analysis (which needs none of the step's kernels) goes to the process that
                    # finishes its half first, while the other still compiles
                    for _, kind, arg in an_subs:
                        an_futs[arg if kind == "measure" else arg[0]] = ex.submit(_analysis_worker, kind, arg, str(out))
                    an_subs = []
                    for half in halves:
                        half.result()
                subs += an_subs
                for _, kind, arg in sorted(subs, key=lambda x: -x[0]):
                    if kind == "case":
                        futs.append(ex.submit(_worker, *arg, t_final, str(out), q))
                    else:
                        an_futs[arg if kind == "measure" else arg[0]] = ex.submit(_analysis_worker, kind, arg, str(out))
                make_bar()
                pending = set(futs)
                while pending:
                    _, pending = cf.wait(pending, timeout=0.2)
                    while not q.empty():
                        advance(*q.get_nowait())
                while not q.empty():
                    advance(*q.get_nowait())
                outs = sorted((f.result() for f in futs), key=lambda o: listed[o["name"]])  # cases' order
                # the figures too, one per task (matplotlib's drawing is most of their 4 s)
                npz = {o["name"]: o["files"]["npz"] for o in outs if not o["diagnostic"]}
                fig_futs = {
                    key: ex.submit(
                        _figure_worker, key, {n: npz[n] for n in plots.paper_figure_runs(key, npz)}, str(out)
                    )
                    for key in plots._PAPER_FIGURES
                    if plots.paper_figure_runs(key, npz)
                }
                if analysis:
                    data = {m: an_futs[m].result() for m in passivity_report.MASSES}
                    an_figs = [an_futs[passivity_report.FIGURES[0]]] + [
                        ex.submit(_analysis_worker, "figure", (name, data), str(out))
                        for name in passivity_report.FIGURES[1:]
                    ]
                summary_parts = _summary_parts(outs, diagnostics)  # (meanwhile, in this process)
                figs = {key: Path(f.result()) for key, f in fig_futs.items()}
                if analysis:
                    section = passivity_report.section_markdown(data)
                    for f in an_figs:
                        f.result()
            finally:
                ex.shutdown(wait=True, cancel_futures=True)
                mgr.shutdown()
    finally:
        if state["bar"] is not None:
            state["bar"].close()
    if fig_futs is None:  # jobs == 1: the figures in this process
        outs.sort(key=lambda o: listed[o["name"]])  # back to the order the cases were given in
        summary_parts = _summary_parts(outs, diagnostics)
        figs = plots.paper_figures(summary_parts[0], out)
        if analysis:
            data = passivity_report.measure(passivity_report.MASSES, passivity_report.N_CONFIGS)
            section = passivity_report.passivity_and_modes_section(out, data=data)
    summary = summary_parts[1]
    files = [f for o in outs for f in o["files"].values()]
    files += [str(p) for p in figs.values()]
    summary["figures"] = {k: Path(p).name for k, p in figs.items()}
    summary["wall_s"] = time.perf_counter() - wall0
    summary["jobs"] = int(jobs)
    summary["t_final"] = t_final
    if analysis:
        files += [str(out / f) for f in passivity_report.FIGURES]
        summary["passivity_and_modes"] = passivity_report.summary_numbers(data)
    summary["files"] = sorted(Path(f).name for f in files) + ["summary.json", "report.md", "report.html"]
    atomic_write_text(out / "summary.json", json.dumps(summary, indent=2, default=_jsonable))
    text = report.render(summary)
    if analysis:
        text = text.rstrip("\n") + "\n\n" + section.rstrip("\n") + "\n"
    atomic_write_text(out / "report.md", text)
    # report.html: report.md with the figures inline and a replay of each paper run under its figure
    runs = {o["name"]: o["files"]["npz"] for o in outs if not o["diagnostic"]}
    replays = {Path(p).name: [runs[n] for n in plots.paper_figure_runs(k, runs)] for k, p in figs.items()}
    write_report_html(out / "report.html", text, out, replays)
    return summary


def unstable_unexpected(summary: dict) -> list[str]:
    """Runs that went unstable although the paper reports them stable (everything but 375 kg)."""
    bad = []
    for k, c in summary.get("cases", {}).items():
        expected_unstable = c.get("controller") == "adaptive" and c.get("payload_mass") == 375.0
        if c["verdict"] != "stable" and not expected_unstable:
            bad.append(k)
    return bad


# ============================================================================ CLI
def _cli_reproduce(args) -> int:
    s = reproduce(
        args.out,
        t_final=args.t_final,
        jobs=args.jobs,
        progress=not args.quiet,
        diagnostics=not args.no_diagnostics,
        analysis=not args.no_analysis,
    )
    print(f"flexpin reproduce: wrote {len(s['files'])} files to {args.out} in {s['wall_s']:.1f} s")
    for k, c in s["cases"].items():
        rp = c.get("rms_position") or {}
        extra = "" if c["verdict"] == "stable" else f" at t = {c['diverged_at']:.3g} s ({c['message']})"
        print(
            f"  {k:>18}: {c['verdict']}{extra}; RMS position error x/y/z "
            + " ".join(f"{rp.get(x, float('nan')):.3g}" for x in COORDS[:3])
            + " m"
        )
    bad = unstable_unexpected(s)
    if bad:
        print(f"flexpin reproduce: unstable although the paper reports them stable: {', '.join(bad)}")
        return 1
    return 0


def add_cli(sub) -> None:
    """Register ``flexpin reproduce``."""
    p = sub.add_parser(
        "reproduce",
        help="run the paper's §4 (3 controllers, payload sweep) and write files, figures and report.md",
        description="Runs PD, fixed-parameter and adaptive control at 15 000 kg and the adaptive "
        "law at 1 500 and 375 kg on the exact truth model; writes per-run .npz/.csv, "
        "summary.json, Figs. 4-8 (PNG) and report.md, with a linear analysis of the "
        "same arm (passivity and modes; --no-analysis skips it). Exit code 0 when every "
        "run the paper reports stable is stable (375 kg is expected to diverge), 1 "
        "otherwise, 2 on bad input.",
        epilog="example:\n  flexpin reproduce --out results        # ~1 min; results/report.md",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--t-final", type=float, default=30.0, help="end of every run (s), default 30")
    p.add_argument("--jobs", type=int, default=2, help="parallel worker processes (default 2)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument(
        "--no-diagnostics",
        action="store_true",
        help="skip the three diagnostic runs that report.md uses to explain the deviations from "
        "the paper (true flexible Jacobian, eq. (30) as printed, rigid arm)",
    )
    p.add_argument(
        "--no-analysis",
        action="store_true",
        help="skip the 'Passivity and modes' section of report.md (modes, passivity indices and mu* "
        "of the mu-tip map, frozen-time closed-loop eigenvalues for 15000/1500/375 kg, figures "
        "analysis_*.png; 2-3.5 s more with two workers)",
    )
    p.set_defaults(func=_cli_reproduce)
