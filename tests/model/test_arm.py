"""The truth model FlexibleArm (paper eq. 1, SPEC §4–§5): every check compares two independent
computations — identities of Lagrangian mechanics by finite differences, the rigid limit against
Pinocchio models built here, a hand-composed flexible forward kinematics, linear modal analysis."""

from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin
import pytest
import scipy.linalg as sl

import flexpin
from flexpin.errors import InputError
from flexpin.model.kinematics import rotation_321

from conftest import THETA_PAPER, payload_inertia_independent, random_state, rel_err, ur5_beam

N_STATES = 6


def wrap(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def fd_pose(arm, q, dq, h):
    """Central difference of ρ(q) along dq (Euler angles wrapped across ±π)."""
    d = arm.tip_pose(q + h * dq) - arm.tip_pose(q - h * dq)
    d[3:] = wrap(d[3:])
    return d / (2 * h)


def states(arm, rng, n=N_STATES, **kw):
    return [random_state(arm, rng, **kw) for _ in range(n)]


# ============================================================================ structure
def test_sizes_and_partitions(arm):
    """nq = 6 + 12; K = diag{0, K_ee}, D = diag{0, D_ee} = 0 (paper), Bᵀ = [1 0]."""
    assert (arm.n_joints, arm.n_modes, arm.nq) == (6, 12, 18)
    K = arm.stiffness
    assert not K[:6].any() and not K[:, :6].any()
    K_ee = sl.block_diag(*[lk.beam.modal_stiffness() for lk in arm.links])
    np.testing.assert_array_equal(K[6:, 6:], K_ee)
    assert not arm.damping.any()
    np.testing.assert_array_equal(arm.B, np.vstack([np.eye(6), np.zeros((12, 6))]))
    assert [lk.name for lk in arm.links] == ["link2", "link3"]
    assert len(arm.coordinate_names) == 18 and arm.coordinate_names[:6] == arm.joint_names


# ============================================================================ mass matrix
def test_mass_matrix_symmetric_positive_definite(arm, arm_light, rng):
    """M(q) = Mᵀ > 0 at random q, including large deflections (q_e up to ~10 cm)."""
    for a in (arm, arm_light):
        for q, _ in states(a, rng, elastic_energy=50.0):
            M = a.mass_matrix(q)
            np.testing.assert_allclose(M, M.T, rtol=0, atol=1e-13 * np.abs(M).max())
            ev = np.linalg.eigvalsh(0.5 * (M + M.T))
            assert ev.min() > 0, ev.min()
            np.linalg.cholesky(M)
            # the smallest eigenvalue is physical (a wrist link, ~0.1–1 kg m²), not round-off
            assert ev.min() > 1e-9 * ev.max()


def test_kinetic_energy_equals_pinocchio_body_sum(arm, rng):
    """½ vᵀ M v = Σ_bodies ½ νᵢᵀ Iᵢ νᵢ (Pinocchio's computeKineticEnergy, from body velocities, not
    from CRBA) of the fine model at q_fine = T q, v_fine = T v: round-off 1e-12 relative."""
    for q, v in states(arm, rng):
        T_kin, V_el = arm.energy(q, v)
        T_pin = pin.computeKineticEnergy(arm.model, arm.model.createData(), arm.T @ q, arm.T @ v)
        assert T_kin == pytest.approx(T_pin, rel=1e-12)
        assert T_kin == pytest.approx(0.5 * v @ arm.mass_matrix(q) @ v, rel=1e-14)
        assert V_el == pytest.approx(0.5 * q @ arm.stiffness @ q, rel=1e-14)


def test_payload_adds_J_hat_transpose_M_t_J_hat(arm, arm_nopay, rng):
    """A rigid payload clamped at F_{N+1} adds exactly Ĵᵀ M_t Ĵ to M(q), Ĵ = [Ĵ_θ Ĵ_e] the body
    Jacobian of the tip (paper eqs. 3, 5), column i = tip_twist(q, e_i): checks the attachment and
    M_t.  Round-off relative to the 1e7 kg m² payload terms: 1e-10."""
    Mt = flexpin.Payload.paper().M_t
    for q, _ in states(arm, rng):
        Jhat = np.column_stack([arm.tip_twist(q, e) for e in np.eye(arm.nq)])
        dM = arm.mass_matrix(q) - arm_nopay.mass_matrix(q)
        assert rel_err(dM, Jhat.T @ Mt @ Jhat) < 1e-10


# ============================================================================ Lagrangian identities
def Mdot_fd(arm, q, v, h=1e-6):
    """Ṁ = dM/dt along v by central differences (h |v| ~ 1e-7: truncation ~1e-14, round-off
    ~ε|M|/h ~ 1e-9 of |M|·|v|/L)."""
    return (arm.mass_matrix(q + h * v) - arm.mass_matrix(q - h * v)) / (2 * h)


def test_lagrange_identity_for_the_bias(arm, arm_light, rng):
    """h(q, v) = Ṁ v − ½ ∂(vᵀ M v)/∂q (Lagrange's equations for T = ½ vᵀ M(q) v), Ṁ and ∂/∂q by
    central differences (h = 1e-6 rad / m: truncation ~h²·|M'''| ~ 1e-12, round-off ~ε|M|/h ~ 1e-9
    relative).  Observed ~4e-9; bound 1e-7 of max|h|."""
    for a in (arm, arm_light):
        for q, v in states(a, rng):
            h = 1e-6
            grad = np.array(
                [(v @ a.mass_matrix(q + h * e) @ v - v @ a.mass_matrix(q - h * e) @ v) / (2 * h) for e in np.eye(a.nq)]
            )
            h_fd = Mdot_fd(a, q, v) @ v - 0.5 * grad
            b = a.bias(q, v)
            assert rel_err(b, h_fd) < 1e-7
            # h is quadratic in v: h(q, 2v) = 4 h(q, v)
            np.testing.assert_allclose(a.bias(q, 2 * v), 4 * b, rtol=0, atol=1e-12 * np.abs(b).max())


def test_power_identity(arm, arm_damped, rng):
    """d/dt(T + V) = vᵀ(Bτ − D v) with q̈ = forward_dynamics: ½ vᵀṀv + vᵀM q̈ + qᵀK v.
    Equivalent to the skew-symmetry of Ṁ − 2C.  Undamped and with 2 % modal damping, random τ.
    Normalised by Σ of the absolute sizes of the terms; FD of Ṁ as above: bound 1e-7."""
    for a in (arm, arm_damped):
        for q, v in states(a, rng):
            tau = rng.standard_normal(6) * 1e3
            acc = a.forward_dynamics(q, v, tau)
            M = a.mass_matrix(q)
            terms = np.array([0.5 * v @ Mdot_fd(a, q, v) @ v, v @ M @ acc, q @ a.stiffness @ v])
            power = v @ (a.B @ tau) - v @ a.damping @ v
            scale = np.abs(terms).sum() + abs(power)
            assert abs(terms.sum() - power) < 1e-7 * scale, (terms, power)
    assert arm_damped.damping.any()


def test_forward_and_inverse_dynamics_agree(arm_damped, rng):
    """inverse_dynamics(q, v, forward_dynamics(q, v, τ)) = B τ: round-off (cond(M) ~ 1e8) → 1e-6·|τ|."""
    a = arm_damped
    for q, v in states(a, rng):
        tau = rng.standard_normal(6) * 1e3
        f = a.inverse_dynamics(q, v, a.forward_dynamics(q, v, tau))
        np.testing.assert_allclose(f, a.B @ tau, rtol=0, atol=1e-6 * np.abs(tau).max())
        # and M q̈ + h + D v + K q = B τ written out
        acc = a.forward_dynamics(q, v, tau)
        lhs = a.mass_matrix(q) @ acc + a.bias(q, v) + a.damping @ v + a.stiffness @ q
        np.testing.assert_allclose(lhs, a.B @ tau, rtol=0, atol=1e-6 * np.abs(tau).max())


def test_coriolis_matrix_skew_symmetry(arm, rng):
    """The public coriolis_matrix: C v = h (round-off) and Ṁ − 2C skew (FD Ṁ: 1e-7 of |Ṁ|)."""
    for q, v in states(arm, rng, 3):
        C = arm.coriolis_matrix(q, v)
        b = arm.bias(q, v)
        np.testing.assert_allclose(C @ v, b, rtol=0, atol=1e-12 * np.abs(b).max())
        N = Mdot_fd(arm, q, v) - 2 * C
        assert np.abs(N + N.T).max() < 1e-7 * np.abs(Mdot_fd(arm, q, v)).max()


# ============================================================================ rigid limit
@pytest.fixture(scope="module")
def independent_rigid(srms_urdf):
    """The URDF + the paper payload, built here: Pinocchio parser, payload by the parallel-axis
    theorem (conftest), appended at the ee frame, gravity off."""
    m = pin.buildModelFromUrdf(str(srms_urdf))
    f = m.frames[m.getFrameId("ee")]
    m.appendBodyToJoint(f.parentJoint, payload_inertia_independent(flexpin.Payload.paper()), f.placement)
    m.gravity = pin.Motion.Zero()
    return m


def test_rigid_limit_matches_pinocchio_rigid_models(arm, independent_rigid, rng):
    """q_e ≡ 0, q̇_e = 0: M[:6, :6], h[:6] and ρ equal arm.rigid_model's and an independently built
    model's (CRBA, NLE, frame placement).  The quadrature reproduces the uniform beam's mass and
    first and second moments exactly, so only round-off separates them: 1e-10 relative."""
    dr, di = arm.rigid_model.createData(), independent_rigid.createData()
    for _ in range(N_STATES):
        th = rng.uniform(-1, 1, 6)
        thd = rng.standard_normal(6) * 0.1
        q = np.r_[th, np.zeros(12)]
        v = np.r_[thd, np.zeros(12)]
        M, b = arm.mass_matrix(q)[:6, :6], arm.bias(q, v)[:6]
        for model, data in ((arm.rigid_model, dr), (independent_rigid, di)):
            Mr = pin.crba(model, data, th)
            Mr = np.triu(Mr) + np.triu(Mr, 1).T
            assert rel_err(M, Mr) < 1e-10
            assert rel_err(b, pin.nonLinearEffects(model, data, th, thd)) < 1e-10
            pin.framesForwardKinematics(model, data, th)
            oMf = data.oMf[model.getFrameId("ee")]
            rho = arm.tip_pose(q)
            np.testing.assert_allclose(rho[:3], oMf.translation, rtol=0, atol=1e-10 * 16.2)
            np.testing.assert_allclose(rotation_321(rho[3:]), oMf.rotation, rtol=0, atol=1e-12)
        np.testing.assert_allclose(arm.tip_pose(q), arm.rigid.F(th), rtol=0, atol=1e-12)
        np.testing.assert_allclose(arm.tip_jacobians(q)[0], arm.rigid.J_theta(th), rtol=0, atol=1e-10)


def test_rigid_srms_is_the_urdf(rigid_srms, srms_urdf, rng):
    """srms(flexible=False): no elastic coordinates, dynamics = the bare URDF's (gravity off)."""
    assert rigid_srms.nq == 6 and rigid_srms.n_modes == 0
    m = pin.buildModelFromUrdf(str(srms_urdf))
    m.gravity = pin.Motion.Zero()
    d = m.createData()
    for _ in range(3):
        th, thd = rng.uniform(-1, 1, 6), rng.standard_normal(6)
        Mr = pin.crba(m, d, th)
        assert rel_err(rigid_srms.mass_matrix(th), np.triu(Mr) + np.triu(Mr, 1).T) < 1e-12
        assert rel_err(rigid_srms.bias(th, thd), pin.nonLinearEffects(m, d, th, thd)) < 1e-12


# ============================================================================ flexible kinematics
def _rot(axis, a):
    c, s = np.cos(a), np.sin(a)
    return {
        "x": np.array([[1, 0, 0], [0, c, -s], [0, s, c]]),
        "y": np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]),
        "z": np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]),
    }[axis]


def _H(R=np.eye(3), p=(0, 0, 0)):
    H = np.eye(4)
    H[:3, :3] = R
    H[:3, 3] = p
    return H


def flexible_fk_independent(q):
    """SRMS tip transform composed by hand: joint rotations (SPEC §2 axes), rigid offsets, and on
    each boom the tip frame displaced by u(L) = Φ(L) q_e and rotated by Rz(v'(L)) Ry(−w'(L)) Rx(φ(L))
    (the section rotation (φ, −w', v') about local x, y, z, applied in z-y-x order)."""
    th, qe = q[:6], q[6:]
    beams = flexpin.srms_beams()
    tips = {}
    for i, name in enumerate(["link2", "link3"]):
        b = beams[name]
        Phi, Th = b.shapes([b.length])
        u, r = Phi[0] @ qe[6 * i : 6 * i + 6], Th[0] @ qe[6 * i : 6 * i + 6]
        tips[name] = _H(_rot("z", r[2]) @ _rot("y", r[1]) @ _rot("x", r[0]), np.array([b.length, 0, 0]) + u)
    H = _H(_rot("y", th[0]))
    H = H @ _H(p=(0.9, 0, 0)) @ _H(_rot("z", th[1]))
    H = H @ tips["link2"] @ _H(_rot("z", th[2]))
    H = H @ tips["link3"] @ _H(_rot("z", th[3]))
    H = H @ _H(p=(0.473, 0, 0)) @ _H(_rot("y", th[4])) @ _H(_rot("x", th[5]))
    return H @ _H(p=(1.397, 0, 0))


def test_tip_pose_equals_hand_composed_flexible_kinematics(arm, rng):
    """ρ(θ, q_e) against the hand-composed chain for random θ and deflections up to ~10 cm:
    round-off only, 1e-12."""
    for q, _ in states(arm, rng, elastic_energy=50.0):
        H = flexible_fk_independent(q)
        rho = arm.tip_pose(q)
        np.testing.assert_allclose(rho[:3], H[:3, 3], rtol=0, atol=1e-12 * 16.2)
        np.testing.assert_allclose(rotation_321(rho[3:]), H[:3, :3], rtol=0, atol=1e-12)


def test_single_mode_tip_displacements(arm):
    """θ = 0 (straight arm along x): a stretch of link2 lengthens the arm by √2 a; its torsion
    rolls the ee by √2 a (ψ1); its first v-bending mode moves the ee along y by ψ(L)a + ℓ sin(ψ'(L)a)
    with ℓ = 8.93 m the rest of the arm, and yaws it by ψ3 = ψ'(L)a."""
    a = 1e-3
    b = flexpin.srms_beams()["link2"]
    ell = 7.06 + 0.473 + 1.397
    Phi, Th = b.shapes([b.length])
    names = arm.coordinate_names
    q = np.zeros(18)
    q[names.index("link2.stretch")] = a
    np.testing.assert_allclose(arm.tip_pose(q), [16.2 + np.sqrt(2) * a, 0, 0, 0, 0, 0], atol=1e-14)
    q = np.zeros(18)
    q[names.index("link2.torsion")] = a
    np.testing.assert_allclose(arm.tip_pose(q), [16.2, 0, 0, np.sqrt(2) * a, 0, 0], atol=1e-14)
    q = np.zeros(18)
    i = names.index("link2.bend_y1")
    q[i] = a
    psiL, slope = Phi[0][1, 0], Th[0][2, 0]
    assert abs(psiL) == pytest.approx(2.0)
    expect = [6.37 + 0.9 + ell * np.cos(slope * a), psiL * a + ell * np.sin(slope * a), 0, 0, 0, slope * a]
    np.testing.assert_allclose(arm.tip_pose(q), expect, atol=1e-13)


def test_tip_velocity_is_the_rate_of_tip_pose(arm, rng):
    """ρ̇ = d/dt ρ(q + t v) by central differences, h = 1e-6 s: truncation ~h²|ρ'''| ~ 1e-12,
    round-off ~ε|ρ|/h ~ 4e-9 against |ρ̇| ~ 0.1–1: bound 1e-6 relative.  tip_state agrees."""
    for q, v in states(arm, rng):
        rd = arm.tip_velocity(q, v)
        assert rel_err(rd, fd_pose(arm, q, v, 1e-6)) < 1e-6
        rho, rd2 = arm.tip_state(q, v)
        np.testing.assert_allclose(rho, arm.tip_pose(q), rtol=0, atol=1e-14)
        np.testing.assert_allclose(rd2, rd, rtol=0, atol=1e-13)


def _jacobian_fd(arm, q, h=1e-6):
    """∂ρ/∂q by central differences: truncation ~h² ~ 1e-12 (|ρ'''| ≲ 20), round-off ~ε·16/h ~ 4e-9."""
    return np.column_stack([fd_pose(arm, q, e, h) for e in np.eye(arm.nq)])


def test_tip_jacobians_against_central_differences(arm, rng):
    """J_θ = ∂ρ/∂θᵀ and J_e = ∂ρ/∂q_eᵀ at random flexible configurations; relative < 1e-6.
    Called in the natural order (first the Jacobians, then anything else), as a controller would."""
    for q, v in states(arm, rng):
        Jt, Je = arm.tip_jacobians(q)
        Jfd = _jacobian_fd(arm, q)
        assert rel_err(Jt, Jfd[:, :6]) < 1e-6
        assert rel_err(Je, Jfd[:, 6:]) < 1e-6
        # ρ̇ = J_θ θ̇ + J_e q̇_e
        J = np.hstack([Jt, Je])
        assert rel_err(J @ v, arm.tip_velocity(q, v)) < 1e-10
        # J_θ(θ, q_e) ≠ J_θ(θ, 0) when deflected, but close (paper: J_θ(θ, q_e) ≐ J_θ(θ, 0))
        assert 0 < rel_err(Jt, arm.rigid.J_theta(q[:6])) < 0.05


def test_tip_jacobians_do_not_depend_on_call_history(arm, rng):
    """Regression (fixed in 124364e): computeFrameJacobian leaves data.oMf stale, and tip_jacobians
    used to take P_t at the previous call's pose (max |ΔJ| = 24.5 at q = (0.4·1, 0) after
    tip_pose(−q)).  The same q must give the same Jacobians whatever was evaluated before."""
    q, _ = random_state(arm, rng)
    arm.tip_pose(q)
    J_ref = np.hstack(arm.tip_jacobians(q))
    arm.tip_pose(-q)  # leave other placements in arm.data
    np.testing.assert_allclose(np.hstack(arm.tip_jacobians(q)), J_ref, rtol=0, atol=1e-12 * np.abs(J_ref).max())


def test_link_centreline_ends(arm, rng):
    """The deformed centreline starts at the link's joint and ends at the next joint."""
    for q, _ in states(arm, rng, 2):
        p, R = arm.link_centreline(q, "link2", [0.0, 6.37])
        p3, R3 = arm.link_centreline(q, "link3", [0.0])
        np.testing.assert_allclose(p[1], p3[0], rtol=0, atol=1e-12)
        # link3's root section = link2's deformed tip section turned by the elbow joint (about z)
        c, s_ = np.cos(q[2]), np.sin(q[2])
        np.testing.assert_allclose(R[1] @ np.array([[c, -s_, 0], [s_, c, 0], [0, 0, 1]]), R3[0], rtol=0, atol=1e-13)
        assert R.shape == (2, 3, 3)


# ============================================================================ the large-payload property
def linear_modes(arm, theta=THETA_PAPER):
    """Undamped free vibration (τ = 0, joints unactuated) linearised at q̄ = (θ̄, 0): K x = ω² M x."""
    q = np.r_[theta, np.zeros(arm.n_modes)]
    w2, X = sl.eigh(arm.stiffness, arm.mass_matrix(q))
    return q, w2, X


def tip_to_link_motion(arm, q, x):
    """Scale-free 'does the tip move' measure of one mode shape x = (θ_α, q_eα):

        r = max over payload points |δp| / max over boom points |δp|

    with δp the first-order displacement of a point.  Payload points: the ee origin and the far
    end of the payload, 10 m along the ee x axis; their motion is the tip twist Ĵ x = P_t(J_θθ_α +
    J_e q_eα) (tip_twist(q, x): v + ω × r in the ee frame).  Boom points: 41 stations on each
    flexible boom (central differences of link_centreline along x with |ε x| ≤ 1e-6 m: linear to
    ~1e-12).  Eigenvector normalisation cancels; r = 0 is a perfectly clamped tip."""
    nu = arm.tip_twist(q, x)
    far = np.array([10.0, 0, 0])
    tip = max(np.linalg.norm(nu[:3]), np.linalg.norm(nu[:3] + np.cross(nu[3:], far)))
    eps = 1e-6 / np.abs(x).max()
    boom = 0.0
    for lk in arm.links:
        s = np.linspace(0.0, lk.beam.length, 41)
        pp = arm.link_centreline(q + eps * x, lk.name, s)[0]
        pm = arm.link_centreline(q - eps * x, lk.name, s)[0]
        boom = max(boom, np.linalg.norm((pp - pm) / (2 * eps), axis=1).max())
    return tip / boom


def clamped_tip_frequencies(arm, q):
    """Frequencies with the tip held fixed (θ = −J_θ⁻¹J_e q_e = −Ĵ_θ⁻¹Ĵ_e q_e; eq. 7 linearised):
    eigenvalues of (K_ee, B_eᵀ M B_e).  Ĵ from tip_twist columns."""
    Jhat = np.column_stack([arm.tip_twist(q, e) for e in np.eye(arm.nq)])
    nj = arm.n_joints
    Be = np.vstack([-np.linalg.solve(Jhat[:, :nj], Jhat[:, nj:]), np.eye(arm.n_modes)])
    return np.sqrt(sl.eigh(arm.stiffness[nj:, nj:], Be.T @ arm.mass_matrix(q) @ Be, eigvals_only=True))


@pytest.fixture(scope="module")
def payload_sweep():
    """r_α of every vibration mode for m_t = 150 t, 15 t (paper), 1.5 t, 15 kg (c_t, J_t scaled)."""
    out = {}
    for m in (150e3, 15e3, 1.5e3, 15.0):
        a = flexpin.srms(payload=flexpin.Payload.paper().scaled(m))
        q, w2, X = linear_modes(a)
        out[m] = (a, q, w2, X, np.array([tip_to_link_motion(a, q, X[:, k]) for k in range(6, a.nq)]))
    return out


def test_linear_modes_have_six_rigid_modes(payload_sweep):
    """τ = 0: six zero-frequency modes q = B η_r (pure joint motion), then 12 vibration modes."""
    a, q, w2, X, _ = payload_sweep[15e3]
    assert np.abs(w2[:6]).max() < 1e-9 * w2[6]
    assert np.abs(X[6:, :6]).max() < 1e-9 * np.abs(X[:6, :6]).max()
    assert w2[6] > (10.0) ** 2  # lowest vibration mode ~17 rad/s


def test_large_payload_clamps_the_tip(payload_sweep):
    """Paper §2: with the 15 t payload the vibration modes satisfy J_θθ_α + J_e q_eα ≈ 0.
    Observed r_α ≤ 0.025 (15 t) against 0.15 (1.5 t) and 0.58 (15 kg); r → 0 as m_t → ∞
    (≤ 0.003 at 150 t).  Bounds: 15 t < 0.05; 15 kg > 0.3 for the worst and > 0.1 for the median mode."""
    r = {m: v[4] for m, v in payload_sweep.items()}
    assert r[15e3].max() < 0.05, r[15e3]
    assert r[15.0].max() > 0.3 and np.median(r[15.0]) > 0.1, r[15.0]
    assert r[150e3].max() < r[15e3].max() / 5 < r[1.5e3].max() / 5 < r[15.0].max() / 5


def test_large_payload_frequencies_are_the_clamped_tip_ones(payload_sweep):
    """…equivalently, the free-joint frequencies approach those of the arm with its tip clamped
    (independent of M_t): within 2 % at 15 t (observed ≤ 1.8 %) and 0.3 % at 150 t, but ≥ 15 %
    off for the lowest mode with 15 kg (observed 21 %)."""
    errs = {}
    for m, (a, q, w2, _, _) in payload_sweep.items():
        w = np.sqrt(w2[6:])
        wc = clamped_tip_frequencies(a, q)
        errs[m] = np.abs(w / wc - 1)
        # Rayleigh interlacing for 6 constraints: ω_k(free, zeros included) ≤ ω_c,k ≤ ω_{k+6}(free)
        w_all = np.sqrt(np.maximum(w2, 0))
        assert np.all(wc <= w * (1 + 1e-9)) and np.all(wc >= w_all[: a.n_modes] * (1 - 1e-9))
    assert errs[15e3].max() < 0.02, errs[15e3]
    assert errs[150e3].max() < 0.003, errs[150e3]
    assert errs[15.0][0] > 0.15, errs[15.0]


# ============================================================================ a generic robot
def test_ur5_flexible_forearm_builds(ur5_flex, ur5_urdf):
    """UR5 (example-robot-data), forearm flexible: nq = 6 + 6, the beam frame along the forearm's
    z offset, cantilever frequencies of the aluminium tube from the closed forms."""
    a = ur5_flex
    assert (a.n_joints, a.n_modes, a.nq) == (6, 6, 12)
    assert a.links[0].name == "forearm_link"
    m = pin.buildModelFromUrdf(ur5_urdf)
    d = m.jointPlacements[m.getJointId("wrist_1_joint")].translation
    assert np.linalg.norm(d) == pytest.approx(0.39225, abs=1e-12)
    np.testing.assert_allclose(a.links[0].beam_placement.rotation @ [1, 0, 0], d / np.linalg.norm(d), atol=1e-15)
    b = ur5_beam()
    w = a.cantilever_frequencies()["forearm_link"]
    assert w[0] == pytest.approx(beta_sq(1) / b.length**2 * np.sqrt(b.EI_z / b.rho_A), rel=1e-12)
    np.testing.assert_allclose(a.cantilever_frequencies(assembled=True)["forearm_link"], np.sort(w), rtol=1e-6)


def beta_sq(k):
    return flexpin.beta_L(k) ** 2


def test_ur5_rigid_limit(ur5_flex, ur5_urdf, rng):
    """q_e ≡ 0: M, h and the tool0 pose are the bare URDF's (gravity off), 1e-10 relative."""
    m = pin.buildModelFromUrdf(ur5_urdf)
    m.gravity = pin.Motion.Zero()
    d = m.createData()
    fid = m.getFrameId("tool0")
    for _ in range(N_STATES):
        th, thd = rng.uniform(-2, 2, 6), rng.standard_normal(6)
        q, v = np.r_[th, np.zeros(6)], np.r_[thd, np.zeros(6)]
        Mr = pin.crba(m, d, th)
        assert rel_err(ur5_flex.mass_matrix(q)[:6, :6], np.triu(Mr) + np.triu(Mr, 1).T) < 1e-10
        assert rel_err(ur5_flex.bias(q, v)[:6], pin.nonLinearEffects(m, d, th, thd)) < 1e-10
        pin.framesForwardKinematics(m, d, th)
        rho = ur5_flex.tip_pose(q)
        np.testing.assert_allclose(rho[:3], d.oMf[fid].translation, rtol=0, atol=1e-12)
        np.testing.assert_allclose(rotation_321(rho[3:]), d.oMf[fid].rotation, rtol=0, atol=1e-12)


def test_ur5_lagrange_and_spd(ur5_flex, rng):
    """The generic build obeys the same identities: M SPD, h = Ṁv − ½∂(vᵀMv)/∂q (FD, 1e-7)."""
    a = ur5_flex
    for q, v in states(a, rng, 3, elastic_energy=0.1, rate=0.5):
        M = a.mass_matrix(q)
        assert np.linalg.eigvalsh(M).min() > 0
        h = 1e-6
        grad = np.array(
            [(v @ a.mass_matrix(q + h * e) @ v - v @ a.mass_matrix(q - h * e) @ v) / (2 * h) for e in np.eye(a.nq)]
        )
        assert rel_err(a.bias(q, v), Mdot_fd(a, q, v) @ v - 0.5 * grad) < 1e-7


# ============================================================================ bad input
@pytest.fixture(scope="module")
def beams():
    return flexpin.srms_beams()


def test_unknown_link_name(srms_urdf, beams):
    with pytest.raises(InputError, match=r"flexible.*'link9'"):
        flexpin.FlexibleArm.from_urdf(srms_urdf, flexible={"link9": beams["link2"]})
    with pytest.raises(InputError, match=r"flexible\['base_link'\]"):
        flexpin.FlexibleArm.from_urdf(srms_urdf, flexible={"base_link": beams["link2"]})


def test_non_positive_beam_property_through_srms():
    with pytest.raises(InputError, match=r"Beam\.EI_y"):
        flexpin.srms(EI_y=-1.0)
    with pytest.raises(InputError, match=r"Beam\.rho_A"):
        flexpin.srms(rho_A=0.0)


def test_beam_length_must_match_the_urdf_offset(srms_urdf, beams):
    bad = dataclasses.replace(beams["link2"], length=6.0)
    with pytest.raises(InputError, match=r"flexible\['link2'\]\.length.*6\.37"):
        flexpin.FlexibleArm.from_urdf(srms_urdf, flexible={"link2": bad})


def test_beam_heavier_than_the_urdf_link(srms_urdf, beams):
    bad = dataclasses.replace(beams["link3"], rho_A=20.0)  # 141 kg > 100.2 kg
    with pytest.raises(InputError, match=r"flexible\['link3'\]\.rho_A"):
        flexpin.FlexibleArm.from_urdf(srms_urdf, flexible={"link3": bad})


def test_bad_payload_and_builder_arguments(srms_urdf, beams):
    with pytest.raises(InputError, match=r"^payload\.inertia"):
        flexpin.srms(payload=flexpin.Payload(1e3, [0, 0, 0], np.diag([1.0, 1.0, -1.0])))
    with pytest.raises(InputError, match=r"^payload"):
        flexpin.FlexibleArm.from_urdf(srms_urdf, flexible=beams, payload=np.eye(6))
    with pytest.raises(InputError, match=r"^n_quadrature"):
        flexpin.srms(n_quadrature=1)
    with pytest.raises(InputError, match=r"^urdf"):
        flexpin.FlexibleArm.from_urdf("/nonexistent/robot.urdf")
    with pytest.raises(InputError, match=r"^ee_frame"):
        flexpin.FlexibleArm.from_urdf(srms_urdf, ee_frame="tool0")
    with pytest.raises(InputError, match=r"flexible\['link2'\]"):
        flexpin.FlexibleArm.from_urdf(srms_urdf, flexible={"link2": dict(length=6.37)})


@pytest.mark.parametrize(
    "method, args, field",
    [
        ("mass_matrix", ("q17",), "q"),
        ("bias", ("q", "v5"), "v"),
        ("bias", ("q17", "v"), "q"),
        ("forward_dynamics", ("q", "v", "tau5"), "tau"),
        ("forward_dynamics", ("q", "v19", "tau"), "v"),
        ("inverse_dynamics", ("q", "v", "a6"), "a"),
        ("energy", ("q", "v6"), "v"),
        ("tip_pose", ("q6",), "q"),
        ("tip_velocity", ("q", "v17"), "v"),
        ("tip_jacobians", ("qnan",), "q"),
    ],
)
def test_wrong_sized_state_raises(arm, method, args, field):
    """Wrong-sized or non-finite q / v / τ / a: InputError naming the argument."""
    vals = {
        "q": np.zeros(18),
        "v": np.zeros(18),
        "tau": np.zeros(6),
        "q17": np.zeros(17),
        "v5": np.zeros(5),
        "tau5": np.zeros(5),
        "v19": np.zeros(19),
        "a6": np.zeros(6),
        "v6": np.zeros(6),
        "q6": np.zeros(6),
        "v17": np.zeros(17),
        "qnan": np.r_[np.zeros(17), np.nan],
    }
    with pytest.raises(InputError, match=rf"^{field}\b"):
        getattr(arm, method)(*[vals[a] for a in args])


def test_unknown_flexible_link_in_queries(arm):
    with pytest.raises(InputError, match=r"^link.*'link1'"):
        arm.link_centreline(np.zeros(18), "link1", [0.0])
    with pytest.raises(InputError, match=r"^link"):
        arm.clamped_modal_mass("nope")
