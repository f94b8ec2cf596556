"""Gains of the μ-tip laws (paper §4): Λ, K_d, Γ and μ, and the divergence bounds of a run.

    Λ = Ω_c 1,   K_d = Ω_c P_tᵀ(ρ̄_d) M_t P_t(ρ̄_d),   ρ̄_d = ρ_d(T),
    Γ_mm = 10 Ω_c / [∫₀ᵀ Wᵀ(ν̇_d, ν_d, ν_d) K̄_d⁻¹ W(ν̇_d, ν_d, ν_d) dt]_mm,   K̄_d = diag(K_d)

**K_d and Γ are designed with the payload's mass matrix M_t** — in the paper that is the true
payload (the designer's nominal knowledge); :meth:`PaperGains.design` takes the design payload
explicitly so that the choice is visible.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import numpy as np

from .._checks import matrix, positive, vector
from ..errors import InputError
from ..model.packing import rigid_view
from ..model.payload import Payload
from .payload_regressor import _P, _P_dot, _regressor
from .trajectory import CycloidalTrajectory, cycloid_kernel_args

__all__ = ["PaperGains", "DivergenceBounds", "gamma_integral", "nu_d_history"]


# ============================================================================ gains
def _square(x, n: int, name: str) -> np.ndarray:
    """A gain given as a scalar (× 1), an n-vector (diagonal) or an n×n matrix."""
    a = np.asarray(x, dtype=float) if not isinstance(x, np.ndarray) else x.astype(float)
    if a.ndim == 0:
        a = float(a) * np.eye(n)
    elif a.ndim == 1:
        a = np.diag(vector(a, n, name))
    a = matrix(a, (n, n), name)
    if not np.allclose(a, a.T, rtol=1e-10, atol=1e-12 * max(1.0, np.abs(a).max())):
        raise InputError(f"{name}: must be symmetric")
    a = 0.5 * (a + a.T)
    ev = np.linalg.eigvalsh(a)
    if ev.min() <= 0:
        raise InputError(f"{name}: must be positive definite, its smallest eigenvalue is {ev.min():.3g}")
    return a


def _kept_on_path(trajectory, store: str, key, compute):
    """``compute()`` (an array or a tuple of arrays), kept in ``trajectory.__dict__[store]`` under
    ``key`` when the trajectory is the paper's cycloidal path (keyed also by its end points,
    duration and rigid kinematics; at most 9 entries); the caller gets copies."""
    if type(trajectory) is not CycloidalTrajectory:
        return compute()
    full = (
        trajectory.theta_start.tobytes(),
        trajectory.theta_final.tobytes(),
        float(trajectory.T),
        id(trajectory.kinematics),
        key,
    )
    cache = trajectory.__dict__.setdefault(store, {})
    hit = cache.get(full)
    if hit is None or hit[1] is not trajectory.kinematics:
        if len(cache) > 8:
            cache.clear()
        hit = cache[full] = (compute(), trajectory.kinematics)
    value = hit[0]
    return tuple(a.copy() for a in value) if isinstance(value, tuple) else value.copy()


def nu_d_history(trajectory, t) -> tuple[np.ndarray, np.ndarray]:
    """ν_d = P_t(ρ_d) ρ̇_d and ν̇_d = Ṗ_t(ρ_d, ρ̇_d) ρ̇_d + P_t(ρ_d) ρ̈_d at the times ``t``.

    For the paper's cycloidal path the result is kept on the trajectory, keyed by its end points,
    duration and ``t`` (a scenario designs the gains twice: once to check them, once to run), and
    computed by the compiled desired-motion kernel the closed loop itself evaluates
    (:func:`flexpin._kernels.plant.cycloid_desired`: 4.2 ms for the 240 nodes of the Γ integral,
    where the path's numpy evaluation took 25 ms — 3–4 % of a paper run)."""
    t = np.atleast_1d(np.asarray(t, dtype=float))

    def compute():
        fast = _cycloid_nu_history(trajectory, t)
        if fast is not None:
            return fast
        nus, nuds = [], []
        for ti in t:
            d = trajectory(float(ti))
            P = _P(d.rho)
            nus.append(P @ d.rho_dot)
            nuds.append(_P_dot(d.rho, d.rho_dot) @ d.rho_dot + P @ d.rho_ddot)
        return np.array(nus), np.array(nuds)

    return _kept_on_path(trajectory, "_nu_d_cache", t.tobytes(), compute)


def _cycloid_nu_history(trajectory, t: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """:func:`nu_d_history` of a cycloidal path on a compiled rigid chain, by the kernel of the
    closed loop's desired motion; None where that does not apply (another path, a chain the
    kernels do not cover, or ρ_d undefined at a node: the numpy evaluation then says why)."""
    args = cycloid_kernel_args(trajectory)
    if args is None:
        return None
    from .._kernels.plant import cycloid_desired  # (deferred for start-up time, as in mu_tip)

    chain, th0, thT, T = args
    cd = rigid_view(chain)
    nus, nuds = np.empty((t.size, 6)), np.empty((t.size, 6))
    for i, ti in enumerate(t):
        _, rho_dot, rho_ddot, P, P_dot = cycloid_desired(cd, th0, thT, T, float(ti))
        nus[i] = P @ rho_dot
        nuds[i] = P_dot @ rho_dot + P @ rho_ddot
    if not (np.all(np.isfinite(nus)) and np.all(np.isfinite(nuds))):
        return None
    return nus, nuds


@functools.lru_cache(maxsize=8)
def _gauss_legendre(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Gauss–Legendre nodes and weights on [−1, 1], computed once per n (≈ 0.1 s at n = 240)."""
    x, w = np.polynomial.legendre.leggauss(n)
    x.setflags(write=False)
    w.setflags(write=False)
    return x, w


def gamma_integral(trajectory, K_d_bar: np.ndarray, n_nodes: int = 240) -> np.ndarray:
    """∫₀ᵀ Wᵀ(ν̇_d, ν_d, ν_d) K̄_d⁻¹ W(ν̇_d, ν_d, ν_d) dt (10×10) by Gauss–Legendre quadrature.

    The integrand is smooth on [0, T] (cycloidal joint motion), so ``n_nodes`` Gauss nodes
    converge spectrally (tested against twice as many).  Kept on the paper's cycloidal path,
    like :func:`nu_d_history` (a scenario designs the gains twice, ~20 ms each).
    """
    T = positive(getattr(trajectory, "T", None), "trajectory.T")
    K_d_bar = np.asarray(K_d_bar, dtype=float)

    def compute():
        x, w = _gauss_legendre(int(n_nodes))
        t = 0.5 * T * (x + 1.0)
        w = 0.5 * T * w
        nu, nud = nu_d_history(trajectory, t)
        Kinv = np.linalg.inv(K_d_bar)
        G = np.zeros((10, 10))
        for wi, n, nd in zip(w, nu, nud):
            W = _regressor(nd, n, n)
            G += wi * (W.T @ Kinv @ W)
        return G

    return _kept_on_path(trajectory, "_gamma_cache", (K_d_bar.tobytes(), K_d_bar.shape, int(n_nodes)), compute)


#: a diagonal entry of the Γ integral at most this fraction of the largest is taken as zero: the
#: integral is quadratic in ν_d, so this is a part of ν_d below 1e-12 of the motion — far above
#: the round-off of its evaluation (~1e-18 relative), far below any motion that excites a parameter
NOT_EXCITED = 1e-24


@dataclass(frozen=True)
class PaperGains:
    """Gains of the μ-tip controllers (paper §4).

    Attributes
    ----------
    Omega_c : float
        Ω_c (rad/s), 1 in the paper.
    mu : float
        μ of the μ-tip (0.99 in the paper; 1 gives the true tip).
    Lambda : ndarray (6, 6)
        Λ = Ω_c 1 (1/s).
    K_d : ndarray (6, 6)
        Ω_c P_tᵀ(ρ̄_d) M_t P_t(ρ̄_d) with ρ̄_d = ρ_d(T).
    Gamma : ndarray (10, 10)
        Diagonal, Γ_mm = 10 Ω_c / [∫₀ᵀ Wᵀ K̄_d⁻¹ W dt]_mm.
    a_design : ndarray (10,)
        Parameters of the payload used to design K_d and Γ (the true payload in the paper).
    rho_bar_d : ndarray (6,)
        ρ̄_d = ρ_d(T).
    overridden : tuple[str, ...]
        Names of the gains that were given instead of computed by the paper's formulas.
    """

    Omega_c: float
    mu: float
    Lambda: np.ndarray
    K_d: np.ndarray
    Gamma: np.ndarray
    a_design: np.ndarray
    rho_bar_d: np.ndarray
    overridden: tuple = field(default=())

    @classmethod
    def design(
        cls,
        payload: Payload,
        trajectory,
        *,
        Omega_c: float = 1.0,
        mu: float = 0.99,
        Lambda=None,
        K_d=None,
        Gamma=None,
        n_nodes: int = 240,
    ) -> "PaperGains":
        """The paper's gains for a design payload and a prescribed trajectory.

        Parameters
        ----------
        payload : Payload
            The payload whose M_t enters K_d and Γ.  The paper uses the true payload.
        trajectory : CycloidalTrajectory
            Gives ρ̄_d = ρ_d(T) and the ν_d, ν̇_d of the Γ integral over [0, T].
        Omega_c : float
            Ω_c (rad/s).
        mu : float
            μ, in [0, 1] (the passivity result needs μ < 1; μ = 1 is the true tip).
        Lambda, K_d, Gamma : scalar, vector (diagonal) or matrix, optional
            Overrides of the paper's formulas (must be symmetric positive definite).
        n_nodes : int
            Gauss–Legendre nodes of the Γ integral.
        """
        if not isinstance(payload, Payload):
            raise InputError(f"gains.payload: expected a flexpin.Payload, got {type(payload).__name__}")
        Omega_c = positive(Omega_c, "gains.Omega_c")
        try:
            mu = float(mu)
        except (TypeError, ValueError) as exc:
            raise InputError(f"gains.mu: expected a number in [0, 1], got {mu!r}") from exc
        if not (0.0 <= mu <= 1.0):
            raise InputError(f"gains.mu: must lie in [0, 1], got {mu!r}")
        over = []
        if Lambda is None:
            Lam = Omega_c * np.eye(6)
        else:
            Lam, _ = _square(Lambda, 6, "gains.Lambda"), over.append("Lambda")
        rho_bar = np.asarray(trajectory(trajectory.T).rho, dtype=float)
        if K_d is None:
            P = _P(rho_bar)
            Kd = Omega_c * (P.T @ payload.M_t @ P)
            Kd = 0.5 * (Kd + Kd.T)
        else:
            Kd, _ = _square(K_d, 6, "gains.K_d"), over.append("K_d")
        if Gamma is None:
            G = gamma_integral(trajectory, np.diag(np.diag(Kd)), n_nodes)
            dg = np.diag(G)
            # an entry of W's columns that is round-off (a path of the compiled kernel leaves ~1e-18
            # where the motion has none) is squared in the integral: "not excited" is an entry
            # below NOT_EXCITED of the largest, not only an exact zero
            if not np.all(np.isfinite(dg)):
                bad = [i for i in range(10) if not np.isfinite(dg[i])]
                raise InputError(
                    f"gains.Gamma: the Gamma integral of the trajectory is not finite for parameter(s) "
                    f"{bad}; give gains.Gamma explicitly"
                )
            if np.any(dg <= NOT_EXCITED * max(dg.max(), 0.0)):
                bad = [i for i in range(10) if not dg[i] > NOT_EXCITED * dg.max()]
                raise InputError(
                    f"gains.Gamma: the trajectory does not excite parameter(s) {bad} (their diagonal entries "
                    f"of the Gamma integral are zero or below {NOT_EXCITED:g} of the largest); give "
                    f"gains.Gamma explicitly"
                )
            Gam = np.diag(10.0 * Omega_c / dg)
        else:
            Gam, _ = _square(Gamma, 10, "gains.Gamma"), over.append("Gamma")
        return cls(Omega_c, mu, Lam, Kd, Gam, payload.params.copy(), rho_bar, tuple(over))

    def to_dict(self) -> dict:
        """A JSON-able record of the gains (matrices as nested lists)."""
        return dict(
            Omega_c=self.Omega_c,
            mu=self.mu,
            Lambda=self.Lambda.tolist(),
            K_d=self.K_d.tolist(),
            Gamma_diag=np.diag(self.Gamma).tolist(),
            Gamma=self.Gamma.tolist(),
            a_design=self.a_design.tolist(),
            rho_bar_d=self.rho_bar_d.tolist(),
            overridden=list(self.overridden),
            design="K_d = Omega_c P_t^T(rho_bar_d) M_t P_t(rho_bar_d), "
            "Gamma_mm = 10 Omega_c / [int_0^T W^T Kbar_d^-1 W dt]_mm, M_t of a_design",
        )


# ============================================================================ divergence
@dataclass(frozen=True)
class DivergenceBounds:
    """Bounds beyond which a μ-tip controller declares the closed loop diverged.

    Attributes
    ----------
    position_error : float
        Largest |x − x_d|, |y − y_d|, |z − z_d| (m).  The arm is 16.2 m long; the paper's
        errors are centimetres.
    attitude_error : float
        Largest |ψ_i − ψ_id| (rad).
    estimate_factor : float
        An estimate â_m is diverged when |â_m| > estimate_factor × scale_m, the scale being
        the design payload's m_t, max|c_t| (or m_t·1 m) and max|J_t| for the mass, first-moment
        and inertia entries.
    """

    position_error: float = 2.0
    attitude_error: float = 1.0
    estimate_factor: float = 100.0

    def __post_init__(self):
        positive(self.position_error, "bounds.position_error")
        positive(self.attitude_error, "bounds.attitude_error")
        positive(self.estimate_factor, "bounds.estimate_factor")


def _estimate_scale(a_design: np.ndarray) -> np.ndarray:
    m = abs(a_design[0])
    c = max(np.abs(a_design[1:4]).max(), m * 1.0)
    J = max(np.abs(a_design[4:]).max(), m * 1.0)
    return np.concatenate([[m], np.full(3, c), np.full(6, J)])
