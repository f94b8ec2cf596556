"""Rigid ρ-kinematics of the SRMS (SPEC §1–§2, paper eqs. 2–3).

Every quantity is compared with an independent computation: a hand-written product of
elementary transforms from the SPEC §2 table, central finite differences, or Pinocchio's own
frame velocity.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from scipy.spatial.transform import Rotation

import flexpin
from flexpin.errors import FlexpinError, InputError, SingularityError
from flexpin.model.kinematics import P_t, P_t_dot, P_t_inv, S, S_dot, euler_321, rotation_321

from conftest import rel_err

# SPEC §2, typed in from the table (not read from the URDF or its generator script).
AXES = [(0, 1, 0), (0, 0, 1), (0, 0, 1), (0, 0, 1), (0, 1, 0), (1, 0, 0)]
OFFSETS = [(0, 0, 0), (0.900, 0, 0), (6.370, 0, 0), (7.060, 0, 0), (0.473, 0, 0), (0, 0, 0)]
EE_OFFSET = (1.397, 0, 0)

N_RANDOM = 20


def fk_independent(theta):
    """World ← ee homogeneous transform as Π Trans(offset_n) Rot(axis_n, θ_n) · Trans(ee)."""
    H = np.eye(4)
    for axis, off, th in zip(AXES, OFFSETS, theta):
        step = np.eye(4)
        step[:3, 3] = off
        step[:3, :3] = Rotation.from_rotvec(th * np.asarray(axis, float)).as_matrix()
        H = H @ step
    tip = np.eye(4)
    tip[:3, 3] = EE_OFFSET
    return H @ tip


def elementary(axis, a):
    """Rx, Ry or Rz written out element by element."""
    c, s = np.cos(a), np.sin(a)
    return {
        "x": np.array([[1, 0, 0], [0, c, -s], [0, s, c]]),
        "y": np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]),
        "z": np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]),
    }[axis]


def wrap(a):
    """Angle differences into (−π, π] (FD across the ±π branch cut of ψ1, ψ3)."""
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def random_thetas(rng, n=N_RANDOM, scale=0.8):
    """Random joint angles; |ψ2| stays well away from π/2 for |θ| ≤ 0.8 on this arm (asserted)."""
    return rng.uniform(-scale, scale, (n, 6))


def fd_rho(kin, theta, direction, h):
    """Central difference of F along a joint-space direction (angles wrapped)."""
    d = kin.F(theta + h * direction) - kin.F(theta - h * direction)
    d[3:] = wrap(d[3:])
    return d / (2 * h)


# --------------------------------------------------------------------------- conventions
def test_rotation_321_is_Rz_Ry_Rx(rng):
    """R = Rz(ψ3) Ry(ψ2) Rx(ψ1) (SPEC §1); round-off only, so 1e-14."""
    for psi in rng.uniform(-1.5, 1.5, (N_RANDOM, 3)):
        R = elementary("z", psi[2]) @ elementary("y", psi[1]) @ elementary("x", psi[0])
        np.testing.assert_allclose(rotation_321(psi), R, rtol=0, atol=1e-14)
        # C_{N+1,0} = R^T = R1(ψ1) R2(ψ2) R3(ψ3) with R_i the principal (frame) rotations
        np.testing.assert_allclose(
            rotation_321(psi).T,
            elementary("x", psi[0]).T @ elementary("y", psi[1]).T @ elementary("z", psi[2]).T,
            rtol=0,
            atol=1e-14,
        )


def test_euler_321_inverts_rotation_321(rng):
    """euler_321 ∘ rotation_321 = id on ψ2 ∈ (−π/2, π/2), ψ1, ψ3 ∈ (−π, π); round-off ~1e-15·cond.

    Near |ψ2| → π/2 the inverse is ill-conditioned (∝ 1/cos ψ2), so keep |ψ2| ≤ 1.4 here.
    """
    for _ in range(200):
        psi = np.array([rng.uniform(-np.pi, np.pi), rng.uniform(-1.4, 1.4), rng.uniform(-np.pi, np.pi)])
        np.testing.assert_allclose(euler_321(rotation_321(psi)), psi, rtol=0, atol=1e-12)
    # random proper rotations (scipy) come back as the same matrix
    for R in Rotation.random(50, random_state=3).as_matrix():
        np.testing.assert_allclose(rotation_321(euler_321(R)), R, rtol=0, atol=1e-13)


# --------------------------------------------------------------------------- forward kinematics
def test_fk_equals_product_of_elementary_transforms(kin, rng):
    """Pinocchio FK (through the URDF) = SPEC §2 chain multiplied out by hand; round-off 1e-12 m."""
    for theta in random_thetas(rng):
        H = fk_independent(theta)
        M = kin.placement(theta)
        np.testing.assert_allclose(M.translation, H[:3, 3], rtol=0, atol=1e-12)
        np.testing.assert_allclose(M.rotation, H[:3, :3], rtol=0, atol=1e-13)
        rho = kin.F(theta)
        np.testing.assert_allclose(rho[:3], H[:3, 3], rtol=0, atol=1e-12)
        np.testing.assert_allclose(rotation_321(rho[3:]), H[:3, :3], rtol=0, atol=1e-13)
        assert abs(rho[4]) < 1.4, "random set strayed near the Euler singularity"


def test_fk_datum_is_straight_arm(kin):
    """θ = 0: arm straight along +x, 16.2 m long, ee frame parallel to F0 (SPEC §1–§2)."""
    np.testing.assert_allclose(kin.F(np.zeros(6)), [16.2, 0, 0, 0, 0, 0], rtol=0, atol=1e-14)


# --------------------------------------------------------------------------- Jacobians
def test_J_theta_against_central_differences(kin, rng):
    """J_θ = ∂F/∂θᵀ (Euler-rate rows).  h = 1e-6 rad: truncation ~h²|F'''|/6 ~ 1e-11 (|F'''| ≲ 20 m),
    round-off ~ε|F|/h ~ 4e-9 m, relative to |J| ~ 10 m: < 1e-9 ≪ the 1e-6 required."""
    h = 1e-6
    worst = 0.0
    for theta in random_thetas(rng):
        J = kin.J_theta(theta)
        Jfd = np.column_stack([fd_rho(kin, theta, e, h) for e in np.eye(6)])
        err = rel_err(J, Jfd)
        worst = max(worst, err)
        assert err < 1e-6, err
    assert worst < 1e-6


def test_body_jacobian_is_P_t_J_theta(kin, rng):
    """Ĵ_θ = P_t J_θ (paper eq. 3): an identity, round-off only."""
    for theta in random_thetas(rng, 5):
        rho = kin.F(theta)
        np.testing.assert_allclose(P_t(rho) @ kin.J_theta(theta), kin.body_jacobian(theta), rtol=0, atol=1e-11)


def test_P_t_maps_rho_dot_to_pinocchio_local_twist(kin, rng):
    """ν_t = P_t(ρ) ρ̇ with ρ̇ from central differences of F along θ̇ (not from J_θ), against
    Pinocchio's LOCAL frame velocity of the ee frame.  FD error as for J_θ: < 1e-9 relative."""
    model, data = kin.model, kin.model.createData()
    h = 1e-6
    for theta in random_thetas(rng):
        theta_dot = rng.standard_normal(6) * 0.05
        rho = kin.F(theta)
        rho_dot_fd = fd_rho(kin, theta, theta_dot, h)
        pin.forwardKinematics(model, data, theta, theta_dot)
        pin.updateFramePlacements(model, data)
        nu = pin.getFrameVelocity(model, data, kin.ee_id, pin.LOCAL).vector
        assert rel_err(P_t(rho) @ rho_dot_fd, nu) < 1e-6
        # and the inverse map used by J_θ / rho_derivatives
        assert rel_err(P_t_inv(rho) @ nu, rho_dot_fd) < 1e-6


def test_P_t_inv_is_inverse(rng):
    """Closed-form P_t⁻¹ · P_t = 1 (round-off, cond(S) ≤ 1/cos ψ2 ≈ 6 for |ψ2| ≤ 1.4)."""
    for _ in range(20):
        rho = np.concatenate(
            [rng.standard_normal(3), rng.uniform(-3, 3, 1), rng.uniform(-1.4, 1.4, 1), rng.uniform(-3, 3, 1)]
        )
        np.testing.assert_allclose(P_t_inv(rho) @ P_t(rho), np.eye(6), rtol=0, atol=1e-13)


def test_S_maps_euler_rates_to_body_angular_velocity(rng):
    """ω^× = Rᵀ Ṙ (body frame) with Ṙ by central differences of rotation_321 along ψ̇.
    h = 1e-6: truncation h²/6 ~ 2e-13, round-off ε/h ~ 2e-10: tolerance 1e-8 absolute on O(1) rates."""
    h = 1e-6
    for _ in range(N_RANDOM):
        psi = rng.uniform(-1.4, 1.4, 3)
        psi_dot = rng.standard_normal(3)
        R = rotation_321(psi)
        Rdot = (rotation_321(psi + h * psi_dot) - rotation_321(psi - h * psi_dot)) / (2 * h)
        W = R.T @ Rdot
        np.testing.assert_allclose(W, -W.T, rtol=0, atol=1e-8)  # skew: a proper angular velocity
        w_fd = np.array([W[2, 1], W[0, 2], W[1, 0]])
        np.testing.assert_allclose(S(psi) @ psi_dot, w_fd, rtol=0, atol=1e-8)


def test_S_dot_and_P_t_dot_against_central_differences(rng):
    """Ṡ and Ṗ_t along (ρ, ρ̇) = FD of S and P_t along ρ̇; h = 1e-6, relative error < 1e-6
    (truncation ~h² ~ 1e-12, round-off ~ε/h ~ 2e-10 on O(1) entries)."""
    h = 1e-6
    for _ in range(N_RANDOM):
        rho = np.concatenate([rng.standard_normal(3) * 5, rng.uniform(-1.4, 1.4, 3)])
        rho_dot = rng.standard_normal(6)
        Sd_fd = (S(rho[3:] + h * rho_dot[3:]) - S(rho[3:] - h * rho_dot[3:])) / (2 * h)
        assert rel_err(S_dot(rho[3:], rho_dot[3:]), Sd_fd) < 1e-6
        Pd_fd = (P_t(rho + h * rho_dot) - P_t(rho - h * rho_dot)) / (2 * h)
        assert rel_err(P_t_dot(rho, rho_dot), Pd_fd) < 1e-6


def test_rho_derivatives_against_central_differences(kin, rng):
    """ρ̈ = J_θ θ̈ + J̇_θ θ̇ from rho_derivatives, against a central difference in time of
    ρ̇(t) = J_θ(θ(t)) θ̇(t) along θ(t) = θ + θ̇ t + ½ θ̈ t².  h = 1e-5 s on O(1) rates:
    truncation ~h²|ρ⁽⁴⁾| ~ 1e-9, round-off ~ε|ρ̇|/h ~ 1e-10: < 1e-6 relative."""
    h = 1e-5
    for theta in random_thetas(rng):
        thd = rng.standard_normal(6) * 0.3
        thdd = rng.standard_normal(6) * 0.3
        rho, rho_dot, rho_ddot = kin.rho_derivatives(theta, thd, thdd)
        np.testing.assert_allclose(rho, kin.F(theta), rtol=0, atol=1e-14)
        np.testing.assert_allclose(rho_dot, kin.J_theta(theta) @ thd, rtol=0, atol=1e-12)

        def rd(t):
            return kin.J_theta(theta + thd * t + 0.5 * thdd * t * t) @ (thd + thdd * t)

        rho_ddot_fd = (rd(h) - rd(-h)) / (2 * h)
        assert rel_err(rho_ddot, rho_ddot_fd) < 1e-6


# --------------------------------------------------------------------------- errors
def test_euler_singularity_raises_singularity_error():
    """|ψ2| = π/2: a SingularityError (a FlexpinError) that names ψ2 and the singularity."""
    R = rotation_321(np.array([0.3, np.pi / 2, -0.2]))
    with pytest.raises(SingularityError, match="singularity"):
        euler_321(R)
    for fn in (P_t, P_t_inv, lambda r: P_t_dot(r, np.zeros(6))):
        with pytest.raises(SingularityError, match="psi2"):
            fn(np.array([1.0, 2.0, 3.0, 0.1, -np.pi / 2, 0.2]))
    assert issubclass(SingularityError, FlexpinError)


def test_singular_pose_of_the_arm_raises(kin):
    """θ5 = π/2 (wrist yaw about +y), others 0 ⇒ ee x axis along −z of F0: ψ2 = π/2, F must refuse."""
    with pytest.raises(SingularityError, match="singularity"):
        kin.F(np.array([0, 0, 0, 0, np.pi / 2, 0]))


@pytest.mark.parametrize(
    "call, field",
    [
        (lambda k: k.F(np.zeros(5)), "theta"),
        (lambda k: k.F(np.zeros((6, 1))), "theta"),
        (lambda k: k.J_theta([0.0] * 7), "theta"),
        (lambda k: k.F([0, 0, 0, 0, 0, np.nan]), "theta"),
        (lambda k: k.body_jacobian("abc"), "theta"),
        (lambda k: k.rho_derivatives(np.zeros(6), np.zeros(5), np.zeros(6)), "theta_dot"),
        (lambda k: k.rho_derivatives(np.zeros(6), np.zeros(6), np.zeros(3)), "theta_ddot"),
        (lambda k: P_t(np.zeros(5)), "rho"),
        (lambda k: P_t_dot(np.zeros(6), np.zeros(7)), "rho_dot"),
    ],
)
def test_wrong_sized_inputs_raise_input_error(kin, call, field):
    """Wrong shapes / non-finite / non-numeric inputs: InputError naming the argument."""
    with pytest.raises(InputError, match=rf"^{field}\b"):
        call(kin)


def test_unknown_ee_frame_raises(rigid_srms):
    with pytest.raises(InputError, match="ee_frame.*'nope'"):
        flexpin.RigidKinematics(rigid_srms.urdf_model, "nope")


def test_J_theta_does_not_depend_on_call_history(kin, rng):
    """Regression: computeFrameJacobian leaves data.oMf untouched, so J_θ once read a stale ee
    orientation from the previous kinematics call.  Same θ ⇒ the same J_θ bit for bit."""
    theta = rng.uniform(-0.8, 0.8, 6)
    kin.F(theta)
    J_ref = kin.J_theta(theta).copy()
    kin.F(-theta)  # leave other placements in kin.data
    np.testing.assert_array_equal(kin.J_theta(theta), J_ref)
    kin.rho_derivatives(theta + 0.3, np.ones(6), np.ones(6))
    np.testing.assert_array_equal(kin.J_theta(theta), J_ref)
