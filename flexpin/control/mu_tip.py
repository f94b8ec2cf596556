"""μ-tip controllers of the paper: regressor W, PD / fixed-parameter / adaptive laws, gains.

Everything here follows the paper's "Summary of the Adaptive Controller" term by term.  At
time t, from the measurement {θ, θ̇, ρ, ρ̇} and the prescribed {ρ_d, ρ̇_d, ρ̈_d}:

1. μ-tip errors, eqs. (28)–(29), with the *rigid* kinematics F(θ), J_θ(θ, 0) of ``arm.rigid``::

       ρ̃̇_μ = [μ ρ̇ + (1 − μ) J_θ(θ, 0) θ̇] − ρ̇_d
       ρ̃_μ = [μ ρ + (1 − μ) F(θ)] − ρ_d

2. filtered error and body-frame rates::

       s_μ  = ρ̃̇_μ + Λ ρ̃_μ                                              (14)
       ν_t  = P_t(ρ) ρ̇                                                   (3)
       ν_r  = P_t(ρ_d) [ρ̇_d − Λ ρ̃_μ]                                     (13), ρ → ρ_d
       ν̇_r  = Ṗ_t(ρ_d) P_t⁻¹(ρ_d) ν_r + P_t(ρ_d) [ρ̈_d − Λ ρ̃̇_μ]

   (Ṗ_t(ρ_d) is the time derivative of t ↦ P_t(ρ_d(t)), i.e. ``P_t_dot(ρ_d, ρ̇_d)``.)

3. torque, eq. (30) — **how this module reads it**::

       τ = Ĵ_θᵀ(θ, 0) W(ν̇_r, ν_r, ν_t) â − J_θᵀ(θ, 0) K_d s_μ,   Ĵ_θ ≜ P_t J_θ

   The printed eq. (30) carries the hat on the *second* Jacobian and eq. (24) on neither,
   but eqs. (9), (15) and (21) put the hat on the feed-forward Jacobian, and the units
   decide it: W â = M̂_t ν̇_r + ν_r^⊗ M̂_t ν_t is a body-frame wrench (eq. 6:
   M_t ν̇_t + ν_t^⊗ M_t ν_t = Ĵ_θ^{-T} τ), so it maps to torque through Ĵ_θᵀ, while
   K_d s_μ is a force in ρ-coordinates (K_d = Ω_c P_tᵀ M_t P_t, s_μ a ρ-rate), which maps
   through J_θᵀ — the feedback of eq. (20), J_θ^{-T} τ̄ = −K_d s_μ.  Only this reading gives
   J_θ^{-T} Ĵ_θᵀ W ã = P_tᵀ W ã, the term cancelled by the adaptation law in eqs. (23), (27).
   Ĵ_θ(θ, 0) = P_t(F(θ)) J_θ(θ, 0) is the rigid arm's body (LOCAL) Jacobian, as the paper's
   remark "J_θ(θ, 0) (Ĵ_θ(θ, 0) in the feedforward part of the controller)" says.

4. adaptation, eq. (25) with P_t(ρ) → P_t(ρ_d) (summary step 4)::

       ż = â̇ = −Γ Wᵀ(ν̇_r, ν_r, ν_t) P_t(ρ_d) s_μ

The three cases of §4 are :class:`PDController` (â ≡ 0), :class:`FixedParameterController`
(â ≡ a) and :class:`AdaptiveController` (â(0) given, zero by default).

Gains (:class:`PaperGains`): Ω_c = 1 rad/s, Λ = Ω_c 1, μ = 0.99,
K_d = Ω_c P_tᵀ(ρ̄_d) M_t P_t(ρ̄_d) with ρ̄_d = ρ_d(T), and Γ diagonal with
Γ_mm = 10 Ω_c / [∫₀ᵀ Wᵀ(ν̇_d, ν_d, ν_d) K̄_d⁻¹ W(ν̇_d, ν_d, ν_d) dt]_mm, K̄_d the diagonal of
K_d, computed here by Gauss–Legendre quadrature.  **K_d and Γ are designed with the payload's
mass matrix M_t** — in the paper that is the true payload (the designer's nominal knowledge);
:meth:`PaperGains.design` takes the design payload explicitly so that the choice is visible.

Implementation: in the default configuration (``P_t_of="rho_d"``, ``eq30="hat_on_feedforward"``)
:meth:`MuTipController.output` and :meth:`MuTipController.jacobian` run numba kernels
(:mod:`flexpin._kernels.mu_tip`, loaded on the first controller built); the numpy code
(``_output_numpy``, ``_jacobian_numpy``, :meth:`MuTipController.terms`) is the reference they
are tested against, and serves every other configuration.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from .._kernels.layouts import MU_TIP
from ..errors import InputError
from ..model.kinematics import RigidKinematics
from ..model.packing import rigid_view
from ..model.payload import PARAM_NAMES, mass_matrix_from_params
from .base import Controller, Measurement
from .gains import DivergenceBounds, PaperGains, _estimate_scale
from .law_packing import pack_law
from .mu_tip_jacobian import jacobian_numpy
from .payload_regressor import (
    _EMPTY,
    _P,
    _P_dot,
    _S_inv,
    _block_diag,
    _P_apply,
    _cross_apply,
    _crossT_apply,
    _regressor,
    _wrap_angles,
    _Yt_apply,
)
from .trajectory import cycloid_kernel_args

__all__ = ["MuTipTerms", "MuTipController"]


# ============================================================================ numba kernels
_KERNEL = None  # flexpin._kernels.mu_tip once loaded


def _mu_tip_kernel():
    """The module of compiled kernels (:mod:`flexpin._kernels.mu_tip`).

    Imported on the first controller construction, not at ``import flexpin`` (deferred for
    start-up time: numba's import, ~0.3–0.5 s, is paid only by the processes that use a law).
    """
    global _KERNEL
    if _KERNEL is None:
        from .._kernels import mu_tip

        _KERNEL = mu_tip
    return _KERNEL


# ============================================================================ controllers
@dataclass
class MuTipTerms:
    """The summary's intermediate quantities at one instant (see the module docstring)."""

    rho_d: np.ndarray
    rho_dot_d: np.ndarray
    rho_ddot_d: np.ndarray
    rho_tilde_mu: np.ndarray
    rho_tilde_mu_dot: np.ndarray
    s_mu: np.ndarray
    nu_t: np.ndarray
    nu_r: np.ndarray
    nu_r_dot: np.ndarray
    W: np.ndarray | None
    a_hat: np.ndarray
    tau: np.ndarray
    a_hat_dot: np.ndarray


class MuTipController(Controller):
    """Common machinery of the μ-tip laws: eqs. (28)–(30) and (25) (module docstring).

    Parameters
    ----------
    kinematics : RigidKinematics or FlexibleArm
        The rigid kinematics F(θ), J_θ(θ, 0) the controller may use (``arm.rigid``).  Must be a
        serial chain of 6 one-dof joints.
    trajectory : callable
        ``trajectory(t)`` → object with ``rho``, ``rho_dot``, ``rho_ddot`` (ρ_d, ρ̇_d, ρ̈_d).
    gains : PaperGains
    bounds : DivergenceBounds, optional
    P_t_of : {"rho_d", "rho"}
        "rho_d" (default): the summary's simplification P_t(ρ) → P_t(ρ_d) in ν_r, ν̇_r and the
        adaptation law.  "rho": eqs. (13) and (25) as analysed in §3, with the measured ρ —
        used to check the Lyapunov function on the approximate model (analytic
        :meth:`jacobian` only for "rho_d"; "rho" falls back to finite differences).
    eq30 : {"hat_on_feedforward", "as_printed"}
        "hat_on_feedforward" (default, see the module docstring): τ = Ĵ_θᵀ W â − J_θᵀ K_d s_μ.
        "as_printed": the literal typography of eq. (30), τ = J_θᵀ W â − Ĵ_θᵀ K_d s_μ — kept only
        to show (``flexpin.experiment`` diagnostic) that it is not the law; finite-difference
        :meth:`jacobian`.
    """

    name = "mu_tip"
    #: True when â is a state (adaptive law)
    adaptive = False

    def __init__(
        self,
        kinematics,
        trajectory,
        gains: PaperGains,
        bounds: DivergenceBounds | None = None,
        P_t_of: str = "rho_d",
        eq30: str = "hat_on_feedforward",
    ):
        kin = getattr(kinematics, "rigid", kinematics)
        if not isinstance(kin, RigidKinematics):
            raise InputError(f"kinematics: expected a RigidKinematics or FlexibleArm, got {type(kinematics).__name__}")
        if kin.n != 6:
            raise InputError(f"kinematics: the μ-tip law needs an invertible J_θ, i.e. 6 joints; the model has {kin.n}")
        m = kin.model
        if any(m.parents[j] != j - 1 for j in range(1, m.njoints)) or m.nq != 6:
            raise InputError("kinematics: the model must be a serial chain of 6 one-dof joints")
        if not isinstance(gains, PaperGains):
            raise InputError(f"gains: expected a PaperGains, got {type(gains).__name__}")
        if P_t_of not in ("rho_d", "rho"):
            raise InputError(f"P_t_of: must be 'rho_d' (the paper's summary) or 'rho' (eqs. 13, 25), got {P_t_of!r}")
        if eq30 not in ("hat_on_feedforward", "as_printed"):
            raise InputError(f"eq30: must be 'hat_on_feedforward' or 'as_printed', got {eq30!r}")
        self.eq30 = eq30
        self.kinematics = kin
        self.trajectory = trajectory
        self.gains = gains
        self.bounds = bounds or DivergenceBounds()
        self.P_t_of = P_t_of
        self._model = m
        self._data = pin.Data(m)  # own Data: the trajectory may share the kinematics object
        self._ee = kin.ee_id
        mu = gains.mu
        self.mu = mu
        self._Lam = np.ascontiguousarray(gains.Lambda)
        self._Kd = np.ascontiguousarray(gains.K_d)
        self._Gam = np.ascontiguousarray(gains.Gamma)
        self._est_scale = _estimate_scale(gains.a_design)
        self._des_cache: dict = {}
        self._last_terms = None  # (t, the inputs, _terms' output) of the last numpy evaluation
        self._M_hat = (None, None)  # (â as bytes, M_t(â)) of the last numpy evaluation
        self._zero_ff = False  # PD: â ≡ 0, no feed-forward
        _mu_tip_kernel()  # load (or compile once, then cache on disk) the numba kernels
        # compiled rigid kinematics of the controller's chain and, for the paper's cycloidal path,
        # of the desired motion (one kernel call each instead of several Pinocchio calls)
        from .._kernels import plant  # (deferred for start-up time, as _mu_tip_kernel)

        self._kern = plant
        self._chain = kin._chain
        # the kernels called from here get the rigid chains as RigidChain views, the type the
        # compiled step loop passes them: one compiled specialisation of each kernel, not two
        self._rigid_chain = None if self._chain is None else rigid_view(self._chain)
        self._cycloid = cycloid_kernel_args(trajectory)
        self._cycloid_rigid = None if self._cycloid is None else (rigid_view(self._cycloid[0]), *self._cycloid[1:])

    # ------------------------------------------------------------------ pieces
    def _desired(self, t: float):
        """(ρ_d, ρ̇_d, ρ̈_d, P_t(ρ_d), Ṗ_t(ρ_d, ρ̇_d)), cached for the last few times."""
        c = self._des_cache.get(t)
        if c is None and self._cycloid is not None:
            c = self._kern.cycloid_desired(*self._cycloid_rigid, t)
            if c[0][4] != c[0][4]:  # NaN: Euler singularity; the generic path below explains it
                c = None
            else:
                if len(self._des_cache) > 16:
                    self._des_cache.clear()
                self._des_cache[t] = c
        if c is None:
            d = self.trajectory(t)
            # own writeable C-contiguous copies (the trajectory's are read-only at rest): one array
            # type for the compiled kernels, hence no second compilation
            rho_d = np.array(d.rho, dtype=float)
            rd = np.array(d.rho_dot, dtype=float)
            rdd = np.array(d.rho_ddot, dtype=float)
            if _KERNEL:
                P_d, Pdot_d = _KERNEL.desired_P(rho_d, rd)
            else:
                P_d, Pdot_d = _P(rho_d), _P_dot(rho_d, rd)
            c = (rho_d, rd, rdd, P_d, Pdot_d)
            if len(self._des_cache) > 16:
                self._des_cache.clear()
            self._des_cache[t] = c
        return c

    def _rigid_placement(self, theta):
        """Placement of the rigid end-effector frame at θ and Ĵ_θ(θ, 0) (the LOCAL Jacobian)."""
        # NB pin.computeFrameJacobian does not update data.oMf (Pinocchio 3/4), hence this sequence
        m, d = self._model, self._data
        pin.computeJointJacobians(m, d, theta)
        M = pin.updateFramePlacement(m, d, self._ee)
        return M, pin.getFrameJacobian(m, d, self._ee, pin.LOCAL)

    def _rigid(self, theta):
        """F(θ), Ĵ_θ(θ, 0) = the rigid body (LOCAL) Jacobian, and the two blocks R(θ), S⁻¹(ψ(F))
        of P_t⁻¹(F(θ)) = diag{R, S⁻¹}: R is Pinocchio's rotation, and S⁻¹ is formed from its
        entries (cos ψ2 = |R[:2, 0]|, R[2, 1:] = cos ψ2 [sin ψ1, cos ψ1]), without trigonometry."""
        M, Jb = self._rigid_placement(theta)
        R = M.rotation
        (r00, _, _), (r10, _, _), (r20, r21, r22) = R.tolist()
        # 3-2-1 angles of R (kinematics.euler_321 without the singularity check)
        c2 = math.hypot(r00, r10)
        x, y, z = M.translation.tolist()
        F = np.array((x, y, z, math.atan2(r21, r22), math.atan2(-r20, c2), math.atan2(r10, r00)))
        if c2 == 0.0:  # exactly at the Euler singularity: S⁻¹ of the angles (about 1e16), as before
            return F, Jb, R, _S_inv(F[3:])
        # S⁻¹(ψ) = [[1, s1 t2, c1 t2], [0, c1, −s1], [0, s1/c2, c1/c2]], t2 = s2/c2, s2 = −R[2, 0]
        s1, c1 = r21 / c2, r22 / c2
        k = -r20 / c2
        Sinv = np.array((1.0, s1 * k, c1 * k, 0.0, c1, -s1, 0.0, s1 / c2, c1 / c2)).reshape(3, 3)
        return F, Jb, R, Sinv

    def _M_t_of(self, a_hat: np.ndarray) -> np.ndarray:
        """M_t(â) (eq. 5), kept while â is unchanged: every evaluation of a fixed-parameter law."""
        key = a_hat.tobytes()
        if self._M_hat[0] != key:
            self._M_hat = (key, mass_matrix_from_params(a_hat))
        return self._M_hat[1]

    def a_hat_of(self, z: np.ndarray) -> np.ndarray:
        """â used by the torque law for controller state z."""
        raise NotImplementedError

    def _measured(self, y: Measurement) -> tuple:
        """The law's terms that depend on the measurement alone (not on t or z): θ, θ̇, ρ, ρ̇,
        F(θ), Ĵ_θ(θ, 0), the blocks R, S⁻¹ of P_t⁻¹(F), J_θ(θ, 0) θ̇ and ν_t = P_t(ρ) ρ̇ (eq. 3)."""
        theta = np.asarray(y.theta, dtype=float)
        theta_dot = np.asarray(y.theta_dot, dtype=float)
        rho = np.asarray(y.rho, dtype=float)
        rho_dot = np.asarray(y.rho_dot, dtype=float)
        F, Jb, R_F, Sinv_F = self._rigid(theta)
        # J_θ(θ, 0) θ̇ = P_t⁻¹(F) Ĵ_θ θ̇ = col{R v̂, S⁻¹ ω̂}, col{v̂, ω̂} = Ĵ_θ θ̇
        tw = Jb.dot(theta_dot)
        rho_dot_F = np.concatenate((R_F.dot(tw[:3]), Sinv_F.dot(tw[3:])))
        nu_t = _P_apply(rho, rho_dot)  # ν_t = P_t(ρ) ρ̇ = col{C(ψ) ṙ, S(ψ) ψ̇}
        return theta, theta_dot, rho, rho_dot, F, Jb, R_F, Sinv_F, rho_dot_F, nu_t

    def _terms(self, t: float, y: Measurement, z: np.ndarray, want_W: bool, measured: tuple | None = None):
        # (the reference implementation, evaluated once per integrator stage when a law runs in
        # numpy: block-diagonal P_t products are applied block by block, and ndarray.dot is used
        # for the small products, about 1 us each against 2 us for the @ operator.  ``measured``:
        # :meth:`_measured` of y, when the caller has it)
        m = self._measured(y) if measured is None else measured
        theta, theta_dot, rho, rho_dot, F, Jb, R_F, Sinv_F, rho_dot_F, nu_t = m
        mu, Lam = self.mu, self._Lam
        rho_d, rho_dot_d, rho_ddot_d, P_d, Pdot_d = self._desired(float(t))
        # (28)-(29): μ-tip errors from the measured ρ, ρ̇ and the rigid F(θ), J_θ(θ, 0) θ̇
        e = mu * rho + (1.0 - mu) * F - rho_d
        if abs(e[3]) > math.pi or abs(e[4]) > math.pi or abs(e[5]) > math.pi:
            e = mu * _wrap_angles(rho - rho_d) + (1.0 - mu) * _wrap_angles(F - rho_d)
        e_dot = mu * rho_dot + (1.0 - mu) * rho_dot_F - rho_dot_d
        s = e_dot + Lam.dot(e)
        if self.P_t_of == "rho_d":
            P_r, Pdot_r = P_d, Pdot_d
        else:
            P_r, Pdot_r = _P(rho), _P_dot(rho, rho_dot)
        x = rho_dot_d - Lam.dot(e)
        nu_r = P_r.dot(x)
        # ν̇_r = Ṗ_t P_t⁻¹ ν_r + P_t [ρ̈_d − Λ ρ̃̇_μ]  (Ṗ_t P_t⁻¹ ν_r = Ṗ_t x)
        nu_r_dot = Pdot_r.dot(x) + P_r.dot(rho_ddot_d - Lam.dot(e_dot))
        a_hat = self.a_hat_of(z)
        # W(ν̇_r, ν_r, ν_t) â = M̂_t ν̇_r + ν_r^⊗ M̂_t ν_t
        W = _regressor(nu_r_dot, nu_r, nu_t) if want_W else None
        if self._zero_ff:
            wrench = np.zeros(6)
        else:
            Mh = self._M_t_of(a_hat)
            wrench = Mh.dot(nu_r_dot) + _cross_apply(nu_r, Mh.dot(nu_t))
        Ks = self._Kd.dot(s)
        # eq. (30): τ = Ĵ_θᵀ W â − J_θᵀ K_d s_μ = Ĵ_θᵀ [W â − P_t^{-T}(F(θ)) K_d s_μ],
        # P_t^{-T}(F) K_d s_μ = col{Rᵀ f, S^{-T} n} for K_d s_μ = col{f, n}
        if self.eq30 == "hat_on_feedforward":
            tau = Jb.T.dot(wrench - np.concatenate((R_F.T.dot(Ks[:3]), Sinv_F.T.dot(Ks[3:]))))
        else:  # the literal typography of (30): J_θᵀ W â − Ĵ_θᵀ K_d s_μ (diagnostic only)
            tau = _block_diag(R_F, Sinv_F).dot(Jb).T.dot(wrench) - Jb.T.dot(Ks)
        if self.adaptive:
            # eq. (25), summary step 4: â̇ = −Γ Wᵀ u, u = P_t(ρ_d) s_μ, with
            # Wᵀ u = Y(ν̇_r)ᵀ u + Y(ν_t)ᵀ (ν_r^⊗)ᵀ u
            u = P_r.dot(s)
            a_hat_dot = -self._Gam.dot(_Yt_apply(nu_r_dot, u) + _Yt_apply(nu_t, _crossT_apply(nu_r, u)))
        else:
            u, a_hat_dot = None, _EMPTY
        cache = (
            theta,
            theta_dot,
            rho,
            rho_dot,
            F,
            Jb,
            (R_F, Sinv_F),
            e,
            e_dot,
            s,
            None,  # (P_t(ρ): formed by the Jacobian)
            P_r,
            Pdot_r,
            x,
            nu_t,
            nu_r,
            nu_r_dot,
            a_hat,
            W,
            wrench,
            Ks,
            u,
            m,
        )
        return tau, a_hat_dot, cache, (rho_d, rho_dot_d, rho_ddot_d)

    def _terms_at_last(self, t: float, y: Measurement, z: np.ndarray, want_W: bool):
        """:meth:`_terms`, reusing the last evaluation when it was at the same (t, y, z) and â: the
        integrator asks for the Jacobian at the point of its last output (the first stage of the
        step).  The inputs are kept as a copy, so a caller may change its arrays in between."""
        key = np.concatenate((y.theta, y.theta_dot, y.rho, y.rho_dot, z, self.a_hat_of(z)))
        last = self._last_terms
        if last is not None and last[0] == t and np.array_equal(last[1], key):
            out = last[2]
            if want_W and out[2][18] is None:  # W(ν̇_r, ν_r, ν_t), eq. (9)
                c = out[2]
                out = (out[0], out[1], (*c[:18], _regressor(c[16], c[15], c[14]), *c[19:]), out[3])
                self._last_terms = (t, key, out)
            return out
        out = self._terms(t, y, z, want_W)
        self._last_terms = (t, key, out)
        return out

    def _kernel_args(self, t: float, y: Measurement, z: np.ndarray):
        """The arguments of the compiled kernels (see :func:`flexpin._kernels.mu_tip.mu_tip_output`)."""
        theta_dot = np.ascontiguousarray(y.theta_dot, dtype=float)
        rho = np.ascontiguousarray(y.rho, dtype=float)
        rho_dot = np.ascontiguousarray(y.rho_dot, dtype=float)
        a_hat = np.ascontiguousarray(self.a_hat_of(z), dtype=float)
        if theta_dot.shape != (6,) or rho.shape != (6,) or rho_dot.shape != (6,) or a_hat.shape != (10,):
            raise InputError(
                f"measurement: expected theta_dot, rho, rho_dot of shape (6,) and a_hat of (10,), "
                f"got {theta_dot.shape}, {rho.shape}, {rho_dot.shape}, {a_hat.shape}"
            )
        rho_d, rho_dot_d, rho_ddot_d, P_d, Pdot_d = self._desired(float(t))
        if self._chain is not None:
            p, R, J_hat = self._kern.rigid_placement_and_jacobian(
                self._rigid_chain, np.ascontiguousarray(y.theta, dtype=float)
            )
        else:
            M, J_hat = self._rigid_placement(np.asarray(y.theta, dtype=float))
            p, R = M.translation, M.rotation
        return (
            theta_dot,
            rho,
            rho_dot,
            p,
            R,
            J_hat,
            rho_d,
            rho_dot_d,
            rho_ddot_d,
            P_d,
            Pdot_d,
            self.mu,
            self._Lam,
            self._Kd,
            self._Gam,
            a_hat,
            self._zero_ff,
            self.adaptive,
        )

    def _law_data(self):
        """The law packed for :mod:`flexpin._kernels.closed_loop` (the built-in PD, fixed and
        adaptive laws with P_t of ρ_d on a compiled cycloidal path), else None."""
        if (
            not type(self).__dict__.get("_packs_as_builtin", False)  # (not a subclass of one: it may differ)
            or not self._output_compiled()
            or self._chain is None
            or self._cycloid is None
        ):
            return None
        tcd, th0, thT, T = self._cycloid
        a_fixed = np.zeros(10) if self.adaptive else np.array(self.a_hat_of(np.zeros(0)), dtype=float)
        return pack_law(
            MU_TIP,
            rigid_view(self._chain),
            rigid_view(tcd),
            self._chain,
            path=(th0, thT, T),
            mu=self.mu,
            Lam=self._Lam,
            Kd=self._Kd,
            Gam=self._Gam,
            a_fixed=a_fixed,
            zero_ff=self._zero_ff,
            adaptive=self.adaptive,
            as_printed=self.eq30 == "as_printed",
        )

    def _uses_kernel(self) -> bool:
        """True in the default configuration, which the compiled kernels implement."""
        return bool(_KERNEL) and self.P_t_of == "rho_d" and self.eq30 == "hat_on_feedforward"

    def _output_compiled(self) -> bool:
        """True when :meth:`output` is compiled: P_t of ρ_d, eq. (30) either way."""
        return bool(_KERNEL) and self.P_t_of == "rho_d"

    # ------------------------------------------------------------------ Controller API
    def output(self, t: float, y: Measurement, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(τ, ż): the torque of eq. (30) and, for the adaptive law, â̇ of eq. (25).

        Compiled (:mod:`flexpin._kernels.mu_tip`) in the default configuration; the same
        arithmetic as :meth:`_output_numpy` to rounding.
        """
        if not self._output_compiled():
            return self._output_numpy(t, y, z)
        return _KERNEL.mu_tip_output(*self._kernel_args(t, y, z), self.eq30 == "as_printed")

    def _output_numpy(self, t: float, y: Measurement, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`output` in numpy (the reference implementation; any configuration)."""
        tau, zdot, _, _ = self._terms_at_last(t, y, z, False)
        return tau, zdot

    def signals_many(self, t, theta, theta_dot, rho, rho_dot, z) -> np.ndarray:
        """:meth:`signals` at many samples (rows): an array (7, m, 6) of ρ_d, ρ̇_d, ρ − ρ_d, ρ̇ − ρ̇_d,
        ρ̃_μ, s_μ and ρ − F(θ) (angle differences wrapped).  One compiled call for the built-in laws."""
        law = self._law_data()
        if law is not None:  # (the signals do not depend on the form of eq. 30)
            from .._kernels import closed_loop  # (deferred for start-up time, as _mu_tip_kernel)

            c = np.ascontiguousarray
            return closed_loop.mu_tip_signals(
                law,
                c(t, dtype=float),
                c(theta, dtype=float),
                c(theta_dot, dtype=float),
                c(rho, dtype=float),
                c(rho_dot, dtype=float),
                c(z, dtype=float) if self.adaptive else np.zeros((len(t), 0)),
            )
        out = np.empty((7, len(t), 6))
        for i, (ti, th, thd, r, rd, zi) in enumerate(zip(t, theta, theta_dot, rho, rho_dot, z)):
            rho_d, rho_dot_d, e, s_mu, F = self.signals(float(ti), Measurement(th, thd, r, rd), zi)
            out[:, i] = (rho_d, rho_dot_d, _wrap_angles(r - rho_d), rd - rho_dot_d, e, s_mu, _wrap_angles(r - F))
        return out

    def signals(self, t: float, y: Measurement, z: np.ndarray):
        """(ρ_d, ρ̇_d, ρ̃_μ, s_μ, F(θ)) at one instant: the signals written to result files.

        Compiled in the default configuration (one kernel call); :meth:`terms` otherwise.
        """
        if not self._uses_kernel():
            tm = self.terms(t, y, z)
            return tm.rho_d, tm.rho_dot_d, tm.rho_tilde_mu, tm.s_mu, self.kinematics.F(y.theta)
        args = self._kernel_args(t, y, z)
        F, _, e, _, s_mu = _KERNEL.mu_tip_terms(*args[:14], args[15], args[16])[:5]
        return args[6], args[7], e, s_mu, F

    def feedforward_and_feedback(self, t: float, y: Measurement, z: np.ndarray):
        """(W â, K_d s_μ): the payload wrench of the feed-forward and the feedback wrench of eq. (30)."""
        if not self._uses_kernel():
            tm = self.terms(t, y, z)
            return tm.W @ tm.a_hat, self._Kd @ tm.s_mu
        args = self._kernel_args(t, y, z)
        out = _KERNEL.mu_tip_terms(*args[:14], args[15], args[16])
        return out[9], out[10]

    def terms(self, t: float, y: Measurement, z: np.ndarray) -> MuTipTerms:
        """All the summary's intermediate quantities at one instant (for result files and tests)."""
        tau, zdot, c, des = self._terms(t, y, z, True)
        (_, _, _, _, _, _, _, e, e_dot, s, _, _, _, _, nu_t, nu_r, nu_r_dot, a_hat, W, _, _, _, _) = c
        return MuTipTerms(des[0], des[1], des[2], e, e_dot, s, nu_t, nu_r, nu_r_dot, W, a_hat, tau, zdot)

    def jacobian(self, t: float, y: Measurement, z: np.ndarray):
        """Analytic (∂τ/∂y, ∂τ/∂z, ∂ż/∂y, ∂ż/∂z), y = col{θ, θ̇, ρ, ρ̇}.

        Derivatives of the rigid Jacobians use the serial-chain identity
        ∂Ĵ_θ[:, j]/∂θ_k = ad(Ĵ_θ[:, j]) Ĵ_θ[:, k] for k > j (0 otherwise) and
        ∂J_θ/∂θ_k = P_t⁻¹ (∂Ĵ_θ/∂θ_k − Ṗ_t(F, J_θ[:, k]) J_θ).  Compiled in the default
        configuration (the arithmetic of :meth:`_jacobian_numpy`) and for eq. (30) as printed;
        central differences of :meth:`output` otherwise (P_t of ρ).
        """
        if not self._output_compiled():
            return self._jacobian_numpy(t, y, z)
        return _KERNEL.mu_tip_jacobian(*self._kernel_args(t, y, z), self.eq30 == "as_printed")

    def _jacobian_numpy(self, t: float, y: Measurement, z: np.ndarray):
        """:meth:`jacobian` in numpy (the reference implementation, :func:`.mu_tip_jacobian.jacobian_numpy`)."""
        if self.P_t_of != "rho_d" or self.eq30 != "hat_on_feedforward":
            return super().jacobian(t, y, z)
        return jacobian_numpy(self, t, y, z)

    def diverged(self, t: float, y: Measurement, z: np.ndarray) -> str | None:
        """A message when ρ̃, â or the measurement leave the bounds of :class:`DivergenceBounds`."""
        z = np.asarray(z, dtype=float)
        if self._cycloid is not None:  # compiled: one call (runs after every integrator step)
            from .._kernels import closed_loop  # (deferred for start-up time, as _mu_tip_kernel)

            c = np.ascontiguousarray  # (the types the step loop passes: one compiled specialisation)
            finite, ep, ea, r_max, m = closed_loop.tip_divergence(
                *self._cycloid_rigid,
                float(t),
                c(y.theta, dtype=float),
                c(y.theta_dot, dtype=float),
                c(y.rho, dtype=float),
                c(y.rho_dot, dtype=float),
                c(z) if self.adaptive else np.zeros(0),
                c(self._est_scale, dtype=float),
            )
        else:
            finite = bool(np.all(np.isfinite(y.as_vector())) and np.all(np.isfinite(z)))
            if finite:
                err = _wrap_angles(np.asarray(y.rho, dtype=float) - self._desired(float(t))[0])
                ep, ea = np.abs(err[:3]).max(), np.abs(err[3:]).max()
                r = np.abs(z) / self._est_scale if self.adaptive else np.zeros(1)
                m = int(np.argmax(r))
                r_max = r[m]
        if not finite:
            return "measurement or controller state is NaN/inf"
        b = self.bounds
        if ep > b.position_error:
            return f"tip position error {ep:.3g} m exceeds {b.position_error:g} m"
        if ea > b.attitude_error:
            return f"tip attitude error {ea:.3g} rad exceeds {b.attitude_error:g} rad"
        if self.adaptive:
            if r_max > b.estimate_factor:
                return (
                    f"parameter estimate {PARAM_NAMES[m]} = {z[m]:.3g} exceeds {b.estimate_factor:g} x "
                    f"its design scale {self._est_scale[m]:.3g}"
                )
        return None
