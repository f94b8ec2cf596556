"""Joint-space PD tracking of a joint trajectory: the collocated baseline law.

    τ = K_p (θ_d(t) − θ) + K_d (θ̇_d(t) − θ̇)

It measures only the joint angles and rates (no tip sensing), so with flexible links it is the
textbook collocated, passive controller; flexpin's benchmark uses it on the SRMS.  Its Jacobian
is exact and constant: ∂τ/∂θ = −K_p, ∂τ/∂θ̇ = −K_d.
"""

from __future__ import annotations

import numpy as np

from .._checks import matrix
from .._kernels.layouts import JOINT_PD
from ..errors import InputError
from ..model.packing import rigid_view
from .base import Controller, Measurement
from .law_packing import pack_law
from .trajectory import cycloid_kernel_args


class JointPDController(Controller):
    """τ = K_p (θ_d − θ) + K_d (θ̇_d − θ̇) along ``trajectory.joint(t)``.

    Parameters
    ----------
    trajectory : object with ``joint(t) -> (θ_d, θ̇_d, θ̈_d)``
        E.g. :class:`flexpin.CycloidalTrajectory`.
    K_p, K_d : float, array_like (n,) or (n, n)
        Stiffness (N m/rad) and damping (N m s/rad) gains; scalars and vectors are diagonal.
    """

    name = "joint_pd"

    def __init__(self, trajectory, K_p, K_d):
        if not callable(getattr(trajectory, "joint", None)):
            raise InputError(
                "trajectory: needs a joint(t) -> (theta, theta_dot, theta_ddot) method, "
                f"got {type(trajectory).__name__}"
            )
        n = np.asarray(trajectory.joint(0.0)[0]).size
        self.trajectory = trajectory
        self.n = n
        self.K_p = self._gain(K_p, n, "K_p")
        self.K_d = self._gain(K_d, n, "K_d")

    @staticmethod
    def _gain(k, n: int, name: str) -> np.ndarray:
        k = np.asarray(k, dtype=float)
        if k.ndim == 0:
            k = np.full(n, float(k))
        if k.ndim == 1:
            if k.size != n:
                raise InputError(f"{name}: expected {n} diagonal gains, got {k.size}")
            k = np.diag(k)
        k = matrix(k, (n, n), name)
        if not np.all(np.isfinite(k)) or np.any(np.diag(k) < 0):
            raise InputError(f"{name}: gains must be finite with a non-negative diagonal")
        return np.ascontiguousarray(k)

    def output(self, t: float, y: Measurement, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(τ, ż) with ż empty (no internal states)."""
        th_d, thd_d, _ = self.trajectory.joint(float(t))
        return self.K_p @ (th_d - y.theta) + self.K_d @ (thd_d - y.theta_dot), np.zeros(0)

    def _law_data(self):
        """This law packed for :mod:`flexpin._kernels.closed_loop` when its trajectory is the
        cycloidal path of a compilable chain, else None."""
        args = cycloid_kernel_args(self.trajectory)
        if type(self) is not JointPDController or args is None:
            return None
        cd, path = args[0], args[1:]
        rigid = rigid_view(cd)
        return pack_law(JOINT_PD, rigid, rigid, cd, path=path, Kp_joint=self.K_p, Kd_joint=self.K_d)

    def jacobian(self, t: float, y: Measurement, z: np.ndarray):
        """Exact (∂τ/∂y, ∂τ/∂z, ∂ż/∂y, ∂ż/∂z), y = col{θ, θ̇, ρ, ρ̇}."""
        n = self.n
        dtau_dy = np.zeros((n, 2 * n + 12))
        dtau_dy[:, :n] = -self.K_p
        dtau_dy[:, n : 2 * n] = -self.K_d
        return dtau_dy, np.zeros((n, 0)), np.zeros((0, 2 * n + 12)), np.zeros((0, 0))
