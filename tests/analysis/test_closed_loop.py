"""Closed-loop eigenvalues along the path, the quasi-static reference, the CLI and the report."""

from __future__ import annotations

import json

import numpy as np

import flexpin
from flexpin.analysis.closed_loop import closed_loop_eigenvalues, path_state
from flexpin.analysis.linearisation import closed_loop_rhs


def test_rest_eigenvalues_match_differenced_closed_loop(arm, paper_trajectory):
    """At t = T the reference is an equilibrium (rest at θ(T), no deflection): the eigenvalues equal
    those of a differenced Jacobian of the closed-loop right-hand side."""
    T = paper_trajectory.T
    c = closed_loop_eigenvalues(arm, "fixed", 0.99, [T])
    gains = flexpin.PaperGains.design(arm.payload, paper_trajectory, mu=0.99)
    ctrl = flexpin.make_controller("fixed", arm, paper_trajectory, gains)
    q, v, a = path_state(arm, paper_trajectory, T)
    np.testing.assert_array_equal(a, 0.0)
    x0 = np.concatenate([q, v])
    h = 1e-4
    cols = []
    for i in range(x0.size):
        e = np.zeros(x0.size)
        e[i] = h

        def f(x):
            return closed_loop_rhs(arm, ctrl, T, x)

        cols.append((8 * (f(x0 + e) - f(x0 - e)) - (f(x0 + 2 * e) - f(x0 - 2 * e))) / (12 * h))
    ev = np.linalg.eigvals(np.array(cols).T)
    np.testing.assert_allclose(c.max_real[0], ev.real.max(), rtol=1e-5)
    assert c.max_real[0] < 0


def test_quasi_static_reference_balances_the_booms(arm, paper_trajectory):
    """The elastic rows of eq. (1) vanish on the reference: M_eθ θ̈_d + h_e + K_ee q_e = 0, evaluated
    here with the mass matrix and bias (not the inverse dynamics the reference is solved with)."""
    q, v, a = path_state(arm, paper_trajectory, 5.0)
    nj = arm.n_joints
    acc = a.copy()
    acc[nj:] = 0.0
    v0 = v.copy()
    v0[nj:] = 0.0
    r = arm.mass_matrix(q) @ acc + arm.bias(q, v0) + arm.stiffness @ q
    np.testing.assert_allclose(r[nj:], 0.0, atol=1e-9 * np.abs(arm.stiffness @ q).max())
    assert np.abs(q[nj:]).max() > 1e-3  # a real deflection under the 15 t payload


def test_adaptive_structural_zeros(arm, paper_trajectory):
    """The â-directions W does not see are zero eigenvalues: their count is 10 − rank(Ĵ_θᵀ W)."""
    c = closed_loop_eigenvalues(arm, "adaptive", 0.99, [5.0])
    gains = flexpin.PaperGains.design(arm.payload, paper_trajectory)
    ctrl = flexpin.make_controller("adaptive", arm, paper_trajectory, gains)
    q, v, _ = path_state(arm, paper_trajectory, 5.0)
    rho, rho_dot = arm.tip_state(q, v)
    y = flexpin.Measurement(q[:6], v[:6], rho, rho_dot)
    dtau_dz = ctrl.jacobian(5.0, y, arm.payload.params)[1]
    assert c.n_zero[0] == 10 - np.linalg.matrix_rank(dtau_dz)


def test_cli_modes_json_and_bad_input(tmp_path, capsys):
    from flexpin.analysis import modes
    from flexpin.cli import main

    assert main(["modes", "--json", "--payload-mass", "1500", "--out", str(tmp_path)]) == 0
    out = json.loads(capsys.readouterr().out)
    arm = flexpin.srms(payload=flexpin.Payload.paper().scaled(1500.0))
    md = modes(arm, np.r_[np.full(6, 0.4), np.zeros(arm.n_modes)])
    np.testing.assert_allclose([m["rad_s"] for m in out["modes"]], md.frequencies, rtol=1e-9, atol=1e-9)
    assert (tmp_path / "modes.png").is_file()
    assert main(["passivity", "--mu", "1.5"]) == 2
    err = capsys.readouterr().err
    assert "--mu" in err and len(err.strip().splitlines()) == 1


def test_report_section_is_generated_from_the_numbers(tmp_path):
    from flexpin.analysis import modes
    from flexpin.experiment.passivity_report import passivity_and_modes_section

    md_text = passivity_and_modes_section(tmp_path, masses=(15000.0,), n_configs=2)
    arm = flexpin.srms(payload=flexpin.Payload.paper())
    md = modes(arm, np.r_[np.full(6, 0.4), np.zeros(arm.n_modes)])
    assert f"first elastic mode at {md.frequencies[6]:.4g} rad/s" in md_text
    assert f"{md.n_rigid} zero-frequency rigid modes" in md_text
    for f in ("analysis_modes.png", "analysis_passivity.png", "analysis_nu.png", "analysis_closed_loop.png"):
        assert (tmp_path / f).is_file()


def test_frequencies_against_mass_match_rebuilt_arms(arm):
    """M(q) is affine in the scaled payload's mass: the frequencies equal those of arms rebuilt with
    each payload, joints free and locked."""
    from flexpin.analysis import modes
    from flexpin.experiment.passivity_report import frequencies_against_mass

    q = np.r_[np.full(6, 0.4), np.zeros(arm.n_modes)]
    masses = [200.0, 15000.0, 30000.0]
    for joints, skip in (("free", 6), ("locked", 0)):
        W = frequencies_against_mass(arm, q, masses, joints, 5)
        for i, m in enumerate(masses):
            md = modes(flexpin.srms(payload=flexpin.Payload.paper().scaled(m)), q, joints)
            np.testing.assert_allclose(W[i], md.frequencies[skip : skip + 5], rtol=1e-6)  # rounding of M
