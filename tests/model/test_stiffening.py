"""Geometric stiffening (flexpin.model.stiffening) against beam theory.

* the tensors, force and tangent against quadrature and finite differences of the energy;
* a rotating cantilever (Kane, Ryan & Banerjee's beam clamped to a spinning hub): steady-spin
  stretch and root tension against ρAΩ²L³/3EA and ρAΩ²L²/2, and the first bending frequencies
  against Southwell's ω² = ω₀² + K₁Ω² (K₁ = 1.193 out of plane, K₁ − 1 in plane) and a
  Rayleigh–Ritz solution of the continuum with the exact axial force;
* a static axial pre-load (gravity along the beam: tension hanging, compression standing)
  shifting the first frequency as the same continuum solution says;
* the paper's plant unchanged (stiffening off by default, K the tangent stiffness).
"""

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

import flexpin
from flexpin.errors import InputError
from flexpin.model import stiffening as S
from flexpin.model.beam import Beam, _bending, beta_L

from conftest import rel_err

SPIN_URDF = Path(flexpin.srms_urdf_path()).with_name("spin_beam.urdf")
L, RHO_A, EI, EA = 10.0, 1.2, 1.4e4, 2.8e7
#: Southwell's first coefficient of a uniform cantilever clamped on the axis (e.g. Wright et al.,
#: J. Appl. Mech. 1982: 1.1933)
K1_SOUTHWELL = 1.1933


def spin_arm(**beam):
    """The spin-up beam of the packaged URDF, with Beam overrides."""
    base = flexpin.FlexibleArm.from_urdf(SPIN_URDF).links[0].beam
    return flexpin.FlexibleArm.from_urdf(SPIN_URDF, flexible={"beam": replace(base, **beam)})


def gauss(n=200):
    x, w = np.polynomial.legendre.leggauss(n)
    return 0.5 * L * (x + 1.0), 0.5 * L * w


def continuum_first_frequencies(N_of_x, nb=6):
    """ω² of the lowest bending mode of the continuum with axial force N(x), Rayleigh–Ritz on nb
    exact cantilever modes (independent of flexpin's model): eig(K + K_G, M)."""
    from scipy.linalg import eigh

    x, w = gauss()
    P = np.array([_bending(x, L, k, 0) for k in range(1, nb + 1)])
    dP = np.array([_bending(x, L, k, 1) for k in range(1, nb + 1)])
    M = RHO_A * (P * w) @ P.T
    K = np.diag([EI * (beta_L(k) / L) ** 4 * L for k in range(1, nb + 1)])
    KG = (dP * (w * N_of_x(x))) @ dP.T
    return eigh(K + KG, M, eigvals_only=True)[0]


def elastic_rows(arm, qe, ve, rate):
    """Elastic rows of M q̈ + n at q̈ = 0 with the joint turning at a constant rate (θ = 0: the
    dynamics do not depend on θ without gravity)."""
    n = arm.nq
    return arm.inverse_dynamics(np.r_[0.0, qe], np.r_[rate, ve], np.zeros(n))[1:]


def steady_spin(arm, rate):
    """The relative equilibrium at a constant spin rate and the frequencies about it: Newton on
    the elastic rows, then the quadratic eigenproblem M δq̈ + C δq̇ + K δq = 0 (C gyroscopic)."""
    m = arm.nq - 1
    qe, ve, h = np.zeros(m), np.zeros(m), 1e-7
    for _ in range(30):
        r = elastic_rows(arm, qe, ve, rate)
        J = np.array(
            [elastic_rows(arm, qe + h * e, ve, rate) - elastic_rows(arm, qe - h * e, ve, rate) for e in np.eye(m)]
        ).T / (2 * h)
        dq = np.linalg.solve(J, -r)
        qe = qe + dq
        if np.abs(dq).max() < 1e-15:
            break
    Kq = np.array(
        [elastic_rows(arm, qe + h * e, ve, rate) - elastic_rows(arm, qe - h * e, ve, rate) for e in np.eye(m)]
    ).T / (2 * h)
    C = np.array(
        [elastic_rows(arm, qe, ve + h * e, rate) - elastic_rows(arm, qe, ve - h * e, rate) for e in np.eye(m)]
    ).T / (2 * h)
    M = arm.mass_matrix(np.r_[0.0, qe])[1:, 1:]
    A = np.block([[np.zeros((m, m)), np.eye(m)], [-np.linalg.solve(M, Kq), -np.linalg.solve(M, C)]])
    lam, vec = np.linalg.eig(A)
    return qe, lam, vec


def first_bending(arm, lam, vec):
    """(in-plane, out-of-plane) frequency of the first bending pair: the eigenvalues whose
    eigenvector is dominated by bend_y1 (v, in the spin plane) or bend_z1 (w)."""
    nb = arm.links[0].beam.n_bending
    out = []
    for idx in (0, nb):
        best = max(
            (i for i in range(lam.size) if lam[i].imag > 1e-9),
            key=lambda i: abs(vec[idx, i]) / np.abs(vec[: arm.nq - 1, i]).max() - 1e-3 * abs(lam[i]),
        )
        out.append(abs(lam[best].imag))
    return out


# ============================================================================ the tensors
def test_beam_refuses_stiffening_without_stretch():
    with pytest.raises(InputError, match="geometric_stiffening: needs the stretch mode"):
        Beam(10.0, 1.2, 1.4e4, 1.4e4, EA=2.8e7, stretch=False, geometric_stiffening=True)
    with pytest.raises(InputError, match="n_bending >= 1"):
        Beam(10.0, 1.2, 1.4e4, 1.4e4, EA=2.8e7, n_bending=0, geometric_stiffening=True)
    with pytest.raises(InputError, match="n_stretch"):
        Beam(10.0, 1.2, 1.4e4, 1.4e4, n_stretch=0)


def test_tensors_against_quadrature_and_the_energy(rng):
    """G_m,ij = EA ∫ψ_m′ψ_i′ψ_j′ against scipy's adaptive quadrature; force = ∂V/∂q and tangent =
    ∂²V/∂q² against central differences; k_m = the modal stiffness entries."""
    from scipy.integrate import quad

    from flexpin.model.beam import _sine

    b = Beam(L, RHO_A, EI, 2 * EI, EA=EA, torsion=False, n_bending=3, n_stretch=2, geometric_stiffening=True)
    st = S.stiffening_of(b)
    for m, i, j in [(1, 1, 1), (1, 2, 3), (2, 3, 2), (2, 1, 1)]:
        ref = EA * quad(lambda x: _sine(x, L, 1, m) * _bending(x, L, i, 1) * _bending(x, L, j, 1), 0, L, limit=200)[0]
        assert st.G[m - 1, i - 1, j - 1] == pytest.approx(ref, rel=1e-10, abs=1e-10 * np.abs(st.G).max())
    np.testing.assert_allclose(st.k, np.diag(b.modal_stiffness())[6:8], rtol=1e-13)
    q = rng.standard_normal(b.n_modes) * 0.3
    h = 1e-5
    E = np.eye(q.size)
    fd = np.array([(S.energy(st, q + h * e) - S.energy(st, q - h * e)) / (2 * h) for e in E])
    assert rel_err(S.force(st, q), fd) < 1e-8
    fd = np.array([(S.force(st, q + h * e) - S.force(st, q - h * e)) / (2 * h) for e in E]).T
    H = S.tangent(st, q)
    assert rel_err(H, fd) < 1e-8
    np.testing.assert_array_equal(H, H.T)
    # the axial energy ½ Σ k_m (a_m + g_m/k_m)² ≥ 0: bounded below (no spurious buckling)
    a = q[6:8]
    g = V_quad = 0.5 * np.einsum("mij,i,j->m", st.G, q[:3], q[:3]) + 0.5 * np.einsum("mij,i,j->m", st.G, q[3:6], q[3:6])
    V_quad = 0.5 * st.k @ (a + g / st.k) ** 2
    assert S.energy(st, q) + 0.5 * st.k @ a**2 == pytest.approx(V_quad, rel=1e-12)


def test_arm_force_and_tangent_are_the_energy_gradient(rng):
    """On an arm: geometric_force = ∂(elastic_energy − ½qᵀKq)/∂q and tangent_stiffness its Hessian
    plus K (the SRMS with stiffening on both booms)."""
    arm = flexpin.srms(geometric_stiffening=True)
    q = np.r_[rng.uniform(-1, 1, 6), rng.standard_normal(arm.n_modes) * 0.05]
    E = np.eye(arm.nq)
    h = 1e-6
    fd = np.array([(arm.elastic_energy(q + h * e) - arm.elastic_energy(q - h * e)) / (2 * h) for e in E])
    assert rel_err(arm.stiffness @ q + arm.geometric_force(q), fd) < 1e-7
    fd = np.array([(arm.geometric_force(q + h * e) - arm.geometric_force(q - h * e)) / (2 * h) for e in E]).T
    assert rel_err(arm.tangent_stiffness(q) - arm.stiffness, fd) < 1e-7
    # inverse dynamics and forward dynamics carry the force
    v = np.zeros(arm.nq)
    tau = arm.inverse_dynamics(q, v, np.zeros(arm.nq))
    plain = flexpin.srms()
    assert rel_err(tau - plain.inverse_dynamics(q, v, np.zeros(arm.nq)), arm.geometric_force(q)) < 1e-9


def test_paper_plant_is_unchanged():
    """srms() keeps the paper's linear plant: no stiffening, zero gravity, K the tangent."""
    arm = flexpin.srms()
    assert not any(lk.beam.geometric_stiffening for lk in arm.links)
    q = np.linspace(-0.1, 0.1, arm.nq)
    assert arm.tangent_stiffness(q) is arm.stiffness
    assert not arm.geometric_force(q).any()
    assert arm.elastic_energy(q) == 0.5 * float(q @ arm.stiffness @ q)
    assert not np.any(arm.gravity)


# ============================================================================ rotating cantilever
def test_steady_spin_stretch_and_root_tension():
    """At a constant spin Ω the stretch settles where the axial force balances the centrifugal
    load: tip stretch and root tension against beam theory (ρAΩ²L³/3EA, ρAΩ²L²/2) — the one-mode
    Galerkin values 32/π⁴ and 16/π³ exactly, beam theory within their −1.4 % / +3.2 %; with three
    axial modes within 0.2 % / 0.4 %."""
    Om = 6.0
    for ns, (c_tip, c_root), tol in (
        (1, (32 / np.pi**4, 16 / np.pi**3), (0.015, 0.033)),
        (3, (None, None), (2e-3, 4e-3)),
    ):
        arm = spin_arm(n_stretch=ns)
        lk = arm.links[0]
        qe, _, _ = steady_spin(arm, Om)
        Phi, _ = lk.beam.shapes([L])
        u_tip = float(Phi[0, 0] @ qe)
        # axial force N(0) = EA Σ ψ_m′(0) N̄_m, N̄_m = a_m + g_m/k_m (g_m ≈ 0: no bending at steady spin)
        st = S.stiffening_of(lk.beam)
        nb = lk.beam.n_bending
        Nbar = qe[2 * nb : 2 * nb + ns] + S.force(st, qe)[2 * nb : 2 * nb + ns] / st.k
        from flexpin.model.beam import _sine

        N0 = EA * sum(_sine(np.array([0.0]), L, 1, m)[0] * Nbar[m - 1] for m in range(1, ns + 1))
        u_ref, N_ref = RHO_A * Om**2 * L**3 / (3 * EA), RHO_A * Om**2 * L**2 / 2
        if (
            c_tip is not None
        ):  # the model is its own Galerkin solution (the stretch mode's own centrifugal softening aside)
            assert u_tip == pytest.approx(c_tip * RHO_A * Om**2 * L**3 / EA, rel=1e-4)
            assert N0 == pytest.approx(c_root * RHO_A * Om**2 * L**2, rel=1e-4)
        assert abs(u_tip / u_ref - 1) < tol[0]
        assert abs(N0 / N_ref - 1) < tol[1]


@pytest.mark.parametrize("ns, tol", [(1, 0.05), (3, 0.005)])
def test_rotating_cantilever_southwell(ns, tol):
    """First bending frequencies at small spin against Southwell (ω² = ω₀² + K₁Ω², K₁ = 1.193
    out of plane, K₁ − 1 in plane), and at Ω = 6 rad/s against a Rayleigh–Ritz solution of the
    continuum with the exact axial force ρAΩ²(L² − x²)/2 (in plane: minus Ω², the centrifugal
    softening the kinematics carry).  One axial mode: its Galerkin axial force makes K₁ 4.6 % low;
    three: within 0.5 %.  Without stiffening the out-of-plane frequency does not move and the
    in-plane one drops as ω₀² − Ω² (the linear model's divergence above 3.80 rad/s)."""
    arm = spin_arm(n_stretch=ns)
    w0 = arm.links[0].beam.cantilever_frequencies()[0]
    Om = 1.0
    w_in, w_out = first_bending(arm, *steady_spin(arm, Om)[1:])
    assert (w_out**2 - w0**2) / Om**2 == pytest.approx(K1_SOUTHWELL, rel=tol)
    assert (w_in**2 - w0**2) / Om**2 == pytest.approx(K1_SOUTHWELL - 1.0, abs=tol * K1_SOUTHWELL)
    Om = 6.0
    w_in, w_out = first_bending(arm, *steady_spin(arm, Om)[1:])
    ref = continuum_first_frequencies(lambda x: RHO_A * Om**2 * (L**2 - x**2) / 2)
    assert (w_out**2 - w0**2) == pytest.approx(ref - w0**2, rel=tol)
    # (in plane the stiffening is mostly cancelled by the softening: compare on the stiffening's scale)
    assert (w_in**2 - w0**2) == pytest.approx(ref - Om**2 - w0**2, abs=tol * (ref - w0**2))
    plain = spin_arm(geometric_stiffening=False)
    w_in, w_out = first_bending(plain, *steady_spin(plain, 2.0)[1:])
    assert w_out == pytest.approx(w0, rel=1e-6)
    assert w_in**2 == pytest.approx(w0**2 - 2.0**2, rel=1e-3)


# ============================================================================ axial pre-load
@pytest.mark.parametrize("sign", [+1.0, -1.0])
def test_axial_preload_shifts_the_frequency(sign):
    """Gravity along the beam axis (the beam hanging from its root, sign +1: tension N = ρAg(L − x);
    standing on it, −1: compression) shifts the first bending frequency of the clamped beam:
    flexpin.modes (joints locked) at the static equilibrium against the continuum's Rayleigh–Ritz
    solution with that N(x), and against the first-order (Rayleigh) shift ∫Nψ₁′²/∫ρAψ₁² to its
    second-order remainder.  Without stiffening gravity does not move it."""
    g = 9.81
    base = flexpin.FlexibleArm.from_urdf(SPIN_URDF).links[0].beam
    for stiff in (True, False):
        arm = flexpin.FlexibleArm.from_urdf(
            SPIN_URDF,
            flexible={"beam": replace(base, n_stretch=3, geometric_stiffening=stiff)},
            gravity=[sign * g, 0, 0],
        )
        # static equilibrium of the elastic coordinates (joint held at θ = 0, gravity along the beam)
        q = np.zeros(arm.nq)
        for _ in range(20):
            r = arm.inverse_dynamics(q, np.zeros(arm.nq), np.zeros(arm.nq))[1:]
            q[1:] -= np.linalg.solve(arm.tangent_stiffness(q)[1:, 1:] + arm.gravity_stiffness(q)[1:, 1:], r)
        assert np.abs(arm.inverse_dynamics(q, np.zeros(arm.nq), np.zeros(arm.nq))[1:]).max() < 1e-9
        w = flexpin.modes(arm, q, joints="locked").frequencies[0]
        w0 = base.cantilever_frequencies()[0]
        if not stiff:
            assert w == pytest.approx(w0, rel=1e-9)
            continue
        N = lambda xx: sign * RHO_A * g * (L - xx)  # noqa: E731
        x, wq = gauss()
        ref = continuum_first_frequencies(N)
        d1, p1 = _bending(x, L, 1, 1), _bending(x, L, 1, 0)
        first = wq @ (N(x) * d1**2) / (RHO_A * wq @ p1**2)
        # the model's axial force is the Galerkin one of its 3 stretch modes (+0.55 % here): against
        # the continuum with that force, tightly; with the exact one, to the Galerkin error
        from flexpin.model.beam import _sine

        def N_galerkin(xx):
            out = np.zeros_like(xx)
            for m in (1, 2, 3):
                a_m = sign * RHO_A * g * (wq @ _sine(x, L, 0, m)) / (EA * wq @ _sine(x, L, 1, m) ** 2)
                out += EA * a_m * _sine(xx, L, 1, m)
            return out

        assert w**2 - w0**2 == pytest.approx(continuum_first_frequencies(N_galerkin) - w0**2, rel=1e-3)
        assert w**2 - w0**2 == pytest.approx(ref - w0**2, rel=1e-2)
        assert np.sign(w - w0) == sign
        assert w**2 - w0**2 == pytest.approx(first, rel=0.02)


def test_no_membrane_locking_under_a_transverse_load():
    """The cantilever sagging 1.05 m under its weight (gravity across the beam): with stiffening
    the sag is the linear one (no axial load, so no geometric stiffness: the condensed axial field
    takes the foreshortening up at no energy), and the stretch mode shortens by its Galerkin share
    of the foreshortening, −ψ_u(L) ∫ψ_u′ s / ∫ψ_u′².  The un-condensed strain ½∫EA(u′ + s)² with this
    one stretch mode would instead hold 184× the bending energy in membrane strain at this shape
    (computed here): it would lock the bending."""
    from flexpin.model.beam import _sine

    sags = {}
    for stiff in (False, True):
        arm = flexpin.FlexibleArm.from_urdf(
            SPIN_URDF,
            flexible={
                "beam": replace(flexpin.FlexibleArm.from_urdf(SPIN_URDF).links[0].beam, geometric_stiffening=stiff)
            },
            gravity=[0, 0, -9.81],
        )
        q = np.zeros(arm.nq)
        for _ in range(30):
            r = arm.inverse_dynamics(q, np.zeros(arm.nq), np.zeros(arm.nq))[1:]
            q[1:] -= np.linalg.solve(arm.tangent_stiffness(q)[1:, 1:], r)
        assert np.abs(r).max() < 1e-9
        Phi, _ = arm.links[0].beam.shapes([L])
        sags[stiff] = (float(Phi[0, 2] @ q[1:]), float(Phi[0, 0] @ q[1:]), q.copy(), arm)
    assert sags[True][0] == pytest.approx(sags[False][0], rel=1e-12)
    assert sags[False][0] == pytest.approx(-1.0512, abs=1e-4)
    q, arm = sags[True][2], sags[True][3]
    x, w = gauss()
    nb = arm.links[0].beam.n_bending
    wp = sum(q[1 + nb + k] * _bending(x, L, k + 1, 1) for k in range(nb))
    s = 0.5 * wp**2
    d = _sine(x, L, 1)
    a_share = -(w @ (d * s)) / (w @ (d * d))
    assert sags[True][1] == pytest.approx(np.sqrt(2.0) * a_share, rel=1e-9)
    assert abs(sags[False][1]) < 1e-15  # (no stretch without stiffening: the load is across the beam)
    membrane = 0.5 * EA * w @ ((a_share * d + s) ** 2)
    bending = 0.5 * q[1:] @ arm.stiffness[1:, 1:] @ q[1:] - 0.5 * arm.stiffness[-1, -1] * q[-1] ** 2
    assert membrane / bending == pytest.approx(184.0, rel=0.01)
