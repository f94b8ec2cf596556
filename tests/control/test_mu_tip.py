"""Controllers: regressor identities, gains, analytic vs finite-difference Jacobians, signs."""

from __future__ import annotations

import numpy as np
import pytest

from _numeric import central_jacobian

import flexpin
from flexpin import control as C
from flexpin.control import gains as G
from flexpin.control import payload_regressor as R
from flexpin.errors import InputError
from flexpin.control.base import Measurement
from flexpin.control.mu_tip_jacobian import rigid_jacobian_derivatives
from flexpin.model.kinematics import S_inv
from flexpin.model.payload import cross_op, mass_matrix_from_params


@pytest.fixture(scope="module")
def setup():
    pl = flexpin.Payload.paper()
    arm = flexpin.srms(flexible=False, payload=pl)
    traj = flexpin.CycloidalTrajectory.paper(arm.rigid)
    g = C.PaperGains.design(pl, traj)
    return pl, arm, traj, g


# ---------------------------------------------------------------- regressor (eq. 9) and ν^⊗ (eq. 4)
def test_regressor_identity_random():
    rng = np.random.default_rng(0)
    for _ in range(20):
        a = rng.normal(size=10) * rng.uniform(0.1, 1e4)
        n1, n2, n3 = rng.normal(size=(3, 6))
        M = mass_matrix_from_params(a)
        np.testing.assert_allclose(
            C.regressor(n1, n2, n3) @ a, M @ n1 + cross_op(n2) @ M @ n3, rtol=1e-12, atol=1e-12 * np.abs(a).max()
        )


def test_mass_times_and_transpose_identities():
    rng = np.random.default_rng(1)
    for _ in range(10):
        a, nu, u = rng.normal(size=10), rng.normal(size=6), rng.normal(size=6)
        np.testing.assert_allclose(C.mass_times(nu) @ a, mass_matrix_from_params(a) @ nu, atol=1e-13)
        # M_t symmetric ⇒ Y(ν)ᵀu = Y(u)ᵀν, used by the analytic Jacobian
        np.testing.assert_allclose(C.mass_times(nu).T @ u, C.mass_times(u).T @ nu, atol=1e-13)
        np.testing.assert_allclose(R._Yt_apply(nu, u), C.mass_times(nu).T @ u, atol=1e-13)
        np.testing.assert_allclose(R._M_apply(a, nu), mass_matrix_from_params(a) @ nu, atol=1e-13)
        np.testing.assert_allclose(C.cross_op_right(u) @ nu, cross_op(nu) @ u, atol=1e-13)
        np.testing.assert_allclose(R._cross_apply(nu, u), cross_op(nu) @ u, atol=1e-13)
        np.testing.assert_allclose(R._crossT_apply(nu, u), cross_op(nu).T @ u, atol=1e-13)


def test_nu_transpose_nu_cross_is_zero():
    rng = np.random.default_rng(2)
    for _ in range(20):
        nu = rng.normal(size=6) * 10
        np.testing.assert_allclose(nu @ cross_op(nu), 0.0, atol=1e-12)


def test_regressor_bad_input_names_field():
    with pytest.raises(InputError, match="nu_r"):
        C.regressor(np.zeros(6), np.zeros(5), np.zeros(6))


# ---------------------------------------------------------------- fast kinematics helpers
def test_fast_P_t_helpers_match_kinematics():
    rng = np.random.default_rng(3)
    for _ in range(10):
        rho, rd, x = rng.normal(size=6) * 0.6, rng.normal(size=6), rng.normal(size=6)
        np.testing.assert_allclose(R._P(rho), flexpin.P_t(rho), atol=1e-15)
        np.testing.assert_allclose(R._P_apply(rho, x), flexpin.P_t(rho) @ x, atol=1e-14)
        np.testing.assert_allclose(R._P_inv(rho), flexpin.P_t_inv(rho), atol=1e-14)
        np.testing.assert_allclose(R._P_dot(rho, rd), flexpin.P_t_dot(rho, rd), atol=1e-14)
        h = 1e-6
        D = np.array([(flexpin.P_t(rho + h * e) @ x - flexpin.P_t(rho - h * e) @ x) / (2 * h) for e in np.eye(6)]).T
        np.testing.assert_allclose(R._dPx_drho(rho, x), D, atol=1e-8)


def test_rigid_jacobian_derivatives_match_central_differences(setup):
    """∂Ĵ_θ/∂θ_k (the serial-chain identity ad(ξ_j) ξ_k, k > j) and ∂J_θ/∂θ_k of
    :func:`rigid_jacobian_derivatives`, used by the analytic controller Jacobian."""
    _, arm, _, _ = setup
    kin = arm.rigid
    th = np.array([0.3, -0.2, 0.5, 0.1, -0.4, 0.7])
    M = kin.placement(th)
    F = kin.F(th)
    J_theta, dJb, dJt = rigid_jacobian_derivatives(kin.body_jacobian(th), M.rotation, S_inv(F[3:]), F[3:])
    np.testing.assert_allclose(J_theta, kin.J_theta(th), rtol=0, atol=1e-13)
    h = 1e-6
    for k in range(6):
        e = np.zeros(6)
        e[k] = h
        dJ = (kin.body_jacobian(th + e) - kin.body_jacobian(th - e)) / (2 * h)
        np.testing.assert_allclose(dJb[k], dJ, rtol=0, atol=1e-7)
        assert not dJb[k][:, k:].any()  # a joint moves only the columns before it
        dJ = (kin.J_theta(th + e) - kin.J_theta(th - e)) / (2 * h)
        np.testing.assert_allclose(dJt[k], dJ, rtol=0, atol=1e-7)


# ---------------------------------------------------------------- gains
def test_paper_gains(setup):
    pl, arm, traj, g = setup
    rho_bar = traj(traj.T).rho
    P = flexpin.P_t(rho_bar)
    np.testing.assert_allclose(g.K_d, P.T @ pl.M_t @ P, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(g.Lambda, np.eye(6))
    assert g.mu == 0.99 and g.Omega_c == 1.0
    np.testing.assert_allclose(g.a_design, pl.params)
    # Γ diagonal, positive, from the integral; the quadrature is converged
    assert np.count_nonzero(g.Gamma - np.diag(np.diag(g.Gamma))) == 0
    G2 = C.gamma_integral(traj, np.diag(np.diag(g.K_d)), n_nodes=480)
    np.testing.assert_allclose(np.diag(g.Gamma), 10.0 / np.diag(G2), rtol=1e-9)


def test_gamma_integral_is_kept_per_path_and_weight(setup):
    """The paper path's Γ integral is computed once per (path, K̄_d, nodes): a second design
    returns the same matrix (a copy), another weight or node count its own."""
    _, _, traj, g = setup
    Kbar = np.diag(np.diag(g.K_d))
    G1 = C.gamma_integral(traj, Kbar)
    G1[0, 0] = -1.0  # the caller's copy: the kept one is unharmed
    G2 = C.gamma_integral(traj, Kbar)
    fresh = C.gamma_integral(traj, Kbar.copy(), n_nodes=241)
    np.testing.assert_allclose(G2, fresh, rtol=1e-9, atol=1e-12 * np.abs(G2).max())
    assert G2[0, 0] > 0
    G3 = C.gamma_integral(traj, 2.0 * Kbar)
    np.testing.assert_allclose(G3, 0.5 * G2, rtol=1e-12, atol=1e-15 * np.abs(G2).max())
    traj.__dict__.pop("_gamma_cache", None)
    np.testing.assert_array_equal(C.gamma_integral(traj, Kbar), G2)


def test_nu_d_history_of_the_compiled_path_equals_the_trajectory(setup):
    """ν_d = P_t(ρ_d) ρ̇_d and ν̇_d = Ṗ_t ρ̇_d + P_t ρ̈_d from the closed loop's desired-motion kernel
    (the cycloidal path's fast branch) equal the trajectory's own numpy evaluation, node by node."""
    _, _, traj, _ = setup
    t = np.linspace(0.0, traj.T + 1.0, 57)  # (past T too: the path at rest)
    fast = G._cycloid_nu_history(traj, t)
    assert fast is not None
    for i, ti in enumerate(t):
        d = traj(float(ti))
        P = flexpin.P_t(d.rho)
        nu = P @ d.rho_dot
        nud = R._P_dot(d.rho, d.rho_dot) @ d.rho_dot + P @ d.rho_ddot
        np.testing.assert_allclose(fast[0][i], nu, rtol=0, atol=1e-14 * max(1.0, np.abs(nu).max()))
        np.testing.assert_allclose(fast[1][i], nud, rtol=0, atol=1e-14 * max(1.0, np.abs(nud).max()))


def test_nu_d_history_of_another_path_is_its_own_evaluation(setup):
    """A path that is not the cycloidal one (here a subclass) is sampled through its own __call__."""
    _, _, traj, _ = setup

    class Slower(flexpin.CycloidalTrajectory):
        def __call__(self, t):
            d = super().__call__(t)
            return type(d)(d.t, d.rho, 0.5 * d.rho_dot, 0.25 * d.rho_ddot)

    slow = Slower(traj.kinematics, traj.theta_final, traj.T, traj.theta_start)
    assert G._cycloid_nu_history(slow, np.array([3.0])) is None
    nu, nud = G.nu_d_history(slow, np.array([3.0, 7.0]))
    ref_nu, ref_nud = G.nu_d_history(traj, np.array([3.0, 7.0]))
    np.testing.assert_allclose(nu, 0.5 * ref_nu, rtol=1e-12, atol=1e-15)
    assert not np.allclose(nud, ref_nud)


def test_a_path_that_does_not_translate_the_tip_does_not_excite_the_mass(setup):
    """Only the wrist roll moves: the tip does not translate, and the Γ integral's mass and
    first-moment entries are zero up to the round-off of the compiled path (about 1e-41 against
    4e-9): the paper's Γ is undefined and the design says which parameters are not excited."""
    pl, arm, _, _ = setup
    roll = flexpin.CycloidalTrajectory(arm.rigid, [0, 0, 0.5, 0, 0, 0.4], 20.0, [0, 0, 0.5, 0, 0, 0])
    with pytest.raises(InputError, match=r"does not excite parameter\(s\) \[0, 1, 5, 6, 9\]"):
        C.PaperGains.design(pl, roll)


def test_a_gamma_integral_that_is_not_finite_is_named_as_such(setup, monkeypatch):
    """A NaN on the Γ integral's diagonal is reported as not finite, for that parameter alone (not
    as "does not excite" for all ten, which a NaN reference level would give)."""
    pl, _, traj, g = setup
    G_ok = C.gamma_integral(traj, np.diag(np.diag(g.K_d)))
    bad = G_ok.copy()
    bad[3, 3] = np.nan
    monkeypatch.setattr(G, "gamma_integral", lambda *a, **k: bad)
    with pytest.raises(InputError, match=r"not finite for parameter\(s\) \[3\]"):
        C.PaperGains.design(pl, traj)


def test_gamma_integral_against_trapezoid(setup):
    """Independent quadrature: dense trapezoid of Wᵀ K̄⁻¹ W with ν_d, ν̇_d from finite differences."""
    _, arm, traj, g = setup
    t = np.linspace(0.0, traj.T, 2001)
    rho, rho_dot, _ = traj.sample(t)
    nu = np.array([flexpin.P_t(r) @ rd for r, rd in zip(rho, rho_dot)])
    nud = np.gradient(nu, t, axis=0, edge_order=2)
    Kinv = np.linalg.inv(np.diag(np.diag(g.K_d)))
    vals = np.array([np.diag(C.regressor(nd, n, n).T @ Kinv @ C.regressor(nd, n, n)) for n, nd in zip(nu, nud)])
    trap = np.trapezoid(vals, t, axis=0) if hasattr(np, "trapezoid") else np.trapz(vals, t, axis=0)
    np.testing.assert_allclose(np.diag(g.Gamma), 10.0 / trap, rtol=2e-4)


def test_gain_overrides_and_errors(setup):
    pl, _, traj, _ = setup
    g = C.PaperGains.design(pl, traj, Omega_c=2.0, Lambda=3.0, Gamma=np.ones(10), mu=1.0)
    np.testing.assert_allclose(g.Lambda, 3.0 * np.eye(6))
    np.testing.assert_allclose(g.Gamma, np.eye(10))
    assert set(g.overridden) == {"Lambda", "Gamma"}
    with pytest.raises(InputError, match="gains.mu"):
        C.PaperGains.design(pl, traj, mu=1.5)
    with pytest.raises(InputError, match="gains.K_d"):
        C.PaperGains.design(pl, traj, K_d=-np.eye(6))
    with pytest.raises(InputError, match="gains.Omega_c"):
        C.PaperGains.design(pl, traj, Omega_c=0.0)


# ---------------------------------------------------------------- controllers
def _measurement(arm, rng):
    th = rng.normal(size=6) * 0.4
    thd = rng.normal(size=6) * 0.1
    return Measurement(
        th, thd, arm.rigid.F(th) + rng.normal(size=6) * 0.02, arm.rigid.J_theta(th) @ thd + rng.normal(size=6) * 0.02
    )


@pytest.mark.parametrize("name", ["pd", "fixed", "adaptive"])
def test_torque_is_eq30_term_by_term(setup, name):
    """τ = Ĵ_θᵀ(θ,0) W â − J_θᵀ(θ,0) K_d s_μ and â̇ = −Γ Wᵀ P_t(ρ_d) s_μ, from independent pieces."""
    pl, arm, traj, g = setup
    rng = np.random.default_rng(4)
    c = C.make_controller(name, arm, traj, g)
    y = _measurement(arm, rng)
    t = 7.3
    z = pl.params * rng.uniform(0.5, 1.5, 10) if name == "adaptive" else np.zeros(0)
    tau, zd = c.output(t, y, z)
    d = traj(t)
    mu, kin = g.mu, arm.rigid
    e = mu * y.rho + (1 - mu) * kin.F(y.theta) - d.rho  # (29)
    ed = mu * y.rho_dot + (1 - mu) * kin.J_theta(y.theta) @ y.theta_dot - d.rho_dot  # (28)
    s = ed + g.Lambda @ e
    nu_t = flexpin.P_t(y.rho) @ y.rho_dot
    Pd = flexpin.P_t(d.rho)
    nu_r = Pd @ (d.rho_dot - g.Lambda @ e)
    nu_r_dot = flexpin.P_t_dot(d.rho, d.rho_dot) @ flexpin.P_t_inv(d.rho) @ nu_r + Pd @ (d.rho_ddot - g.Lambda @ ed)
    a_hat = {"pd": np.zeros(10), "fixed": pl.params, "adaptive": z}[name]
    W = C.regressor(nu_r_dot, nu_r, nu_t)
    Jhat = kin.body_jacobian(y.theta)
    np.testing.assert_allclose(Jhat, flexpin.P_t(kin.F(y.theta)) @ kin.J_theta(y.theta), atol=1e-12)
    expect = Jhat.T @ (W @ a_hat) - kin.J_theta(y.theta).T @ g.K_d @ s
    np.testing.assert_allclose(tau, expect, rtol=1e-10, atol=1e-8 * np.abs(expect).max())
    tm = c.terms(t, y, z)
    np.testing.assert_allclose(tm.s_mu, s, atol=1e-12)
    np.testing.assert_allclose(tm.nu_r_dot, nu_r_dot, atol=1e-12)
    if name == "adaptive":
        np.testing.assert_allclose(zd, -g.Gamma @ W.T @ Pd @ s, rtol=1e-10, atol=1e-10 * np.abs(zd).max())
    else:
        assert zd.size == 0


@pytest.mark.parametrize("name", ["pd", "fixed", "adaptive", "fixed_as_printed", "adaptive_as_printed"])
def test_analytic_jacobian_matches_finite_differences(setup, name):
    """The analytic Jacobian (compiled) against the base class's central differences of the
    output, also for eq. (30) as printed (the diagnostic), whose τ rows swap Ĵ_θ and J_θ."""
    pl, arm, traj, g = setup
    rng = np.random.default_rng(5)
    if name.endswith("_as_printed"):
        name = name[: -len("_as_printed")]
        cls = C.FixedParameterController if name == "fixed" else C.AdaptiveController
        c = cls(arm, traj, g, eq30="as_printed")
    else:
        c = C.make_controller(name, arm, traj, g)
    for _ in range(2):
        y = _measurement(arm, rng)
        # every â_m of the order of its design scale: the base class steps by 1e-7·max(1, |z_m|),
        # so an entry at 0 (c_y, J_xy, … of the paper's payload) would be differenced with roundoff
        # ~ 1e-16·|τ|/1e-7 ≈ 1e-3 of the sensitivity
        z = G._estimate_scale(pl.params) * rng.uniform(0.5, 1.5, 10) if name == "adaptive" else np.zeros(0)
        A = c.jacobian(4.1, y, z)
        B = central_jacobian(c, 4.1, y, z)
        for a_, b_ in zip(A, B):
            assert a_.shape == b_.shape
            if b_.size:
                np.testing.assert_allclose(a_, b_, rtol=1e-5, atol=1e-6 * max(1.0, np.abs(b_).max()))


@pytest.mark.parametrize("name", ["fixed", "adaptive"])
def test_numpy_jacobian_returns_the_time_derivative(setup, name):
    """The numpy Jacobian's 5th and 6th items, (∂τ/∂t, ∂ż/∂t) (so the integrator does not take
    that difference itself), against central differences of the output in t; its four pieces equal
    the compiled Jacobian's also when the output before it was at the same point (reused terms)."""
    pl, arm, traj, g = setup
    c = C.make_controller(name, arm, traj, g)
    rng = np.random.default_rng(11)
    for t in (2.0, 4.1, 11.0):
        y = _measurement(arm, rng)
        z = G._estimate_scale(pl.params) * rng.uniform(0.5, 1.5, 10) if name == "adaptive" else np.zeros(0)
        c._output_numpy(t, y, z)  # (the integrator's order: the step's first stage, then its Jacobian)
        J = c._jacobian_numpy(t, y, z)
        assert len(J) == 6
        for a_, b_ in zip(J[:4], c.jacobian(t, y, z)):
            assert a_.shape == b_.shape
            if b_.size:
                np.testing.assert_allclose(a_, b_, rtol=1e-9, atol=1e-12 * np.abs(b_).max())
        h = 1e-4
        (tp, zp), (tm, zm) = c._output_numpy(t + h, y, z), c._output_numpy(t - h, y, z)
        for a_, b_ in zip(J[4:], ((tp - tm) / (2 * h), (zp - zm) / (2 * h))):
            assert a_.shape == b_.shape
            if b_.size:
                np.testing.assert_allclose(a_, b_, rtol=1e-5, atol=1e-6 * np.abs(b_).max())


def test_rigid_terms_exactly_at_the_euler_singularity_do_not_raise(setup, monkeypatch):
    """F(θ) and S⁻¹ at a rigid pose with cos ψ2 exactly 0 (R[0, 0] = R[1, 0] = 0): the numpy law
    evaluates (huge S⁻¹, as S⁻¹ of the angles gives) instead of raising ZeroDivisionError; the step
    loop explains the singularity."""
    import pinocchio as pin

    pl, arm, traj, g = setup
    c = C.make_controller("fixed", arm, traj, g)
    R = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])  # Ry(π/2)
    monkeypatch.setattr(c, "_rigid_placement", lambda theta: (pin.SE3(R, np.zeros(3)), np.eye(6)))
    F, Jb, R_F, Sinv = c._rigid(np.zeros(6))
    assert F[4] == pytest.approx(np.pi / 2)
    np.testing.assert_array_equal(R_F, R)
    assert np.all(np.isfinite(Sinv)) and np.abs(Sinv).max() > 1e15


def test_controller_never_needs_q_e(setup):
    """The controller works from a Measurement only; its inputs are the paper's θ, θ̇, ρ, ρ̇."""
    pl, arm, traj, g = setup
    c = C.make_controller("adaptive", arm, traj, g)
    y = Measurement(np.zeros(6), np.zeros(6), arm.rigid.F(np.zeros(6)), np.zeros(6))
    tau, zd = c.output(0.0, y, c.initial_state())
    np.testing.assert_allclose(tau, 0.0, atol=1e-9)  # on the path at rest with â = 0
    np.testing.assert_allclose(zd, 0.0, atol=1e-12)


def test_divergence_detection(setup):
    pl, arm, traj, g = setup
    c = C.make_controller("adaptive", arm, traj, g)
    th = np.zeros(6)
    rho = arm.rigid.F(th)
    y = Measurement(th, np.zeros(6), rho, np.zeros(6))
    assert c.diverged(0.0, y, np.zeros(10)) is None
    far = Measurement(th, np.zeros(6), rho + np.array([3.0, 0, 0, 0, 0, 0]), np.zeros(6))
    assert "position error" in c.diverged(0.0, far, np.zeros(10))
    z = np.zeros(10)
    z[0] = 1e3 * pl.mass
    assert "m_t" in c.diverged(0.0, y, z)
    z[0] = np.nan
    assert "NaN" in c.diverged(0.0, y, z)


def test_make_controller_errors(setup):
    _, arm, traj, g = setup
    with pytest.raises(InputError, match="controller"):
        C.make_controller("lqr", arm, traj, g)
    with pytest.raises(InputError, match="a_hat0"):
        C.AdaptiveController(arm, traj, g, a_hat0=np.zeros(3))
    with pytest.raises(InputError, match="P_t_of"):
        C.PDController(arm, traj, g, P_t_of="rho_x")


# ---------------------------------------------------------------- closed loop, signs
def test_fixed_law_mu1_rigid_arm_error_decays(setup):
    """μ = 1, fixed parameters, rigid SRMS with the payload, started 2 cm / 0.01 rad off the path:
    the tracking error decays (sanity of every sign in eq. 30)."""
    pl, arm, traj, _ = setup
    g1 = C.PaperGains.design(pl, traj, mu=1.0)
    c = C.FixedParameterController(arm, traj, g1)
    # start off the path: a joint offset, held still
    q0 = np.array([0.0, 0.02, -0.03, 0.02, 0.01, 0.01])
    r = flexpin.simulate(arm, c, 12.0, q0=q0, dt_out=0.05)
    assert r.ok, r.message
    rd = traj.sample(r.t)[0]
    e = np.linalg.norm(r.tip_pose - rd, axis=1)
    assert e[0] > 0.05
    assert e[-1] < 0.05 * e[0]
    # decays on the whole (mean over the last seconds well below the first)
    assert e[r.t > 9].max() < 0.1 * e[r.t < 1].max()


def test_eq30_as_printed_option(setup):
    """The literal typography of eq. (30) (diagnostic only): J_θᵀ W a − Ĵ_θᵀ K_d s_μ."""
    pl, arm, traj, g = setup
    rng = np.random.default_rng(8)
    y = _measurement(arm, rng)
    c = C.FixedParameterController(arm, traj, g, eq30="as_printed")
    tm = c.terms(2.0, y, np.zeros(0))
    kin = arm.rigid
    expect = kin.J_theta(y.theta).T @ (tm.W @ pl.params) - kin.body_jacobian(y.theta).T @ g.K_d @ tm.s_mu
    np.testing.assert_allclose(c.output(2.0, y, np.zeros(0))[0], expect, rtol=1e-10, atol=1e-8 * np.abs(expect).max())
    with pytest.raises(InputError, match="eq30"):
        C.FixedParameterController(arm, traj, g, eq30="other")
