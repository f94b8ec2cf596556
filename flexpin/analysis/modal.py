"""Undamped modes of the linearised arm at a configuration, payload included (paper §2).

About a configuration q at rest (v = 0, τ = 0 — an equilibrium when q_e = 0, no gravity), the
linearised eq. (1) is M(q) δq̈ + D δq̇ + K_t δq = B δτ: the RNEA derivatives vanish at zero velocity
and acceleration except gravity's, so the undamped modes are the generalised eigenpairs
K_t φ = ω² M(q) φ, K_t = K + ∂²V_geo/∂q² + ∂g/∂q (geometric stiffening and gravity; K alone for the
paper's plant).

* ``joints="free"`` (τ = 0): the whole q; K = diag{0, K_ee} gives n_joints zero-frequency rigid
  modes, q = B η_r (six for the SRMS, as the paper states), then the unconstrained vibration modes.
* ``joints="locked"`` (θ held): the elastic block, K_ee φ_e = ω² M_ee(q) φ_e.

Shapes are mass-normalised (φᵢᵀ M φⱼ = δᵢⱼ) columns over the full q (θ rows zero when locked).
With structural damping (``arm.damping`` ≠ 0) ``damping_ratios`` are ζᵢ = φᵢᵀ D φᵢ / (2 ωᵢ), the
modal (first-order) ratios, exact when D is diagonal in the modes (e.g. one clamped beam).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._checks import vector
from ..model.arm import FlexibleArm
from ..errors import InputError

#: eigenvalues ω² below this fraction of the largest are rigid (zero-frequency) modes
RIGID_TOL = 1e-10


@dataclass
class Modes:
    """Modes of the linearised arm.

    Attributes
    ----------
    frequencies : ndarray (m,)
        Natural frequencies ω (rad/s), ascending; exact zeros for the rigid modes.
    shapes : ndarray (nq, m)
        Mass-normalised mode shapes, columns over q.
    damping_ratios : ndarray (m,) or None
        Modal damping ratios when the arm has damping (NaN for rigid modes), else None.
    n_rigid : int
        Number of zero-frequency modes.
    energy : ndarray (nq, m)
        Kinetic-energy fraction of each coordinate in each mode, φ ∘ (M φ) (columns sum to 1).
    coordinate_names : list[str]
    joints : str
        "free" or "locked".
    q : ndarray
        The configuration.
    """

    frequencies: np.ndarray
    shapes: np.ndarray
    damping_ratios: np.ndarray | None
    n_rigid: int
    energy: np.ndarray
    coordinate_names: list
    joints: str
    q: np.ndarray

    @property
    def hz(self) -> np.ndarray:
        """Frequencies in Hz."""
        return self.frequencies / (2.0 * np.pi)

    def dominant(self, i: int) -> str:
        """Name of the coordinate holding most of mode ``i``'s kinetic energy."""
        return self.coordinate_names[int(np.argmax(self.energy[:, i]))]

    def dominant_link(self, i: int) -> str:
        """The link (or "joints") of the dominant coordinate of mode ``i``."""
        name = self.dominant(i)
        return name.split(".", 1)[0] if "." in name else "joints"

    def table(self) -> list[dict]:
        """One row per mode: index, rad/s, Hz, ζ, dominant coordinate and link."""
        rows = []
        for i, w in enumerate(self.frequencies):
            rows.append(
                dict(
                    mode=i + 1,
                    rad_s=float(w),
                    hz=float(w / (2 * np.pi)),
                    damping_ratio=None
                    if self.damping_ratios is None or not np.isfinite(self.damping_ratios[i])
                    else float(self.damping_ratios[i]),
                    rigid=bool(i < self.n_rigid),
                    dominant=self.dominant(i),
                    link=self.dominant_link(i),
                )
            )
        return rows


def modes(arm: FlexibleArm, q=None, joints: str = "free") -> Modes:
    """Undamped modes of the arm linearised at configuration q (payload included).

    Parameters
    ----------
    arm : FlexibleArm
    q : array_like (nq,), optional
        Configuration; zero (the datum) by default.
    joints : {"free", "locked"}
        "free": joints unlocked, τ = 0 (rigid zero-frequency modes included); "locked": θ held.

    Returns
    -------
    Modes
    """
    if not isinstance(arm, FlexibleArm):
        raise InputError(f"arm: expected a flexpin.FlexibleArm, got {type(arm).__name__}")
    if joints not in ("free", "locked"):
        raise InputError(f"joints: must be 'free' or 'locked', got {joints!r}")
    n, nj = arm.nq, arm.n_joints
    q = np.zeros(n) if q is None else vector(q, n, "q")
    M = arm.mass_matrix(q)
    M = 0.5 * (M + M.T)
    # the tangent stiffness at q: K, the geometric-stiffening Hessian, gravity's (zero in orbit)
    K, D = arm.tangent_stiffness(q) + arm.gravity_stiffness(q), arm.damping
    sel = np.arange(n) if joints == "free" else np.arange(nj, n)
    if sel.size == 0:
        raise InputError("joints: 'locked' leaves no coordinate (the arm has no elastic modes)")
    Ms, Ks = M[np.ix_(sel, sel)], K[np.ix_(sel, sel)]
    from scipy.linalg import eigh  # (deferred for start-up time: scipy.linalg costs ~0.3 s to import)

    lam, vec = eigh(Ks, Ms)
    scale = max(float(np.abs(lam).max()), 1e-300)
    rigid = lam <= RIGID_TOL * scale
    lam = np.where(rigid, 0.0, lam)
    order = np.argsort(lam, kind="stable")
    lam, vec, rigid = lam[order], vec[:, order], rigid[order]
    shapes = np.zeros((n, sel.size))
    shapes[sel] = vec
    # a deterministic sign: the largest entry of each shape positive
    idx = np.argmax(np.abs(shapes), axis=0)
    shapes *= np.sign(shapes[idx, np.arange(shapes.shape[1])])
    w = np.sqrt(lam)
    energy = shapes * (M @ shapes)
    zeta = None
    if np.any(D != 0.0):
        with np.errstate(divide="ignore", invalid="ignore"):
            zeta = np.where(rigid, np.nan, np.einsum("ij,ik,kj->j", shapes, D, shapes) / (2.0 * w))
    return Modes(w, shapes, zeta, int(rigid.sum()), energy, list(arm.coordinate_names), joints, q)
