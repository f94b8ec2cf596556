"""passivity(): the transfer G against its modal expansion and python-control's LMI verdict."""

from __future__ import annotations

import numpy as np
import pytest

from flexpin.analysis import modes, passivity
from flexpin.analysis.positive_real import _Transfer, mu_star

Q_END = np.full(6, 0.4)


def _q(arm):
    return np.r_[Q_END, np.zeros(arm.n_modes)]


def test_transfer_matches_modal_expansion(arm):
    """G(jω) = R₀/(jω) + Σ_α (J_θθ_α + μ J_eq_eα)(J_θθ_α)ᵀ jω/(ω_α² − ω² + 2jζω_αω), R₀ = J_θ M_θθ⁻¹ J_θᵀ."""
    q, mu, zeta = _q(arm), 0.7, 0.01
    w = np.array([0.3, 5.0, 40.0, 300.0])
    tf = _Transfer(arm, q, zeta, 0.0, w)
    md = modes(arm, q)
    Jt, Je = arm.tip_jacobians(q)
    nj = arm.n_joints
    R0 = Jt @ np.linalg.solve(arm.mass_matrix(q)[:nj, :nj], Jt.T)
    np.testing.assert_allclose(tf.R0, R0, rtol=1e-9, atol=1e-12 * np.abs(R0).max())
    G = tf.G(mu)
    for i, om in enumerate(w):
        s = 1j * om
        Gm = R0 / s
        for a in range(md.n_rigid, arm.nq):
            phi, wa = md.shapes[:, a], md.frequencies[a]
            c = Jt @ phi[:nj]
            b = c + mu * Je @ phi[nj:]
            Gm = Gm + np.outer(b, c) * s / (s * s + 2 * zeta * wa * s + wa * wa)
        np.testing.assert_allclose(G[i], Gm, rtol=1e-7, atol=1e-9 * np.abs(Gm).max())


def test_mu_zero_is_passive_mu_one_is_not(arm):
    """μ = 0 is the collocated map J_θ⁻ᵀτ ↦ J_θ θ̇ (passive); μ = 1, the true tip, is not (paper §1)."""
    q = _q(arm)
    assert passivity(arm, q, 0.0).passive
    r1 = passivity(arm, q, 1.0)
    assert not r1.passive and r1.violations and r1.rigid_positive_real


@pytest.mark.parametrize("mu", [0.0, 1.0])
def test_agrees_with_python_control_lmi(ur5_flex, mu):
    """Off axis (s = σ + jω, σ = 0.5 1/s: the shifted system A − σ1 is strictly stable) on the UR5 with
    a flexible forearm, with 5 % modal damping: the frequency-domain verdict equals python-control's
    KYP-LMI ``ispassive`` on the state-space realisation built here independently."""
    control = pytest.importorskip("control")
    pytest.importorskip("cvxopt")
    arm, sigma, zeta = ur5_flex, 0.5, 0.05
    q = np.r_[np.array([0.3, -1.0, 1.2, -0.5, 0.8, 0.2]), np.zeros(arm.n_modes)]
    n = arm.nq
    md = modes(arm, q)
    M, K = arm.mass_matrix(q), arm.stiffness
    el = slice(md.n_rigid, n)
    Phi = md.shapes[:, el]
    D = M @ Phi @ np.diag(2 * zeta * md.frequencies[el]) @ Phi.T @ M
    Jt, Je = arm.tip_jacobians(q)
    Minv = np.linalg.inv(M)
    A = np.block([[np.zeros((n, n)), np.eye(n)], [-Minv @ K, -Minv @ D]]) - sigma * np.eye(2 * n)
    B = np.vstack([np.zeros((n, 6)), Minv @ arm.B @ Jt.T])
    C = np.hstack([np.zeros((6, n)), np.hstack([Jt, mu * Je])])
    sysc = control.ss(A, B, C, np.zeros((6, 6)))
    r = passivity(arm, q, mu, damping_ratio=zeta, sigma=sigma)
    # the same G on the grid
    w = r.omegas[::40]
    Gc = np.array([sysc(1j * om) for om in w])
    tf = _Transfer(arm, q, zeta, sigma, w)
    np.testing.assert_allclose(tf.G(mu), Gc, rtol=1e-6, atol=1e-9 * np.abs(Gc).max())
    assert r.passive == bool(control.ispassive(sysc))


def test_mu_star_bisection_brackets_the_verdict(arm):
    ms, r = mu_star(arm, _q(arm))
    assert 0.0 <= ms < 1.0 and r.passive
    assert not passivity(arm, _q(arm), min(1.0, ms * 1.01 + 1e-12)).passive


def test_shared_transfer_and_relative_tolerance(arm):
    """One transfer serves every μ: the same certificate as a fresh one; the rtol search brackets μ*
    to rtol of itself and agrees with the 40-step bisection; the verdict alone equals the full one."""
    from flexpin.analysis.positive_real import transfer

    q = _q(arm)
    tf = transfer(arm, q)
    for mu in (0.0, 0.5, 0.99):
        a, b = passivity(arm, q, mu), passivity(arm, q, mu, transfer=tf)
        assert a.index == pytest.approx(b.index, rel=1e-12) and a.passive == b.passive
    for tol in (1e-9, 1e-3):
        full, _ = mu_star(arm, q, tol=tol)
        ms, r = mu_star(arm, q, tol=tol, transfer=tf, rtol=1e-3)
        assert r.passive and r.mu == ms
        assert not passivity(arm, q, ms * (1 + 1e-3) * (1 + 1e-9), tol=tol).passive
        assert ms <= full * (1 + 1e-12) and ms >= full / (1 + 1e-3) ** 2
        for mu in (0.5 * ms, ms, 2.0 * ms, 0.99):
            assert tf.passive(mu, tol) == passivity(arm, q, mu, tol=tol, transfer=tf).passive
