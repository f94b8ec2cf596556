"""Kane, Ryan & Banerjee's spin-up (J. Guidance 10(2), 1987), the classic test of geometric stiffening.

A 10 m beam (EI = 1.4e4 N m², EA = 2.8e7 N, ρA = 1.2 kg/m) clamped to a hub spun up to Ω_s in
T_s = 15 s, θ(t) = (Ω_s/T_s)[t²/2 + (T_s/2π)²(cos 2πt/T_s − 1)], then at constant rate; Ω_s = 4
and 6 rad/s, both above the first bending frequency 3.80 rad/s.  The hub follows θ(t) through a
stiff computed-torque servo (a torque function of the full state: 50 rad/s PD around I θ̈_d).

* with geometric stiffening the in-plane tip deflection stays bounded, and follows the
  quasi-static rotating-beam solution of the continuum (Rayleigh–Ritz, exact axial force
  ρAθ̇²(L² − x²)/2, centrifugal softening −θ̇², load −ρA x θ̈);
* without it (the linear assumed-modes model) it diverges once θ̇ passes 3.80 rad/s;
* after the spin-up the stretch settles on ρAΩ²L³/3EA (the one-mode Galerkin 32/π⁴ of it).

Measured (rtol 1e-6; the same to 4 digits at 1e-8 and with 2 or 4 bending modes), tip deflection v
in the rotating frame: Ω_s = 4: peak −0.406 m, v(15 s) = 2.5 mm; Ω_s = 6: peak −0.589 m, v(15 s)
= 5.6 mm (θ̈ = 0 at T_s: the quasi-static load is gone).  Without stiffening the runs stop as
diverged (|q_e| > 2.5 m, tip > 5 m) at t = 12.7 s (Ω_s = 4) and 8.75 s (Ω_s = 6).
"""

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

import flexpin
from flexpin.model.beam import _bending, beta_L

SPIN_URDF = Path(flexpin.srms_urdf_path()).with_name("spin_beam.urdf")
L, RHO_A, EI, EA = 10.0, 1.2, 1.4e4, 2.8e7
TS = 15.0
I_HUB = RHO_A * L**3 / 3  # the beam's inertia about the hub axis


def hub_path(Os, t):
    """(θ, θ̇, θ̈) of the spin-up."""
    if t <= TS:
        w = 2 * np.pi / TS
        c = (TS / (2 * np.pi)) ** 2
        return (
            Os / TS * (t * t / 2 + c * (np.cos(w * t) - 1)),
            Os / TS * (t - np.sin(w * t) / w),
            Os / TS * (1 - np.cos(w * t)),
        )
    return Os * TS / 2 + Os * (t - TS), Os, 0.0


def servo(Os, wn=50.0):
    Kp, Kd = I_HUB * wn**2, 2 * I_HUB * wn

    def tau(t, q, v):
        th, thd, thdd = hub_path(Os, t)
        return np.array([I_HUB * thdd + Kp * (th - q[0]) + Kd * (thd - v[0])])

    return tau


def quasi_static_tip(Os, t, stiffening=True, nb=6):
    """In-plane tip deflection of the continuum under the spin-up's load at time t, quasi-statically
    (K + K_G(θ̇) − θ̇² M) q = −θ̈ ∫ρA x ψ dx on nb exact cantilever modes (K_G = 0: the linear theory)."""
    x, w = np.polynomial.legendre.leggauss(200)
    x, w = 0.5 * L * (x + 1), 0.5 * L * w
    P = np.array([_bending(x, L, k, 0) for k in range(1, nb + 1)])
    dP = np.array([_bending(x, L, k, 1) for k in range(1, nb + 1)])
    M = RHO_A * (P * w) @ P.T
    K = np.diag([EI * (beta_L(k) / L) ** 4 * L for k in range(1, nb + 1)])
    _, thd, thdd = hub_path(Os, t)
    KG = (dP * (w * RHO_A * thd**2 * (L**2 - x**2) / 2)) @ dP.T if stiffening else 0.0
    q = np.linalg.solve(K + KG - thd**2 * M, -thdd * RHO_A * (P * w) @ x)
    return float(np.array([_bending(np.array([L]), L, k, 0)[0] for k in range(1, nb + 1)]) @ q)


def run(Os, stiffening, t_final=20.0):
    base = flexpin.FlexibleArm.from_urdf(SPIN_URDF).links[0].beam
    arm = flexpin.FlexibleArm.from_urdf(SPIN_URDF, flexible={"beam": replace(base, geometric_stiffening=stiffening)})
    res = flexpin.simulate(arm, servo(Os), t_final, dt_out=0.05, rtol=1e-6)
    Phi, _ = arm.links[0].beam.shapes([L])
    return res, res.q[:, 1:] @ Phi[0, 1], res.q[:, 1:] @ Phi[0, 0]


@pytest.mark.parametrize("Os", [4.0, 6.0])
def test_spin_up_bounded_with_stiffening(Os):
    res, v, u = run(Os, True)
    assert res.status == "ok"
    th = np.array([hub_path(Os, t)[0] for t in res.t])
    assert np.abs(res.q[:, 0] - th).max() < 1e-4  # the servo tracks θ(t)
    # bounded: well below the beam length, and following the quasi-static continuum solution
    # (dynamics and the one-mode axial force: within 6 % of the peak deflection)
    peak = np.abs(v).max()
    assert 0.3 < peak < 0.7
    for t in (5.0, 7.5, 10.0, 12.5):
        i = int(np.argmin(abs(res.t - t)))
        assert v[i] == pytest.approx(quasi_static_tip(Os, t), abs=0.06 * peak)
    i15 = int(np.argmin(abs(res.t - TS)))
    assert abs(v[i15]) < 0.05 * peak  # θ̈(T_s) = 0: the load is gone, a small free vibration remains
    assert np.abs(v[res.t > TS]).max() < 0.1 * peak  # and stays small at constant spin
    # steady-spin stretch: the one-mode Galerkin value 32/π⁴ ρAΩ²L³/EA (beam theory: 1/3 of it)
    u_mean = u[res.t > 16.0].mean()
    assert u_mean == pytest.approx(32 / np.pi**4 * RHO_A * Os**2 * L**3 / EA, rel=2e-3)
    assert u_mean == pytest.approx(RHO_A * Os**2 * L**3 / (3 * EA), rel=0.02)


@pytest.mark.parametrize("Os, t_div", [(4.0, 12.7), (6.0, 8.75)])
def test_spin_up_diverges_without_stiffening(Os, t_div):
    """The linear model: the in-plane stiffness K − θ̇²M turns negative at θ̇ = 3.80 rad/s, reached
    at t = 11.96 s (Ω_s = 4) and 8.51 s (Ω_s = 6); the deflection then grows past the beam length."""
    res, v, _ = run(Os, False)
    assert res.status == "diverged"
    assert res.t[-1] == pytest.approx(t_div, abs=0.2)
    assert np.abs(v).max() > 4.0
    # well before the loss of stiffness it follows the quasi-static linear continuum
    t_crit = next(t for t in np.linspace(0, TS, 15001) if hub_path(Os, t)[1] >= 3.7977)
    assert t_crit == pytest.approx({4.0: 11.96, 6.0: 8.51}[Os], abs=0.01)
    for t in (0.3 * t_crit, 0.6 * t_crit):
        i = int(np.argmin(abs(res.t - t)))
        assert v[i] == pytest.approx(quasi_static_tip(Os, res.t[i], stiffening=False), rel=0.06)
