"""Assumed modes of the booms (SPEC §4, Table 1): shapes, boundary conditions, orthogonality,
modal mass and stiffness, cantilever frequencies and their convergence in the assembled model."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import scipy.linalg as sl

import flexpin
from flexpin.errors import InputError
from flexpin.model.beam import Beam, beta_L, srms_beams

# Table 1 of the paper (rad/s): first bending, second bending, first stretch, first torsion
TABLE1 = {"link2": (37.18, 233.0, 2791.0, 1401.0), "link3": (34.53, 216.4, 2224.0, 1116.0)}
BEAMS = srms_beams()
GL_X, GL_W = np.polynomial.legendre.leggauss(60)


def gauss(L):
    """60-point Gauss–Legendre on [0, L]: exact to round-off for these entire functions
    (|β|L ≤ 4.7: the Taylor tail beyond degree 119 is < 1e-60)."""
    return 0.5 * L * (GL_X + 1), 0.5 * L * GL_W


def table1_order(b: Beam):
    """Frequencies of a Beam in Table 1 order (its modes are v1 v2 w1 w2 stretch torsion)."""
    w = b.cantilever_frequencies()
    return np.array([w[0], w[1], w[4], w[5]]), np.array([w[2], w[3]])


def bending_shape(b: Beam, plane: str, k: int):
    """(ψ(x), ψ'(x)) callables of bending mode k in plane 'v' (along y) or 'w' (along z)."""
    nb = b.n_bending
    if plane == "v":
        i = k - 1
        return (lambda x: b.shapes(x)[0][:, 1, i]), (lambda x: b.shapes(x)[1][:, 2, i])
    i = nb + k - 1
    return (lambda x: b.shapes(x)[0][:, 2, i]), (lambda x: -b.shapes(x)[1][:, 1, i])


# --------------------------------------------------------------------------- eigenvalues
def test_beta_L_roots():
    """Roots of cos βL cosh βL = −1: SPEC's 1.8751041, 4.6940911 (7 decimals), the residual of the
    characteristic equation at round-off (|f'| ~ cosh βL, so |f| < 1e-12·cosh), and the
    asymptote (k − ½)π: |βL − (k − ½)π| ≈ 1/cosh βL ≈ 2e^{−βL}, checked to 10 % for k = 4..6."""
    assert beta_L(1) == pytest.approx(1.8751041, abs=5e-8)
    assert beta_L(2) == pytest.approx(4.6940911, abs=5e-8)
    for k in range(1, 7):
        b = beta_L(k)
        assert abs(np.cos(b) * np.cosh(b) + 1) < 1e-12 * np.cosh(b)
    for k in (4, 5, 6):
        b = beta_L(k)
        assert abs(b - (k - 0.5) * np.pi) == pytest.approx(1 / np.cosh(b), rel=0.1)
    assert all(beta_L(k) < beta_L(k + 1) for k in range(1, 6))
    with pytest.raises(InputError):
        beta_L(0)


@pytest.mark.parametrize("link", ["link2", "link3"])
def test_cantilever_frequencies_equal_table1(link):
    """From the modal matrices (generalised eigenproblem of K_ee, M_ee): Table 1 within 0.1 %."""
    b = BEAMS[link]
    w = np.sqrt(sl.eigh(b.modal_stiffness(), b.modal_mass(), eigvals_only=True))
    expected = np.sort(np.r_[TABLE1[link][:2], TABLE1[link][:2], TABLE1[link][2:]])
    np.testing.assert_allclose(w, expected, rtol=1e-3)
    ours, plane_z = table1_order(b)
    np.testing.assert_allclose(ours, TABLE1[link], rtol=1e-3)
    np.testing.assert_allclose(plane_z, TABLE1[link][:2], rtol=1e-3)  # EI_y = EI_z
    np.testing.assert_allclose(
        b.cantilever_frequencies(), np.sqrt(np.diag(b.modal_stiffness()) / np.diag(b.modal_mass())), rtol=1e-15
    )


@pytest.mark.parametrize("link", ["link2", "link3"])
def test_frequencies_from_the_closed_forms(link):
    """ω = β²√(EI/ρA), (π/2L)√(EA/ρA), (π/2L)√(GJ/ρJ): SPEC's printed properties give Table 1's
    printed (4-digit) values to half a unit of the last digit (rel 2e-4)."""
    b = BEAMS[link]
    L = b.length
    wb = [beta_L(k) ** 2 / L**2 * np.sqrt(b.EI_z / b.rho_A) for k in (1, 2)]
    ws = np.pi / (2 * L) * np.sqrt(b.EA / b.rho_A)
    wt = np.pi / (2 * L) * np.sqrt(b.GJ / b.rho_J)
    np.testing.assert_allclose([*wb, ws, wt], TABLE1[link], rtol=2e-4)
    np.testing.assert_allclose(table1_order(b)[0], [*wb, ws, wt], rtol=1e-14)


# --------------------------------------------------------------------------- shapes
@pytest.mark.parametrize("link", ["link2", "link3"])
@pytest.mark.parametrize("plane", ["v", "w"])
@pytest.mark.parametrize("k", [1, 2])
def test_bending_boundary_conditions(link, plane, k):
    """Clamped at 0: ψ = ψ' = 0 (exact in the closed form: 1e-15); free at L: ψ''(L) = ψ'''(L) = 0,
    by central differences of the slope ψ' (the shapes' section rotation), h = 1e-4 L.
    Normalised by |ψ''(0)| = 2β² and 2β³: truncation ~(βh)² ≲ 4e-8, round-off ~ε/(βh)² ≲ 1e-8."""
    b = BEAMS[link]
    L, beta = b.length, beta_L(k) / b.length
    psi, dpsi = bending_shape(b, plane, k)
    assert abs(psi(0.0)[0]) < 1e-15 and abs(dpsi(0.0)[0]) < 1e-15
    h = 1e-4 * L
    d2_L = (dpsi(L + h) - dpsi(L - h))[0] / (2 * h)
    d3_L = (dpsi(L + h) - 2 * dpsi(L) + dpsi(L - h))[0] / h**2
    d2_0 = (dpsi(h) - dpsi(-h))[0] / (2 * h)
    assert d2_0 == pytest.approx(2 * beta**2, rel=1e-6)  # ψ''(0) = 2β² of the closed form
    assert abs(d2_L) / (2 * beta**2) < 1e-6
    assert abs(d3_L) / (2 * beta**3) < 1e-6
    assert abs(psi(L)[0]) == pytest.approx(2.0, rel=1e-12)  # the normalisation |ψ(L)| = 2


@pytest.mark.parametrize("link", ["link2", "link3"])
def test_slopes_are_derivatives_of_displacements(link):
    """Section rotation = spatial derivative of deflection: Θ_z = v', Θ_y = −w' (Euler–Bernoulli),
    against central differences of Φ, h = 1e-5 L: relative error < 1e-7."""
    b = BEAMS[link]
    L = b.length
    x = np.linspace(0.05, 0.95, 7) * L
    h = 1e-5 * L
    Phi, Th = b.shapes(x)
    dPhi = (b.shapes(x + h)[0] - b.shapes(x - h)[0]) / (2 * h)
    nb = b.n_bending
    scale = np.abs(Th).max()
    np.testing.assert_allclose(Th[:, 2, :nb], dPhi[:, 1, :nb], rtol=0, atol=1e-7 * scale)
    np.testing.assert_allclose(Th[:, 1, nb : 2 * nb], -dPhi[:, 2, nb : 2 * nb], rtol=0, atol=1e-7 * scale)
    # bending shapes are planar; stretch is axial only; torsion only twists
    assert not Phi[:, 0, : 2 * nb].any() and not Phi[:, 2, :nb].any() and not Phi[:, 1, nb : 2 * nb].any()
    assert not Phi[:, 1:, 2 * nb].any() and not Th[:, :, 2 * nb].any()
    assert not Phi[:, :, 2 * nb + 1].any() and not Th[:, 1:, 2 * nb + 1].any()


@pytest.mark.parametrize("link", ["link2", "link3"])
def test_stretch_and_torsion_boundary_conditions(link):
    """ψ = √2 sin(πx/2L): ψ(0) = 0, ψ'(L) = 0 (free end, no axial force / torque);
    FD h = 1e-4 L: truncation ~(πh/2L)² ~ 2.5e-9 of the slope scale √2 π/2L."""
    b = BEAMS[link]
    L = b.length
    nb = b.n_bending
    st = lambda x: b.shapes(x)[0][:, 0, 2 * nb]  # noqa: E731
    tw = lambda x: b.shapes(x)[1][:, 0, 2 * nb + 1]  # noqa: E731
    h = 1e-4 * L
    slope = np.sqrt(2) * np.pi / (2 * L)
    for f in (st, tw):
        assert abs(f(0.0)[0]) < 1e-15
        assert abs((f(L + h) - f(L - h))[0] / (2 * h)) < 1e-8 * slope
        assert f(L)[0] == pytest.approx(np.sqrt(2), rel=1e-15)


@pytest.mark.parametrize("link", ["link2", "link3"])
def test_orthonormality(link):
    """∫₀ᴸ ψ_i ψ_j dx = L δ_ij over all modes (displacements Φ for bending/stretch, twist Θ_x for
    torsion), by 60-point Gauss quadrature (exact to round-off): atol 1e-12 L."""
    b = BEAMS[link]
    L = b.length
    x, w = gauss(L)
    Phi, Th = b.shapes(x)
    G = np.einsum("k,kai,kaj->ij", w, Phi, Phi) + np.einsum("k,ki,kj->ij", w, Th[:, 0, :], Th[:, 0, :])
    np.testing.assert_allclose(G, L * np.eye(b.n_modes), rtol=0, atol=1e-12 * L)
    # the modal mass ∫ρA|u|² + ∫ρJ φ² equals Beam.modal_mass()
    Mq = b.rho_A * np.einsum("k,kai,kaj->ij", w, Phi, Phi) + b.rho_J * np.einsum(
        "k,ki,kj->ij", w, Th[:, 0, :], Th[:, 0, :]
    )
    np.testing.assert_allclose(Mq, b.modal_mass(), rtol=0, atol=1e-12 * b.modal_mass().max())


@pytest.mark.parametrize("link", ["link2", "link3"])
def test_modal_stiffness_is_the_strain_energy_integral(link):
    """K_ee = EI∫ψ_i''ψ_j'' (bending), EA∫ψ_i'ψ_j' (stretch), GJ∫φ_i'φ_j' (torsion) computed
    numerically: ψ'' by central differences of the section slope and ψ' of the stretch/twist
    shapes (h = 1e-5 L: truncation ~(βh)²/6 ~ 1e-11, round-off ~ε/(βh) ~ 5e-11) and 60-point
    Gauss quadrature.  Relative 1e-7 of the largest entry and of each diagonal entry."""
    b = BEAMS[link]
    L, nb = b.length, b.n_bending
    x, w = gauss(L)
    h = 1e-5 * L
    Thp, Thm = b.shapes(x + h)[1], b.shapes(x - h)[1]
    Php, Phm = b.shapes(x + h)[0], b.shapes(x - h)[0]
    curv_v = (Thp[:, 2, :] - Thm[:, 2, :]) / (2 * h)  # v'' from Θ_z = v'
    curv_w = -(Thp[:, 1, :] - Thm[:, 1, :]) / (2 * h)  # w'' from Θ_y = −w'
    strain = (Php[:, 0, :] - Phm[:, 0, :]) / (2 * h)  # u'
    twist = (Thp[:, 0, :] - Thm[:, 0, :]) / (2 * h)  # φ'
    K = (
        b.EI_z * np.einsum("k,ki,kj->ij", w, curv_v, curv_v)
        + b.EI_y * np.einsum("k,ki,kj->ij", w, curv_w, curv_w)
        + b.EA * np.einsum("k,ki,kj->ij", w, strain, strain)
        + b.GJ * np.einsum("k,ki,kj->ij", w, twist, twist)
    )
    K0 = b.modal_stiffness()
    np.testing.assert_allclose(K, K0, rtol=0, atol=1e-7 * np.abs(K0).max())
    np.testing.assert_allclose(np.diag(K), np.diag(K0), rtol=1e-7)
    # bending: EI β⁴ L exactly
    assert K0[0, 0] == pytest.approx(b.EI_z * beta_L(1) ** 4 / L**3, rel=1e-14)
    assert K0[nb + 1, nb + 1] == pytest.approx(b.EI_y * beta_L(2) ** 4 / L**3, rel=1e-14)


# --------------------------------------------------------------------------- the assembled model
def test_assembled_cantilever_frequencies_converge(arm):
    """The Gauss-station bodies assembled by Pinocchio (CRBA, clamped root) → M_ee(n); eig(K, M_ee)
    → Table-1 frequencies as n grows: error strictly decreasing over n = 4, 6, 8, 10 (spectral:
    observed ~1e-2, 3e-5, 2e-8, 7e-12), < 1e-6 at the default n = 8."""
    exact = arm.cantilever_frequencies()
    assembled = arm.cantilever_frequencies(assembled=True)
    assert arm.n_quadrature == 8
    for lk in arm.links:
        K = lk.beam.modal_stiffness()
        w0 = np.sort(exact[lk.name])
        errs = []
        for n in (4, 6, 8, 10):
            M = arm.clamped_modal_mass(lk.name, n_quadrature=n)
            np.testing.assert_allclose(M, M.T, rtol=0, atol=1e-13 * np.abs(M).max())
            w = np.sort(np.sqrt(sl.eigh(K, M, eigvals_only=True)))
            errs.append(np.abs(w / w0 - 1).max())
        assert all(a > b for a, b in zip(errs, errs[1:])), errs
        assert errs[2] < 1e-6, errs
        assert errs[3] < 1e-10, errs
        np.testing.assert_allclose(np.sort(assembled[lk.name]), w0, rtol=1e-6)
        np.testing.assert_allclose(
            np.sort(assembled[lk.name]), np.sort(TABLE1[lk.name] + TABLE1[lk.name][:2]), rtol=1e-3
        )


def test_assembled_modal_mass_equals_analytic(arm):
    """M_ee from Pinocchio's CRBA of the station bodies at n = 12 equals ∫ρA ψψ, ∫ρJ φφ to 1e-13."""
    for lk in arm.links:
        M = arm.clamped_modal_mass(lk.name, n_quadrature=12)
        M0 = lk.beam.modal_mass()
        np.testing.assert_allclose(M, M0, rtol=0, atol=1e-13 * M0.max())


# --------------------------------------------------------------------------- damping, options
def test_modal_damping_ratio():
    """D_ee = 2ζωm: the damped modal oscillator's eigenvalues have damping ratio ζ (exact)."""
    b = dataclasses.replace(BEAMS["link2"], damping_ratio=0.03)
    Kd, Md, Dd = np.diag(b.modal_stiffness()), np.diag(b.modal_mass()), np.diag(b.modal_damping())
    for k, m, d in zip(Kd, Md, Dd):
        lam = np.roots([m, d, k])
        zeta = -lam.real / np.abs(lam)
        np.testing.assert_allclose(zeta, 0.03, rtol=1e-12)
        np.testing.assert_allclose(np.abs(lam), np.sqrt(k / m), rtol=1e-12)
    assert not BEAMS["link2"].modal_damping().any()  # the paper: D_ee = 0


def test_mode_selection_options():
    b = Beam(
        length=2.0, rho_A=3.0, EI_y=10.0, EI_z=20.0, EA=1e3, rho_J=0.1, GJ=5.0, n_bending=3, stretch=False, torsion=True
    )
    assert b.n_modes == 7 and len(b.mode_labels()) == 7
    assert b.mode_labels()[-1] == "torsion" and "stretch" not in b.mode_labels()
    Phi, Th = b.shapes([0.3, 1.0])
    assert Phi.shape == Th.shape == (2, 3, 7)
    w = b.cantilever_frequencies()
    np.testing.assert_allclose(w[:3] / w[3:6], np.sqrt(20.0 / 10.0), rtol=1e-14)  # EI_z vs EI_y planes
    assert b.mass == 6.0
    x, wq = gauss(2.0)
    P = b.shapes(x)[0][:, 1, :3]  # three v-bending modes stay orthonormal
    np.testing.assert_allclose(np.einsum("k,ki,kj->ij", wq, P, P), 2.0 * np.eye(3), atol=1e-12)


@pytest.mark.parametrize("field", ["length", "rho_A", "EI_y", "EI_z", "EA", "rho_J", "GJ"])
@pytest.mark.parametrize("value", [0.0, -1.0, np.nan, np.inf])
def test_non_positive_beam_property_raises(field, value):
    """Every beam property must be finite and > 0: InputError naming Beam.<field>."""
    good = dict(length=1.0, rho_A=1.0, EI_y=1.0, EI_z=1.0, EA=1.0, rho_J=1.0, GJ=1.0)
    good[field] = value
    with pytest.raises(InputError, match=rf"Beam\.{field}\b"):
        Beam(**good)


@pytest.mark.parametrize(
    "kwargs, field",
    [
        (dict(n_bending=7), "n_bending"),
        (dict(n_bending=-1), "n_bending"),
        (dict(n_bending=1.5), "n_bending"),
        (dict(damping_ratio=-0.1), "damping_ratio"),
        (dict(damping_ratio=1.0), "damping_ratio"),
        (dict(n_bending=0, stretch=False, torsion=False), "no elastic modes"),
    ],
)
def test_bad_mode_selection_raises(kwargs, field):
    with pytest.raises(InputError, match=field):
        Beam(length=1.0, rho_A=1.0, EI_y=1.0, EI_z=1.0, **kwargs)


def test_srms_beams_are_spec_section_4():
    b2, b3 = BEAMS["link2"], BEAMS["link3"]
    assert (b2.length, b2.rho_A, b2.EI_y, b2.EA, b2.rho_J, b2.GJ) == (
        6.37,
        25.0782,
        4.61712e6,
        3.21259e9,
        7.20845e-2,
        2.32679e6,
    )
    assert (b3.length, b3.rho_A, b3.EI_z, b3.EA, b3.rho_J, b3.GJ) == (
        7.06,
        14.1950,
        3.40130e6,
        1.41832e9,
        6.80825e-2,
        1.71291e6,
    )
    assert b2.EI_y == b2.EI_z and b3.EI_y == b3.EI_z
    assert all(b.n_modes == 6 and b.damping_ratio == 0 for b in BEAMS.values())
    assert srms_beams(damping_ratio=0.01)["link3"].damping_ratio == 0.01
    assert flexpin.srms_beams is srms_beams


def test_srms_beams_overrides_any_field():
    """Regression: overriding a property given explicitly (EI_y, rho_A, …) raised TypeError
    ('multiple values for keyword argument'); now it overrides, and bad values are InputErrors."""
    b = srms_beams(EI_y=1.0e6, n_bending=1, torsion=False)
    assert b["link2"].EI_y == b["link3"].EI_y == 1.0e6
    assert b["link2"].EI_z == 4.61712e6 and b["link2"].n_modes == 3
    with pytest.raises(InputError, match=r"Beam\.EI_y"):
        srms_beams(EI_y=-1.0)
    with pytest.raises(InputError, match=r"srms_beams.*'stiffness'"):
        srms_beams(stiffness=3.0)
