"""Benchmark of the truth model and the closed loop (prints figures; asserts nothing).

    python scripts/bench.py                 # per-evaluation costs, 20 s joint PD, the paper's runs,
                                            # flexpin reproduce
    python scripts/bench.py --reference     # also rtol = 1e-9 reference runs (about 8 min) and
                                            # the deviation of every RMS figure from them
    python scripts/bench.py --quick         # per-evaluation costs and the 20 s joint-PD run only
    python scripts/bench.py --sweeps        # only the sweeps: 200 Monte-Carlo runs, the boundary search

Figures:
1. µs per dynamics evaluation (forward dynamics, M, h, the fused hot-path pass), per closed-loop
   f(t, x) and per closed-loop Jacobian.
2. 20 s of the SRMS with the paper payload under a joint PD law (issue 3's benchmark): wall
   time, steps, f-evaluations, Jacobians, LU factorisations; with --reference the largest tip
   pose deviation from an rtol = 1e-9 run.
3. The paper's runs (pd, fixed, adaptive at 15 t; adaptive at 1.5 t and 375 kg), 30 s each, as
   ``flexpin run`` does them: integration wall time, whole-run wall time (signals included; the
   fastest of --repeat runs, and their median), steps, evaluations; with --reference the largest
   relative deviation of the summary's RMS figures (position and rate, every coordinate) from
   an rtol = 1e-9 run of the same model.  Then the diagnostic runs of ``flexpin reproduce``.
4. The adaptive 15 t run on the Python evaluation path (``compiled=False``), for comparison.
5. ``flexpin run --controller pd|fixed|adaptive`` and ``flexpin reproduce`` as a user runs them
   (a new process: imports, numba's kernels from its cache, the run, its files).
6. ``flexpin reproduce`` wall time (2 workers), without and with the diagnostic runs.
7. Laws written in Python on the compiled plant (``--python-laws``, issue 17's targets; fastest of
   --repeat [median], each next to its accuracy against an rtol = 1e-9 run of the same case):
   the SRMS with the 15 t payload under open-loop torques as a plain torque function, the planar
   two-link flexible arm (``flexpin.planar_two_link``, 15 t) with 2 and 4 bending modes per boom
   under open-loop torques, and the paper's fixed-parameter run with the law as a ``Controller``
   subclass in plain numpy (its analytic Jacobian, and the default finite differences) against
   the built-in law.
8. ``--first-use``: on copies of the package with an empty numba cache, ``flexpin reproduce``
   with the kernels compiled on first use, then again with the cache filled; and
   ``flexpin compile`` (the compilation ``pip install -e`` runs) followed by the first reproduce.
9. Sweeps (``--sweeps`` runs only this section): the machine (cores, load), then
   ``flexpin.sweep`` of the packaged ``payload-montecarlo`` (200 adaptive 30 s runs) and
   ``payload-boundary`` (the bisection of the three gain sets) on every core: wall time (fastest
   of --sweep-repeat [median]), runs, steps and the CPU time of the runs themselves.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time

import numpy as np

import flexpin
from flexpin.experiment import PAPER_CASES, case_summary, reproduce, run_case
from flexpin.experiment import cases as experiment_cases
from flexpin.control import Controller
from flexpin.sim.closed_loop import _ClosedLoop
from flexpin.sim.simulation import _as_controller, simulate

KP, KD = 2e5, 2e6  # joint PD gains (N m/rad, N m s/rad) for the 15 t payload


def _cpu_name() -> str:
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return "unknown CPU"


def per_call_us(fn, n=2000) -> float:
    fn()
    t0 = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t0) / n * 1e6


def rms_deviation(res, ref) -> float:
    """Largest relative deviation of the RMS position/rate figures of ``res`` from ``ref``."""
    a, b = case_summary(res), case_summary(ref)
    return max(abs(a[k][c] - b[k][c]) / abs(b[k][c]) for k in ("rms_position", "rms_rate") for c in a[k])


def evaluation_costs(arm, pd) -> None:
    rng = np.random.default_rng(0)
    q, v = rng.normal(size=arm.nq) * 0.05, rng.normal(size=arm.nq) * 0.05
    tau = np.zeros(arm.n_joints)
    print(
        f"SRMS truth model: nq = {arm.nq}, fine Pinocchio model nv = {arm.model.nv}, "
        f"{arm.n_quadrature} Gauss stations per boom"
    )
    print(f"  forward dynamics (checked API)  : {per_call_us(lambda: arm.forward_dynamics(q, v, tau)):8.1f} us")
    print(f"  mass matrix M(q)                : {per_call_us(lambda: arm.mass_matrix(q)):8.1f} us")
    print(f"  bias h(q, v)                    : {per_call_us(lambda: arm.bias(q, v)):8.1f} us")
    print(f"  hot path M, n, rho, rho_dot     : {per_call_us(lambda: arm._state_terms(q, v)):8.1f} us")
    loop = _ClosedLoop(arm, _as_controller(pd))
    x = np.concatenate([q, v])
    print(f"  closed-loop f(t, x), joint PD   : {per_call_us(lambda: loop(1.0, x)):8.1f} us")
    from flexpin.control import PaperGains, make_controller

    traj = flexpin.CycloidalTrajectory.paper(arm.rigid)
    g = PaperGains.design(arm.payload, traj)
    ctrl = make_controller("adaptive", arm.rigid, traj, g)
    loop = _ClosedLoop(arm, ctrl)
    x = np.concatenate([q, v, np.asarray(ctrl.initial_state(), float)])
    ts = iter(np.linspace(1.0, 19.0, 10**6))  # a new t each call, as in a run
    print(f"  closed-loop f(t, x), adaptive   : {per_call_us(lambda: loop(next(ts), x)):8.1f} us")
    print(
        f"  closed-loop Jacobian + df/dt    : {per_call_us(lambda: loop.jacobian_and_time_derivative(next(ts), x), 300):8.1f} us"
    )


def joint_pd_run(arm, pd, t_final, reference: bool) -> None:
    print(
        f"\n{t_final:g} s of the SRMS, 15 t payload, joint PD (Kp={KP:g}, Kd={KD:g}), "
        "flexpin.JointPDController (exact Jacobian):"
    )
    ref = simulate(arm, pd, t_final, rtol=1e-9) if reference else None
    if ref is not None:
        print(f"  reference rtol=1e-9: wall {ref.stats['wall_s']:.1f} s, steps {ref.stats['n_steps']}")
    # the default (energy) error norm at two tolerances, then the unit norm of the paper's runs
    for rtol, atol in ((1e-6, None), (1e-5, None), (1e-6, "unit")):
        r = simulate(arm, pd, t_final, rtol=rtol, atol=atol)
        s = r.stats
        norm = "" if atol is None else f" atol={atol!r}"
        line = (
            f"  {s['method']} rtol={rtol:g}{norm}: wall {s['wall_s']:.2f} s ({t_final / s['wall_s']:.0f}x real "
            f"time), steps {s['n_steps']}, f-evals {s['nfev']}, Jacobians {s['njev']}, LUs {s['nlu']}, "
            f"status {r.status}"
        )
        if ref is not None:
            d = np.abs(r.tip_pose - ref.tip_pose).max(axis=0)
            line += f"; max |tip pose - reference| {d[:3].max():.1e} m, {d[3:].max():.1e} rad"
        print(line, flush=True)


def paper_runs(reference: bool, repeat: int) -> None:
    print(
        f"\nThe paper's runs, 30 s each (flexpin.run_case, default rtol = 1e-6; wall times: the fastest "
        f"of {repeat} runs, median in brackets):"
    )
    for name, controller, mass in PAPER_CASES:
        walls, integ = [], []
        for _ in range(repeat):
            t0 = time.perf_counter()
            res = run_case(controller, payload_mass=mass, t_final=30.0)
            walls.append(time.perf_counter() - t0)
            integ.append(res.stats["wall_s"])
        s = res.stats
        line = (
            f"  {name:17s}: integration {min(integ):5.2f} s ({min(integ) / s['n_steps'] * 1e6:3.0f} us/step), "
            f"whole run {min(walls):5.2f} s [{float(np.median(walls)):.2f}], steps {s['n_steps']}, "
            f"f-evals {s['nfev']}, Jacobians {s['njev']}, LUs {s['nlu']}, {res.status}"
        )
        if reference:
            ref = run_case(controller, payload_mass=mass, t_final=30.0, rtol=1e-9)
            line += (
                f"; RMS figures vs rtol=1e-9 ({ref.stats['wall_s']:.0f} s, {ref.stats['n_steps']} steps): "
                f"max relative deviation {rms_deviation(res, ref):.1e}"
            )
        print(line, flush=True)


def diagnostic_runs() -> None:
    from flexpin.experiment import DIAGNOSTICS, run_diagnostic

    print("\nThe diagnostic runs of flexpin reproduce (30 s, 15 t):")
    for kind in DIAGNOSTICS:
        t0 = time.perf_counter()
        res = run_diagnostic(kind)
        s = res.stats
        print(
            f"  {kind:22s}: whole run {time.perf_counter() - t0:5.2f} s, steps {s['n_steps']}, "
            f"f-evals {s['nfev']}, compiled {s['compiled']}, {res.status}",
            flush=True,
        )


def python_path_run() -> None:
    sim = experiment_cases.simulate
    experiment_cases.simulate = lambda *a, **k: sim(*a, **{**k, "compiled": False})
    try:
        res = run_case("adaptive", t_final=30.0)
    finally:
        experiment_cases.simulate = sim
    s = res.stats
    print(
        f"\nThe adaptive 15 t run on the Python evaluation path (compiled=False): integration "
        f"{s['wall_s']:.2f} s ({s['wall_s'] / s['n_steps'] * 1e6:.0f} us/step), steps {s['n_steps']}",
        flush=True,
    )


def _command(args: list[str], env: dict | None = None) -> float:
    exe = shutil.which("flexpin")  # the installed command, as a user runs it
    cmd = [exe] if exe else [sys.executable, "-c", "import sys; from flexpin.cli import console; sys.exit(console())"]
    t0 = time.perf_counter()
    subprocess.run(
        cmd + args,
        check=True,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env=None if env is None else dict(os.environ, **env),
    )
    return time.perf_counter() - t0


def cli_run(repeat: int) -> None:
    """The commands as a user runs them, each in a new process (numba's kernels from its cache,
    filled by ``flexpin compile`` first)."""
    _command(["compile"])
    modes = [("numba's kernels from its cache", None)]
    print(f"\nflexpin run, a new process each time (fastest of {repeat} [median]):")
    for ctl in ("pd", "fixed", "adaptive"):
        for label, env in modes:
            w = []
            for _ in range(repeat):
                with tempfile.TemporaryDirectory() as d:
                    w.append(_command(["run", "--controller", ctl, "--out", d, "--quiet"], env))
            print(f"  --controller {ctl:8s} {label:27s}: {min(w):5.2f} s [{np.median(w):.2f}]", flush=True)
    print("\nflexpin reproduce --out DIR as a command (2 workers):")
    for label, env in modes:
        with tempfile.TemporaryDirectory() as d:
            w = _command(["reproduce", "--out", d], env)
        print(f"  {label:27s}: {w:5.1f} s", flush=True)


def reproduce_runs() -> None:
    print("\nflexpin reproduce (2 workers, 30 s runs):")
    for diagnostics in (False, True):
        with tempfile.TemporaryDirectory() as d:
            t0 = time.perf_counter()
            reproduce(d, progress=False, diagnostics=diagnostics)
            w = time.perf_counter() - t0
        what = "paper cases + diagnostics" if diagnostics else "paper cases (3 controllers + sweep)"
        print(f"  {what:38s}: {w:5.1f} s", flush=True)


# ---------------------------------------------------------------- 7. laws written in Python
A_SRMS = np.array([800.0, 1200.0, -900.0, 300.0, -250.0, 150.0])  # N m: issue 17's open-loop case
A_PLANAR = np.array([1200.0, -900.0])


def _sine(a):
    def torque(t, q, v):
        return a * np.sin(2 * np.pi * t / 20.0)

    return torque


def _timed(fn, repeat):
    walls, res = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        res = fn()
        walls.append(time.perf_counter() - t0)
    return res, min(walls), float(np.median(walls))


def _tip_error_mm(res, ref) -> float:
    return float(np.abs(res.tip_pose[:, :3] - ref.tip_pose[:, :3]).max() * 1e3)


class NumpyFixedLaw(Controller):
    """The fixed-parameter law of eqs. (28)-(30) in plain numpy, as a user's Controller subclass:
    flexpin's numpy reference implementation of the law (``MuTipController._output_numpy`` and
    ``_jacobian_numpy``) behind a class with no packed form, so the kernels call it back."""

    name = "numpy_fixed"

    def __init__(self, inner, analytic: bool):
        self.inner, self.analytic = inner, analytic

    def output(self, t, y, z):
        return self.inner._output_numpy(t, y, z)

    def jacobian(self, t, y, z):
        return self.inner._jacobian_numpy(t, y, z) if self.analytic else super().jacobian(t, y, z)

    def diverged(self, t, y, z):
        return self.inner.diverged(t, y, z)


def python_law_runs(repeat: int, t_final: float = 20.0) -> None:
    print(
        f"\nLaws written in Python on the compiled plant (issue 17; fastest of {repeat} [median]; accuracy "
        "against an rtol = 1e-9 run):"
    )
    cases = [("SRMS, 15 t, open-loop torque function", flexpin.srms(payload=flexpin.Payload.paper()), A_SRMS)]
    for nb in (2, 4):
        arm = flexpin.planar_two_link(payload=flexpin.Payload.paper(), n_bending=nb)
        cases.append((f"planar 2-link, {nb} modes/plane, 15 t, open loop", arm, A_PLANAR))
    for label, arm, a in cases:
        torque = _sine(a)  # a plain function: the integrator takes forward differences for its Jacobian
        res, best, med = _timed(lambda: simulate(arm, torque, t_final), repeat)
        zero = np.zeros((a.size, arm.nq))  # (the reference: the same input with its exact, zero, Jacobian)
        ref = simulate(arm, flexpin.TorqueFunction(torque, jacobian=lambda t, q, v: (zero, zero)), t_final, rtol=1e-9)
        s = res.stats
        print(
            f"  {label:44s}: {best:5.2f} s [{med:.2f}], steps {s['n_steps']} ({s['n_rejected']} rejected), "
            f"{res.status}; max |tip position - reference| {_tip_error_mm(res, ref):.3f} mm "
            f"(reference: {ref.stats['n_steps']} steps, {ref.stats['wall_s']:.1f} s)",
            flush=True,
        )
    # the paper's fixed-parameter run: the built-in law and the same law as a numpy Controller
    arm = flexpin.srms(payload=flexpin.Payload.paper())
    traj = flexpin.CycloidalTrajectory.paper(arm.rigid)
    gains = experiment_cases._design_gains(None, arm.payload, traj)
    inner = experiment_cases.make_controller("fixed", arm, traj, gains)
    ref = simulate(arm, inner, 30.0, rtol=1e-9)
    # the three timed in turn, run after run: the machine's speed drifts by 10-30 % within minutes,
    # and a ratio of two blocks timed one after the other measured that drift (2.5x once, where
    # alternating runs gave 3.9-4.2x)
    laws = {"built-in": inner, True: NumpyFixedLaw(inner, True), False: NumpyFixedLaw(inner, False)}
    walls = {k: [] for k in laws}
    results = {}
    for _ in range(repeat):
        for k, law in laws.items():
            t0 = time.perf_counter()
            results[k] = simulate(arm, law, 30.0)
            walls[k].append(time.perf_counter() - t0)
    b_best, b_med = min(walls["built-in"]), float(np.median(walls["built-in"]))
    built = results["built-in"]
    print(
        f"  paper's fixed-parameter run, 30 s, built-in law            : {b_best:5.2f} s [{b_med:.2f}], "
        f"steps {built.stats['n_steps']}; max |tip position - reference| {_tip_error_mm(built, ref):.3f} mm",
        flush=True,
    )
    for analytic in (True, False):
        res, best, med = results[analytic], min(walls[analytic]), float(np.median(walls[analytic]))
        ratios = np.array(walls[analytic]) / np.array(walls["built-in"])
        what = "its analytic Jacobian" if analytic else "finite-difference Jacobian"
        print(
            f"  the same law as a numpy Controller ({what:26s}): {best:5.2f} s [{med:.2f}] = "
            f"{best / b_best:.1f}x the built-in (run by run {ratios.min():.1f}-{ratios.max():.1f}x), steps "
            f"{res.stats['n_steps']}, {res.status}; max |tip position - reference| {_tip_error_mm(res, ref):.3f} mm",
            flush=True,
        )
    # where the analytic-Jacobian run's time goes: the law's own Python, and the rest
    law = _ClockedLaw(inner, True)
    t0 = time.perf_counter()
    res = simulate(arm, law, 30.0)
    wall = time.perf_counter() - t0
    own = sum(law.seconds.values())
    calls = sum(law.calls.values())
    rest = wall - own - b_best
    print(
        f"    of one such run's {wall:.2f} s: the law's own Python {own:.2f} s in {calls} calls "
        f"({', '.join(f'{k} {law.calls[k]} x {law.seconds[k] / max(law.calls[k], 1) * 1e6:.0f} us' for k in law.calls)}), "
        f"the built-in run's time {b_best:.2f} s, and {rest:.2f} s more: the callbacks' own cost, "
        f"{rest / calls * 1e6:.1f} us per call",
        flush=True,
    )


class _ClockedLaw(NumpyFixedLaw):
    """:class:`NumpyFixedLaw` with the time spent in each of its methods added up."""

    def __init__(self, inner, analytic: bool):
        super().__init__(inner, analytic)
        self.seconds = {"output": 0.0, "jacobian": 0.0, "diverged": 0.0}
        self.calls = {"output": 0, "jacobian": 0, "diverged": 0}

    def _clock(self, what, fn, *args):
        t0 = time.perf_counter()
        out = fn(*args)
        self.seconds[what] += time.perf_counter() - t0
        self.calls[what] += 1
        return out

    def output(self, t, y, z):
        return self._clock("output", super().output, t, y, z)

    def jacobian(self, t, y, z):
        return self._clock("jacobian", super().jacobian, t, y, z)

    def diverged(self, t, y, z):
        return self._clock("diverged", super().diverged, t, y, z)


def _package_copy(d: str, src: str) -> None:
    """A copy of the source tree in ``d`` with no numba cache (its package data linked in)."""
    for sub in ("flexpin", "urdf", "scenarios"):
        shutil.copytree(os.path.join(src, sub), os.path.join(d, sub), ignore=shutil.ignore_patterns("__pycache__"))
    os.symlink(os.path.join(d, "urdf"), os.path.join(d, "flexpin", "model", "urdf"))
    os.symlink(os.path.join(d, "scenarios"), os.path.join(d, "flexpin", "scenario", "packaged"))


def first_use() -> None:
    """From copies of the source tree with no numba cache: ``flexpin reproduce`` twice (a first use
    that compiles), and ``flexpin compile`` (what the editable install runs) then ``flexpin reproduce``."""
    src = os.path.dirname(os.path.dirname(os.path.abspath(flexpin.__file__)))
    code = "import sys; from flexpin.cli import console; sys.exit(console())"
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    print("\nFirst use, from fresh copies of the package (empty numba cache):")
    plans = (
        (("reproduce", "first reproduce (kernels compiled)"), ("reproduce", "second reproduce (numba's cache)")),
        (("compile", "flexpin compile (as pip install -e)"), ("reproduce", "then the first reproduce")),
    )
    for plan in plans:
        with tempfile.TemporaryDirectory() as d:
            _package_copy(d, src)
            for command, label in plan:
                with tempfile.TemporaryDirectory() as out:
                    args = ["reproduce", "--out", out, "--quiet"] if command == "reproduce" else ["compile"]
                    t0 = time.perf_counter()
                    subprocess.run(
                        [sys.executable, "-c", code, *args],
                        check=False,
                        stdout=subprocess.DEVNULL,
                        stderr=subprocess.DEVNULL,
                        env=dict(env, PYTHONPATH=d),
                        cwd=d,
                    )
                    print(f"  {label:38s}: {time.perf_counter() - t0:6.1f} s", flush=True)


def machine() -> str:
    import platform

    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:
        cores = os.cpu_count()
    load = ", ".join(f"{x:.2f}" for x in os.getloadavg()) if hasattr(os, "getloadavg") else "?"
    return f"{platform.node()} ({platform.machine()}, {cores} cores, Python {platform.python_version()}), load average {load}"


def sweep_runs(repeat: int) -> None:
    """The packaged sweeps as ``flexpin sweep`` runs them (a process pool on every core; numba's
    kernels from its cache, so warm after the first use in this worktree)."""
    print(f"\nsweeps on {machine()}:", flush=True)
    for name, what in (
        ("payload-montecarlo", "200 adaptive 30 s runs, m_t, c_t, J_t within +-50 %"),
        ("payload-boundary", "bisection to 25 kg, 3 gain sets"),
    ):
        w, last = [], None
        for _ in range(repeat):
            with tempfile.TemporaryDirectory() as d:
                t0 = time.perf_counter()
                last = flexpin.sweep(name, d, progress=False, plots=False)
                w.append(time.perf_counter() - t0)
        t = last.table
        workers = int(last.backend.split()[0]) if last.backend[0].isdigit() else 1
        print(
            f"  {name:20s} ({what}): {min(w):6.1f} s [{np.median(w):.1f}] on {last.backend}; {len(t)} runs, "
            f"{int(t['n_steps'].sum())} steps; the runs' wall time {t['wall_s'].sum():.1f} s in all "
            f"({t['wall_s'].median():.2f} s median, {t['wall_s'].max():.2f} s max), their CPU time "
            f"{t['cpu_s'].sum():.1f} s ({t['cpu_s'].median():.2f} s median), i.e. {t['cpu_s'].sum() / workers:.1f} s "
            f"on {workers} idle cores",
            flush=True,
        )
        for case, b in (last.search or {}).items():
            sub = t[t["case"] == case].sort_values("index")
            # a search is sequential within a case: its two ends in parallel, then one run per step
            path = sub["cpu_s"].iloc[:2].max() + sub["cpu_s"].iloc[2:].sum()
            print(f"    {case}: {len(sub)} runs, critical path {path:.1f} s of CPU time", end="; ")
            if b.get("found"):
                print(f"    {case}: stable at {b['stable']:.6g} kg, unstable at {b['unstable']:.6g} kg")
            else:
                print(f"    {case}: no boundary ({b.get('reason')})")
    print(f"  load average after: {machine().rsplit('load average ', 1)[1]}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--reference", action="store_true", help="also run rtol = 1e-9 references (slow)")
    ap.add_argument("--quick", action="store_true", help="evaluation costs and the joint-PD run only")
    ap.add_argument("--t-final", type=float, default=20.0, help="length of the joint-PD run (s)")
    ap.add_argument("--repeat", type=int, default=3, help="runs per paper case (the fastest is reported)")
    ap.add_argument("--sweeps", action="store_true", help="only the sweeps section (9)")
    ap.add_argument("--sweep-repeat", type=int, default=1, help="runs of each sweep (the fastest is reported)")
    ap.add_argument("--python-laws", action="store_true", help="only the laws written in Python (section 7)")
    ap.add_argument("--first-use", action="store_true", help="only the first-use timing (section 8; ~6 min)")
    args = ap.parse_args()
    print(f"machine: {os.cpu_count()} cores, {_cpu_name()}")
    if args.python_laws:
        python_law_runs(max(1, args.repeat))
        return
    if args.first_use:
        first_use()
        return
    if args.sweeps:
        sweep_runs(max(1, args.sweep_repeat))
        return

    arm = flexpin.srms(payload=flexpin.Payload.paper())
    traj = flexpin.CycloidalTrajectory.paper(arm.rigid)

    def pd(t, q, v):
        th, thd, _ = traj.joint(t)
        return KP * (th - q[:6]) + KD * (thd - v[:6])

    evaluation_costs(arm, pd)
    simulate(arm, flexpin.JointPDController(traj, KP, KD), 0.5)  # load the compiled kernels first
    joint_pd_run(arm, flexpin.JointPDController(traj, KP, KD), args.t_final, args.reference)
    r = simulate(arm, pd, args.t_final, rtol=1e-6)
    print(
        f"  the same law as a torque callable pd(t, q, v) (Jacobian by 37 forward differences): "
        f"wall {r.stats['wall_s']:.2f} s, steps {r.stats['n_steps']}"
    )
    if args.quick:
        return
    paper_runs(args.reference, max(1, args.repeat))
    diagnostic_runs()
    python_path_run()
    cli_run(max(1, args.repeat))
    reproduce_runs()
    python_law_runs(max(1, args.repeat))
    sweep_runs(max(1, args.sweep_repeat))


if __name__ == "__main__":
    main()
