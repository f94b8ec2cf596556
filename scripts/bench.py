"""Benchmark of the truth model and closed-loop integration (prints figures; asserts nothing).

    python scripts/bench.py                # per-evaluation costs, 20 s SRMS under joint PD,
                                           # the paper's 30 s runs (pd, fixed, adaptive)
    python scripts/bench.py --reference    # also tight-tolerance reference runs (minutes)

Figures: µs per dynamics evaluation (forward dynamics, M, h, Newton Jacobian), then for 20 s of
the SRMS with the paper payload under a joint PD law: wall time, integrator steps, function and
Jacobian evaluations, LU decompositions, and the deviation of the tip pose from a reference run
(rtol = 1e-10) when --reference is given.
"""
from __future__ import annotations

import argparse
import time

import numpy as np

import flexpin
from flexpin.simulate import _as_controller, _ClosedLoop, simulate

KP, KD = 2e5, 2e6  # joint PD gains (N m/rad, N m s/rad) for the 15 t payload


def per_call_us(fn, n=2000) -> float:
    fn()
    t0 = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t0) / n * 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--reference", action="store_true", help="also run a tight-tolerance reference (slow)")
    ap.add_argument("--t-final", type=float, default=20.0)
    args = ap.parse_args()

    arm = flexpin.srms(payload=flexpin.Payload.paper())
    traj = flexpin.CycloidalTrajectory.paper(arm.rigid)

    def pd(t, q, v):
        th, thd, _ = traj.joint(t)
        return KP * (th - q[:6]) + KD * (thd - v[:6])

    rng = np.random.default_rng(0)
    q, v = rng.normal(size=arm.nq) * 0.05, rng.normal(size=arm.nq) * 0.05
    tau = np.zeros(arm.n_joints)
    loop = _ClosedLoop(arm, _as_controller(pd))
    x = np.concatenate([q, v])
    print(f"SRMS truth model: nq = {arm.nq}, fine Pinocchio model nv = {arm.model.nv}, "
          f"{arm.n_quadrature} Gauss stations per boom")
    print(f"  forward dynamics (checked API) : {per_call_us(lambda: arm.forward_dynamics(q, v, tau)):8.1f} us")
    print(f"  forward dynamics (hot path)    : {per_call_us(lambda: arm._accel(q, v, tau)):8.1f} us")
    print(f"  mass matrix M(q)               : {per_call_us(lambda: arm.mass_matrix(q)):8.1f} us")
    print(f"  bias h(q, v)                   : {per_call_us(lambda: arm.bias(q, v)):8.1f} us")
    print(f"  closed-loop f(t, x) (PD)       : {per_call_us(lambda: loop(1.0, x)):8.1f} us")
    print(f"  closed-loop Jacobian (analytic): {per_call_us(lambda: loop.jacobian(1.0, x), 200):8.1f} us")

    print(f"\n{args.t_final:g} s of the SRMS, 15 t payload, joint PD (Kp={KP:g}, Kd={KD:g}):")
    ref = simulate(arm, pd, args.t_final, rtol=1e-9) if args.reference else None
    if ref is not None:
        print(f"  reference rtol=1e-9: wall {ref.stats['wall_s']:.1f} s, steps {ref.stats['n_steps']}")
    for rtol in (1e-6, 1e-5):
        r = simulate(arm, pd, args.t_final, rtol=rtol)
        s = r.stats
        line = (f"  {s['method']} rtol={rtol:g}: wall {s['wall_s']:.2f} s ({args.t_final / s['wall_s']:.0f}x real "
                f"time), steps {s['n_steps']}, f-evals {s['nfev']}, Jacobians {s['njev']}, LUs {s['nlu']}, "
                f"status {r.status}")
        if ref is not None:
            d = np.abs(r.tip_pose - ref.tip_pose).max(axis=0)
            line += f"; max |tip pose - reference| {d[:3].max():.1e} m, {d[3:].max():.1e} rad"
        print(line, flush=True)

    print("\nThe paper's 30 s runs, 15 t payload (flexpin.run_case, default rtol = 1e-6):")
    from flexpin.experiment import run_case

    for name in ("pd", "fixed", "adaptive"):
        res = run_case(name, t_final=30.0)
        s = res.stats
        rms = np.sqrt(((res.tip_pose - res.extra["rho_d"]) ** 2).mean(axis=0))
        line = (f"  {name:8s}: wall {s['wall_s']:5.2f} s, steps {s['n_steps']}, f-evals {s['nfev']}, "
                f"Jacobians {s['njev']}, LUs {s['nlu']}, status {res.status}")
        if args.reference:
            ref = run_case(name, t_final=30.0, rtol=1e-9)
            rms_ref = np.sqrt(((ref.tip_pose - ref.extra["rho_d"]) ** 2).mean(axis=0))
            line += (f"; RMS tip errors vs rtol=1e-9 reference ({ref.stats['wall_s']:.0f} s): "
                     f"max relative deviation {np.max(np.abs(rms - rms_ref) / rms_ref):.1e}")
        print(line, flush=True)


if __name__ == "__main__":
    main()
