"""Compiled closed loop of the built-in laws: τ and ż of a packed law, f(t, x) and its Jacobian.

The plant is :mod:`flexpin._kernels.chain` (through :mod:`flexpin._kernels.plant`); the laws are
the kernels the Python controllers already call (:mod:`flexpin._kernels.mu_tip` for the μ-tip
laws, eq. 30 as printed included; the joint PD and the true-Jacobian diagnostic of
:mod:`flexpin.experiment` in :func:`law_output`), so the arithmetic is the same as the Python
path's; the tests compare the two.  The step loop around them is :mod:`flexpin._kernels.rosenbrock`.

The plant's part of the Jacobian is Pinocchio's RNEA derivatives on the fine model, once per step
(:func:`_jacobian` takes them as arguments).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numba.core.extending import intrinsic

from .calls import call_kernel, kernel_only, unowned
from .chain import tip_jacobian
from .layouts import (
    CB_ADDRESS,
    CB_DONE,
    CB_FAILED,
    CB_HANDLE,
    CB_JACOBIAN,
    CB_MODE,
    CB_OUTPUT,
    JOINT_PD,
    PY_HELD,
    PY_MEASURED,
    PY_STATE,
    TRUE_JACOBIAN,
)
from .mu_tip import mu_tip_jacobian, mu_tip_output, mu_tip_terms
from .tip_algebra import P_t_inv, _wrap_angle
from .rigid import rigid_placement_and_jacobian
from .plant import (
    _chain,
    accel,
    chain_state_terms,
    chain_tip_state,
    closed_loop_jacobian,
    cycloid_desired,
    cycloid_joint,
    mat_mul,
    mat_t_vec,
    mat_vec,
    project,
    tangent_stiffness,
    tip_rate_jacobians,
)


@intrinsic
def call_address(typingctx, address, handle):
    """``int64 f(int64 handle)`` called through its address: a ctypes callback into Python (the
    derivative pass of :mod:`flexpin.sim.compiled`, a Python law's output or Jacobian): a plain C
    call, cheaper than numba's object mode."""
    from llvmlite import ir
    from numba import types

    sig = types.int64(types.int64, types.int64)

    def codegen(context, builder, signature, args):
        fnty = ir.FunctionType(ir.IntType(64), [ir.IntType(64)])
        fn = builder.inttoptr(args[0], fnty.as_pointer())
        return builder.call(fn, [args[1]])

    return sig, codegen


@kernel_only
def python_law(law, mode, t, q, v, z, rho, rho_dot):
    """Ask a Python law (PY_MEASURED, PY_STATE) for its output (mode CB_OUTPUT: τ, ż into
    ``law.cb_out``) or its Jacobian (CB_JACOBIAN, at the τ, ż in ``cb_out``: into ``law.cb_jac``)
    at (t, q, q̇, z, ρ, ρ̇), through its callback.  Returns False when the call failed, now or
    before (``cb[CB_FAILED]`` is then set, and the law is not called again): the integration stops
    and the caller re-raises the law's exception."""
    cb = law.cb
    if cb[CB_FAILED] != 0:
        return False
    buf = law.cb_in
    n, nz = q.size, z.size
    buf[0] = t
    for i in range(n):
        buf[1 + i] = q[i]
        buf[1 + n + i] = v[i]
    for i in range(nz):
        buf[1 + 2 * n + i] = z[i]
    for i in range(6):
        buf[1 + 2 * n + nz + i] = rho[i]
        buf[7 + 2 * n + nz + i] = rho_dot[i]
    cb[CB_MODE] = mode
    cb[CB_DONE] = 0
    if call_address(cb[CB_ADDRESS], cb[CB_HANDLE]) != 0 or (cb[CB_DONE] != 1 and cb[CB_DONE] != 2):
        cb[CB_FAILED] = 1
        return False
    return True


@kernel_only
def _python_output(law, t, q, v, z, rho, rho_dot):
    """(τ, ż) of a Python law (NaN when its call failed)."""
    nj = law.cb_out.size - z.size
    if not python_law(law, np.int64(CB_OUTPUT), t, q, v, z, rho, rho_dot):
        return np.full(nj, np.nan), np.full(z.size, np.nan)
    return law.cb_out[:nj].copy(), law.cb_out[nj:].copy()


@kernel_only
def _python_jacobian(law, t, q, v, z, rho, rho_dot, tau, zdot):
    """The Jacobian rows [τ; ż] of a Python law at (τ, ż) = its output there (NaN when its call
    failed); columns as :attr:`~flexpin._kernels.layouts.LawData.cb_jac`."""
    nj = tau.size
    law.cb_out[:nj] = tau
    law.cb_out[nj:] = zdot
    if not python_law(law, np.int64(CB_JACOBIAN), t, q, v, z, rho, rho_dot):
        return np.full(law.cb_jac.shape, np.nan)
    return law.cb_jac.copy()


@njit(cache=True, inline="always")
def _mu_tip_inputs(law, t, theta, z):
    """What a μ-tip law needs besides the measurement: the rigid end-effector placement and
    Ĵ_θ(θ, 0), the desired motion (ρ_d, ρ̇_d, ρ̈_d, P_t(ρ_d), Ṗ_t) at t, and â."""
    p, R, Jb = call_kernel(rigid_placement_and_jacobian, law.rcd, theta)
    rho_d, rd, rdd, P_d, Pdot_d = call_kernel(cycloid_desired, law.tcd, law.th0, law.thT, law.T, t)
    a_hat = z.copy() if law.adaptive else law.a_fixed
    return p, R, Jb, rho_d, rd, rdd, P_d, Pdot_d, a_hat


@njit(cache=True, inline="always")
def law_output(law, t, theta, theta_dot, rho, rho_dot, z, q, v):
    """(τ, ż) of the packed law at the measurement (θ, θ̇, ρ, ρ̇) and controller state z (q and q̇,
    the arm's coordinates and velocities, are read by TRUE_JACOBIAN and the Python laws only)."""
    if law.kind == PY_MEASURED or law.kind == PY_STATE:
        return _python_output(law, t, q, v, z, rho, rho_dot)
    if law.kind == PY_HELD:  # a sampled law: τ_k, held since its last sample
        return law.cb_out[: theta.size].copy(), np.zeros(0)
    if law.kind == JOINT_PD:
        th_d, thd_d, _ = cycloid_joint(law.th0, law.thT, law.T, t)
        return mat_vec(law.Kp_joint, th_d - theta) + mat_vec(law.Kd_joint, thd_d - theta_dot), np.zeros(0)
    p, R, Jb, rho_d, rd, rdd, P_d, Pdot_d, a_hat = _mu_tip_inputs(law, t, theta, z)
    if law.kind == TRUE_JACOBIAN:
        # τ = Ĵ_θᵀ(θ, q_e) W a − J_θᵀ(θ, q_e) K_d s_μ, Ĵ_θ(θ, q_e) the joint columns of the LOCAL tip
        # Jacobian and J_θ = P_t(ρ)⁻¹ Ĵ_θ (experiment._TrueJacobianFixedLaw)
        terms = call_kernel(
            mu_tip_terms,
            theta_dot,
            rho,
            rho_dot,
            p,
            R,
            Jb,
            rho_d,
            rd,
            rdd,
            P_d,
            Pdot_d,
            law.mu,
            law.Lam,
            law.Kd,
            a_hat,
            law.zero_ff,
        )
        wrench, Ks = terms[9], terms[10]
        nj = theta.size
        Jl = np.ascontiguousarray(call_kernel(tip_jacobian, law.fcd, q)[2][:, :nj])
        Jt = mat_mul(P_t_inv(rho), Jl)
        return mat_t_vec(Jl, wrench) - mat_t_vec(Jt, Ks), np.zeros(0)
    return call_kernel(
        mu_tip_output,
        theta_dot,
        rho,
        rho_dot,
        p,
        R,
        Jb,
        rho_d,
        rd,
        rdd,
        P_d,
        Pdot_d,
        law.mu,
        law.Lam,
        law.Kd,
        law.Gam,
        a_hat,
        law.zero_ff,
        law.adaptive,
        law.as_printed,
    )


#: :func:`law_output` as a kernel of its own, for the callers off the hot path (the Jacobian's time
#: difference, the true-Jacobian law's torque, the output samples), which call it through its
#: address: inlined, its branches over the packed law (about a hundred arrays) cost each of them
#: several seconds of compilation.  :func:`closed_loop_f`, called at every stage, inlines it.
@kernel_only
def _law_output(law, t, theta, theta_dot, rho, rho_dot, z, q, v):
    """:func:`law_output`, compiled once."""
    return law_output(law, t, theta, theta_dot, rho, rho_dot, z, q, v)


@kernel_only
def _law_jacobian(law, t, theta, theta_dot, rho, rho_dot, z, tau, zdot, dt, q, v):
    """(∂τ/∂y, ∂τ/∂z, ∂ż/∂y, ∂ż/∂z, ∂τ/∂t, ∂ż/∂t) of the packed law (a measurement law: not
    TRUE_JACOBIAN, whose torque depends on q_e, see :func:`_jacobian`), y =
    col{θ, θ̇, ρ, ρ̇}; ∂/∂t by a forward difference dt of :func:`law_output` (τ, ż its value at t)."""
    n = theta.size
    if law.kind == PY_MEASURED:  # the law's own Jacobian (or its finite differences), from Python
        jac = _python_jacobian(law, t, q, v, z, rho, rho_dot, tau, zdot)
        ny, nz = 2 * n + 12, z.size
        return (
            np.ascontiguousarray(jac[:n, :ny]),
            np.ascontiguousarray(jac[:n, ny : ny + nz]),
            np.ascontiguousarray(jac[n:, :ny]),
            np.ascontiguousarray(jac[n:, ny : ny + nz]),
            jac[:n, ny + nz].copy(),
            jac[n:, ny + nz].copy(),
        )
    if law.kind == JOINT_PD:
        dtau_dy = np.zeros((n, 2 * n + 12))
        dtau_dy[:, :n] = -law.Kp_joint
        dtau_dy[:, n : 2 * n] = -law.Kd_joint
        dtau_dz, dzd_dy, dzd_dz = np.zeros((n, 0)), np.zeros((0, 2 * n + 12)), np.zeros((0, 0))
    else:
        p, R, Jb, rho_d, rd, rdd, P_d, Pdot_d, a_hat = _mu_tip_inputs(law, t, theta, z)
        dtau_dy, dtau_dz, dzd_dy, dzd_dz = call_kernel(
            mu_tip_jacobian,
            theta_dot,
            rho,
            rho_dot,
            p,
            R,
            Jb,
            rho_d,
            rd,
            rdd,
            P_d,
            Pdot_d,
            law.mu,
            law.Lam,
            law.Kd,
            law.Gam,
            a_hat,
            law.zero_ff,
            law.adaptive,
            law.as_printed,
        )
    tau1, zdot1 = call_kernel(_law_output, law, t + dt, theta, theta_dot, rho, rho_dot, z, q, v)
    return dtau_dy, dtau_dz, dzd_dy, dzd_dz, (tau1 - tau) / dt, (zdot1 - zdot) / dt


@kernel_only
def _truth_torque(plant, law, t, q, v):
    """τ(t, q, q̇) of a TRUE_JACOBIAN law: the measurement from the plant's tip state, then the law."""
    nj = plant.jtype.shape[0]
    rho, rho_dot = call_kernel(chain_tip_state, plant, q, v)[:2]
    return call_kernel(_law_output, law, t, q[:nj].copy(), v[:nj].copy(), rho, rho_dot, np.zeros(0), q, v)[0]


@kernel_only
def _truth_torque_derivatives(plant, law, t, q, v, tau, dt):
    """(∂τ/∂q, ∂τ/∂q̇, ∂τ/∂t) of a TRUE_JACOBIAN law by forward differences, the arithmetic of
    :meth:`flexpin.sim.closed_loop._ClosedLoop._fd_torque` for a torque callable (steps 1e-7·max(1, |x_i|);
    ∂τ/∂t from τ, the law's value at (t, q, q̇), and step dt)."""
    n = q.size
    nj = plant.jtype.shape[0]
    tau0 = _truth_torque(plant, law, t, q, v)
    dq = np.empty((nj, n))
    dv = np.empty((nj, n))
    for i in range(n):
        hq = 1e-7 * max(1.0, abs(q[i]))
        qp = q.copy()
        qp[i] += hq
        dq[:, i] = (_truth_torque(plant, law, t, qp, v) - tau0) / hq
        hv = 1e-7 * max(1.0, abs(v[i]))
        vp = v.copy()
        vp[i] += hv
        dv[:, i] = (_truth_torque(plant, law, t, q, vp) - tau0) / hv
    return dq, dv, (_truth_torque(plant, law, t + dt, q, v) - tau) / dt


@kernel_only
def _jacobian(
    plant, K, D, law, t, x, M, tau, zdot, rho, rho_dot, dtau_q, dtau_v, T_csr, R_tip, nu_tip, Jb_tip, dnu_dq, dt
):
    """(∂f/∂x, ∂f/∂t) of the compiled closed loop, the arithmetic of
    :meth:`flexpin.sim.closed_loop._ClosedLoop.jacobian_and_time_derivative`: the plant from Pinocchio's
    RNEA derivatives on the fine model (dtau_q, dtau_v, projected with T_csr = (ptr, col, val),
    the rows of T) and its tip frame (R, LOCAL twist, Jacobian and velocity derivatives, after
    that pass), the law from :func:`_law_jacobian` (a TRUE_JACOBIAN law, a torque of the full
    state, by the forward differences of :func:`_truth_torque_derivatives`)."""
    n = plant.nq
    nj = plant.jtype.shape[0]
    ptr, col, val = T_csr
    K = tangent_stiffness(plant, K, x[:n].copy())  # K + ∂²V_geo/∂q² (K itself without geometric stiffening)
    if law.kind == PY_HELD or law.kind == PY_STATE or law.kind == TRUE_JACOBIAN:
        # a torque of the full state (none at all for a held one): its ∂τ/∂q, ∂τ/∂q̇, ∂τ/∂t
        if law.kind == PY_HELD:  # a held torque: the plant's Jacobian alone
            dtq, dtv, dtau_dt = np.zeros((nj, n)), np.zeros((nj, n)), np.zeros(nj)
        elif law.kind == PY_STATE:  # its Jacobian from Python
            jac = _python_jacobian(law, t, x[:n].copy(), x[n : 2 * n].copy(), np.zeros(0), rho, rho_dot, tau, zdot)
            dtq, dtv = np.ascontiguousarray(jac[:, :n]), np.ascontiguousarray(jac[:, n : 2 * n])
            dtau_dt = jac[:, 2 * n].copy()
        else:  # TRUE_JACOBIAN: forward differences, as _fd_torque
            dtq, dtv, dtau_dt = call_kernel(
                _truth_torque_derivatives, plant, law, t, x[:n].copy(), x[n : 2 * n].copy(), tau, dt
            )
        return call_kernel(
            closed_loop_jacobian,
            M,
            project(dtau_q, ptr, col, val, n),
            project(dtau_v, ptr, col, val, n),
            K,
            D,
            dtq,
            dtv,
            np.zeros((nj, 0)),
            dtau_dt,
            np.zeros((0, n)),
            np.zeros((0, n)),
            np.zeros((0, 0)),
            np.zeros(0),
        )
    theta, theta_dot = x[:nj].copy(), x[n : n + nj].copy()
    z = x[2 * n :].copy()
    dtau_dy, dtau_dz, dzd_dy, dzd_dz, dtau_dt, dzdt = call_kernel(
        _law_jacobian, law, t, theta, theta_dot, rho, rho_dot, z, tau, zdot, dt, x[:n].copy(), x[n : 2 * n].copy()
    )
    Jtip, drho_dot_dq = tip_rate_jacobians(rho, R_tip, nu_tip, Jb_tip, dnu_dq, T_csr, n)
    dtq = _chain(dtau_dy, Jtip, drho_dot_dq, nj, True)
    dtv = _chain(dtau_dy, Jtip, drho_dot_dq, nj, False)
    dzq = _chain(dzd_dy, Jtip, drho_dot_dq, nj, True)
    dzv = _chain(dzd_dy, Jtip, drho_dot_dq, nj, False)
    return call_kernel(
        closed_loop_jacobian,
        M,
        project(dtau_q, ptr, col, val, n),
        project(dtau_v, ptr, col, val, n),
        K,
        D,
        dtq,
        dtv,
        np.ascontiguousarray(dtau_dz),
        dtau_dt,
        dzq,
        dzv,
        np.ascontiguousarray(dzd_dz),
        dzdt,
    )


@njit(cache=True)
def jacobian(
    plant, K, D, law, t, x, M, tau, zdot, rho, rho_dot, dtau_q, dtau_v, T_csr, R_tip, nu_tip, Jb_tip, dnu_dq, dt
):
    """:func:`_jacobian` for a call from Python (the Python step loop of a compiled closed loop,
    :meth:`flexpin.sim.closed_loop._ClosedLoop.jacobian_and_time_derivative`)."""
    return call_kernel(
        _jacobian,
        plant,
        K,
        D,
        law,
        t,
        x,
        M,
        tau,
        zdot,
        rho,
        rho_dot,
        dtau_q,
        dtau_v,
        T_csr,
        R_tip,
        nu_tip,
        Jb_tip,
        dnu_dq,
        dt,
    )


@njit(cache=True)
def closed_loop_f(plant, K, D, law, t, x):
    """f(t, x) = col{q̇, q̈, ż} and what it computed: (f, M, q̈, τ, ż, ρ, ρ̇)."""
    return _closed_loop_f(plant, K, D, law, t, x)


@njit(cache=True, inline="always")
def _closed_loop_f(plant, K, D, law, t, x):
    """:func:`closed_loop_f`'s body, with the law's and the plant's wrappers it calls inlined
    (:func:`law_output`, :func:`_mu_tip_inputs`, :func:`~flexpin._kernels.plant.chain_state_terms`): a
    compiled call counts a reference to every array of its NamedTuple arguments on entry and
    exit — the packed plant and law hold about a hundred — and those atomic operations were 14 %
    of an evaluation (21.5 → 18.5 µs inlined).  The step (:mod:`flexpin._kernels.rosenbrock`)
    calls :func:`closed_loop_f` itself: inlining this body at its three call sites there cost
    compile time (each copy re-typed and re-optimised) and bought no measurable speed."""
    n = plant.nq
    nj = plant.jtype.shape[0]
    q = x[:n].copy()
    v = x[n : 2 * n].copy()
    z = x[2 * n :].copy()
    M, nvec, rho, rho_dot = chain_state_terms(plant, K, D, q, v)
    tau, zdot = law_output(law, t, q[:nj].copy(), v[:nj].copy(), rho, rho_dot, z, q, v)
    qdd = accel(M, nvec, tau)
    f = np.empty(x.size)
    f[:n] = v
    f[n : 2 * n] = qdd
    f[2 * n :] = zdot
    return f, M, qdd, tau, zdot, rho, rho_dot


@njit(cache=True)
def sample_outputs(plant, K, D, law, ts, X):
    """(τ, ρ, ρ̇) at the output samples (rows of X at times ts)."""
    plant, K, D, law = unowned((plant, K, D, law))  # (borrowed: calls.unowned)
    m = ts.size
    nj = plant.jtype.shape[0]
    taus = np.empty((m, nj))
    rhos = np.empty((m, 6))
    rhods = np.empty((m, 6))
    n = plant.nq
    for i in range(m):
        x = X[i]
        # the tip state from the chain's forward kinematics, then the law
        rho, rho_dot = call_kernel(chain_tip_state, plant, x[:n].copy(), x[n : 2 * n].copy())[:2]
        tau, _ = call_kernel(
            _law_output,
            law,
            ts[i],
            x[:nj].copy(),
            x[n : n + nj].copy(),
            rho,
            rho_dot,
            x[2 * n :].copy(),
            x[:n].copy(),
            x[n : 2 * n].copy(),
        )
        taus[i] = tau
        rhos[i] = rho
        rhods[i] = rho_dot
    return taus, rhos, rhods


# ============================================================================ per-step checks, signals
@njit(cache=True)
def tip_divergence(tcd, th0, thT, T, t, theta, theta_dot, rho, rho_dot, z, est_scale):
    """The quantities of :meth:`flexpin.control.MuTipController.diverged`: (all finite, largest
    |position error|, largest |attitude error| (wrapped), largest |â_m| / scale_m, its index m)."""
    finite = True
    for a in (theta, theta_dot, rho, rho_dot):
        for i in range(a.size):
            if not math.isfinite(a[i]):
                finite = False
    for i in range(z.size):
        if not math.isfinite(z[i]):
            finite = False
    if not finite:
        return False, 0.0, 0.0, 0.0, 0
    rho_d = call_kernel(cycloid_desired, tcd, th0, thT, T, t)[0]
    ep = max(abs(rho[0] - rho_d[0]), abs(rho[1] - rho_d[1]), abs(rho[2] - rho_d[2]))
    ea = 0.0
    for i in range(3, 6):
        ea = max(ea, abs(_wrap_angle(rho[i] - rho_d[i])))
    r_max, m = 0.0, 0
    for i in range(z.size):
        r = abs(z[i]) / est_scale[i]
        if r > r_max:
            r_max, m = r, i
    return True, ep, ea, r_max, m


@njit(cache=True)
def mu_tip_signals(law, ts, TH, THD, RHO, RHOD, Z):
    """The result-file signals of :func:`flexpin.experiment.case_signals` at every sample, for a
    μ-tip law: an array (7, m, 6) of ρ_d, ρ̇_d, ρ − ρ_d (angles wrapped),
    ρ̇ − ρ̇_d, ρ̃_μ, s_μ, ρ − F(θ) (wrapped)."""
    law = unowned(law)  # (borrowed: calls.unowned)
    m = ts.size
    out = np.empty((7, m, 6))
    for i in range(m):
        p, R, Jb, rho_d, rd, rdd, P_d, Pdot_d, a_hat = _mu_tip_inputs(law, ts[i], TH[i].copy(), Z[i])
        rho, rho_dot = RHO[i].copy(), RHOD[i].copy()
        terms = mu_tip_terms(
            THD[i].copy(),
            rho,
            rho_dot,
            p,
            R,
            Jb,
            rho_d,
            rd,
            rdd,
            P_d,
            Pdot_d,
            law.mu,
            law.Lam,
            law.Kd,
            a_hat,
            law.zero_ff,
        )
        F, e, s_mu = terms[0], terms[2], terms[4]
        for c in range(6):
            out[0, i, c] = rho_d[c]
            out[1, i, c] = rd[c]
            te, td = rho[c] - rho_d[c], rho[c] - F[c]
            if c >= 3:
                te, td = _wrap_angle(te), _wrap_angle(td)
            out[2, i, c] = te
            out[3, i, c] = rho_dot[c] - rd[c]
            out[4, i, c] = e[c]
            out[5, i, c] = s_mu[c]
            out[6, i, c] = td
    return out
