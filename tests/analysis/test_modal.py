"""modes(): beam theory (clamped-free, pinned-free with a tip mass) and the SRMS rigid modes."""
from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from scipy.optimize import brentq

import flexpin
from flexpin.analysis import modes
from flexpin.model.fine_model import beam_rigid_inertia

L, RHO_A, EI = 2.0, 3.0, 5.0e3


def _one_link_arm(beam: flexpin.Beam, payload=None, n_quadrature=16) -> flexpin.FlexibleArm:
    """One revolute joint (about z) carrying one uniform flexible link of the beam's length."""
    m = pin.Model()
    j = m.addJoint(0, pin.JointModelRZ(), pin.SE3.Identity(), "joint1")
    m.appendBodyToJoint(j, beam_rigid_inertia(beam, pin.SE3.Identity()), pin.SE3.Identity())
    m.addBodyFrame("link1", j, pin.SE3.Identity(), 0)
    m.addFrame(pin.Frame("ee", j, 0, pin.SE3(np.eye(3), np.array([beam.length, 0, 0])), pin.FrameType.OP_FRAME))
    return flexpin.FlexibleArm(m, "ee", {"link1": beam}, payload, n_quadrature)


def test_clamped_free_beam_euler_bernoulli():
    """Joint locked: a cantilever; ω_k = (β_k L)² √(EI / ρA L⁴), β_k L roots of cos cosh = −1."""
    beam = flexpin.Beam(length=L, rho_A=RHO_A, EI_y=EI, EI_z=EI, n_bending=4, stretch=False, torsion=False)
    md = modes(_one_link_arm(beam), joints="locked")
    roots = [brentq(lambda b: np.cos(b) * np.cosh(b) + 1.0, (k - 0.5) * np.pi - 0.6, (k - 0.5) * np.pi + 0.6)
             for k in range(1, 5)]
    w_eb = np.array(roots) ** 2 * np.sqrt(EI / (RHO_A * L ** 4))
    np.testing.assert_allclose(md.frequencies, np.repeat(w_eb, 2), rtol=1e-7)   # both planes
    assert md.n_rigid == 0


def _pinned_free_tip_mass(r: float, k: int) -> float:
    """k-th root λ = βL of the pinned-free beam with a tip point mass m = r ρA L:
    w = A sin βx + C sinh βx (w(0) = w''(0) = 0), w''(L) = 0 and EI w'''(L) = −m ω² w(L) give
    sin λ cosh λ − cos λ sinh λ + 2 r λ sin λ sinh λ = 0."""
    def f(lam):
        return (np.sin(lam) * np.cosh(lam) - np.cos(lam) * np.sinh(lam)
                + 2 * r * lam * np.sin(lam) * np.sinh(lam)) / np.cosh(lam)
    grid = np.linspace(0.5, 20.0, 4000)
    vals = f(grid)
    brackets = [(a, b) for a, b, fa, fb in zip(grid[:-1], grid[1:], vals[:-1], vals[1:]) if fa * fb < 0]
    return brentq(f, *brackets[k - 1])


def _clamped_free_tip_mass(r: float, k: int) -> float:
    """k-th root of 1 + cos λ cosh λ + r λ (cos λ sinh λ − sin λ cosh λ) = 0 (cantilever + tip mass)."""
    def f(lam):
        return (1 + np.cos(lam) * np.cosh(lam) + r * lam * (np.cos(lam) * np.sinh(lam) - np.sin(lam) * np.cosh(lam))) / np.cosh(lam)
    grid = np.linspace(0.3, 20.0, 4000)
    vals = f(grid)
    brackets = [(a, b) for a, b, fa, fb in zip(grid[:-1], grid[1:], vals[:-1], vals[1:]) if fa * fb < 0]
    return brentq(f, *brackets[k - 1])


def test_pinned_free_beam_with_tip_mass():
    """Joint free: one rigid mode, then the in-plane (bending about z, the joint axis) modes of a
    pinned-free beam with a tip mass; the out-of-plane ones stay clamped-free with the tip mass.
    The clamped-free shapes are not the exact shapes here (the tip mass adds shear at the tip), so
    the Ritz frequencies converge from above: with 6 shapes per plane the measured errors are
    3.7e-4 and 2.0e-3 (in plane), 4e-5 and 6e-4 (out of plane)."""
    r = 0.5
    beam = flexpin.Beam(length=L, rho_A=RHO_A, EI_y=EI, EI_z=EI, n_bending=6, stretch=False, torsion=False)
    m_tip = r * RHO_A * L
    # a point mass (tiny, positive-definite inertia about its centre)
    payload = flexpin.Payload(m_tip, np.zeros(3), np.eye(3) * 1e-9 * m_tip * L * L)
    md = modes(_one_link_arm(beam, payload), joints="free")
    assert md.n_rigid == 1 and md.frequencies[0] == 0.0
    scale = np.sqrt(EI / (RHO_A * L ** 4))
    # in-plane modes: bending about z = the bend_y coordinates (deflection along y)
    inplane = [i for i in range(1, len(md.frequencies)) if md.dominant(i).split(".")[1].startswith("bend_y")]
    out = [i for i in range(1, len(md.frequencies)) if md.dominant(i).split(".")[1].startswith("bend_z")]
    w_in = md.frequencies[inplane[:2]]
    w_out = md.frequencies[out[:2]]
    exact_in = np.array([_pinned_free_tip_mass(r, k) ** 2 * scale for k in (1, 2)])
    exact_out = np.array([_clamped_free_tip_mass(r, k) ** 2 * scale for k in (1, 2)])
    assert np.all(w_in >= exact_in * (1 - 1e-9)) and np.all(w_out >= exact_out * (1 - 1e-9))  # Ritz: from above
    for w, exact, tols in ((w_in, exact_in, (5e-4, 2.5e-3)), (w_out, exact_out, (1e-4, 1e-3))):
        for k in range(2):
            np.testing.assert_allclose(w[k], exact[k], rtol=tols[k])


def test_srms_six_rigid_modes_and_state_space(arm):
    """The SRMS with 15 t, joints free: six zero-frequency rigid modes q = B η_r (paper §2)."""
    q = np.r_[np.full(6, 0.4), np.zeros(arm.n_modes)]
    md = modes(arm, q)
    assert md.n_rigid == 6
    np.testing.assert_array_equal(md.frequencies[:6], 0.0)
    assert md.frequencies[6] > 1.0
    # the rigid modes have no elastic part, and the shapes are mass-normalised
    np.testing.assert_allclose(md.shapes[6:, :6], 0.0, atol=1e-9)
    M = arm.mass_matrix(q)
    np.testing.assert_allclose(md.shapes.T @ M @ md.shapes, np.eye(arm.nq), atol=1e-9)
    K = arm.stiffness
    np.testing.assert_allclose(K @ md.shapes, M @ md.shapes * md.frequencies ** 2, rtol=0,
                               atol=1e-8 * np.abs(K).max())


def test_cantilever_damping_ratio():
    beam = flexpin.Beam(length=L, rho_A=RHO_A, EI_y=EI, EI_z=EI, n_bending=2, stretch=False, torsion=False,
                        damping_ratio=0.03)
    md = modes(_one_link_arm(beam), joints="locked")
    np.testing.assert_allclose(md.damping_ratios, 0.03, rtol=1e-6)


def test_ur5_locked_frequencies_match_cantilever(ur5_flex):
    """UR5 forearm, joints locked, no payload: the outboard wrist links load the beam's tip, so
    every frequency lies below the bare cantilever's (ur5_beam docstring: 3 169 rad/s first)."""
    md = modes(ur5_flex, joints="locked")
    bare = ur5_flex.cantilever_frequencies()["forearm_link"]
    assert md.n_rigid == 0
    assert np.all(md.frequencies < np.sort(bare) * (1 + 1e-9))


def test_bad_joints_argument(arm):
    with pytest.raises(flexpin.InputError, match="joints"):
        modes(arm, joints="clamped")
