"""flexpin.viz.strain: bending moments from the modal curvatures, checked against beam theory.

The reference is the static cantilever under a tip load P: M(x) = P (L − x).  The assumed-modes
(Rayleigh–Ritz) solution with the first n clamped-free modes is q = K⁻¹ Φ(L)ᵀ P, and its moment
EI Σ ψ_k''(x) q_k is the best approximation of P (L − x) in the strain-energy norm
∫ (M − M_exact)² / EI dx over the span of the ψ_k'' (the Ritz property).  So

* against the independent least-squares projection of P (L − x) on ψ_1'', ψ_2'' (computed here by
  quadrature, not by the modal matrices) it must agree to quadrature accuracy (1e-6 relative);
* against P (L − x) itself it is as good as two modes allow: the measured error of the projection
  is 6.8 % (RMS over the span, relative to the RMS of P (L − x)) and at most 7.5 % of P L (at
  x ≈ 0.8 L, and 4.4 % at the root) — the test bounds them by 7 % and 8 %, and checks that they
  shrink with more modes (6 modes: 1.4 % and 2.5 %).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import flexpin
from flexpin.model.beam import srms_beams
from flexpin.viz.strain import (
    PEAK_STATIONS,
    bending_moment,
    colormap,
    curvature_shapes,
    format_moment,
    legend_html,
    strain_field,
)

P = 1000.0  # N


def _static_tip_load(beam, direction):
    """q of the cantilever under a tip force P·direction (local y, z), from K q = Φ(L)ᵀ f."""
    Phi, _ = beam.shapes([beam.length])
    f = P * np.array([0.0, *direction])
    return np.linalg.solve(beam.modal_stiffness(), Phi[0].T @ f)


@pytest.fixture(scope="module")
def boom():
    return srms_beams()["link3"]


def test_curvature_shapes_are_second_derivatives_of_the_displacement_shapes(boom):
    """C(x) against a central second difference of Φ(x) (Beam.shapes), both planes."""
    x = np.linspace(0.3, boom.length - 0.3, 9)
    h = 1e-3
    d2 = (boom.shapes(x + h)[0] - 2 * boom.shapes(x)[0] + boom.shapes(x - h)[0]) / h**2
    C = curvature_shapes(boom, x)
    np.testing.assert_allclose(C[:, 0], d2[:, 1], rtol=1e-5, atol=1e-6 * np.abs(C).max())  # v'' from Φ_y
    np.testing.assert_allclose(C[:, 1], d2[:, 2], rtol=1e-5, atol=1e-6 * np.abs(C).max())  # w'' from Φ_z
    assert np.all(C[:, :, 2 * boom.n_bending :] == 0.0)  # stretch and torsion bend nothing


def test_static_cantilever_moment_is_the_ritz_projection_of_P_L_minus_x(boom):
    L = boom.length
    q = _static_tip_load(boom, (1.0, 0.0))
    x = np.linspace(0.0, L, 2001)
    Mz, My, M = bending_moment(boom, q, x)
    exact = P * (L - x)
    # the independent projection: least squares of P(L − x) on ψ1'', ψ2'' (trapezoidal quadrature)
    B = curvature_shapes(boom, x)[:, 0, : boom.n_bending] * boom.EI_z
    w = np.full_like(x, x[1] - x[0])
    w[[0, -1]] *= 0.5
    coef = np.linalg.solve(B.T @ (w[:, None] * B), B.T @ (w * exact))
    np.testing.assert_allclose(Mz, B @ coef, rtol=0, atol=1e-6 * P * L)
    np.testing.assert_allclose(My, 0.0, atol=1e-9 * P * L)
    np.testing.assert_allclose(M, np.abs(Mz), atol=1e-9 * P * L)
    err = Mz - exact
    rms = np.sqrt(np.sum(w * err**2) / np.sum(w * exact**2))
    assert rms < 0.07
    assert np.abs(err).max() < 0.08 * P * L
    assert abs(M[0] - P * L) < 0.05 * P * L  # the root moment, within 5 %
    assert M[-1] == pytest.approx(0.0, abs=1e-9 * P * L)  # free end: no moment


def test_more_modes_converge_to_beam_theory(boom):
    errs = []
    for nb in (1, 2, 4, 6):
        b = dataclasses.replace(boom, n_bending=nb)
        x = np.linspace(0.0, b.length, 801)
        Mz = bending_moment(b, _static_tip_load(b, (1.0, 0.0)), x)[0]
        errs.append(np.abs(Mz - P * (b.length - x)).max() / (P * b.length))
    assert errs == sorted(errs, reverse=True) and errs[-1] < 0.03


def test_both_planes_combine(boom):
    """A tip load at 30° between y and z: |M| = P (L − x) as for one plane, components in proportion."""
    L = boom.length
    c, s = np.cos(np.pi / 6), np.sin(np.pi / 6)
    x = np.linspace(0.0, L, 11)
    Mz, My, M = bending_moment(boom, _static_tip_load(boom, (c, s)), x)
    M1 = bending_moment(boom, _static_tip_load(boom, (1.0, 0.0)), x)[0]
    np.testing.assert_allclose(Mz, c * M1, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(My, s * M1, rtol=1e-12, atol=1e-9)  # EI_y = EI_z on the SRMS
    np.testing.assert_allclose(M, np.abs(M1), rtol=1e-12, atol=1e-9)


def test_strain_field_of_a_run_and_its_peak():
    """strain_field on the arm: segment midpoints and the peak agree with bending_moment on q[link.coord_slice]."""
    arm = flexpin.srms(payload=flexpin.Payload.paper())
    rng = np.random.default_rng(3)
    t = np.linspace(0.0, 2.0, 21)
    q = np.zeros((len(t), arm.nq))
    q[:, arm.n_joints :] = 1e-3 * rng.standard_normal((len(t), arm.nq - arm.n_joints))
    lk = arm.links[1]
    q[13, lk.coord_slice.start] = 0.05  # a large v_1 on link3 at t = 1.3 s
    ft = np.array([0.0, 0.65, 1.3])
    field = strain_field(arm, t, q, ft, n_segments=4)
    mid = (np.arange(4) + 0.5) * lk.beam.length / 4
    np.testing.assert_allclose(field.values[lk.name][2], bending_moment(lk.beam, q[13, lk.coord_slice], mid)[2])
    qi = 0.5 * (q[6] + q[7])  # 0.65 s: halfway between two samples
    np.testing.assert_allclose(field.values[lk.name][1], bending_moment(lk.beam, qi[lk.coord_slice], mid)[2])
    assert field.peak_link == lk.name and field.peak_t == pytest.approx(1.3)
    xs = np.linspace(0.0, lk.beam.length, PEAK_STATIONS)
    M = bending_moment(lk.beam, q[13, lk.coord_slice], xs)[2]
    assert field.peak == pytest.approx(M.max()) and field.peak_x == pytest.approx(xs[np.argmax(M)])
    assert field.vmax >= max(v.max() for v in field.values.values())
    assert "peak |M|" in field.label() and lk.name in field.label()


def test_colour_scale_and_legend():
    rgb = colormap([0.0, 0.5, 1.0, 2.0], 1.0)
    np.testing.assert_allclose(rgb[0], [0.267, 0.005, 0.329])
    np.testing.assert_allclose(rgb[2], [0.993, 0.906, 0.144])
    np.testing.assert_allclose(rgb[3], rgb[2])  # clipped at the top of the scale
    assert len({tuple(c) for c in colormap(np.linspace(0, 1, 50), 1.0)}) == 50
    assert format_moment(1.54e5) == "154 kN·m" and format_moment(1.38e6) == "1.38 MN·m"
    html = legend_html(1.54e5)
    assert "linear-gradient" in html and "154 kN·m" in html and "<script" not in html
