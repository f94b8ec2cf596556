"""The paper's prescribed motion (§4) and Table 2 (SPEC §6–§7)."""

from __future__ import annotations

from decimal import Decimal

import numpy as np
import pytest

import flexpin
from flexpin.errors import InputError
from flexpin.control.trajectory import TABLE2_PAPER, CycloidalTrajectory, table2

from conftest import rel_err

# Table 2 exactly as printed in the paper (strings keep the printed digits: "5.30" has three).
TABLE2_PRINTED = {
    "x": "16.2",
    "y": "9.18",
    "z": "5.30",
    "psi1": "0.83",
    "psi2": "0.51",
    "psi3": "1.39",
    "x_dot": "0.637",
    "y_dot": "0.959",
    "z_dot": "0.600",
    "psi1_dot": "9.39",
    "psi2_dot": "6.53",
    "psi3_dot": "0.14",
}
# SPEC §7: the values this geometry and Euler convention give (rad/s for the rates, which is
# how SPEC lists them; Table 2 prints ψ̇1, ψ̇2 in crad/s).
TABLE2_SPEC_EXPECTED = {
    "x": "16.200",
    "y": "9.185",
    "z": "5.300",
    "psi1": "0.829",
    "psi2": "0.511",
    "psi3": "1.391",
    "x_dot": "0.6366",
    "y_dot": "0.9593",
    "z_dot": "0.6003",
    "psi1_dot": "0.0939",
    "psi2_dot": "0.0653",
    "psi3_dot": "0.1419",
}


def half_unit(s: str) -> float:
    """Half a unit of the last printed digit of a decimal string ("5.30" → 0.005)."""
    return 0.5 * 10.0 ** Decimal(s).as_tuple().exponent


@pytest.fixture(scope="module")
def t2(paper_trajectory):
    return table2(paper_trajectory)


def test_table2_paper_constants_are_the_printed_ones():
    """flexpin's TABLE2_PAPER holds the same numbers as the paper (units too)."""
    assert set(TABLE2_PAPER) == set(TABLE2_PRINTED)
    for k, s in TABLE2_PRINTED.items():
        assert TABLE2_PAPER[k][0] == float(s), k
    assert TABLE2_PAPER["psi1_dot"][1] == TABLE2_PAPER["psi2_dot"][1] == "crad/s"
    assert TABLE2_PAPER["psi3_dot"][1] == "rad/s"


@pytest.mark.parametrize("key", list(TABLE2_PRINTED))
def test_table2_matches_paper(t2, key):
    """SPEC §7: within half a unit of the last printed digit or 0.2 %, whichever is larger."""
    s = TABLE2_PRINTED[key]
    paper = float(s)
    tol = max(half_unit(s), 2e-3 * paper)
    assert abs(t2[key] - paper) <= tol, (key, t2[key], paper, tol)


@pytest.mark.parametrize("key", list(TABLE2_SPEC_EXPECTED))
def test_table2_matches_spec_expected_digits(t2, key):
    """SPEC §7's expected values, to the digits it lists (half a unit of the last one)."""
    s = TABLE2_SPEC_EXPECTED[key]
    model = t2[key] / 100.0 if TABLE2_PAPER[key][1] == "crad/s" else t2[key]
    assert abs(model - float(s)) <= half_unit(s), (key, model, s)


def test_table2_maxima_are_converged_in_sampling(paper_trajectory, t2):
    """The maxima of smooth curves sampled every 5 ms are off by ~½|f''|Δt² ≲ 1e-6 relative;
    a 4× finer grid (which contains the coarse one) must agree to 1e-5 and never be smaller."""
    fine = table2(paper_trajectory, n_samples=16001)
    for k in t2:
        assert abs(fine[k] - t2[k]) <= 1e-5 * abs(fine[k]), k
        assert fine[k] >= t2[k] * (1 - 1e-15), k


def test_x_max_is_the_straight_arm(t2, kin):
    """|x|max = 16.2 m: the fully extended length, reached at t = 0 (θ = 0)."""
    assert t2["x"] == pytest.approx(16.2, abs=1e-12)
    assert kin.F(np.zeros(6))[0] == pytest.approx(16.2, abs=1e-12)


# --------------------------------------------------------------------------- the joint path
def test_joint_path_is_cycloidal(paper_trajectory):
    """θ_n(t) = 0.4 [t/T − sin(2πt/T)/(2π)], rest to rest; derivatives exact."""
    T = 20.0
    for t in np.linspace(0.0, T, 17):
        th, thd, thdd = paper_trajectory.joint(t)
        s = t / T - np.sin(2 * np.pi * t / T) / (2 * np.pi)
        np.testing.assert_allclose(th, 0.4 * s, rtol=0, atol=1e-15)
        np.testing.assert_allclose(thd, 0.4 * (1 - np.cos(2 * np.pi * t / T)) / T, rtol=0, atol=1e-15)
        np.testing.assert_allclose(thdd, 0.4 * 2 * np.pi / T**2 * np.sin(2 * np.pi * t / T), rtol=0, atol=1e-15)
    np.testing.assert_allclose(paper_trajectory.joint(T)[0], 0.4, rtol=0, atol=1e-15)


def test_joint_rates_against_central_differences(paper_trajectory):
    """θ̇, θ̈ = central differences of θ, θ̇; h = 1e-4 s on a 20 s period: truncation
    (2πh/T)²/6 ~ 1e-10 relative, round-off ε/h ~ 2e-12."""
    h = 1e-4
    for t in [0.7, 3.3, 9.0, 13.1, 19.2]:  # not T/2, where θ̈ = 0
        thp, thdp, _ = paper_trajectory.joint(t + h)
        thm, thdm, _ = paper_trajectory.joint(t - h)
        _, thd, thdd = paper_trajectory.joint(t)
        assert rel_err(thd, (thp - thm) / (2 * h)) < 1e-6
        assert rel_err(thdd, (thdp - thdm) / (2 * h)) < 1e-6


def test_rho_d_derivatives_against_central_differences(paper_trajectory):
    """ρ̇_d = d/dt ρ_d and ρ̈_d = d/dt ρ̇_d (analytic J θ̇ and J̇ θ̇ + J θ̈ vs central differences in
    time).  h = 1e-4 s: truncation ~(2πh/T)² ~ 1e-9, round-off ~ε|ρ|/(h|ρ̇|) ~ 1e-10 relative."""
    h = 1e-4
    for t in [0.5, 2.5, 6.0, 9.9, 14.2, 18.0, 19.7]:
        d, dp, dm = paper_trajectory(t), paper_trajectory(t + h), paper_trajectory(t - h)
        assert rel_err(d.rho_dot, (dp.rho - dm.rho) / (2 * h)) < 1e-6
        assert rel_err(d.rho_ddot, (dp.rho_dot - dm.rho_dot) / (2 * h)) < 1e-6


def test_rho_d_is_rigid_fk_of_the_joint_path(paper_trajectory, kin):
    """ρ_d = F(θ(t)) and ρ̇_d = J_θ(θ) θ̇ (identities, round-off)."""
    for t in [0.0, 4.0, 12.5, 20.0]:
        th, thd, _ = paper_trajectory.joint(t)
        d = paper_trajectory(t)
        np.testing.assert_allclose(d.rho, kin.F(th), rtol=0, atol=1e-13)
        np.testing.assert_allclose(d.rho_dot, kin.J_theta(th) @ thd, rtol=0, atol=1e-13)


def test_holds_at_rest_after_T(paper_trajectory, kin):
    """After T: ρ_d = F(θ(T)), ρ̇_d = ρ̈_d = 0 exactly; before 0: at θ(0) at rest."""
    rho_T = kin.F(np.full(6, 0.4))
    for t in [20.0, 20.5, 30.0]:
        d = paper_trajectory(t)
        np.testing.assert_allclose(d.rho, rho_T, rtol=0, atol=1e-14)
        assert not d.rho_dot.any() and not d.rho_ddot.any()
    d = paper_trajectory(-1.0)
    np.testing.assert_allclose(d.rho, kin.F(np.zeros(6)), rtol=0, atol=1e-14)
    assert not d.rho_dot.any() and not d.rho_ddot.any()
    # and continuous at the ends: cycloidal rates and accelerations vanish at t = 0 and T
    for t in (1e-9, 20.0 - 1e-9):
        d = paper_trajectory(t)
        assert np.abs(d.rho_dot).max() < 1e-8 and np.abs(d.rho_ddot).max() < 1e-8


def test_sample_matches_pointwise_calls(paper_trajectory):
    t = np.array([0.0, 3.0, 11.0, 25.0])
    R, Rd, Rdd = paper_trajectory.sample(t)
    assert R.shape == Rd.shape == Rdd.shape == (4, 6)
    for i, ti in enumerate(t):
        d = paper_trajectory(ti)
        np.testing.assert_array_equal(R[i], d.rho)
        np.testing.assert_array_equal(Rdd[i], d.rho_ddot)


def test_theta_start_offsets_the_path(kin):
    """A general start: θ(t) = θ0 + Δθ s(t)."""
    th0 = np.linspace(-0.2, 0.3, 6)
    tr = CycloidalTrajectory(kin, th0 + 0.1, T=5.0, theta_start=th0)
    np.testing.assert_allclose(tr.joint(2.5)[0], th0 + 0.1 * 0.5, rtol=0, atol=1e-15)


@pytest.mark.parametrize(
    "kwargs, field",
    [
        (dict(theta_final=np.zeros(5)), "theta_final"),
        (dict(theta_final=np.zeros(6), T=0.0), "trajectory.T"),
        (dict(theta_final=np.zeros(6), T=-3.0), "trajectory.T"),
        (dict(theta_final=np.zeros(6), theta_start=np.zeros(7)), "theta_start"),
    ],
)
def test_bad_trajectory_inputs(kin, kwargs, field):
    with pytest.raises(InputError, match=rf"^{field}"):
        CycloidalTrajectory(kin, **kwargs)


def test_public_api_names():
    assert flexpin.CycloidalTrajectory is CycloidalTrajectory and flexpin.table2 is table2
