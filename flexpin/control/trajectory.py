"""The paper's prescribed motion: cycloidal joint paths and ρ_d, ρ̇_d, ρ̈_d (§4).

θ_n(t) = θ_n(T) [t/T − sin(2πt/T)/(2π)] for 0 ≤ t ≤ T, held at θ(T) afterwards.  The Cartesian
reference comes from the rigid kinematics of that joint path, analytically:
ρ_d = F(θ), ρ̇_d = J_θ θ̇, ρ̈_d = J_θ θ̈ + J̇_θ θ̇ (no differencing of samples).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._checks import positive, vector
from ..model.kinematics import RigidKinematics


@dataclass(frozen=True)
class Desired:
    """The prescribed tip motion at one instant.

    Attributes
    ----------
    t : float
        Time (s).
    rho, rho_dot, rho_ddot : ndarray (6,)
        ρ_d, ρ̇_d, ρ̈_d.
    """

    t: float
    rho: np.ndarray
    rho_dot: np.ndarray
    rho_ddot: np.ndarray


class CycloidalTrajectory:
    """Rest-to-rest cycloidal joint motion θ(0) = θ0 → θ(T) = θ0 + Δθ.

    Parameters
    ----------
    kinematics : RigidKinematics
        Rigid F(θ) and J_θ used to form ρ_d.
    theta_final : array_like
        θ(T) (rad); the paper uses 0.4 rad for every joint.
    T : float
        Manoeuvre duration (s), 20 s in the paper.
    theta_start : array_like, optional
        θ(0), zero by default (the datum of Fig. 3).
    """

    def __init__(self, kinematics: RigidKinematics, theta_final, T: float = 20.0, theta_start=None):
        n = kinematics.n
        self.kinematics = kinematics
        self.T = positive(T, "trajectory.T")
        self.theta_start = np.zeros(n) if theta_start is None else vector(theta_start, n, "theta_start")
        self.theta_final = vector(theta_final, n, "theta_final")

    @classmethod
    def paper(cls, kinematics: RigidKinematics) -> "CycloidalTrajectory":
        """The paper's manoeuvre: every joint 0 → 0.4 rad in T = 20 s."""
        return cls(kinematics, np.full(kinematics.n, 0.4), 20.0)

    def joint(self, t: float):
        """θ(t), θ̇(t), θ̈(t); at rest at θ(T) for t ≥ T and at θ(0) for t ≤ 0."""
        d = self.theta_final - self.theta_start
        T = self.T
        if t >= T:
            return self.theta_final.copy(), np.zeros_like(d), np.zeros_like(d)
        if t <= 0.0:
            return self.theta_start.copy(), np.zeros_like(d), np.zeros_like(d)
        w = 2.0 * np.pi / T
        s = t / T - np.sin(w * t) / (2.0 * np.pi)
        sd = (1.0 - np.cos(w * t)) / T
        sdd = w * np.sin(w * t) / T
        return self.theta_start + d * s, d * sd, d * sdd

    def __call__(self, t: float) -> Desired:
        """ρ_d, ρ̇_d, ρ̈_d at time ``t``."""
        t = float(t)
        if t >= self.T or t <= 0.0:
            # at rest: ρ_d is constant, computed once per end (the integrator asks ~10⁴ times)
            key = "_rest_end" if t >= self.T else "_rest_start"
            rest = self.__dict__.get(key)
            if rest is None:
                th, thd, thdd = self.joint(t)
                rest = self.kinematics.rho_derivatives(th, thd, thdd)
                for a in rest:
                    a.setflags(write=False)  # shared by every Desired at rest
                self.__dict__[key] = rest
            return Desired(t, *rest)
        th, thd, thdd = self.joint(t)
        rho, rho_dot, rho_ddot = self.kinematics._rho_derivatives(th, thd, thdd)
        if rho[4] != rho[4]:  # NaN: the kernel's mark of the Euler singularity
            self.kinematics.rho_derivatives(th, thd, thdd)  # raises SingularityError, explained
        return Desired(t, rho, rho_dot, rho_ddot)

    def sample(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """ρ_d, ρ̇_d, ρ̈_d at the times ``t`` as (len(t), 6) arrays."""
        ds = [self(ti) for ti in np.atleast_1d(t)]
        return (np.array([d.rho for d in ds]), np.array([d.rho_dot for d in ds]), np.array([d.rho_ddot for d in ds]))


def cycloid_kernel_args(trajectory) -> tuple | None:
    """(chain, θ_start, θ_final, T) of the paper's cycloidal path, as the compiled desired-motion
    kernels take it (:func:`flexpin._kernels.plant.cycloid_desired`, with the chain's
    ``RigidChain`` view), or None for any other path (a subclass included: it may change
    ``__call__``) and for a chain the kernels do not cover.

    Parameters
    ----------
    trajectory : object
        The desired motion of a law.

    Returns
    -------
    tuple (ChainData, ndarray (n,), ndarray (n,), float) or None
    """
    if type(trajectory) is not CycloidalTrajectory or trajectory.kinematics._chain is None:
        return None
    return (
        trajectory.kinematics._chain,
        np.array(trajectory.theta_start, dtype=float),
        np.array(trajectory.theta_final, dtype=float),
        float(trajectory.T),
    )


#: Table 2 of the paper: maximum absolute values of the prescribed trajectory.
TABLE2_PAPER = {
    "x": (16.2, "m"),
    "y": (9.18, "m"),
    "z": (5.30, "m"),
    "psi1": (0.83, "rad"),
    "psi2": (0.51, "rad"),
    "psi3": (1.39, "rad"),
    "x_dot": (0.637, "m/s"),
    "y_dot": (0.959, "m/s"),
    "z_dot": (0.600, "m/s"),
    "psi1_dot": (9.39, "crad/s"),
    "psi2_dot": (6.53, "crad/s"),
    "psi3_dot": (0.14, "rad/s"),
}


def table2(trajectory: CycloidalTrajectory, n_samples: int = 4001) -> dict[str, float]:
    """Maxima of |ρ_d| and |ρ̇_d| over [0, T], in Table 2's units (crad/s where it uses them).

    Parameters
    ----------
    trajectory : CycloidalTrajectory
        The prescribed motion (the paper's: ``CycloidalTrajectory.paper(arm.rigid)``).
    n_samples : int
        Uniform samples of [0, T].

    Returns
    -------
    dict[str, float]
        Keyed as :data:`TABLE2_PAPER` (``"x"``, …, ``"psi3_dot"``).
    """
    t = np.linspace(0.0, trajectory.T, n_samples)
    rho, rho_dot, _ = trajectory.sample(t)
    keys = list(TABLE2_PAPER)
    vals = np.concatenate([np.abs(rho).max(axis=0), np.abs(rho_dot).max(axis=0)])
    out = {}
    for k, v in zip(keys, vals):
        out[k] = float(v * 100.0) if TABLE2_PAPER[k][1] == "crad/s" else float(v)
    return out
