"""Geometric stiffening of a beam: the strain energy of the nonlinear axial strain.

With the floating-frame assumed modes of :mod:`flexpin.model.beam` the centreline strain is the
nonlinear (von Kármán) axial strain

    ε(x) = u′ + s(x),   s = (v′² + w′²)/2,

whose energy ½ ∫ EA ε² dx couples stretch and bending: an axial force N = EA ε stiffens bending
in tension (a spinning blade) and softens it in compression (buckling), and bending shortens
the beam (foreshortening).  The linear model keeps only ½ ∫ EA u′² (the stretch entry of K).

The axial field, condensed
--------------------------
The axial displacement is split into the modelled stretch modes and a quasi-static complement,
u = Σ_m a_m ψ_m + u_c, with u_c′ orthogonal to every ψ_m′ and no inertia (the axial modes are two
orders faster than bending: 760 rad/s against 3.8 for the spin-up beam of Kane, Ryan and
Banerjee).  Minimising the strain energy over u_c (static condensation) leaves

    V_ax = Σ_m ½ k_m (a_m + g_m/k_m)²,   g_m(q_b) = EA ∫ ψ_m′ s dx = ½ Σ_ij G_m,ij (v_i v_j + w_i w_j),

G_m,ij = EA ∫ ψ_m′ ψ_i′ ψ_j′ dx, k_m = EA ∫ ψ_m′² (the modal stiffness).  So the model's elastic
energy is ½ qᵀ K q + V_geo with

    V_geo = Σ_m (a_m g_m + g_m² / 2k_m)          (cubic and quartic in q),

the axial force is N(x) = EA Σ_m ψ_m′(x) N̄_m, N̄_m = a_m + g_m/k_m, and the bending forces are
N̄_m G_m q_v, N̄_m G_m q_w: the geometric stiffness ∫ N ψ_i′ ψ_j′ of beam theory.

Why condense instead of keeping ½ ∫ EA (u′ + s)² with the stretch modes alone: the sine modes'
ψ_m′ are largest at the root, s is largest at the tip, so a few modes cannot take up the
foreshortening; the residual membrane energy then locks bending (for the spin-up beam with one
stretch mode: 184 times the bending energy at its 1.05 m sag under gravity, ~25 times at 0.4 m).  The complement takes the
foreshortening up at no energy, as the inextensible beam does.  What remains approximate is the
axial force distribution, the Galerkin one of the stretch modes: one mode gives N(0) = 16/π³ ρAΩ²L²
(beam theory ρAΩ²L²/2, +3.2 %), the tip stretch 32/π⁴ ρAΩ²L³/EA (1/3, −1.4 %) and a first
Southwell coefficient 4.6 % low; ``n_stretch=2`` brings it to 0.45 %, 3 to 0.15 %.  What the
condensation leaves out is the inertia of u_c, the second-order axial motion of foreshortening.

Energy is conserved exactly (the force is −∂V/∂q of a potential); :func:`tangent` is its exact
Hessian, for the integrator's Jacobian and the linearisation.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .beam import Beam, _bending, _sine

#: Gauss–Legendre points of the G_m integrals (exact to 1e-13 for n_bending, n_stretch ≤ 6)
N_POINTS = 96

__all__ = ["Stiffening", "stiffening_of", "energy", "force", "tangent"]


class Stiffening(NamedTuple):
    """The stiffening tensors of one beam (see the module docstring)."""

    n_bending: int  #: nb: coordinates [v (nb), w (nb), a (na), …] of the beam
    G: np.ndarray  #: (na, nb, nb) G_m,ij = EA ∫ ψ_m′ ψ_i′ ψ_j′ dx
    k: np.ndarray  #: (na,) k_m = EA ∫ ψ_m′² dx


def stiffening_of(beam: Beam, n_points: int = N_POINTS) -> Stiffening:
    """The tensors G_m and k_m of a beam, by Gauss–Legendre quadrature.

    Parameters
    ----------
    beam : Beam
        A beam with stretch and bending modes.
    n_points : int
        Quadrature points.

    Returns
    -------
    Stiffening
    """
    L, nb, na = beam.length, beam.n_bending, beam.n_axial
    xg, wg = np.polynomial.legendre.leggauss(n_points)
    x, w = 0.5 * L * (xg + 1.0), 0.5 * L * wg
    dpsi = np.array([_bending(x, L, k, 1) for k in range(1, nb + 1)])  # (nb, P)
    G = np.empty((na, nb, nb))
    k = np.empty(na)
    for m in range(1, na + 1):
        du = _sine(x, L, 1, m)
        Gm = beam.EA * (dpsi * (w * du)) @ dpsi.T
        G[m - 1] = 0.5 * (Gm + Gm.T)  # symmetric to the last bit
        k[m - 1] = beam.EA * float(w @ (du * du))
    return Stiffening(nb, G, k)


def _parts(st: Stiffening, qe: np.ndarray):
    nb = st.n_bending
    qv, qw, a = qe[:nb], qe[nb : 2 * nb], qe[2 * nb : 2 * nb + st.k.size]
    Gv = st.G @ qv  # (na, nb)
    Gw = st.G @ qw
    g = 0.5 * (Gv @ qv + Gw @ qw)  # (na,)
    return qv, qw, a, Gv, Gw, g


def energy(st: Stiffening, qe) -> float:
    """V_geo(q_e) = Σ_m a_m g_m + g_m²/2k_m (the strain energy beyond ½ q_eᵀ K_ee q_e)."""
    _, _, a, _, _, g = _parts(st, np.asarray(qe, dtype=float))
    return float(a @ g + 0.5 * (g * g) @ (1.0 / st.k))


def force(st: Stiffening, qe) -> np.ndarray:
    """∂V_geo/∂q_e (the elastic force is its negative), same layout as q_e."""
    qe = np.asarray(qe, dtype=float)
    nb = st.n_bending
    _, _, a, Gv, Gw, g = _parts(st, qe)
    Nb = a + g / st.k
    f = np.zeros(qe.size)
    f[:nb] = Nb @ Gv
    f[nb : 2 * nb] = Nb @ Gw
    f[2 * nb : 2 * nb + st.k.size] = g
    return f


def tangent(st: Stiffening, qe) -> np.ndarray:
    """∂²V_geo/∂q_e² (symmetric), the geometric tangent stiffness at q_e."""
    qe = np.asarray(qe, dtype=float)
    nb, na = st.n_bending, st.k.size
    _, _, a, Gv, Gw, g = _parts(st, qe)
    Nb = a + g / st.k
    H = np.zeros((qe.size, qe.size))
    v, w, u = slice(0, nb), slice(nb, 2 * nb), slice(2 * nb, 2 * nb + na)
    Gs = np.tensordot(Nb, st.G, axes=1)
    H[v, v] = Gs + (Gv.T / st.k) @ Gv
    H[w, w] = Gs + (Gw.T / st.k) @ Gw
    H[v, w] = (Gv.T / st.k) @ Gw
    H[w, v] = H[v, w].T
    H[u, v] = Gv
    H[v, u] = Gv.T
    H[u, w] = Gw
    H[w, u] = Gw.T
    return 0.5 * (H + H.T)
