"""Kernels that see their arguments and scratch arrays as borrowed (``unowned`` at entry, and
``kept_until_here`` for a scratch array's owner) still return arrays of their own, and a scratch
array lives until ``kept_until_here``.

An array returned to Python without an owner has ``base`` None and would not keep its data alive
(``tests/kernels/test_calls.py``); a scratch array freed before its last use would be
overwritten by the next allocation of the same size.
"""

from __future__ import annotations

import numba
import numpy as np
import pytest
from numba import njit

import flexpin
from flexpin._kernels import chain as ck
from flexpin._kernels import mu_tip as mk
from flexpin._kernels import plant as pk
from flexpin._kernels import rigid as rk
from flexpin._kernels import rosenbrock as rb
from flexpin._kernels import tip_algebra as ta
from flexpin._kernels.calls import kept_until_here, unowned
from flexpin.model.packing import rigid_view


@njit
def _scratch_survives(n, rounds):
    """Fill a borrowed scratch array, allocate and fill ``rounds`` arrays of the same size (which
    would take its memory if it had been freed), then read it back."""
    own = (np.empty(n),)
    (s,) = unowned(own)
    for i in range(n):
        s[i] = 1.0 + i
    total = 0.0
    for r in range(rounds):
        other = np.full(n, -7.0)
        total += other[r % n]
    ok = True
    for i in range(n):
        if s[i] != 1.0 + i:
            ok = False
    kept_until_here(own)
    return ok, total


def test_scratch_lives_until_kept_until_here():
    ok, total = _scratch_survives(64, 50)
    assert ok
    assert total == -350.0


def _owned(out) -> list:
    """Every array in ``out`` (nested tuples) as (shape, has an owner)."""
    if isinstance(out, np.ndarray):
        return [(out.shape, out.base is not None)]
    if isinstance(out, tuple):
        return [x for o in out for x in _owned(o)]
    return []


@pytest.mark.skipif(numba.config.DISABLE_JIT, reason="a property of compiled code (plain numpy arrays have base None)")
def test_borrowing_kernels_return_owned_arrays():
    arm = flexpin.srms(payload=flexpin.Payload.paper())
    cd = arm._chain
    rng = np.random.default_rng(3)
    q = 0.05 * rng.standard_normal(arm.nq)
    v = 0.05 * rng.standard_normal(arm.nq)
    a = 0.05 * rng.standard_normal(arm.nq)
    rc = rigid_view(arm.rigid._chain)  # (the arm's rigid kinematics, as the laws carry it)
    th, thd, thdd = q[:6].copy(), v[:6].copy(), a[:6].copy()
    rho = np.array([1.0, 2.0, 3.0, 0.1, 0.2, 0.3])
    rd = np.array([0.1, -0.2, 0.3, 0.01, -0.02, 0.03])
    R = ta.rotation_321(0.1, 0.2, 0.3)
    p, Rr, Jb = rk.rigid_placement_and_jacobian(rc, th)
    P_d, Pdot_d = mk.desired_P(rho, rd)
    Lam, Kd, Gam = np.eye(6), 2.0 * np.eye(6), np.eye(10)
    a_hat = np.arange(1.0, 11.0)
    G = np.eye(4) * 3.0
    piv = np.empty(4, dtype=np.int64)
    J = np.zeros((6, 6))
    J[:2, 2:4] = np.eye(2)
    assert rb._lu_factor(G, piv)
    outs = {
        "inverse_dynamics": ck.inverse_dynamics(cd, q, v, a),
        "mass_matrix": ck.mass_matrix(cd, q),
        "rigid_placement_and_jacobian": (p, Rr, Jb),
        "rigid_ee_motion": rk.rigid_ee_motion(rc, th, thd, thdd),
        "rho_of": pk.rho_of(R, rho[:3].copy()),
        "rho_dot_of": pk.rho_dot_of(rho, R, rd),
        "rho_rates_of": pk.rho_rates_of(R, rho[:3].copy(), rd, rd),
        "cycloid_joint": pk.cycloid_joint(th, thd, 20.0, 7.0),
        "cycloid_desired": pk.cycloid_desired(rc, th, thd, 20.0, 7.0),
        "P_t": ta.P_t(rho),
        "P_t_inv": ta.P_t_inv(rho),
        "P_t_dot": ta.P_t_dot(rho, rd),
        "_mv": ta._mv(Lam, rho),
        "_mtv": ta._mtv(Lam, rho),
        "desired_P": (P_d, Pdot_d),
        "mu_tip_errors": mk.mu_tip_errors(thd, rho, rd, rho, P_d, Jb, rho, rd, 0.7),
        "mu_tip_terms": mk.mu_tip_terms(thd, rho, rd, p, Rr, Jb, rho, rd, rd, P_d, Pdot_d, 0.7, Lam, Kd, a_hat, False),
        "mu_tip_output": mk.mu_tip_output(
            thd, rho, rd, p, Rr, Jb, rho, rd, rd, P_d, Pdot_d, 0.7, Lam, Kd, Gam, a_hat, False, True
        ),
        "reduced_solve": rb.reduced_solve(G, piv, J, 0.5, 2, np.arange(6.0)),
    }
    for name, out in outs.items():
        arrays = _owned(out)
        assert arrays, name
        for shape, owned in arrays:
            assert owned, f"{name} returned an array {shape} without an owner"
