"""Diagnostics of the reproduction: eq. (30) as printed, the true Jacobian J_θ(θ, q_e), the rigid
arm, the feed-forward wrench error and the static tip compliance of the booms."""

from __future__ import annotations

import time

import numpy as np

from .._kernels.layouts import TRUE_JACOBIAN
from ..control.base import Measurement
from ..control.gains import PaperGains
from ..control.paper_laws import FixedParameterController, make_controller
from ..control.trajectory import CycloidalTrajectory
from ..errors import InputError
from ..model.kinematics import P_t
from ..model.payload import PARAM_NAMES, Payload
from ..model.presets import arm_from_description, srms
from ..sim.result import Result
from ..sim.simulation import simulate
from .cases import _trajectory_meta, case_signals, run_case
from .summary import _per_coord

# ============================================================================ diagnostics
#: Diagnostic runs of :func:`reproduce` (not the paper's): the fixed-parameter law with one
#: ingredient changed, to locate the source of its error.
DIAGNOSTICS = {
    "fixed_rigid_arm": "rigid SRMS (same links and payload): no flexibility, unmodelled link inertia only",
    "fixed_true_jacobian": "true J_theta(theta, q_e) in eq. (30) instead of J_theta(theta, 0) (needs q_e: "
    "not implementable, diagnostic only)",
    "fixed_eq30_as_printed": "eq. (30) with the hat where the paper prints it: J_theta^T W a - Jhat_theta^T K_d s_mu",
}


_NO_STATE = np.zeros(0)


class _TrueJacobianFixedLaw:
    """τ = Ĵ_θᵀ(θ, q_e) W a − J_θᵀ(θ, q_e) K_d s_μ: the fixed-parameter law with the *flexible* arm's
    Jacobian.  A truth-side torque function ``(t, q, v) -> τ`` (it reads q_e), for diagnosis only."""

    def __init__(self, arm, ctrl):
        self.arm, self.ctrl = arm, ctrl
        self.n = arm.n_joints

    def __call__(self, t, q, v):

        arm, n = self.arm, self.n
        rho, rho_dot = arm.tip_state(q, v)
        w, Ks = self.ctrl.feedforward_and_feedback(float(t), Measurement(q[:n], v[:n], rho, rho_dot), _NO_STATE)
        Jt, _ = arm.tip_jacobians(q)
        return (P_t(rho) @ Jt).T @ w - Jt.T @ Ks

    def _law_data(self):
        """This law for the compiled closed loop (kind TRUE_JACOBIAN: the fixed law's packing and
        the arm's chain for Ĵ_θ(θ, q_e)), or None when either is not compilable."""
        law = self.ctrl._law_data()
        if law is None or self.arm._chain is None or law.zero_ff or law.adaptive or law.as_printed:
            return None

        return law._replace(kind=TRUE_JACOBIAN, fcd=self.arm._chain)


def run_diagnostic(
    kind: str, *, t_final: float = 30.0, rtol: float = 1e-6, dt_out: float = 0.01, progress_callback=None
) -> Result:
    """One of :data:`DIAGNOSTICS` at the paper's 15 000 kg case (a :class:`Result` like run_case's)."""

    if kind not in DIAGNOSTICS:
        raise InputError(f"diagnostic: must be one of {sorted(DIAGNOSTICS)}, got {kind!r}")
    payload = Payload.paper()
    if kind == "fixed_rigid_arm":
        res = run_case(
            "fixed",
            arm=srms(flexible=False, payload=payload),
            t_final=t_final,
            rtol=rtol,
            dt_out=dt_out,
            name=kind,
            progress_callback=progress_callback,
        )
    elif kind == "fixed_eq30_as_printed":
        arm = srms(payload=payload)
        traj = CycloidalTrajectory.paper(arm.rigid)
        g = PaperGains.design(payload, traj)
        ctrl = FixedParameterController(arm, traj, g, eq30="as_printed")
        meta = dict(
            name=kind,
            controller="fixed",
            arm=arm.describe(),
            gains=g.to_dict(),
            payload=dict(zip(PARAM_NAMES, payload.params.tolist())),
            trajectory=_trajectory_meta(traj),
            t_final=t_final,
            rtol=rtol,
            dt_out=dt_out,
        )
        t0 = time.perf_counter()
        res = simulate(arm, ctrl, t_final, dt_out=dt_out, rtol=rtol, atol="unit", progress=progress_callback, meta=meta)
        res.extra.update(case_signals(res, arm, ctrl))
        res.meta["wall_s"] = time.perf_counter() - t0
        res.meta["stability"] = "stable" if res.status == "ok" else "unstable"
    else:
        arm = srms(payload=payload)
        traj = CycloidalTrajectory.paper(arm.rigid)
        g = PaperGains.design(payload, traj)
        ctrl = make_controller("fixed", arm, traj, g)
        meta = dict(
            name=kind,
            controller="fixed",
            arm=arm.describe(),
            gains=g.to_dict(),
            payload=dict(zip(PARAM_NAMES, payload.params.tolist())),
            trajectory=_trajectory_meta(traj),
            t_final=t_final,
            rtol=rtol,
            dt_out=dt_out,
        )
        t0 = time.perf_counter()
        res = simulate(
            arm,
            _TrueJacobianFixedLaw(arm, ctrl),
            t_final,
            dt_out=dt_out,
            rtol=rtol,
            atol="unit",  # (as run_case: flexpin.sim.tolerances)
            progress=progress_callback,
            meta=meta,
        )
        res.extra.update(case_signals(res, arm, ctrl))
        res.meta["wall_s"] = time.perf_counter() - t0
        res.meta["stability"] = "stable" if res.status == "ok" else "unstable"
    res.meta["description"] = DIAGNOSTICS[kind]
    res.meta["diagnostic"] = kind
    return res


def feedforward_wrench_error(result: Result, every: int = 10, max_cond: float = 1e4) -> dict | None:
    """How wrong the feed-forward wrench is on the flexible arm, along a fixed-parameter run.

    The law applies τ_ff = Ĵ_θᵀ(θ, 0) W a; on the truth model that torque acts on the payload as
    the wrench f = Ĵ_θ^{-T}(θ, q_e) τ_ff (eq. 6 with the true Jacobian).  Returns the RMS and max of
    |f − W a| / max_t |W a| over the run (force and moment parts separately), skipping the samples
    where Ĵ_θ(θ, q_e) is near-singular (condition number > ``max_cond``: the start at θ = 0);
    None when every sample is.
    """

    meta = result.meta or {}
    arm = arm_from_description(meta["arm"])
    traj = CycloidalTrajectory.paper(arm.rigid)
    g = PaperGains.design(arm.payload, traj)
    ctrl = make_controller("fixed", arm, traj, g)
    n = arm.n_joints
    wa, err = [], []
    for k in range(0, len(result.t), max(1, int(every))):
        q, v = result.q[k], result.v[k]
        rho, rho_dot = result.tip_pose[k], result.tip_velocity[k]
        tm = ctrl.terms(float(result.t[k]), Measurement(q[:n], v[:n], rho, rho_dot), np.zeros(0))
        w = tm.W @ ctrl.a
        tau_ff = arm.rigid.body_jacobian(q[:n]).T @ w
        Jt, _ = arm.tip_jacobians(q)
        Jh = P_t(rho) @ Jt
        if np.linalg.cond(Jh) > max_cond:  # θ(0) = 0 is a singular configuration of the SRMS
            continue
        f = np.linalg.solve(Jh.T, tau_ff)
        wa.append(w)
        err.append(f - w)
    if not wa:
        return None
    wa, err = np.array(wa), np.array(err)
    out = {}
    for part, sl in (("force", slice(0, 3)), ("moment", slice(3, 6))):
        ref = np.linalg.norm(wa[:, sl], axis=1).max()
        e = np.linalg.norm(err[:, sl], axis=1) / ref
        out[part] = dict(
            rms_relative=float(np.sqrt(np.mean(e**2))),
            max_relative=float(e.max()),
            max_abs=float(np.linalg.norm(err[:, sl], axis=1).max()),
            max_reference=float(ref),
        )
    out["samples"] = int(len(wa))
    # translational feedback stiffness of the PD part at ρ̄_d: (K_d Λ)_xx = Ω_c² m_t for the paper's gains
    out["feedback_stiffness_N_per_m"] = float((g.K_d @ g.Lambda)[0, 0])
    return out


def static_tip_compliance(arm=None) -> dict:
    """Diagonal of the tip compliance J_e K_ee⁻¹ J_eᵀ at θ = 0, q_e = 0 (m/N and rad/(N m))."""

    arm = arm or srms(payload=Payload.paper())
    _, Je = arm.tip_jacobians(np.zeros(arm.nq))
    K = arm.stiffness[arm.n_joints :, arm.n_joints :]
    Cm = Je @ np.linalg.solve(K, Je.T)
    return _per_coord(np.diag(Cm))
