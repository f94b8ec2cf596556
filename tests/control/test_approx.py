"""The approximate model (eqs. 6–7) and the theory of §3 on it: V̇ ≤ 0 and passivity."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from scipy.integrate import cumulative_simpson

import flexpin
from flexpin.control import approx as A
from flexpin import control as C

#: A non-singular start (θ = 0, the paper's datum, is a singular configuration of the SRMS:
#: the straight arm cannot move its tip along x; eq. 6 alone then has no solution for θ̈).
THETA0 = np.array([0.1, 0.3, -0.6, 0.5, 0.2, 0.1])


@pytest.fixture(scope="module")
def setup():
    pl = flexpin.Payload.paper()
    kin = flexpin.srms(flexible=False).rigid
    traj = flexpin.CycloidalTrajectory(kin, THETA0 + 0.4, 20.0, THETA0)
    return pl, kin, traj


def test_eq6_is_massless_links_newton_euler(setup):
    """Eq. (6) with τ = Ĵ_θᵀ f equals Pinocchio's dynamics of the arm with massless links + payload."""
    pl, kin, _ = setup
    m = pin.Model(kin.model)
    for j in range(1, m.njoints):
        m.inertias[j] = pin.Inertia.Zero()
    f = m.frames[kin.ee_id]
    m.appendBodyToJoint(f.parentJoint, pl.pinocchio_inertia(), f.placement)
    m.gravity = pin.Motion.Zero()
    d = m.createData()
    mod = A.RigidPayloadModel(kin, pl)
    rng = np.random.default_rng(0)
    for _ in range(5):
        th = THETA0 + rng.normal(size=6) * 0.2
        thd, tau = rng.normal(size=6) * 0.1, rng.normal(size=6) * 1e4
        M = pin.crba(m, d, th)
        M = np.triu(M) + np.triu(M, 1).T
        expect = np.linalg.solve(M, tau - pin.nonLinearEffects(m, d, th, thd))
        np.testing.assert_allclose(
            mod.forward_dynamics(th, thd, tau), expect, rtol=1e-9, atol=1e-9 * np.abs(expect).max()
        )


def test_fixed_law_is_exact_inverse_of_eq6(setup):
    """On the model it was designed for, the fixed-parameter summary law tracks exactly from rest."""
    pl, kin, traj = setup
    g = C.PaperGains.design(pl, traj)
    mod = A.RigidPayloadModel(kin, pl)
    r = mod.simulate(C.FixedParameterController(kin, traj, g), 20.0, theta0=THETA0, dt_out=0.5)
    e = np.array([kin.F(th) for th in r["theta"]]) - traj.sample(r["t"])[0]
    np.testing.assert_allclose(e, 0.0, atol=1e-8)


def test_lyapunov_rigid_mu1_adaptive_law(setup):
    """μ = 1, P_t(ρ) as in eqs. (13), (25): V = ½ν̃_rᵀM_tν̃_r + ½ãᵀΓ⁻¹ã obeys V̇ = −s_μᵀK_d s_μ ≤ 0
    along the closed loop of control.AdaptiveController on eq. (6)."""
    pl, kin, traj = setup
    g = C.PaperGains.design(pl, traj, mu=1.0)
    c = C.AdaptiveController(kin, traj, g, P_t_of="rho")
    mod = A.RigidPayloadModel(kin, pl)
    r = mod.simulate(c, 4.0, theta0=THETA0 + 0.02, dt_out=0.005)
    L = A.rigid_lyapunov(mod, c, r)
    V, Vd = L["V"], L["V_dot_predicted"]
    assert np.all(Vd <= 0)
    assert np.diff(V).max() <= 1e-9 * V[0]
    np.testing.assert_allclose(V - V[0], cumulative_simpson(Vd, x=r["t"], initial=0.0), atol=1e-7 * V[0])
    assert V[-1] < 0.5 * V[0]


def _elastic_model(pl, damping=0.02):
    rng = np.random.default_rng(7)
    ne = 4
    Mee = np.diag([200.0, 300.0, 150.0, 250.0])
    wn = np.array([5.0, 8.0, 12.0, 20.0])
    return A.ElasticPayloadModel(pl, Mee, damping * 2 * Mee * wn, Mee * wn**2, rng.normal(size=(6, ne)) * 0.02)


@pytest.mark.parametrize("damping", [0.02, 0.0])
def test_lyapunov_and_passivity_elastic(setup, damping):
    """Eqs. (6)–(7) with μ < 1 under the law of §3: V (eq. 26) never increases, V(t) − V(0) equals
    −∫ (s_μᵀ K_d s_μ + (1 − μ) q̃̇_eᵀ D_ee q̃̇_e) dt (eq. 27), and Lemma 1's passivity inequality
    ∫ s_μᵀ (J_θ^{-T} τ̃) dt ≥ −𝒮_μ(0) holds, with the identity of eq. (19)."""
    pl, kin, traj = setup
    mdl = _elastic_model(pl, damping)
    g = C.PaperGains.design(pl, traj, mu=0.9)
    rho0 = traj(0.0).rho + np.array([0.05, -0.03, 0.02, 0.01, 0.0, 0.02])
    r = A.analysis_closed_loop(mdl, traj, g, 6.0, rho0=rho0, dt_out=0.01)
    V = r["V"]
    scale = V[0]
    assert np.all(r["V_dot_predicted"] <= 0)
    assert np.diff(V).max() <= 1e-8 * scale
    np.testing.assert_allclose(V - V[0], -r["dissipated"], atol=1e-8 * scale)
    beta = r["storage"][0]
    assert r["passivity"].min() >= -beta
    np.testing.assert_allclose(
        r["passivity"], r["storage"] - r["storage"][0] + r["elastic_dissipated"], atol=1e-8 * scale
    )
    assert np.abs(r["q_e"]).max() > 1e-3  # the elastic part is really excited


def test_elastic_model_validation(setup):
    pl = setup[0]
    with pytest.raises(flexpin.InputError, match="K_ee"):
        A.ElasticPayloadModel(pl, np.eye(2), np.zeros((2, 2)), -np.eye(2), np.zeros((6, 2)))
    with pytest.raises(flexpin.InputError, match="J_e"):
        A.ElasticPayloadModel(pl, np.eye(2), np.zeros((2, 2)), np.eye(2), np.zeros((5, 2)))


def test_elastic_acceleration_is_eq7():
    rng = np.random.default_rng(3)
    M = np.diag([2.0, 3.0])
    D, K = np.diag([0.1, 0.2]), np.diag([10.0, 20.0])
    Jh = rng.normal(size=(6, 2))
    qe, qed, f = rng.normal(size=2), rng.normal(size=2), rng.normal(size=6)
    qdd = A.elastic_acceleration(M, D, K, Jh, qe, qed, f)
    np.testing.assert_allclose(M @ qdd + D @ qed + K @ qe, -Jh.T @ f, atol=1e-12)
