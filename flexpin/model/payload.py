"""The rigid payload B_{N+1}: mass properties (m_t, c_t, J_t) ↔ a, M_t (eq. 5) and ν^⊗ (eq. 4).

All moments are taken about the end-effector frame origin and expressed in F_{N+1}:
c_t = ∫ r dm, J_t = ∫ (rᵀr 1 − r rᵀ) dm.  The parameter vector is
a = col{m_t, c_t, j_t} with j_t = [J11, J22, J33, J12, J13, J23].
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from .._checks import matrix, vector
from ..errors import InputError

#: Order of the six independent entries of J_t inside a.
J_INDEX = ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))
PARAM_NAMES = ("m_t", "c_x", "c_y", "c_z", "J_xx", "J_yy", "J_zz", "J_xy", "J_xz", "J_yz")


def cross_op(nu) -> np.ndarray:
    """ν^⊗ = [[ω^×, 0], [v^×, ω^×]] for ν = col{v, ω} (eq. 4); νᵀ ν^⊗ = 0.

    Parameters
    ----------
    nu : array_like (6,)
        A body twist col{v, ω}.

    Returns
    -------
    ndarray (6, 6)
    """
    v0, v1, v2, w0, w1, w2 = np.asarray(nu, dtype=float).tolist()
    # (built from Python floats in one array: the controllers' Jacobians form it every step)
    return np.array(
        (
            (0.0, -w2, w1, 0.0, 0.0, 0.0),
            (w2, 0.0, -w0, 0.0, 0.0, 0.0),
            (-w1, w0, 0.0, 0.0, 0.0, 0.0),
            (0.0, -v2, v1, 0.0, -w2, w1),
            (v2, 0.0, -v0, w2, 0.0, -w0),
            (-v1, v0, 0.0, -w1, w0, 0.0),
        )
    )


def mass_matrix_from_params(a) -> np.ndarray:
    """M_t(a) = [[m_t 1, −c_t^×], [c_t^×, J_t]] (eq. 5); linear in a, any a allowed."""
    m, c0, c1, c2, J11, J22, J33, J12, J13, J23 = np.asarray(a, dtype=float).tolist()
    return np.array(
        (
            (m, 0.0, 0.0, 0.0, c2, -c1),
            (0.0, m, 0.0, -c2, 0.0, c0),
            (0.0, 0.0, m, c1, -c0, 0.0),
            (0.0, -c2, c1, J11, J12, J13),
            (c2, 0.0, -c0, J12, J22, J23),
            (-c1, c0, 0.0, J13, J23, J33),
        )
    )


@dataclass(frozen=True)
class Payload:
    """A rigid payload cantilevered at the end-effector frame.

    Parameters
    ----------
    mass : float
        m_t (kg), > 0.
    first_moment : array_like (3,)
        c_t = m_t · r_com (kg m) in the end-effector frame.
    inertia : array_like (3, 3)
        J_t, second moment about the end-effector frame origin (kg m²).
    length, radius : float, optional
        Size of the cylinder drawn for it (m); drawing only.
    """

    mass: float
    first_moment: np.ndarray
    inertia: np.ndarray
    length: float | None = None
    radius: float | None = None

    def __post_init__(self):
        m = self.mass
        if not (np.isfinite(m) and m > 0):
            raise InputError(f"payload.mass: must be a finite number > 0 kg, got {m!r}")
        c = vector(self.first_moment, 3, "payload.first_moment")
        J = matrix(self.inertia, (3, 3), "payload.inertia")
        if not np.allclose(J, J.T, rtol=1e-12, atol=1e-9 * max(1.0, np.abs(J).max())):
            raise InputError("payload.inertia: J_t must be symmetric")
        J = 0.5 * (J + J.T)
        object.__setattr__(self, "first_moment", c)
        object.__setattr__(self, "inertia", J)
        Ic = self.inertia_about_com
        ev = np.linalg.eigvalsh(Ic)
        if ev.min() <= 0:
            raise InputError(
                f"payload.inertia: the inertia about the centre of mass must be positive definite, "
                f"its eigenvalues are {ev}; J_t is taken about the end-effector origin "
                f"(J_t = I_com + m (|r|^2 1 - r r^T))"
            )
        s = np.sort(ev)
        if s[0] + s[1] < s[2] * (1 - 1e-9):
            raise InputError(
                f"payload.inertia: principal moments about the centre of mass {s} violate the "
                f"triangle inequality I1 + I2 >= I3: no physical body has them"
            )

    # ------------------------------------------------------------------ constructors
    @classmethod
    def paper(cls) -> "Payload":
        """The paper's payload: 15 000 kg, c_t = [75 000, 0, 0] kg m, J_t = diag{30, 515, 515}·10³."""
        return cls(15000.0, np.array([75000.0, 0, 0]), np.diag([30e3, 515e3, 515e3]), 10.0, 2.0)

    @classmethod
    def from_params(cls, a, length=None, radius=None) -> "Payload":
        """Payload of a parameter vector a = col{m_t, c_t, j_t}."""
        a = vector(a, 10, "a")
        M = mass_matrix_from_params(a)
        return cls(float(a[0]), a[1:4].copy(), M[3:, 3:].copy(), length, radius)

    def scaled(self, mass: float) -> "Payload":
        """The same payload with c_t and J_t scaled linearly to a new mass (the paper's sweep)."""
        s = mass / self.mass
        ln = self.length
        return Payload(float(mass), self.first_moment * s, self.inertia * s, ln, self.radius)

    # ------------------------------------------------------------------ views
    @property
    def com(self) -> np.ndarray:
        """Centre of mass in the end-effector frame (m)."""
        return self.first_moment / self.mass

    @property
    def inertia_about_com(self) -> np.ndarray:
        """Rotational inertia about the centre of mass (kg m²)."""
        r = self.com
        return self.inertia - self.mass * (r @ r * np.eye(3) - np.outer(r, r))

    @property
    def params(self) -> np.ndarray:
        """a = col{m_t, c_t, j_t} (10 entries)."""
        return np.concatenate([[self.mass], self.first_moment, [self.inertia[i, j] for i, j in J_INDEX]])

    @property
    def M_t(self) -> np.ndarray:
        """The payload mass matrix relative to F_{N+1} (eq. 5)."""
        return mass_matrix_from_params(self.params)

    def pinocchio_inertia(self) -> pin.Inertia:
        """The payload as a ``pinocchio.Inertia`` in the end-effector frame."""
        return pin.Inertia(self.mass, self.com, self.inertia_about_com)
