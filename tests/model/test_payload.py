"""The payload (SPEC §3, paper eqs. 4–5): mass properties ↔ a, M_t, ν^⊗."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import flexpin
from flexpin.errors import InputError
from flexpin.model.kinematics import skew
from flexpin.model.payload import PARAM_NAMES, Payload, cross_op, mass_matrix_from_params

from conftest import payload_inertia_independent


def point_cloud(rng, n=40):
    """A rigid body made of point masses (positions in the ee frame)."""
    return rng.uniform(0.5, 2.0, n), rng.standard_normal((n, 3)) + [2.0, 0.3, -0.1]


def moments(m, r):
    """m_t, c_t = Σ m r, J_t = Σ m (|r|² 1 − r rᵀ) about the ee origin (eq. 5 definitions)."""
    c = (m[:, None] * r).sum(0)
    J = sum(mi * (ri @ ri * np.eye(3) - np.outer(ri, ri)) for mi, ri in zip(m, r))
    return m.sum(), c, J


def test_paper_payload_is_the_uniform_cylinder():
    """15 t, c_t = [75 000, 0, 0], J_t = diag{30, 515, 515}·10³ about the ee origin =
    a solid cylinder r = 2 m, ℓ = 10 m along x from the ee: COM 5 m, I_com = diag{½mr², m(3r²+ℓ²)/12 ×2}."""
    p = Payload.paper()
    np.testing.assert_array_equal(p.params, [15000, 75000, 0, 0, 30e3, 515e3, 515e3, 0, 0, 0])
    np.testing.assert_allclose(p.com, [5, 0, 0], rtol=0, atol=1e-15)
    m, r, ell = 15000.0, 2.0, 10.0
    np.testing.assert_allclose(
        p.inertia_about_com,
        np.diag([m * r * r / 2, m * (3 * r * r + ell**2) / 12, m * (3 * r * r + ell**2) / 12]),
        rtol=1e-14,
    )
    np.testing.assert_allclose(p.inertia_about_com, np.diag([30e3, 140e3, 140e3]), rtol=1e-14)
    assert (p.length, p.radius) == (10.0, 2.0)
    assert len(PARAM_NAMES) == 10


def test_M_t_is_eq5_and_pinocchio_spatial_inertia(rng):
    """M_t = [[m 1, −c^×], [c^×, J]] (eq. 5), and equals Pinocchio's spatial inertia matrix of the
    same body (Pinocchio's [linear; angular] ordering) built independently: round-off only."""
    m, r = point_cloud(rng)
    mt, c, J = moments(m, r)
    p = Payload(mt, c, J)
    Mt = p.M_t
    np.testing.assert_allclose(Mt[:3, :3], mt * np.eye(3), rtol=1e-15)
    np.testing.assert_allclose(Mt[:3, 3:], -skew(c), rtol=1e-15)
    np.testing.assert_allclose(Mt[3:, :3], skew(c), rtol=1e-15)
    np.testing.assert_allclose(Mt[3:, 3:], J, rtol=1e-14)
    np.testing.assert_allclose(Mt, payload_inertia_independent(p).matrix(), rtol=1e-12, atol=1e-10 * np.abs(Mt).max())
    np.testing.assert_allclose(Mt, p.pinocchio_inertia().matrix(), rtol=1e-12, atol=1e-10 * np.abs(Mt).max())
    np.testing.assert_allclose(mass_matrix_from_params(p.params), Mt, rtol=0, atol=0)


def test_kinetic_energy_of_point_masses(rng):
    """½ νᵀ M_t ν = Σ ½ m_i |v + ω × r_i|² for body twists ν = (v, ω): relative 1e-13."""
    m, r = point_cloud(rng)
    p = Payload(*moments(m, r))
    for _ in range(10):
        nu = rng.standard_normal(6)
        T_points = 0.5 * sum(mi * np.sum((nu[:3] + np.cross(nu[3:], ri)) ** 2) for mi, ri in zip(m, r))
        assert 0.5 * nu @ p.M_t @ nu == pytest.approx(T_points, rel=1e-13)


def test_cross_operator(rng):
    """ν^⊗ (eq. 4): νᵀν^⊗ = 0, and ν^⊗ f is Pinocchio's dual cross product ν ×* f of a twist with a
    wrench; so M_t ν̇ + ν^⊗ M_t ν is the Newton–Euler body wrench (= Inertia's I a + v ×* I v)."""
    p = Payload.paper()
    for _ in range(10):
        nu, f, a = rng.standard_normal(6), rng.standard_normal(6), rng.standard_normal(6)
        X = cross_op(nu)
        np.testing.assert_allclose(nu @ X, 0.0, atol=1e-14)
        np.testing.assert_allclose(X @ f, pin.Motion(nu).cross(pin.Force(f)).vector, rtol=0, atol=1e-14)
        Ipin = p.pinocchio_inertia()
        wrench = Ipin * pin.Motion(a) + pin.Motion(nu).cross(Ipin * pin.Motion(nu))
        np.testing.assert_allclose(
            p.M_t @ a + X @ p.M_t @ nu, wrench.vector, rtol=1e-12, atol=1e-12 * np.abs(wrench.vector).max()
        )


def test_params_round_trip_and_linearity(rng):
    """a ↔ Payload is a bijection on valid a; M_t(a) is linear in a (any a, even non-physical)."""
    m, r = point_cloud(rng)
    p = Payload(*moments(m, r))
    q = Payload.from_params(p.params)
    np.testing.assert_allclose(q.params, p.params, rtol=1e-15)
    a1, a2 = rng.standard_normal(10), rng.standard_normal(10)
    np.testing.assert_allclose(
        mass_matrix_from_params(2 * a1 - 3 * a2),
        2 * mass_matrix_from_params(a1) - 3 * mass_matrix_from_params(a2),
        atol=1e-14,
    )


def test_scaled_is_the_paper_sweep():
    """m_t = 1500 kg, c_t and J_t scaled linearly (paper §4): COM unchanged, a scaled by 0.1."""
    p = Payload.paper()
    s = p.scaled(1500.0)
    np.testing.assert_allclose(s.params, 0.1 * p.params, rtol=1e-15)
    np.testing.assert_allclose(s.com, p.com, rtol=1e-15)


@pytest.mark.parametrize(
    "kwargs, field",
    [
        (dict(mass=0.0), "payload.mass"),
        (dict(mass=-5.0), "payload.mass"),
        (dict(mass=np.nan), "payload.mass"),
        (dict(first_moment=[1.0, 2.0]), "payload.first_moment"),
        (dict(inertia=np.eye(2)), "payload.inertia"),
        (dict(inertia=np.diag([-1.0, 1.0, 1.0])), "payload.inertia"),  # not positive definite
        (
            dict(mass=15e3, first_moment=[75e3, 0, 0], inertia=np.diag([30e3, 51.5e3, 51.5e3])),
            "payload.inertia",
        ),  # J_t PD, but I_com = J_t − m(|r|²1 − rrᵀ) is not
        (dict(inertia=np.diag([1e3, 1e3, 5e3])), "payload.inertia"),  # triangle inequality
        (dict(inertia=np.array([[1.0, 0.5, 0], [0, 1.0, 0], [0, 0, 1.0]])), "payload.inertia"),  # asymmetric
    ],
)
def test_bad_payload_raises(kwargs, field):
    """Non-physical mass properties: InputError naming the field."""
    base = dict(mass=10.0, first_moment=np.zeros(3), inertia=np.eye(3))
    base.update(kwargs)
    with pytest.raises(InputError, match=rf"^{field}"):
        Payload(**base)


def test_from_params_wrong_size():
    with pytest.raises(InputError, match=r"^a\b"):
        Payload.from_params(np.ones(9))


def test_non_positive_definite_payload_rejected_by_arm_builder():
    """Bad payloads never reach the model: the arm builder only takes a validated Payload."""
    with pytest.raises(InputError, match="payload"):
        flexpin.srms(payload=dict(mass=1.0))
