"""linearize(): analytic A, B, C against central differences of f and of the outputs."""

from __future__ import annotations

import numpy as np
import pytest

import flexpin
from flexpin.analysis import linearize
from flexpin.analysis.linearisation import closed_loop_rhs, outputs
from tests.conftest import random_state


def _fd(f, x, h):
    """Fourth-order central differences, column by column."""
    return np.array(
        [(8 * (f(x + e) - f(x - e)) - (f(x + 2 * e) - f(x - 2 * e))) / (12 * e[i]) for i, e in enumerate(np.diag(h))]
    ).T


def _steps(arm, nz=0):
    n, nj = arm.nq, arm.n_joints
    # steps of 1e-4 with the fourth-order stencil: smaller ones are dominated by the rounding of the
    # 10⁶–10⁷-scale stiffness rows (measured: 1e-6 steps give 5e-4 block errors, 1e-4 steps 4e-6)
    return np.concatenate([np.full(nj, 1e-4), np.full(n - nj, 1e-4), np.full(n, 1e-4), np.full(nz, 1e-3)])


def _blockwise(a, b, blocks):
    """max relative error of each (rows, cols) block, relative to the block's own scale."""
    errs = np.array([np.abs(a[r, c] - b[r, c]).max() / max(np.abs(b[r, c]).max(), 1e-300) for r, c in blocks])
    assert np.all(np.isfinite(errs)), errs
    return float(errs.max())


def test_open_loop_A_B_C_match_finite_differences(arm, rng):
    q, v = random_state(arm, rng, theta_scale=0.5)
    tau = rng.standard_normal(arm.n_joints) * 1e3
    ls = linearize(arm, q, v, tau, mu=0.9)
    n = arm.nq
    x0 = np.concatenate([q, v])
    h = _steps(arm)
    A_fd = _fd(lambda x: closed_loop_rhs(arm, None, 0.0, x, tau), x0, h)
    blocks = [(slice(n, 2 * n), slice(0, n)), (slice(n, 2 * n), slice(n, 2 * n))]
    assert _blockwise(ls.A, A_fd, blocks) < 3e-6  # measured 2.9e-7 (difference error)
    np.testing.assert_array_equal(ls.A[:n, n:], np.eye(n))
    B_fd = _fd(lambda u: closed_loop_rhs(arm, None, 0.0, x0, u), tau, np.full(arm.n_joints, 1.0))
    np.testing.assert_allclose(ls.B, B_fd, rtol=0, atol=1e-8 * np.abs(B_fd).max())
    C_fd = _fd(lambda x: outputs(arm, x[:n], x[n:], 0.9), x0, h)
    np.testing.assert_allclose(ls.C, C_fd, rtol=0, atol=1e-6 * np.abs(C_fd).max())
    assert len(ls.state_names) == 2 * n and len(ls.output_names) == ls.C.shape[0] == 18 + n


def test_closed_loop_adaptive_matches_finite_differences(arm, paper_trajectory, rng):
    gains = flexpin.PaperGains.design(arm.payload, paper_trajectory)
    ctrl = flexpin.make_controller("adaptive", arm, paper_trajectory, gains)
    q, v = random_state(arm, rng, theta_scale=0.5)
    z = arm.payload.params * (1.0 + 0.1 * rng.standard_normal(10))
    t = 7.0
    ls = linearize(arm, q, v, controller=ctrl, t=t, z=z)
    n = arm.nq
    x0 = np.concatenate([q, v, z])
    steps = _steps(arm, 10) * np.r_[np.ones(2 * n), np.maximum(1.0, np.abs(z))]
    A_fd = _fd(lambda x: closed_loop_rhs(arm, ctrl, t, x), x0, steps)
    rows = [slice(n, 2 * n), slice(2 * n, 2 * n + 10)]
    cols = [slice(0, n), slice(n, 2 * n), slice(2 * n, 2 * n + 10)]
    assert _blockwise(ls.A, A_fd, [(r, c) for r in rows for c in cols]) < 3e-6  # measured 2.1e-7
    assert ls.state_names[-10] == "z:m_t" and ls.closed_loop


def test_rest_state_eigenvalues_are_the_modes(arm):
    """At rest A = [[0, 1], [−M⁻¹K, 0]]: its eigenvalues ±jω are the free modes' frequencies."""
    from flexpin.analysis import modes

    q = np.r_[np.full(6, 0.4), np.zeros(arm.n_modes)]
    ev = linearize(arm, q).eigenvalues()
    w = np.sort(np.abs(ev.imag))[::2]
    md = modes(arm, q)
    np.testing.assert_allclose(w[md.n_rigid :], md.frequencies[md.n_rigid :], rtol=1e-7)


def test_ur5_flexible_forearm(ur5_flex, rng):
    """Any FlexibleArm: the UR5 with a flexible forearm, analytic A against differences."""
    arm = ur5_flex
    q, v = random_state(arm, rng, theta_scale=0.5)
    ls = linearize(arm, q, v)
    n = arm.nq
    A_fd = _fd(lambda x: closed_loop_rhs(arm, None, 0.0, x), np.concatenate([q, v]), _steps(arm))
    assert _blockwise(ls.A, A_fd, [(slice(n, 2 * n), slice(0, n)), (slice(n, 2 * n), slice(n, 2 * n))]) < 3e-7  # 2.4e-8


def test_to_control_statespace(arm):
    control = pytest.importorskip("control")
    ls = linearize(arm).select("rho_dot_mu")
    sys = ls.to_control()
    assert isinstance(sys, control.StateSpace)
    w = 30.0
    G = ls.C @ np.linalg.solve(1j * w * np.eye(ls.n_states) - ls.A, ls.B)
    np.testing.assert_allclose(sys(1j * w), G, rtol=1e-9, atol=1e-12 * np.abs(G).max())


def test_reference_acceleration_linearisation(arm, paper_trajectory, rng):
    """linearize(..., qdd=a): the Jacobian of φ(x) = M(q₀)⁻¹ [B τ_c(x) − ID(q, v, a)] at x₀ (ID the
    inverse dynamics M a + h + D v + K q at the fixed reference acceleration a), differenced here."""
    from flexpin.control.base import Measurement

    gains = flexpin.PaperGains.design(arm.payload, paper_trajectory)
    ctrl = flexpin.make_controller("fixed", arm, paper_trajectory, gains)
    q, v = random_state(arm, rng, theta_scale=0.5)
    a = rng.standard_normal(arm.nq) * 1e-2
    t = 4.0
    ls = linearize(arm, q, v, controller=ctrl, t=t, qdd=a)
    n, nj = arm.nq, arm.n_joints
    M0 = arm.mass_matrix(q)

    def phi(x):
        qq, vv = x[:n], x[n:]
        rho, rho_dot = arm.tip_state(qq, vv)
        tau, _ = ctrl.output(t, Measurement(qq[:nj].copy(), vv[:nj].copy(), rho, rho_dot), np.zeros(0))
        r = -arm.inverse_dynamics(qq, vv, a)
        r[:nj] += tau
        return np.linalg.solve(M0, r)

    J = _fd(phi, np.concatenate([q, v]), _steps(arm))
    assert (
        _blockwise(ls.A[n : 2 * n], J, [(slice(None), slice(0, n)), (slice(None), slice(n, 2 * n))]) < 1e-9
    )  # 2.6e-12


def test_to_control_without_python_control_names_the_extra(arm, monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "control", None)  # import control → ImportError
    with pytest.raises(flexpin.InputError, match=r"\.\[control\]"):
        linearize(arm).to_control()


def test_open_loop_A_with_stiffening_and_gravity(srms_urdf, rng):
    """The SRMS on the ground with geometric stiffening on both booms: the q-columns of A carry the
    stiffening tangent and gravity's RNEA derivatives (against central differences of f)."""
    from dataclasses import replace

    from flexpin.model.urdf_tags import read_beam_tags

    beams = {k: replace(b, geometric_stiffening=True) for k, b in read_beam_tags(srms_urdf).items()}
    arm = flexpin.FlexibleArm.from_urdf(
        srms_urdf, flexible=beams, payload=flexpin.Payload.paper(), gravity=[0, 0, -9.81]
    )
    q, v = random_state(arm, rng, theta_scale=0.5, elastic_energy=50.0)
    tau = rng.standard_normal(arm.n_joints) * 1e3
    n = arm.nq
    ls = linearize(arm, q, v, tau)
    x0 = np.concatenate([q, v])
    A_fd = _fd(lambda x: closed_loop_rhs(arm, None, 0.0, x, tau), x0, _steps(arm))
    blocks = [(slice(n, 2 * n), slice(0, n)), (slice(n, 2 * n), slice(n, 2 * n))]
    assert _blockwise(ls.A, A_fd, blocks) < 3e-6
    # a real difference from the linear plant's A
    assert np.abs(arm.tangent_stiffness(q) - arm.stiffness).max() > 1e-4 * np.abs(arm.stiffness).max()
