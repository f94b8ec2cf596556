"""Benchmark of prescribed joint motion (prints figures; asserts nothing).

    python scripts/bench_prescribed.py              # the paper's manoeuvre, prescribed
    python scripts/bench_prescribed.py --reference  # also rtol = 1e-9 and the deviations from it

The SRMS with the 15 t payload driven along the paper's cycloid (every joint 0 → 0.4 rad in
20 s), run to 30 s with ``flexpin.simulate(arm, None, 30, prescribed=trajectory)``:
1. µs per elastic f(t, y) and per Jacobian (with ∂f/∂t);
2. wall time (fastest of --repeat runs, and their median) of the whole call and of its
   integration (``stats["wall_s"]``; the rest is the 3 001 output samples), steps, evaluations;
3. with --compare: the paper's 30 s PD run (``run_case("pd")``, compiled step loop) timed the
   same way, for scale on a machine whose speed varies;
4. with --reference: the largest deviation of q_e, q̇_e and τ from an rtol = 1e-9 run.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import flexpin
from flexpin.sim.prescribed import _PrescribedElastic


def per_call_us(fn, n=2000) -> float:
    fn()
    t0 = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t0) / n * 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reference", action="store_true", help="compare with an rtol = 1e-9 run")
    ap.add_argument("--repeat", type=int, default=5, help="runs per timing (fastest and median shown)")
    ap.add_argument("--compare", action="store_true", help="also time the paper's PD run")
    ap.add_argument("--rtol", type=float, default=1e-6)
    ap.add_argument("--t-final", type=float, default=30.0)
    args = ap.parse_args()

    arm = flexpin.srms(payload=flexpin.Payload.paper())
    traj = flexpin.CycloidalTrajectory.paper(arm.rigid)
    sysf = _PrescribedElastic(arm, traj.joint)
    y = np.random.default_rng(0).normal(size=2 * arm.n_modes) * 1e-3
    print(f"SRMS, 15 t payload, paper cycloid (T = {traj.T:g} s), prescribed: {2 * arm.n_modes} elastic states")
    print(f"  elastic f(t, y)          : {per_call_us(lambda: sysf(7.0, y)):8.1f} us")
    print(f"  Jacobian and df/dt       : {per_call_us(lambda: sysf.jacobian_and_time_derivative(7.0, y), 500):8.1f} us")

    flexpin.simulate(arm, None, 0.5, prescribed=traj)  # (kernels loaded)
    walls, integ = [], []
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        res = flexpin.simulate(arm, None, args.t_final, prescribed=traj, rtol=args.rtol)
        walls.append(time.perf_counter() - t0)
        integ.append(res.stats["wall_s"])
    s = res.stats
    print(
        f"  {args.t_final:g} s run, rtol {args.rtol:g}: {min(walls):.3f} s [{np.median(walls):.3f} s] "
        f"(integration {min(integ):.3f} s [{np.median(integ):.3f} s]; {len(res.t)} samples), "
        f"{s['n_steps']} steps ({s['n_rejected']} rejected), {s['nfev']} f, {s['njev']} Jacobians; "
        f"status {res.status}"
    )
    nj = arm.n_joints
    print(
        f"  max |q_e| {np.abs(res.q[:, nj:]).max():.4g}, max |tau| per joint (N m): "
        + ", ".join(f"{x:.4g}" for x in np.abs(res.tau).max(axis=0))
    )
    if args.compare:
        pd_walls, pd_integ = [], []
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            r = flexpin.run_case("pd", arm=arm, t_final=args.t_final, rtol=args.rtol)
            pd_walls.append(time.perf_counter() - t0)
            pd_integ.append(r.stats["wall_s"])
        print(
            f"  for scale, run_case('pd'): {min(pd_walls):.3f} s [{np.median(pd_walls):.3f} s] "
            f"(integration {min(pd_integ):.3f} s [{np.median(pd_integ):.3f} s]), {r.stats['n_steps']} steps"
        )
    if args.reference:
        t0 = time.perf_counter()
        ref = flexpin.simulate(arm, None, args.t_final, prescribed=traj, rtol=1e-9)
        print(f"  reference rtol 1e-9: {time.perf_counter() - t0:.2f} s, {ref.stats['n_steps']} steps")
        for name, a, b in (
            ("q_e", res.q[:, nj:], ref.q[:, nj:]),
            ("q_e dot", res.v[:, nj:], ref.v[:, nj:]),
            ("tau", res.tau, ref.tau),
            ("tip position", res.tip_pose[:, :3], ref.tip_pose[:, :3]),
        ):
            d = np.abs(a - b).max()
            print(f"  deviation {name:>12}: {d:.3g} (of max {np.abs(b).max():.4g}: {d / np.abs(b).max():.2g} relative)")


if __name__ == "__main__":
    main()
