"""Compiled Rosenbrock steps and whole runs of a closed loop (:mod:`flexpin._kernels.closed_loop`).

A 30 s paper run takes ~2 000 Rosenbrock steps of six stages each.  Evaluated from Python, every
stage pays for a dozen calls (plant, desired motion, rigid kinematics, law, solve) and their
argument conversion.  Here :func:`rosenbrock_attempt` does one step attempt — the Rosenbrock
matrix, its factorisation, the six stages with their closed-loop evaluations, the error estimate
and the dense-output rows — :func:`_advance` one whole accepted step around it (Jacobian
assembly, step-size control, divergence checks, dense output), and :func:`integrate` the steps
of a run, in one compiled call that :func:`flexpin.sim.simulation` makes once (again after each
progress report).

The plant's part of the Jacobian is Pinocchio's RNEA derivatives on the fine model, once per
step: :func:`integrate` calls it back through a C function pointer (a ctypes callback).  The
Jacobian's first block row is exactly [0 I 0] (q̇ = v), so each linear system
(1/(hγ) I − J) k = r is solved by eliminating the q block: with c = 1/(hγ), k_q = (r_q + k_v)/c and

    [c I − A_v − A_q/c   −A_z    ] [k_v]   [r_v + A_q r_q / c]
    [−Z_v − Z_q/c        c I − Z_z] [k_z] = [r_z + Z_q r_q / c],

an (n + n_z)-square system (28 instead of 46 for the adaptive law), factorised once per attempt by
Gaussian elimination with partial pivoting.

Compile time: :func:`rosenbrock_attempt`, called from one place, is inlined (``inline="always"``)
into :func:`_advance`, one accepted step, which takes its 40 inputs in five tuples.
:func:`integrate` and :func:`_advance` call each other's kernels (the step, the closed loop, its
Jacobian) through their addresses (:mod:`flexpin._kernels.calls`), so that no kernel's compilation
repeats its callees'; the call of
:func:`_advance` is typed by a declared return type (:func:`_advance_returns`), so that the two
are compiled side by side in the two processes of a first use (:mod:`flexpin._kernels.warm`).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, types

from .calls import call_kernel, call_kernel_returning, kernel_only, unowned
from .closed_loop import _jacobian, closed_loop_f, call_address, python_law, tip_divergence
from .layouts import CB_CHECKS, CB_DIVERGED, CB_DONE, CB_FAILED, CB_SAMPLE, PY_HELD, STALL_FRACTION, STALL_STEPS
from .plant import mat_mul


# ============================================================================ linear algebra
@njit(cache=True)
def _lu_factor(A, piv):
    """In-place LU with partial pivoting (A = P L U); False if singular."""
    A, piv = unowned((A, piv))  # (borrowed from the caller; written in place, not returned)
    m = A.shape[0]
    for k in range(m):
        p = k
        big = abs(A[k, k])
        for i in range(k + 1, m):
            if abs(A[i, k]) > big:
                big = abs(A[i, k])
                p = i
        piv[k] = p
        if big == 0.0 or big != big:
            return False
        if p != k:
            for j in range(m):
                A[k, j], A[p, j] = A[p, j], A[k, j]
        inv = 1.0 / A[k, k]
        for i in range(k + 1, m):
            l_ = A[i, k] * inv
            A[i, k] = l_
            if l_ != 0.0:
                for j in range(k + 1, m):
                    A[i, j] -= l_ * A[k, j]
    return True


@njit(cache=True)
def _lu_solve(LU, piv, b):
    """Solve with the factors of :func:`_lu_factor` (b overwritten and returned)."""
    LU, piv = unowned((LU, piv))  # (b, returned, keeps its owner)
    m = LU.shape[0]
    for k in range(m):
        p = piv[k]
        if p != k:
            b[k], b[p] = b[p], b[k]
    for i in range(m):
        s = b[i]
        for j in range(i):
            s -= LU[i, j] * b[j]
        b[i] = s
    for i in range(m - 1, -1, -1):
        s = b[i]
        for j in range(i + 1, m):
            s -= LU[i, j] * b[j]
        b[i] = s / LU[i, i]
    return b


@njit(cache=True)
def reduced_matrix(J, c, n):
    """The (N − n)-square matrix of the q-eliminated system (module docstring); J's first n rows
    must be [0 I 0]."""
    N = J.shape[0]
    m = N - n
    G = np.empty((m, m))
    for i in range(m):
        for j in range(m):
            G[i, j] = -J[n + i, n + j] - J[n + i, j] / c if j < n else -J[n + i, n + j]
        G[i, i] += c
    return G


@njit(cache=True)
def reduced_solve(LU, piv, J, c, n, r):
    """k with (c I − J) k = r from the factors of :func:`reduced_matrix`."""
    LU, piv, J, r = unowned((LU, piv, J, r))  # (borrowed from the caller; k is new)
    N = r.size
    m = N - n
    b = np.empty(m)
    for i in range(m):
        s = r[n + i]
        for j in range(n):
            s += J[n + i, j] * r[j] / c
        b[i] = s
    _lu_solve(LU, piv, b)
    k = np.empty(N)
    for i in range(m):
        k[n + i] = b[i]
    for i in range(n):
        k[i] = (r[i] + b[i]) / c
    return k


# ============================================================================ one step attempt
@njit(cache=True, inline="always")
def rosenbrock_attempt(
    plant, K, D, law, gamma, alpha, gamma_i, A, C, Mw, E, H, new_f, t, y, f0, J, dfdt, h, rtol, atol, filt, start
):
    """One attempted Rosenbrock step of size h from (t, y) (the arithmetic of
    :meth:`flexpin.sim.integrators.Rosenbrock._attempt`); ``start`` is :func:`closed_loop_f`'s output
    at (t, y) (f0 its first item).

    Returns (ok, y_new, err_norm, hk, n_evals, end): ``ok`` False when the matrix is singular; hk
    the dense-output rows H K; ``end`` the :func:`closed_loop_f` output at (t + h, y_new) when the
    step is accepted (err_norm ≤ 1; counted in n_evals), to be the next step's first stage, and
    ``start`` itself otherwise (no evaluation).  ``filt``: measure (I − hγJ)⁻¹ e instead of the
    error estimate e (:class:`flexpin.sim.integrators.Rosenbrock`'s ``filter_error``).
    """
    n = plant.nq
    N = y.size
    ns = Mw.size
    c = 1.0 / (h * gamma)
    G = reduced_matrix(J, c, n)
    piv = np.empty(G.shape[0], dtype=np.int64)
    Kst = np.zeros((ns, N))
    if not _lu_factor(G, piv):
        return False, y.copy(), np.inf, np.zeros((H.shape[0], N)), 0, start
    n_evals = 0
    Fi = f0
    for i in range(ns):
        if i > 0 and new_f[i]:
            yi = y.copy()
            for j in range(i):
                a = A[i, j]
                if a != 0.0:
                    for r in range(N):
                        yi[r] += a * Kst[j, r]
            Fi = call_kernel(closed_loop_f, plant, K, D, law, t + alpha[i] * h, yi)[0]
            n_evals += 1
        rhs = Fi.copy()
        for j in range(i):
            cij = C[i, j] / h
            if cij != 0.0:
                for r in range(N):
                    rhs[r] += cij * Kst[j, r]
        if gamma_i[i] != 0.0:
            g = h * gamma_i[i]
            for r in range(N):
                rhs[r] += g * dfdt[r]
        Kst[i] = reduced_solve(G, piv, J, c, n, rhs)
    y_new = y.copy()
    ev = np.zeros(N)
    for r in range(N):
        s = 0.0
        for i in range(ns):
            s += Mw[i] * Kst[i, r]
            ev[r] += E[i] * Kst[i, r]
        y_new[r] += s
    if filt:  # (I − hγJ)⁻¹ e = c (c I − J)⁻¹ e
        ev = reduced_solve(G, piv, J, c, n, ev)
        for r in range(N):
            ev[r] *= c
    acc = 0.0
    finite = True
    for r in range(N):
        sc = atol[r] + rtol * max(abs(y[r]), abs(y_new[r]))
        er = ev[r] / sc
        if er != er or math.isinf(er):
            finite = False
        acc += er * er
    err_norm = max(math.sqrt(acc / N), 1e-10) if finite else np.inf
    hk = mat_mul(H, Kst)
    if err_norm > 1.0:  # rejected: no end point
        return True, y_new, err_norm, hk, n_evals, start
    end = call_kernel(closed_loop_f, plant, K, D, law, t + h, y_new)  # the next step's first stage
    return True, y_new, err_norm, hk, n_evals + 1, end


# ============================================================================ one whole step
#: status codes of :func:`_advance` and :func:`integrate` (EULER: only from :func:`integrate`;
#: CALLBACK: the derivative pass or a Python law raised, the caller re-raises its exception)
RUNNING, FINISHED, SINGULAR, UNDERFLOW, NOT_FINITE, ELASTIC, TIP_OR_ESTIMATE, EULER, CALLBACK, STALLED = (
    0,
    1,
    2,
    3,
    4,
    5,
    6,
    7,
    8,
    9,
)


@njit(cache=True)
def _dense_into(out, hk, y_old, y_new, f_old, f_new, h, s):
    """The continuous extension at θ = s on the last step (the method's own rows hk, or the
    cubic Hermite interpolant of (y, f) when the tableau has none)."""
    N = y_new.size
    if hk.shape[0]:
        for r in range(N):
            inner = hk[hk.shape[0] - 1, r]
            for i in range(hk.shape[0] - 2, -1, -1):
                inner = hk[i, r] + s * inner
            out[r] = (1.0 - s) * y_old[r] + s * (y_new[r] + (1.0 - s) * inner)
    else:
        h00 = (1 + 2 * s) * (1 - s) ** 2
        h10 = s * (1 - s) ** 2
        h01 = s * s * (3 - 2 * s)
        h11 = s * s * (s - 1)
        for r in range(N):
            out[r] = h00 * y_old[r] + h10 * h * f_old[r] + h01 * y_new[r] + h11 * h * f_new[r]


@kernel_only
def _advance(plant, K, D, law, tab, ctl, deriv, checks, t_bound, t, y, f0, end, dt, h, t_out, k, X_out):
    """One accepted step of the compiled closed loop, everything :func:`flexpin.sim.simulation.simulate`
    does per step: the Jacobian (from Pinocchio's derivative pass at (t, y), see :func:`_jacobian`),
    the attempts of :meth:`flexpin.sim.integrators.Rosenbrock.step` with its step-size control, the
    divergence checks of the loop (non-finite state, elastic bound, and for the μ-tip laws the
    tip error and estimate bounds of :meth:`~flexpin.control.MuTipController.diverged`), and the
    dense-output samples t_out[k:] ≤ t_new written into X_out.

    ``end`` is :func:`closed_loop_f`'s output at (t, y).  Returns (status, t, y, f, end, h, k,
    n_attempts, n_rejected, n_evals, n_lu); status RUNNING or FINISHED after an accepted step
    whose samples were written, else the reason it stopped (no samples written)."""
    gamma, alpha, gamma_i, A, C, Mw, E, H, new_f, order = tab
    safety, fac_min, fac_max, max_step, rtol, atol, filt = ctl
    dtau_q, dtau_v, T_csr, R_tip, nu_tip, Jb_tip, dnu_dq = deriv
    elastic_bound, tip_checks, bounds, est_scale = checks
    n = plant.nq
    nj = plant.jtype.shape[0]
    _, M, qdd, tau, zdot, rho, rho_dot = end
    J, dfdt = call_kernel(
        _jacobian,
        plant,
        K,
        D,
        law,
        t,
        y,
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
    reject_last = False
    n_att = n_rej = n_ev = n_lu = 0
    while True:
        if law.cb[CB_FAILED] != 0:  # a Python law raised: stop here (the caller re-raises)
            return CALLBACK, t, y, f0, end, h, k, n_att, n_rej, n_ev, n_lu
        hh = min(h, max_step, t_bound - t)
        ok, y_new, err, hk, ne, new_end = rosenbrock_attempt(
            plant, K, D, law, gamma, alpha, gamma_i, A, C, Mw, E, H, new_f, t, y, f0, J, dfdt, hh, rtol, atol, filt, end
        )
        n_ev += ne
        if law.cb[CB_FAILED] != 0:
            return CALLBACK, t, y, f0, end, hh, k, n_att, n_rej, n_ev, n_lu
        if not ok:
            return SINGULAR, t, y, f0, end, hh, k, n_att, n_rej, n_ev, n_lu
        n_lu += 1
        n_att += 1
        if math.isfinite(err):
            fac = min(fac_max, max(fac_min, safety / err ** (1.0 / order)))
        else:
            fac = fac_min
        if err <= 1.0:
            t_new = t + hh
            h_next = hh * (min(fac, 1.0) if reject_last else fac)
            break
        n_rej += 1
        h = hh * fac  # (as flexpin.sim.integrators.Rosenbrock.step)
        reject_last = True
        if h < 1e-14 * max(1.0, abs(t)):
            return UNDERFLOW, t, y, f0, end, h, k, n_att, n_rej, n_ev, n_lu
    status = FINISHED if t_new >= t_bound - 1e-14 * max(1.0, abs(t_bound)) else RUNNING
    # ---- the loop's divergence checks at the new state
    for r in range(y_new.size):
        if not math.isfinite(y_new[r]):
            return NOT_FINITE, t_new, y_new, new_end[0], new_end, h_next, k, n_att, n_rej, n_ev, n_lu
    for r in range(nj, n):
        if abs(y_new[r]) > elastic_bound:
            return ELASTIC, t_new, y_new, new_end[0], new_end, h_next, k, n_att, n_rej, n_ev, n_lu
    if tip_checks:
        rho1, rho_dot1 = new_end[5], new_end[6]
        finite, ep, ea, r_max, _ = call_kernel(
            tip_divergence,
            law.tcd,
            law.th0,
            law.thT,
            law.T,
            t_new,
            y_new[:nj].copy(),
            y_new[n : n + nj].copy(),
            rho1,
            rho_dot1,
            y_new[2 * n :].copy() if law.adaptive else np.zeros(0),
            est_scale,
        )
        if not finite or ep > bounds[0] or ea > bounds[1] or (law.adaptive and r_max > bounds[2]):
            return TIP_OR_ESTIMATE, t_new, y_new, new_end[0], new_end, h_next, k, n_att, n_rej, n_ev, n_lu
    if law.cb[CB_CHECKS] != 0:  # a Python controller's own divergence check
        ok = call_kernel(
            python_law,
            law,
            np.int64(CB_DIVERGED),
            t_new,
            y_new[:n].copy(),
            y_new[n : 2 * n].copy(),
            y_new[2 * n :].copy(),
            new_end[5],
            new_end[6],
        )
        if not ok:
            return CALLBACK, t, y, f0, end, hh, k, n_att, n_rej, n_ev, n_lu
        if law.cb[CB_DONE] == 2:
            return TIP_OR_ESTIMATE, t_new, y_new, new_end[0], new_end, h_next, k, n_att, n_rej, n_ev, n_lu
    # ---- dense output on [t, t_new]
    f_new = new_end[0]
    while k < t_out.size and t_out[k] <= t_new + 1e-12:
        _dense_into(X_out[k], hk, y, y_new, f0, f_new, hh, (t_out[k] - t) / hh)
        k += 1
    return status, t_new, y_new, f_new, new_end, h_next, k, n_att, n_rej, n_ev, n_lu


def _advance_returns(argtypes: tuple) -> types.Type:
    """The type :func:`_advance` returns for its argument types: (status, t, y, f, end, h, k,
    n_attempts, n_rejected, n_evals, n_lu), with y, f and end of the types of its arguments y, f0
    and end (a test checks it against the compiled kernel)."""
    y, f0, end = argtypes[10], argtypes[11], argtypes[12]
    return types.Tuple((types.int64, types.float64, y, f0, end, types.float64) + (types.int64,) * 5)


#: ``_advance(...)`` through its address, typed by :func:`_advance_returns`: compiling
#: :func:`integrate` compiles no step, so the two can be compiled side by side
#: (:mod:`flexpin._kernels.warm`)
_call_advance = call_kernel_returning(_advance, _advance_returns)


# ============================================================================ the whole run
@njit(cache=True, inline="always")
def _all_finite(a):
    for r in range(a.size):
        if not math.isfinite(a[r]):
            return False
    return True


@njit(cache=True, inline="always")
def _fine(T_csr, x, start, n):
    """T x[start:start + n]: the fine model's coordinates (T by rows, (ptr, col, val))."""
    ptr, col, val = T_csr
    out = np.empty(ptr.size - 1)
    for r in range(ptr.size - 1):
        acc = 0.0
        for k in range(ptr[r], ptr[r + 1]):
            acc += val[k] * x[start + col[k]]
        out[r] = acc
    return out


@njit(cache=True)
def integrate(
    plant,
    K,
    D,
    law,
    gamma,
    alpha,
    gamma_i,
    A,
    C,
    Mw,
    E,
    H,
    new_f,
    order,
    safety,
    fac_min,
    fac_max,
    max_step,
    t_bound,
    rtol,
    atol,
    filt,
    T_csr,
    t,
    y,
    end,
    h,
    t_out,
    k,
    X_out,
    elastic_bound,
    tip_checks,
    bounds,
    est_scale,
    callback,
    handle,
    io,
    t_yield,
    dt_rel,
    counts,
):
    """Accepted steps of :func:`_advance` from (t, y) — each after Pinocchio's derivative pass at its
    start state — until t ≥ ``t_yield`` (status RUNNING: call again to go on), the end
    (FINISHED), or a stop: a status of :func:`_advance`, EULER when the new state's tip (or the
    desired path) is at the Euler singularity (the caller explains it), CALLBACK when the
    derivative pass raised (the caller re-raises), or STALLED when :data:`STALL_STEPS` accepted
    steps advanced less than :data:`STALL_FRACTION` × t_bound (a step size that collapsed without
    underflowing: the run would otherwise crawl on without end).  Without a Python round trip per step, a step
    costs the compiled work and the derivative pass only.

    The derivative pass is called through ``callback`` (the address of an ``int64 f(int64)``, 0
    for success) with ``handle``; ``io`` = (fine_in, dtau_q, dtau_v, R_tip, nu_tip, Jb_tip,
    dnu_dq, done) are the arrays it shares with the caller: this kernel writes the fine
    coordinates (T q, T q̇, T q̈) into the rows of fine_in, the callback writes Pinocchio's results
    into the others and, last, 1 into done[0] (:func:`flexpin.sim.compiled._derivative_pass`; a
    callback whose exception escaped it returns no defined value, hence the flag).

    ``filt`` turns on the filtered error estimate of :func:`rosenbrock_attempt`.  ``end`` is
    :func:`closed_loop_f`'s output at (t, y); ``counts`` (steps, f-evaluations,
    Jacobians, LU factorisations, rejected attempts) is updated in place, and the dense-output
    samples are written into X_out from row k.  Returns (status, t, y, end, h, k, t_good): t_good
    the time of the last step of this call that passed the divergence checks (the start time if
    none did).
    """
    # the packed plant and law, the tableau and the shared arrays as borrowed (the caller holds
    # them for the call; nothing below returns them): no atomic reference counts at every call
    plant, K, D, law, T_csr, io = unowned((plant, K, D, law, T_csr, io))
    A, C, Mw, E, H, new_f, atol = unowned((A, C, Mw, E, H, new_f, atol))
    fine_in, dtau_q, dtau_v, R_tip, nu_tip, Jb_tip, dnu_dq, done = io
    n = plant.nq
    nj = plant.jtype.shape[0]
    t_good = t
    t_mark, s_mark = t, counts[0]
    held = law.kind == PY_HELD
    t_stop = t_bound
    while k < t_out.size:
        if counts[0] - s_mark >= STALL_STEPS:
            if t - t_mark < STALL_FRACTION * t_bound:
                return STALLED, t, y, end, h, k, t_good
            t_mark, s_mark = t, counts[0]
        if held:  # a sampled law: steps end at its samples, where it is called back
            t_next = law.cb_out[nj]
            if t >= t_next - 1e-12 * max(1.0, abs(t_next)):
                if not call_kernel(
                    python_law,
                    law,
                    np.int64(CB_SAMPLE),
                    t,
                    y[:n].copy(),
                    y[n : 2 * n].copy(),
                    np.zeros(0),
                    end[5],
                    end[6],
                ):
                    return CALLBACK, t, y, end, h, k, t_good
                if law.cb[CB_DONE] == 2:  # the law says it has diverged
                    return TIP_OR_ESTIMATE, t, y, end, h, k, t_good
                end = call_kernel(closed_loop_f, plant, K, D, law, t, y)  # f jumps with the new τ_k
                counts[1] += 1
                t_next = law.cb_out[nj]
            t_stop = min(t_bound, t_next)
        fine_in[0] = _fine(T_csr, y, 0, n)  # T q
        fine_in[1] = _fine(T_csr, y, n, n)  # T q̇
        fine_in[2] = _fine(T_csr, end[2], 0, n)  # T q̈
        done[0] = 0
        if call_address(callback, handle) != 0 or done[0] != 1:  # (done: set last by the callback)
            return CALLBACK, t, y, end, h, k, t_good
        code, t1, y1, _, end1, h, k, n_att, n_rej, n_ev, n_lu = _call_advance(
            plant,
            K,
            D,
            law,
            (gamma, alpha, gamma_i, A, C, Mw, E, H, new_f, order),
            (safety, fac_min, fac_max, max_step, rtol, atol, filt),
            (dtau_q, dtau_v, T_csr, R_tip, nu_tip, Jb_tip, dnu_dq),
            (elastic_bound, tip_checks, bounds, est_scale),
            t_stop,
            t,
            y,
            end[0],
            end,
            dt_rel * max(1.0, abs(t)),
            h,
            t_out,
            k,
            X_out,
        )
        counts[1] += n_ev
        counts[2] += 1
        counts[3] += n_lu
        counts[4] += n_rej
        if code == SINGULAR or code == UNDERFLOW or code == CALLBACK:
            return code, t, y, end, h, k, t_good
        counts[0] += 1
        t, y, end = t1, y1, end1
        if code == NOT_FINITE or code == ELASTIC or code == TIP_OR_ESTIMATE:
            return code, t, y, end, h, k, t_good
        if not (_all_finite(end[2]) and _all_finite(end[3])):  # q̈, τ
            return EULER, t, y, end, h, k, t_good
        t_good = t
        if code == FINISHED and t >= t_bound - 1e-14 * max(1.0, abs(t_bound)):
            return FINISHED, t, y, end, h, k, t_good
        if t >= t_yield:
            return RUNNING, t, y, end, h, k, t_good
    return FINISHED, t, y, end, h, k, t_good
