"""Prescribed joint motion: the boom response to a given joint path and the torques it needs.

The joints follow θ(t), θ̇(t), θ̈(t) exactly; only the elastic coordinates are integrated.  With
M(q) partitioned into its joint (θ) and elastic (e) blocks and n = h + D q̇ + K q the nonlinear
vector of :meth:`~flexpin.model.FlexibleArm._state_terms` (M q̈ = B τ − n), the elastic rows of
eq. (1) give

    q̈_e = M_ee⁻¹ (−M_eθ θ̈ − n_e)          (integrated, state y = col{q_e, q̇_e})

and its joint rows the torques the path needs,

    τ = M_θθ θ̈ + M_θe q̈_e + n_θ           (recorded in Result.tau).

The elastic subsystem keeps the stiff stretch/torsion modes (1 100–2 900 rad/s on the SRMS,
undamped), so it is integrated with the L-stable RODAS4 of :mod:`flexpin.sim.integrators` (or the
other Rosenbrock tableaus, or scipy's Radau) and the exact Jacobian: q̈_e is defined implicitly by
F_e(q, q̇, q̈) = 0, F = RNEA + K q + D q̇, so

    ∂q̈_e/∂q_e = −M_ee⁻¹ (∂RNEA/∂q + K)_ee,   ∂q̈_e/∂q̇_e = −M_ee⁻¹ (∂RNEA/∂q̇ + D)_ee,
    ∂q̈_e/∂t   = −M_ee⁻¹ [(∂RNEA/∂q + K)_eθ θ̇ + (∂RNEA/∂q̇ + D)_eθ θ̈ + M_eθ θ⃛]

with Pinocchio's RNEA derivatives on the fine model at (q, q̇, q̈) (projected by T, as the closed
loop's Jacobian takes them) and θ⃛ by a forward difference of the path.  M and n come from the
compiled chain kernels (:mod:`flexpin._kernels.chain`) when the arm is a serial chain.

:func:`simulate_prescribed` is what ``flexpin.simulate(arm, None, t_final, prescribed=path)``
runs.
"""

from __future__ import annotations

import time

import numpy as np
import pinocchio as pin

from .._checks import positive, vector
from ..errors import FlexpinError, InputError, SingularityError
from ..model.arm import FlexibleArm
from .integrators import TABLEAUS, start_solver
from .result import Result
from .tip_output import tip_quaternions
from .run_inputs import check_arm, check_callbacks, check_elastic_bound, check_max_step, check_rtol, output_times
from .tolerances import default_atol

_NAMES = ("theta", "theta_dot", "theta_ddot")


def joint_path(path):
    """The callable ``path(t) -> (θ, θ̇, θ̈)`` of a prescribed motion.

    Parameters
    ----------
    path : callable or trajectory
        ``path(t)`` returning three arrays over the joints, or an object with such a ``joint``
        method (a :class:`~flexpin.CycloidalTrajectory`, whose ``__call__`` gives the tip path
        instead).

    Returns
    -------
    callable
    """
    joint = getattr(path, "joint", None)
    if callable(joint):
        return joint
    if not callable(path):
        raise InputError(
            f"prescribed: expected a callable path(t) -> (theta, theta_dot, theta_ddot) or a trajectory "
            f"with a joint(t) method, got {type(path).__name__}"
        )
    return path


class _PrescribedElastic:
    """f(t, y) of the elastic coordinates y = col{q_e, q̇_e} under a prescribed joint path, its
    Jacobian (with ∂f/∂t), and the torques and tip state at a sample.

    Each evaluation keeps (t, y, M, q̈) of its state: the integrator asks for the Jacobian at the
    state it has just evaluated (the step's end point), which then reuses them.
    """

    #: forward-difference step of θ⃛ (relative to max(1, |t|))
    dt_rel = 1e-7

    def __init__(self, arm: FlexibleArm, path):
        self.arm = arm
        self.path = path
        self.nj, self.ne, self.n = arm.n_joints, arm.n_modes, arm.nq
        self.nfev = 0
        self.njev = 0
        self._last = None
        self._D = np.ascontiguousarray(arm.damping)

    # ---- the path, checked at every call (a wrong shape or a NaN is named, not propagated)
    def joint(self, t: float, finite: bool = True):
        """(θ, θ̇, θ̈) at t as float arrays of shape (n_joints,); InputError naming the field.
        ``finite`` False leaves the NaN/inf test to the caller (:meth:`_evaluate` tests q̈_e, which
        any non-finite entry of the path reaches: one test instead of three)."""
        out = self.path(t)
        try:
            parts = tuple(out)
        except TypeError:
            parts = ()
        if len(parts) != 3:
            raise InputError(
                f"prescribed: path(t) must return (theta, theta_dot, theta_ddot), three arrays of shape "
                f"({self.nj},); at t = {t:.6g} s it returned {type(out).__name__}"
            )
        try:
            th, thd, thdd = (np.asarray(a, dtype=float) for a in parts)
        except (TypeError, ValueError):
            self._explain(t, parts)
        shape = (self.nj,)
        if th.shape != shape or thd.shape != shape or thdd.shape != shape:
            self._explain(t, parts)
        if finite:
            s = th.sum() + thd.sum() + thdd.sum()  # NaN iff an entry is NaN or inf (or the sum overflows)
            if s - s != 0.0:
                self._explain(t, parts)
        return th, thd, thdd

    def _explain(self, t: float, parts) -> None:
        """Raise the InputError that names the first bad entry of the path's value at t (returns
        if there is none: a finite path whose entries' sum overflowed)."""
        for name, a in zip(_NAMES, parts):
            try:
                a = np.asarray(a, dtype=float)
            except (TypeError, ValueError):
                raise InputError(
                    f"prescribed: path(t) returned a {name} that is not numbers at t = {t:.6g} s: {a!r}"
                ) from None
            if a.shape != (self.nj,):
                raise InputError(
                    f"prescribed: path(t) returned {name} of shape {a.shape} at t = {t:.6g} s; expected "
                    f"({self.nj},), one entry per joint"
                )
            if not np.isfinite(a).all():
                raise InputError(f"prescribed: path(t) returned a non-finite {name} at t = {t:.6g} s: {a}")

    # ---- the plant
    def terms(self, q: np.ndarray, v: np.ndarray):
        """(M, n, ρ, ρ̇) at (q, q̇): :meth:`FlexibleArm._state_terms`, the plant of every run
        (compiled chain kernels for a serial chain, else the fine Pinocchio model).  Where the tip
        is at the 3-2-1 Euler singularity (which that method refuses) the same M and n with NaN
        ρ, ρ̇: the tip angles are outputs here, and the prescribed motion is defined there."""
        return self.arm._state_terms(q, v, explain=False)

    def _state(self, t: float, y: np.ndarray, finite: bool = True):
        th, thd, thdd = self.joint(t, finite)
        ne = self.ne
        q = np.concatenate([th, y[:ne]])
        v = np.concatenate([thd, y[ne:]])
        return q, v, thdd

    def _evaluate(self, t: float, y: np.ndarray):
        """(q, q̇, q̈, M, n, ρ, ρ̇) at (t, y)."""
        q, v, thdd = self._state(t, y, finite=False)
        M, n, rho, rho_dot = self.terms(q, v)
        nj = self.nj
        qdd_e = _solve_spd(M[nj:, nj:], -(n[nj:] + M[nj:, :nj] @ thdd))
        s = qdd_e.sum()
        if s - s != 0.0:  # not finite: the path's fault (named), or the state's (the integrator's)
            self._explain(t, (q[:nj], v[:nj], thdd))
        qdd = np.concatenate([thdd, qdd_e])
        self._last = (t, y.copy(), q, v, qdd, M, n)
        return q, v, qdd, M, n, rho, rho_dot

    def __call__(self, t, y):
        self.nfev += 1
        qdd = self._evaluate(t, y)[2]
        return np.concatenate([y[self.ne :], qdd[self.nj :]])

    def jacobian(self, t, y):
        """∂f/∂y (for scipy's Radau)."""
        return self.jacobian_and_time_derivative(t, y)[0]

    def jacobian_and_time_derivative(self, t, y):
        """(∂f/∂y, ∂f/∂t): see the module docstring."""
        self.njev += 1
        arm, nj, ne, nq = self.arm, self.nj, self.ne, self.n
        c = self._last
        if c is not None and c[0] == t and np.array_equal(c[1], y):
            q, v, qdd, M = c[2], c[3], c[4], c[5]
        else:
            q, v, qdd, M = self._evaluate(t, y)[:4]
        # the path first (user code may use Pinocchio on arm.data, whose derivative matrices the
        # RNEA-derivative pass returns by reference)
        dt = self.dt_rel * max(1.0, abs(t))
        thddd = (self.joint(t + dt)[2] - qdd[:nj]) / dt
        T = arm.T
        dq, dv, _ = pin.computeRNEADerivatives(arm.model, arm.data, T @ q, T @ v, T @ qdd)
        kern = arm._kernels
        ptr, col, val = arm._T_csr
        Gq = kern.project(dq, ptr, col, val, nq) + arm.tangent_stiffness(q)  # (K + geometric stiffening)
        Gv = kern.project(dv, ptr, col, val, nq) + self._D
        rhs = np.empty((ne, 2 * ne + 1))
        rhs[:, :ne] = Gq[nj:, nj:]
        rhs[:, ne : 2 * ne] = Gv[nj:, nj:]
        rhs[:, 2 * ne] = Gq[nj:, :nj] @ v[:nj] + Gv[nj:, :nj] @ qdd[:nj] + M[nj:, :nj] @ thddd
        sol = -_solve_spd(M[nj:, nj:], rhs)
        J = np.zeros((2 * ne, 2 * ne))
        J[:ne, ne:] = np.eye(ne)
        J[ne:] = sol[:, : 2 * ne]
        dfdt = np.zeros(2 * ne)
        dfdt[ne:] = sol[:, 2 * ne]
        return J, dfdt

    # ---- output samples
    def sample(self, t: float, y: np.ndarray):
        """(q, q̇, τ, ρ, ρ̇) at a sample; never raises for a finite state (NaN angles at the
        Euler singularity, as :func:`~flexpin.simulate`'s samples)."""
        arm, nj = self.arm, self.nj
        if self.ne:
            q, v, qdd, M, n, rho, rho_dot = self._evaluate(t, y)
        else:
            q, v, qdd = self._state(t, y)
            M, n, rho, rho_dot = self.terms(q, v)
        tau = M[:nj] @ qdd + n[:nj]
        if not (np.isfinite(rho).all() and np.isfinite(rho_dot).all()):
            try:
                rho, rho_dot = arm._tip_state(q, v)
            except SingularityError:
                rho, rho_dot = arm._tip_state_at_singularity(q, v)
        return q, v, tau, rho, rho_dot


#: fractions of the run at which the path's derivatives are checked (away from round fractions,
#: where a path's segments tend to join)
_CHECK_AT = (0.0713, 0.2291, 0.3877, 0.5342, 0.6819, 0.8468, 0.9731)


def _check_consistent(sysf: _PrescribedElastic, t_final: float) -> None:
    """Refuse a path whose θ̇ is not the derivative of its θ, or θ̈ of θ̇ (central differences at a
    few times; a mismatch above 1e-4 of the largest rate there is an error of the path, far above
    the differences' own error)."""
    h = 1e-6 * max(1.0, t_final)
    rows = []
    for c in _CHECK_AT:
        t = c * t_final
        try:
            m, mid, p = sysf.joint(t - h), sysf.joint(t), sysf.joint(t + h)
        except InputError:
            raise
        except FlexpinError:  # (the run fails there, with the reason)
            continue
        # (rounding in the differences: ~1e-16 |value| / h)
        noise = [1e-13 * max(1.0, float(np.abs(mid[i]).max())) / h for i in (0, 1)]
        rows.append((t, mid, [(p[i] - m[i]) / (2 * h) for i in (0, 1)], noise))
    for k, (name, of) in enumerate((("theta_dot", "theta"), ("theta_ddot", "theta_dot"))):
        scale = max([float(np.abs(mid[k + 1]).max()) for _, mid, _, _ in rows], default=0.0)
        for t, mid, fd, noise in rows:
            err = float(np.abs(fd[k] - mid[k + 1]).max())
            if err > 1e-4 * scale + noise[k]:
                raise InputError(
                    f"prescribed: path(t) returned a {name} that is not the time derivative of its {of} at "
                    f"t = {t:.6g} s (differs from the central difference by {err:.3g}, of {scale:.3g}): "
                    f"return (theta, theta_dot, theta_ddot) of one motion"
                )


def _solve_spd(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """A⁻¹ b for the symmetric positive-definite block M_ee (LAPACK's Cholesky solver directly:
    numpy's solve costs several times this 12 × 12 factorisation); numpy's LU if it is not."""
    from scipy.linalg.lapack import dposv  # (0.25 s to import: on use, as the integrator's getrf)

    _, x, info = dposv(A, b)
    if info != 0:
        return np.linalg.solve(A, b)
    return x


def _initial(x, n: int, nj: int, name: str, joint0: np.ndarray, what: str) -> np.ndarray:
    """The elastic part of q0 or v0 (zero by default); its joint part must be the path's."""
    if x is None:
        return np.zeros(n - nj)
    x = vector(x, n, name)
    if not np.allclose(x[:nj], joint0, rtol=1e-9, atol=1e-9):
        raise InputError(
            f"{name}: its joint entries {np.round(x[:nj], 9).tolist()} differ from the prescribed path's "
            f"{what} at t = 0, {np.round(joint0, 9).tolist()}: the joints follow the path (give q0/v0 with "
            f"those joint entries, or omit it for q_e = 0, q̇_e = 0)"
        )
    return x[nj:].copy()


def _elastic_atol(atol, rtol: float, arm: FlexibleArm) -> np.ndarray:
    """The absolute tolerances of y = col{q_e, q̇_e}: :func:`flexpin.sim.tolerances.default_atol`'s
    (the energy norm; ``atol="unit"`` its unit norm) by default, else ``atol`` as a number,
    2·n_modes numbers or 2·nq (the whole arm's q, q̇; the joint entries dropped)."""
    n, nj = arm.nq, arm.n_joints
    ne = n - nj
    if atol is None or isinstance(atol, str):
        a = default_atol(arm, rtol, np.zeros(0), "energy" if atol is None else atol)
        return np.concatenate([a[nj:n], a[n + nj :]])
    try:
        a = np.asarray(atol, dtype=float).ravel()
    except (TypeError, ValueError):
        a = np.array([np.nan])
    if a.size == 2 * n:
        a = np.concatenate([a[nj:n], a[n + nj :]])
    elif a.size == 1:
        a = np.full(2 * ne, a[0])
    if a.size != 2 * ne or not np.all(np.isfinite(a)) or np.any(a <= 0):
        raise InputError(f"atol: expected a number > 0, {2 * ne} numbers (q_e, q̇_e) or {2 * n} (q, q̇), got {atol!r}")
    return a


def simulate_prescribed(
    arm: FlexibleArm,
    path,
    t_final: float,
    q0=None,
    v0=None,
    dt_out: float = 0.01,
    rtol: float = 1e-6,
    atol=None,
    max_step: float = np.inf,
    elastic_bound: float | None = None,
    progress=None,
    meta: dict | None = None,
    method: str = "rodas4",
    *,
    torque=None,
) -> Result:
    """Integrate the elastic coordinates under a prescribed joint motion (see the module docstring).

    Parameters are those of :func:`~flexpin.simulate` (``path`` in place of ``torque``; see
    :func:`joint_path`); ``torque`` must be None (it is there to name the conflict when
    :func:`~flexpin.simulate` is given both).  q0, v0 (nq,) may set the initial elastic state; their joint entries
    must equal the path's θ(0), θ̇(0).  ``atol`` defaults to :func:`~flexpin.simulate`'s energy
    norm (:mod:`flexpin.sim.tolerances`; ``"unit"``: rtol in m and m/s for every elastic state); an
    array is per elastic state (2·n_modes) or per state of the whole arm (2·nq, whose joint entries
    are ignored).

    Returns
    -------
    Result
        q, q̇ with the path's θ, θ̇; τ the joint torques the path needs; z empty; ``stats`` with
        ``drive = "prescribed"``; ``meta`` has ``drive`` and ``arm`` (:meth:`FlexibleArm.describe`)
        unless given.
    """
    if torque is not None and path is not None:
        raise InputError(
            "prescribed: give either a torque law or prescribed=path, not both (torque must be None "
            "when the joint motion is prescribed)"
        )
    if path is None:
        raise InputError(
            "torque: got None; give a torque(t, q, v) callable or a Controller, or torque=None with "
            "prescribed=path(t) -> (theta, theta_dot, theta_ddot)"
        )
    arm = check_arm(arm)
    t_final = positive(t_final, "t_final")
    dt_out = positive(dt_out, "dt_out")
    rtol, max_step = check_rtol(rtol), check_max_step(max_step)
    meta = check_callbacks(progress, meta)
    t_out = output_times(t_final, dt_out)
    if method not in TABLEAUS and method != "radau":
        raise InputError(f"method: must be one of {sorted(TABLEAUS) + ['radau']}, got {method!r}")
    sysf = _PrescribedElastic(arm, joint_path(path))
    n, nj, ne = arm.nq, arm.n_joints, arm.n_modes
    th0, thd0, _ = sysf.joint(0.0)
    y0 = np.concatenate([_initial(q0, n, nj, "q0", th0, "theta"), _initial(v0, n, nj, "v0", thd0, "theta_dot")])
    elastic_bound = check_elastic_bound(elastic_bound, arm)
    atol = _elastic_atol(atol, rtol, arm)
    # the path at every output time first: a bad path is an InputError before anything runs (a
    # path that raises another flexpin error, e.g. a SingularityError, fails the run there instead)
    n_ok, path_error = len(t_out), None
    for i, ti in enumerate(t_out):
        try:
            sysf.joint(float(ti))
        except InputError:
            raise
        except FlexpinError as exc:
            n_ok, path_error = i, f"integrator failed at t = {ti:.6g} s: the prescribed path: {exc}"
            break
    if path_error is None:
        _check_consistent(sysf, t_final)
    ys = [y0]
    status, message, t_good, n_steps = "ok", "", 0.0, 0
    wall0 = time.perf_counter()
    solver = None
    if ne:
        solver, dense_of = start_solver(sysf, y0, t_final, method, rtol, atol, max_step)
    else:  # a rigid arm: nothing to integrate, the torques are the inverse dynamics of the path
        ys = [y0] * n_ok
        t_good = float(t_out[n_ok - 1])
        if path_error is not None:
            status, message = "failed", path_error
    k = 1
    while solver is not None and k < len(t_out):
        if k >= n_ok:  # the integration went past a sample time where the path fails
            status, message, t_good = "failed", path_error, float(t_out[n_ok - 1])
            break
        try:
            msg = solver.step()
        except InputError:
            raise  # bad input (the path's shape or values): an error, not a failed run
        except (np.linalg.LinAlgError, FloatingPointError, FlexpinError) as exc:
            status, message = "failed", f"integrator failed at t = {solver.t:.6g} s: {exc}"
            break
        if solver.status == "failed":
            status, message = "failed", f"integrator failed at t = {solver.t:.6g} s: {msg}"
            break
        n_steps += 1
        y = solver.y
        why = None
        if not np.all(np.isfinite(y)):
            why = "state became NaN/inf"
        elif np.abs(y[:ne]).max() > elastic_bound:
            why = f"elastic coordinate exceeded {elastic_bound:.3g} m"
        if why is not None:
            status, message = "diverged", f"diverged at t = {solver.t:.4g} s: {why}"
            break
        dense = dense_of(solver)
        while k < n_ok and t_out[k] <= solver.t + 1e-12:
            ys.append(dense(t_out[k]))
            k += 1
        t_good = solver.t
        if progress is not None:
            progress(solver.t)
        if solver.status == "finished":
            break
    wall = time.perf_counter() - wall0
    T = t_out[: len(ys)]
    rows = [sysf.sample(float(ti), yi) for ti, yi in zip(T, ys)]
    Q, V, TAU, RHO, RHOD = (np.array([r[i] for r in rows]).reshape(len(T), -1) for i in range(5))
    if solver is None:
        stats_solver = dict(n_steps=0, nlu=0, n_rejected=0)
    elif method in TABLEAUS:
        stats_solver = dict(n_steps=n_steps, nlu=solver.stats.nlu, n_rejected=solver.stats.n_rejected)
    else:
        stats_solver = dict(n_steps=n_steps, nlu=int(getattr(solver, "nlu", 0)))
    stats = dict(
        method=method,
        rtol=rtol,
        nfev=sysf.nfev,
        njev=sysf.njev,
        wall_s=wall,
        compiled=False,
        drive="prescribed",
        **stats_solver,
    )
    meta = dict(meta or {})
    meta.setdefault("drive", "prescribed")
    meta.setdefault("arm", arm.describe())
    return Result(
        T,
        Q,
        V,
        np.zeros((len(T), 0)),
        TAU.reshape(len(T), nj),
        RHO.reshape(len(T), 6),
        RHOD.reshape(len(T), 6),
        status,
        message,
        float(T[-1]) if status == "ok" else float(t_good),
        stats,
        meta,
        tip_quaternion=tip_quaternions(arm, Q, RHO.reshape(len(T), 6)),
    )
