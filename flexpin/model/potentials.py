"""The potential-energy side of :class:`~flexpin.model.arm.FlexibleArm`: geometric stiffening and gravity.

A mixin (FlexibleArm is its only user) holding what the elastic force and the gravitational terms
add beyond ½ qᵀ K q: the geometric-stiffening force, its tangent stiffness and strain energy
(:mod:`flexpin.model.stiffening`), and the gravitational potential, force and stiffness of the
fine Pinocchio model (whose ``model.gravity`` the arm sets).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ..errors import InputError
from . import stiffening as _stiffening


class Potentials:
    """Geometric-stiffening and gravity terms of a :class:`~flexpin.model.arm.FlexibleArm` (reads its
    ``stiffness``, ``_stiff``, ``gravity``, ``model``, ``data``, ``T``, ``_Tt``, ``nq``)."""

    def _geometric_force(self, q: np.ndarray) -> np.ndarray:
        f = np.zeros(self.nq)
        for i0, st in self._stiff:
            n = 2 * st.n_bending + st.k.size
            f[i0 : i0 + n] += _stiffening.force(st, q[i0 : i0 + n])
        return f

    def geometric_force(self, q) -> np.ndarray:
        """∂V_geo/∂q: the elastic force of geometric stiffening beyond K q (zero without it).

        The elastic force is −(K q + ∂V_geo/∂q); see :mod:`flexpin.model.stiffening`.
        """
        return self._geometric_force(self._q(q))

    def tangent_stiffness(self, q) -> np.ndarray:
        """∂(K q + ∂V_geo/∂q)/∂q = K + ∂²V_geo/∂q²: the elastic tangent stiffness at q (K without
        geometric stiffening)."""
        q = self._q(q)
        if not self._stiff:
            return self.stiffness
        Kt = self.stiffness.copy()
        for i0, st in self._stiff:
            n = 2 * st.n_bending + st.k.size
            Kt[i0 : i0 + n, i0 : i0 + n] += _stiffening.tangent(st, q[i0 : i0 + n])
        return Kt

    def elastic_energy(self, q) -> float:
        """½ qᵀ K q + V_geo(q): the strain energy (with the geometric-stiffening terms)."""
        q = self._q(q)
        V = 0.5 * float(q @ self.stiffness @ q)
        for i0, st in self._stiff:
            V += _stiffening.energy(st, q[i0 : i0 + 2 * st.n_bending + st.k.size])
        return V

    def gravity_energy(self, q) -> float:
        """Gravitational potential −Σ_b m_b g·c_b of every body (Pinocchio's, on the fine model); 0
        without gravity."""
        q = self._q(q)
        if not np.any(self.gravity):
            return 0.0
        return float(pin.computePotentialEnergy(self.model, self.data, self._fine(q)))

    def gravity_forces(self, q) -> np.ndarray:
        """g(q) = ∂(gravitational potential)/∂q = Tᵀ g_fine(T q): the generalised gravity force
        that ``bias`` and ``inverse_dynamics`` include (zero without gravity)."""
        q = self._q(q)
        return self._Tt @ pin.computeGeneralizedGravity(self.model, self.data, self._fine(q))

    def gravity_stiffness(self, q) -> np.ndarray:
        """∂g/∂q = Tᵀ (∂g_fine/∂q_fine) T, the Hessian of the gravitational potential (symmetric;
        zero without gravity): what gravity adds to the stiffness of motions about q at rest."""
        q = self._q(q)
        if not np.any(self.gravity):
            return np.zeros((self.nq, self.nq))
        dg = pin.computeGeneralizedGravityDerivatives(self.model, self.data, self._fine(q))
        G = self._Tt @ dg @ self.T
        return 0.5 * (G + G.T)


def _gravity(g) -> np.ndarray:
    """The gravity vector (3,) of ``FlexibleArm(gravity=…)``, checked."""
    if g is None:
        return np.zeros(3)
    try:
        a = np.array(g, dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"gravity: expected 3 numbers (m/s^2, base frame), e.g. [0, 0, -9.81]; got {g!r}") from None
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise InputError(f"gravity: expected 3 finite numbers (m/s^2, base frame), e.g. [0, 0, -9.81]; got {g!r}")
    return a
