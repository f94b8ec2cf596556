"""The μ-tip passivity certificate (paper §2): is J_θ⁻ᵀ τ ↦ ρ̇_μ positive real at a configuration?

The map.  About a configuration q at rest (v = 0; q_e = 0 makes it an equilibrium — with q_e ≠ 0
the spring force K q would accelerate the arm, and those ∂M/∂q q̈ terms are left out), the
linearised eq. (1) with the input wrench f, τ = J_θᵀ f
(f = J_θ⁻ᵀ τ when J_θ is square), and the output ρ̇_μ = J_θ θ̇ + μ J_e q̇_e (eq. 2) has the transfer
matrix

    G(s) = [J_θ  μ J_e] · s (s² M + s D_ev + K)⁻¹ B J_θᵀ          (6 × 6),

with M, K, J_θ, J_e at q.  Its modal expansion is G(s) = R₀/s + Σ_α R_α s/(s² + 2ζω_α s + ω_α²):
the rigid part R₀ = J_θ M_θθ⁻¹ J_θᵀ (q = B η_r) is symmetric positive definite, a pure integrator,
which is positive real, and the elastic residues are R_α = (J_θθ_α + μ J_e q_eα)(J_θθ_α)ᵀ =
(1 − μ) c cᵀ + μ e cᵀ with c = J_θθ_α and e = J_θθ_α + J_e q_eα the tip motion of mode α.  The
paper's large-payload modes have a clamped tip, e ≈ 0, and then every residue is symmetric PSD for
μ ≤ 1; for the exact model e ≠ 0 and R_α + R_αᵀ is indefinite for every μ > 0 (eigenvalues
bᵀc ± |b||c|, b = (1 − μ)c + μe), so positive realness hinges on how well the payload clamps the tip.

How the imaginary-axis poles are handled.  The undamped arm has poles at 0 (rigid) and ±jω_α.
G is evaluated on s = jω for ω > 0 only, never at a pole:

* the rigid integrators: R₀/(jω) has a zero Hermitian part when R₀ = R₀ᵀ ⪰ 0, so they do not
  enter λ_min(G + Gᴴ); that R₀ is symmetric PSD (the ω → 0 condition of positive realness) is
  checked separately (``rigid_positive_real``);
* the elastic poles: evaluated with a small modal damping ζ_ev on every free elastic mode
  (``damping_ratio``, 0.01 by default; added to the arm's own D as D_ev = D + M Φ diag(2ζω) Φᵀ M),
  with grid points at ω_α (1 + k ζ_ev), |k| ≤ 8, around each mode so that every resonance is
  resolved.  Why damping rather than a bare jω axis: the undamped Hermitian part
  Σ_α jω/(ω_α² − ω²) (R_α − R_αᵀ) has zero trace, so it is indefinite whenever some residue is not
  symmetric, and infinite at the poles.  That skew part is first order in e and acts *between*
  the resonances (the worst ν of the SRMS lies at a few rad/s, below the first mode, or between
  modes), while at a resonance the indefinite part of R_α + R_αᵀ is second order in e; with light
  damping the normalised index tends to a ζ-independent limit as ζ_ev → 0.  Measured on the SRMS with 15 t at θ(T): index −0.315 / −0.365 / −0.388 / −0.390 at
  μ = 0.99 and −7.7e-4 / −1.8e-3 / −2.7e-3 / −2.8e-3 at μ = 0.5 for ζ_ev = 0.05 / 0.01 / 0.001 /
  1e-4.  So ζ_ev does not decide the verdict at any μ > 0 with a non-clamped tip; only the μ* of a
  lightly damped arm depends on it (≈ ∝ ζ_ev: for small μ the violation is the O(μ) skew part of
  the residues, which only the O(ζ) dissipation offsets).
* optionally ``sigma`` > 0 evaluates off-axis at s = σ + jω, i.e. the shifted system A − σ1, which
  is strictly stable (used to cross-check with python-control's LMI test).

Normalisation.  ν(ω) = λ_min(G + Gᴴ) / (2 ‖G(jω)‖₂) ∈ [−1, 1]: the cosine of the worst "phase" of
G at ω, scale-free (independent of the payload's size and of units).  The passivity index is
min_ω ν(ω); the map is declared passive when index ≥ −tol (tol = 1e-9: rounding of the 6 × 6 solve).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .._checks import vector
from ..model.arm import FlexibleArm
from ..errors import InputError
from .modal import modes

#: default modal damping ratio used to evaluate G near the elastic poles
DAMPING_RATIO = 0.01
#: the tolerance of the verdict on the normalised index
TOL = 1e-9


@dataclass
class PassivityResult:
    """The passivity certificate of J_θ⁻ᵀτ ↦ ρ̇_μ at one configuration.

    Attributes
    ----------
    passive : bool
        index ≥ −tol and the rigid residue is symmetric positive semi-definite.
    index : float
        min_ω ν(ω), ν = λ_min(G + Gᴴ) / (2‖G‖₂) (see the module docstring).
    violations : list[dict]
        Contiguous frequency bands where ν < −tol: ``omega_lo``, ``omega_hi``, ``omega_worst``,
        ``nu_worst``, ``mode`` (index of the nearest elastic mode, 1-based among elastic modes) and
        ``mode_rad_s``.
    omegas, lambda_min, nu : ndarray
        The grid (rad/s), λ_min(G + Gᴴ) and ν on it.
    mu : float
    rigid_positive_real : bool
        R₀ = lim s G(s) symmetric PSD.
    mode_frequencies : ndarray
        The elastic natural frequencies (rad/s) the grid resolves.
    mode_nu : ndarray
        ν at each elastic natural frequency ω_α.
    damping_ratio, sigma, tol : float
        The evaluation settings.
    """

    passive: bool
    index: float
    violations: list
    omegas: np.ndarray
    lambda_min: np.ndarray
    nu: np.ndarray
    mu: float
    rigid_positive_real: bool
    mode_frequencies: np.ndarray
    mode_nu: np.ndarray
    damping_ratio: float
    sigma: float
    tol: float = TOL
    extra: dict = field(default_factory=dict)

    def summary(self) -> str:
        """One line: the verdict, the index and where it fails."""
        v = "passive" if self.passive else "NOT passive"
        s = f"mu = {self.mu:g}: {v}, index {self.index:.3e}"
        if self.violations:
            w = min(self.violations, key=lambda b: b["nu_worst"])
            s += (
                f"; violated in {len(self.violations)} band(s), worst at {w['omega_worst']:.4g} rad/s "
                f"(elastic mode {w['mode']}, {w['mode_rad_s']:.4g} rad/s)"
            )
        return s


class Transfer:
    """G(s) = J_θ X_θ(s) + μ J_e X_e(s) on a grid, X = s (s² M + s D + K)⁻¹ B J_θᵀ computed once.

    G is affine in μ: the two terms G_θ = J_θ X_θ and G_e = J_e X_e are stored, so that one
    transfer serves every μ (:func:`passivity`, :func:`mu_star` and :func:`index_curve` accept it
    as ``transfer=``).  The solves for all frequencies are one stacked :func:`numpy.linalg.solve`.

    Parameters
    ----------
    arm : FlexibleArm
    q : ndarray (nq,)
        Configuration (at rest).
    damping_ratio : float
        Modal damping ζ_ev of the evaluation (module docstring).
    sigma : float
        Evaluate at s = σ + jω.
    omegas : array_like, optional
        Frequencies (rad/s, > 0); :func:`default_grid` by default.
    points_per_mode : int
        Grid points around each elastic mode (default grid only).
    joints_modes : Modes, optional
        ``modes(arm, q, "free")`` if already computed (it is not recomputed).
    """

    def __init__(
        self,
        arm: FlexibleArm,
        q: np.ndarray,
        damping_ratio: float,
        sigma: float,
        omegas=None,
        points_per_mode: int = 17,
        joints_modes=None,
    ):
        nj = arm.n_joints
        md = joints_modes if joints_modes is not None else modes(arm, q, "free")
        M = arm.mass_matrix(q)
        K = arm.tangent_stiffness(q) + arm.gravity_stiffness(q)  # K at q = 0 in orbit without stiffening
        el = np.arange(md.n_rigid, len(md.frequencies))
        self.w_modes = md.frequencies[el]
        Phi = md.shapes[:, el]
        D = arm.damping + M @ Phi @ np.diag(2.0 * damping_ratio * self.w_modes) @ Phi.T @ M
        Jt, Je = arm.tip_jacobians(q)
        self.Jt, self.Je = Jt, Je
        Bf = arm.B @ Jt.T
        if omegas is None:
            omegas = default_grid(self.w_modes, max(damping_ratio, 1e-4), points_per_mode)
        else:
            omegas = np.sort(np.asarray(omegas, dtype=float).ravel())
            if omegas.size == 0 or not np.all(np.isfinite(omegas)) or omegas[0] <= 0:
                raise InputError("omegas: expected finite frequencies > 0 rad/s (G has its rigid poles at 0)")
        self.omegas = omegas
        self.damping_ratio, self.sigma = float(damping_ratio), float(sigma)
        self.s_mode = sigma + 1j * self.w_modes

        def x_of(s):  # X(s) for a vector of s, one stacked solve: (len, n, 6)
            s = s[:, None, None]
            Z = s * s * M + s * D + K
            return s * np.linalg.solve(Z, np.broadcast_to(Bf, (Z.shape[0],) + Bf.shape))

        X, Xm = x_of(sigma + 1j * omegas), x_of(self.s_mode)
        self.Xt, self.Xe, self.Xm = X[:, :nj], X[:, nj:], Xm
        self.Gt, self.Ge = Jt @ self.Xt, Je @ self.Xe
        self.Gt_m, self.Ge_m = Jt @ Xm[:, :nj], Je @ Xm[:, nj:]
        self._Gt_all, self._Ge_all = np.concatenate([self.Gt, self.Gt_m]), np.concatenate([self.Ge, self.Ge_m])
        self._Ge_fro = _fro(self._Ge_all)  # ≥ ‖G_e‖₂: how fast ‖G(μ)‖ can change with μ
        # rigid residue R0 = lim_{s→0} s G(s) = J_θ M_θθ⁻¹ J_θᵀ (the q_e rows of the rigid modes vanish)
        Phi_r = md.shapes[:, : md.n_rigid]
        self.R0 = Jt @ Phi_r[:nj] @ Phi_r[:nj].T @ Jt.T if md.n_rigid else np.zeros((6, 6))
        scale = max(float(np.abs(self.R0).max()), 1e-300)
        R0 = self.R0
        self.rigid_ok = bool(
            np.abs(R0 - R0.T).max() <= 1e-9 * scale and np.linalg.eigvalsh(0.5 * (R0 + R0.T)).min() >= -1e-9 * scale
        )
        self.nj = nj

    def G(self, mu: float, which: str = "grid") -> np.ndarray:
        """G on the grid (or at the natural frequencies, ``which="modes"``), shape (len, 6, 6).

        Parameters
        ----------
        mu : float
        which : {"grid", "modes"}

        Returns
        -------
        ndarray
        """
        if which == "modes":
            return self.Gt_m + mu * self.Ge_m
        return self.Gt + mu * self.Ge

    def _verdict(self, mu: float, tol: float, idx=None) -> tuple[bool, np.ndarray, np.ndarray]:
        """(verdict at μ from the stacked grid + natural frequencies ``idx`` (all by default),
        λ_min(G + Gᴴ) there, a lower bound of ‖G‖₂ there)."""
        Gt, Ge = (self._Gt_all, self._Ge_all) if idx is None else (self._Gt_all[idx], self._Ge_all[idx])
        G = Gt + mu * Ge
        ev = np.linalg.eigvalsh(G + np.conj(np.swapaxes(G, 1, 2)))
        lam = ev[:, 0]
        # ν = λ_min / (2‖G‖₂) ≥ −tol needs ‖G‖₂ only where λ_min < 0, and there only when the bounds
        # max(max|λ(G + Gᴴ)| / 2, ‖G‖_F / √6) ≤ ‖G‖₂ ≤ ‖G‖_F leave the verdict open
        fro = _fro(G)
        low = np.maximum(0.5 * np.abs(ev).max(axis=1), fro / np.sqrt(G.shape[1]))
        neg = np.flatnonzero(lam < 0)
        if neg.size == 0:
            return self.rigid_ok, lam, low
        if np.any(lam[neg] < -2.0 * tol * fro[neg]):
            return False, lam, low
        open_ = neg[lam[neg] < -2.0 * tol * low[neg]]
        ok = bool(open_.size == 0 or _nu(G[open_])[1].min() >= -tol)
        return self.rigid_ok and ok, lam, low

    def passive(self, mu: float, tol: float = TOL) -> bool:
        """The verdict of :func:`passivity` at μ, without the full result.

        ‖G‖ only normalises ν where λ_min(G + Gᴴ) < 0 (elsewhere ν ≥ 0 ≥ −tol), so it is
        computed there only; the verdict is exactly ``PassivityResult.passive``.

        Parameters
        ----------
        mu, tol : float

        Returns
        -------
        bool
        """
        return self._verdict(mu, tol)[0]


def _fro(G: np.ndarray) -> np.ndarray:
    """Frobenius norms of a stack of complex matrices."""
    return np.sqrt(np.einsum("wij,wij->w", G.real, G.real) + np.einsum("wij,wij->w", G.imag, G.imag))


#: the former private name (kept for callers of the first version)
_Transfer = Transfer


def transfer(
    arm: FlexibleArm,
    q=None,
    omegas=None,
    *,
    damping_ratio: float = DAMPING_RATIO,
    sigma: float = 0.0,
    joints_modes=None,
) -> Transfer:
    """The transfer G(jω) of the μ-tip map at q, for every μ (checked inputs; see :class:`Transfer`).

    Parameters
    ----------
    arm, q, omegas, damping_ratio, sigma
        As :func:`passivity`.
    joints_modes : Modes, optional
        ``modes(arm, q, "free")`` if already computed.

    Returns
    -------
    Transfer
    """
    q, _ = _check(arm, q, 0.0, damping_ratio, sigma, TOL)
    return Transfer(arm, q, damping_ratio, sigma, omegas, joints_modes=joints_modes)


def default_grid(w_modes: np.ndarray, zeta: float, points_per_mode: int = 17) -> np.ndarray:
    """A log grid over [ω₁/100, 10 ω_max] plus ``points_per_mode`` points ω_α (1 + k ζ), |k| ≤ 8."""
    w_modes = np.asarray(w_modes, dtype=float)
    if w_modes.size == 0:
        return np.logspace(-2, 3, 200)
    lo, hi = w_modes.min() / 100.0, w_modes.max() * 10.0
    base = np.logspace(np.log10(lo), np.log10(hi), 200)
    k = np.linspace(-8.0, 8.0, points_per_mode)
    near = (w_modes[:, None] * (1.0 + zeta * k[None, :])).ravel()
    return np.unique(np.concatenate([base, near[near > 0]]))


def _nu(G: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(λ_min(G + Gᴴ), ν = λ_min / (2‖G‖₂)) for a stack of matrices."""
    H = G + np.conj(np.swapaxes(G, 1, 2))
    lam = np.linalg.eigvalsh(H)[:, 0]
    # ‖G‖₂ = √λ_max(GᴴG): one Hermitian eigensolve per matrix, cheaper than the SVD of norm(ord=2)
    GhG = np.conj(np.swapaxes(G, 1, 2)) @ G
    norm = np.sqrt(np.maximum(np.linalg.eigvalsh(GhG)[:, -1], 0.0))
    return lam, lam / np.where(norm > 0, 2.0 * norm, 1.0)


def _bands(omegas, nu, tol, w_modes) -> list[dict]:
    bad = nu < -tol
    out = []
    i = 0
    while i < bad.size:
        if not bad[i]:
            i += 1
            continue
        j = i
        while j + 1 < bad.size and bad[j + 1]:
            j += 1
        k = i + int(np.argmin(nu[i : j + 1]))
        m = int(np.argmin(np.abs(w_modes - omegas[k]))) if w_modes.size else -1
        out.append(
            dict(
                omega_lo=float(omegas[i]),
                omega_hi=float(omegas[j]),
                omega_worst=float(omegas[k]),
                nu_worst=float(nu[k]),
                mode=m + 1,
                mode_rad_s=float(w_modes[m]) if m >= 0 else float("nan"),
            )
        )
        i = j + 1
    return out


def _check(arm, q, mu, damping_ratio, sigma, tol):
    if not isinstance(arm, FlexibleArm):
        raise InputError(f"arm: expected a flexpin.FlexibleArm, got {type(arm).__name__}")
    q = np.zeros(arm.nq) if q is None else vector(q, arm.nq, "q")
    try:
        mu = float(mu)
    except (TypeError, ValueError) as exc:
        raise InputError(f"mu: expected a number, got {mu!r}") from exc
    if not np.isfinite(mu):
        raise InputError(f"mu: expected a finite number, got {mu!r}")
    for name, val in (("damping_ratio", damping_ratio), ("sigma", sigma), ("tol", tol)):
        if not (np.isfinite(val) and val >= 0):
            raise InputError(f"{name}: expected a finite number >= 0, got {val!r}")
    return q, mu


def _result(tf: Transfer, mu: float, damping_ratio: float, sigma: float, tol: float) -> PassivityResult:
    lam, nu = _nu(tf.G(mu))
    _, nu_m = _nu(tf.G(mu, "modes")) if tf.w_modes.size else (None, np.zeros(0))
    rigid_ok = tf.rigid_ok
    index = float(min(nu.min(), nu_m.min() if nu_m.size else np.inf))
    viol = _bands(tf.omegas, nu, tol, tf.w_modes)
    return PassivityResult(
        bool(index >= -tol and rigid_ok),
        index,
        viol,
        tf.omegas,
        lam,
        nu,
        mu,
        rigid_ok,
        tf.w_modes,
        nu_m,
        damping_ratio,
        sigma,
        tol,
    )


def _transfer_for(arm, q, omegas, damping_ratio, sigma, transfer) -> Transfer:
    if transfer is None:
        return Transfer(arm, q, damping_ratio, sigma, omegas)
    if not isinstance(transfer, Transfer):
        raise InputError(f"transfer: expected a flexpin.analysis.positive_real.Transfer, got {type(transfer).__name__}")
    return transfer


def passivity(
    arm: FlexibleArm,
    q=None,
    mu: float = 0.99,
    omegas=None,
    *,
    damping_ratio: float = DAMPING_RATIO,
    sigma: float = 0.0,
    tol: float = TOL,
    transfer: Transfer | None = None,
) -> PassivityResult:
    """Evaluate the μ-tip passivity certificate of J_θ⁻ᵀτ ↦ ρ̇_μ at configuration q.

    Parameters
    ----------
    arm : FlexibleArm
    q : array_like (nq,), optional
        Configuration (at rest); the datum by default.
    mu : float
        μ of ρ̇_μ = J_θ θ̇ + μ J_e q̇_e.
    omegas : array_like, optional
        Frequencies (rad/s, > 0); by default a log grid plus points around every elastic mode.
    damping_ratio : float
        Modal damping ζ_ev added to every free elastic mode for the evaluation (module docstring).
    sigma : float
        Evaluate at s = σ + jω (σ ≥ 0).
    tol : float
        Verdict tolerance on the normalised index.
    transfer : Transfer, optional
        :func:`transfer` of this arm at this q, to share between several μ; then ``omegas``,
        ``damping_ratio`` and ``sigma`` are the transfer's own.

    Returns
    -------
    PassivityResult
    """
    q, mu = _check(arm, q, mu, damping_ratio, sigma, tol)
    tf = _transfer_for(arm, q, omegas, damping_ratio, sigma, transfer)
    return _result(tf, mu, tf.damping_ratio, tf.sigma, tol)


def mu_star(
    arm: FlexibleArm,
    q=None,
    omegas=None,
    *,
    damping_ratio: float = DAMPING_RATIO,
    sigma: float = 0.0,
    tol: float = TOL,
    iterations: int = 40,
    rtol: float | None = None,
    transfer: Transfer | None = None,
) -> tuple[float, PassivityResult]:
    """The largest μ in [0, 1] for which the map is passive (bisection; G is affine in μ).

    Each step needs only the verdict (:meth:`Transfer.passive`, the same as
    ``passivity(...).passive``); the full certificate is computed once, at μ*.

    Parameters
    ----------
    arm, q, omegas, damping_ratio, sigma, tol, transfer
        As :func:`passivity`.
    iterations : int
        The most bisection steps.
    rtol : float, optional
        None (default): plain bisection of [0, 1], ``iterations`` halvings (absolute tolerance
        2⁻ⁱᵗᵉʳᵃᵗᶦᵒⁿˢ).  A number: a relative tolerance — μ is divided by 16 until passive, then
        the bracket [lo, hi] is bisected geometrically until hi ≤ lo (1 + rtol), so μ* is known to
        ``rtol`` of itself in ≈ log₁₆(1/μ*) + log₂(ln 16 / rtol) steps (about 15 for rtol = 1e-3)
        whatever its size.

    Returns
    -------
    (float, PassivityResult)
        μ* (1.0 when μ = 1 itself is passive, NaN when even μ = 0 is not; the largest μ found
        passive, a bracket's lower end) and the certificate at μ*.
    """
    q, _ = _check(arm, q, 0.0, damping_ratio, sigma, tol)
    if rtol is not None and not (np.isfinite(rtol) and rtol > 0):
        raise InputError(f"rtol: expected a finite number > 0, got {rtol!r}")
    tf = _transfer_for(arm, q, omegas, damping_ratio, sigma, transfer)

    def res(m):
        return _result(tf, m, tf.damping_ratio, tf.sigma, tol)

    ok1, lam1, low1 = tf._verdict(1.0, tol)
    if ok1:
        return 1.0, res(1.0)
    ok0, lam0, low0 = tf._verdict(0.0, tol)
    if not ok0:
        return float("nan"), res(0.0)
    # Only μ inside the bracket (lo, hi) are tried from now on, and there a frequency cannot fail when
    # min(λ(lo), λ(hi)) ≥ 0 (λ_min(G + Gᴴ) is concave in μ, G being affine in μ), nor when that minimum
    # is ≥ −2 tol times a lower bound of ‖G‖₂ on the bracket (‖G(μ)‖ ≥ ‖G(lo or hi)‖ − (hi − lo) ‖G_e‖):
    # such frequencies are left out of the later steps, which changes no verdict.
    watch = np.arange(lam0.size)
    lam_lo, low_lo, lam_hi, low_hi = lam0, low0, lam1, low1
    lo, hi, n = 0.0, 1.0, 0

    def keep():
        lmin = np.minimum(lam_lo, lam_hi)
        nlow = np.maximum(low_lo, low_hi) - (hi - lo) * tf._Ge_fro[watch]
        return ~((lmin >= 0) | ((nlow > 0) & (lmin >= -2.0 * tol * nlow)))

    k = keep()
    watch, lam_lo, low_lo, lam_hi, low_hi = watch[k], lam_lo[k], low_lo[k], lam_hi[k], low_hi[k]
    while n < int(iterations):
        if rtol is None:
            mid = 0.5 * (lo + hi)
        elif lo == 0.0:
            mid = hi / 16.0
        elif hi <= lo * (1.0 + rtol):
            break
        else:
            mid = float(np.sqrt(lo * hi))
        n += 1
        if watch.size == 0:  # nothing can fail inside the bracket
            lo = mid
            continue
        ok, lam, low = tf._verdict(mid, tol, watch)
        if ok:
            lo, lam_lo, low_lo = mid, lam, low
        else:
            hi, lam_hi, low_hi = mid, lam, low
        k = keep()
        watch, lam_lo, low_lo, lam_hi, low_hi = watch[k], lam_lo[k], low_lo[k], lam_hi[k], low_hi[k]
    return lo, res(lo)


def index_curve(
    arm: FlexibleArm,
    q=None,
    mus=None,
    *,
    damping_ratio: float = DAMPING_RATIO,
    sigma: float = 0.0,
    transfer: Transfer | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The passivity index against μ at one configuration (one transfer evaluation for all μ).

    Parameters
    ----------
    arm, q, damping_ratio, sigma, transfer
        As :func:`passivity`.
    mus : array_like, optional
        μ values; 0 … 1 by default.

    Returns
    -------
    (ndarray, ndarray)
        μ and the index at each.
    """
    q, _ = _check(arm, q, 0.0, damping_ratio, sigma, TOL)
    mus = np.linspace(0.0, 1.0, 21) if mus is None else np.asarray(mus, dtype=float)
    tf = _transfer_for(arm, q, None, damping_ratio, sigma, transfer)
    return mus, np.array([_result(tf, m, tf.damping_ratio, tf.sigma, TOL).index for m in mus])
