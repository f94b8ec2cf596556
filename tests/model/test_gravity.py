"""Gravity (FlexibleArm(..., gravity=g)) and the energy balance with gravity and stiffening.

* rigid arm: the gravity torques are Pinocchio's rnea(q, 0, 0) of the URDF with that gravity;
* flexible cantilever: the static sag under its weight against beam theory, q L⁴/(8 EI) (through
  the modal truncation, whose series is computed here independently);
* free motion (τ = 0, no damping) conserves kinetic + strain (with the geometric-stiffening terms)
  + gravitational energy, and under torques the change of that energy is the work ∫τ θ̇ dt.
"""

from dataclasses import replace
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from scipy.integrate import solve_ivp

import flexpin
from flexpin.errors import InputError
from flexpin.model.beam import _bending, beta_L

SPIN_URDF = Path(flexpin.srms_urdf_path()).with_name("spin_beam.urdf")
L, RHO_A, EI = 10.0, 1.2, 1.4e4
G = 9.81


def spin_arm(gravity=None, **beam):
    base = flexpin.FlexibleArm.from_urdf(SPIN_URDF).links[0].beam
    return flexpin.FlexibleArm.from_urdf(SPIN_URDF, flexible={"beam": replace(base, **beam)}, gravity=gravity)


def test_gravity_default_zero_and_checked():
    assert not np.any(flexpin.srms().gravity)
    assert flexpin.srms().describe()["gravity"] == [0.0, 0.0, 0.0]
    for bad in ([0, 0], "down", [0, 0, np.nan]):
        with pytest.raises(InputError, match="^gravity: expected 3"):
            flexpin.FlexibleArm.from_urdf(SPIN_URDF, gravity=bad)


def test_rigid_arm_gravity_torques_are_pinocchios(srms_urdf, rng):
    """The rigid SRMS with g = (0, 0, −9.81): τ = rnea(q, 0, 0) of Pinocchio's model of the URDF
    (whose default gravity is that one), at random configurations; bias(q, 0) and gravity_forces
    are the same vector, and the gravitational energy's gradient."""
    arm = flexpin.FlexibleArm.from_urdf(srms_urdf, flexible=False, gravity=[0, 0, -G])
    model = pin.buildModelFromUrdf(str(srms_urdf))
    assert np.allclose(model.gravity.linear, [0, 0, -G])
    data = model.createData()
    for _ in range(5):
        q = rng.uniform(-2, 2, 6)
        ref = pin.rnea(model, data, q, np.zeros(6), np.zeros(6))
        assert np.abs(ref).max() > 1e3  # a real test: the SRMS's links weigh tons on the ground
        np.testing.assert_allclose(arm.inverse_dynamics(q, np.zeros(6), np.zeros(6)), ref, rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(arm.gravity_forces(q), ref, rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(arm.bias(q, np.zeros(6)), ref, rtol=1e-12, atol=1e-9)
        h = 1e-6
        fd = [(arm.gravity_energy(q + h * e) - arm.gravity_energy(q - h * e)) / (2 * h) for e in np.eye(6)]
        np.testing.assert_allclose(fd, ref, rtol=1e-6, atol=1e-6 * np.abs(ref).max())


def modal_sag(nb):
    """Tip deflection of the nb-mode assumed-modes cantilever under q = ρA g: Σ_k ψ_k(L) ∫ψ_k q dx
    / (EI β_k⁴ L) (the shapes are orthogonal, ∫ψ_k² = L)."""
    x, w = np.polynomial.legendre.leggauss(100)
    x, w = 0.5 * L * (x + 1), 0.5 * L * w
    tip = 0.0
    for k in range(1, nb + 1):
        tip += (
            _bending(np.array([L]), L, k, 0)[0]
            * (w @ _bending(x, L, k, 0))
            * RHO_A
            * G
            / (EI * (beta_L(k) / L) ** 4 * L)
        )
    return tip


@pytest.mark.parametrize("nb", [2, 6])
def test_cantilever_static_sag(nb):
    """The spin-up beam held horizontal, gravity along −z: the static elastic equilibrium
    K_ee q_e = −g_e(q) has the tip deflection of the nb-mode truncation, which is
    q L⁴/(8 EI) = 1.051 m within the truncation's remainder (−9.1e-4 with 2 modes, −6.1e-6 with 6)."""
    arm = spin_arm(gravity=[0, 0, -G], n_bending=nb, geometric_stiffening=False)
    q = np.zeros(arm.nq)
    q[1:] = -np.linalg.solve(arm.stiffness[1:, 1:], arm.gravity_forces(q)[1:])
    # an equilibrium of the full dynamics (the hub holds no torque: gravity is along its axis)
    assert np.abs(arm.inverse_dynamics(q, np.zeros(arm.nq), np.zeros(arm.nq))).max() < 1e-9
    Phi, _ = arm.links[0].beam.shapes([L])
    w_tip = float(Phi[0, 2] @ q[1:])
    ref = RHO_A * G * L**4 / (8 * EI)
    # (the model integrates the load over its 8 Gauss stations: exact for 2 modes, 1e-7 for mode 6)
    assert -w_tip == pytest.approx(modal_sag(nb), rel={2: 1e-10, 6: 1e-6}[nb])
    assert -w_tip == pytest.approx(ref, rel={2: 1e-3, 6: 1e-5}[nb])


def test_damped_run_settles_on_the_sag():
    """A damped run (ζ = 0.3, compiled chain dynamics with gravity) released from the undeformed
    beam settles on the static sag; the hub servo holds θ = 0."""
    arm = spin_arm(gravity=[0, 0, -G], damping_ratio=0.3, n_bending=2, geometric_stiffening=False)
    res = flexpin.simulate(arm, lambda t, q, v: np.array([-1e4 * q[0] - 1e3 * v[0]]), t_final=8.0, rtol=1e-8)
    assert res.status == "ok"
    Phi, _ = arm.links[0].beam.shapes([L])
    w_tip = res.q[:, 1:] @ Phi[0, 2]
    assert w_tip.min() < -1.2 * modal_sag(2)  # it swings through the equilibrium first (ζ = 0.3: 37 % overshoot)
    assert w_tip[-1] == pytest.approx(-modal_sag(2), rel=2e-3)


def energy_run(arm, q0, t_final, tau=None, rtol=1e-11):
    """DOP853 on forward_dynamics with the work W = ∫τθ̇ dt as an extra state; E(t) and W(t)."""
    n, nj = arm.nq, arm.n_joints

    def f(t, x):
        q, v = x[:n], x[n : 2 * n]
        u = np.zeros(nj) if tau is None else tau(t)
        return np.concatenate([v, arm.forward_dynamics(q, v, u), [u @ v[:nj]]])

    t_eval = np.linspace(0, t_final, 31)
    sol = solve_ivp(f, (0, t_final), np.r_[q0, np.zeros(n), 0.0], "DOP853", t_eval=t_eval, rtol=rtol, atol=rtol)
    assert sol.success
    E = np.array([sum(arm.energy(x[:n], x[n : 2 * n])) for x in sol.y.T])
    return sol, E, sol.y[2 * n]


def test_free_swing_conserves_energy_with_gravity_and_stiffening():
    """The beam swinging as a flexible pendulum (gravity −y in its plane of rotation), released
    horizontal from a bent shape, geometric stiffening on: kinetic + strain + gravitational energy
    constant to 1e-10 of the energy exchanged over 1.5 s (590 J of kinetic energy; observed 5e-14).  EA is lowered 100× (stretch
    mode 76 rad/s instead of 760: cheaper to resolve, and a stronger stretch–bending coupling)."""
    arm = spin_arm(gravity=[0, -G, 0], geometric_stiffening=True, n_bending=2, EA=2.8e5)
    q0 = np.zeros(arm.nq)
    q0[1], q0[3] = 0.05, 0.02  # bend in and out of the plane
    sol, E, _ = energy_run(arm, q0, 1.5)
    n = arm.nq
    T = np.array([arm.energy(x[:n], x[n : 2 * n])[0] for x in sol.y.T])
    assert T.max() > 500.0  # it really falls
    assert np.abs(sol.y[1:n]).max() > 0.05  # and flexes
    assert np.abs(E - E[0]).max() < 1e-10 * T.max()


def test_work_equals_energy_change_with_gravity_and_stiffening():
    """A smooth hub torque (ramped in, 0–200 N m) for 1.5 s: E(t) − E(0) = ∫τθ̇ dt to 1e-10 of
    max |W| = 78 J (observed 6e-14; EA lowered as above)."""
    arm = spin_arm(gravity=[0, -G, 0], geometric_stiffening=True, n_bending=2, EA=2.8e5)

    def tau(t):
        return np.array([200.0 * np.sin(3.0 * t) * min(t, 0.5) / 0.5])

    sol, E, W = energy_run(arm, np.zeros(arm.nq), 1.5, tau)
    assert np.abs(W).max() > 50.0
    assert np.abs(E - E[0] - W).max() < 1e-10 * np.abs(W).max()


@pytest.mark.slow
def test_srms_free_motion_conserves_energy_with_stiffening(rng):
    """The SRMS (15 t payload, stiffening on both booms), free from a strained state: T + V with
    V = ½qᵀKq + V_geo constant to 1e-8 of E₀ = 195 J (V_geo = 21 J) over 0.1 s (observed 8e-10; its
    stretch modes are at 2 800 rad/s, DOP853 at rtol 1e-11: ~10 s)."""
    arm = flexpin.srms(payload=flexpin.Payload.paper(), geometric_stiffening=True)
    q0 = np.r_[rng.uniform(-1, 1, 6), np.zeros(arm.n_modes)]
    for lk in arm.links:  # bend both booms by ~5 cm at the tip, stretch nothing
        q0[lk.coord_slice.start] = 0.025
        q0[lk.coord_slice.start + 2] = -0.02
    sol, E, _ = energy_run(arm, q0, 0.1, rtol=1e-11)
    V_geo = arm.elastic_energy(q0) - 0.5 * q0 @ arm.stiffness @ q0
    assert V_geo != 0.0
    assert np.abs(E - E[0]).max() < 1e-8 * E[0]
