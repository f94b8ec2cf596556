"""Shared fixtures: the models are built once per test session.

Building an arm costs ~0.05–0.1 s; the simulations that use them are the expensive part, so
every fixture here is session-scoped and must be treated as read-only by the tests.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import flexpin

#: The paper's manoeuvre end point (SPEC §6): every joint at 0.4 rad.
THETA_PAPER = np.full(6, 0.4)


def pytest_sessionstart(session):
    """A cold numba cache (an edited kernel, or an install with ``FLEXPIN_COMPILE_AT_INSTALL=0``;
    README's editable install compiles the kernels itself, by the same function) is compiled first,
    in two processes at once, as a first ``flexpin reproduce`` does
    (:func:`flexpin.experiment.warmup.compile_kernels`): about a minute instead of the 150 s the
    first integrating tests would take in one.  A failure is reported and left to the tests, which
    then compile what they need themselves."""
    import multiprocessing as mp
    import sys
    import time

    from flexpin.experiment import warmup

    if warmup.step_loop_cached() or "fork" not in mp.get_all_start_methods():
        return
    t0 = time.perf_counter()
    try:
        halves = warmup.compile_kernels()
        print(
            f"\nconftest: compiled the kernels in two processes in {time.perf_counter() - t0:.0f} s "
            f"(halves {halves[0]:.0f} s, {halves[1]:.0f} s)",
            file=sys.stderr,
        )
    except Exception as exc:  # (reported; the tests then show what is wrong)
        print(f"\nconftest: the two-process compile failed ({type(exc).__name__}: {exc})", file=sys.stderr)


@pytest.fixture(scope="session")
def srms_urdf():
    """Path of the packaged SRMS URDF."""
    return flexpin.srms_urdf_path()


@pytest.fixture(scope="session")
def rigid_srms():
    """The rigid SRMS, no payload (what `flexpin table2` uses)."""
    return flexpin.srms(flexible=False)


@pytest.fixture(scope="session")
def kin(rigid_srms):
    """RigidKinematics F(θ), J_θ of the SRMS URDF."""
    return rigid_srms.rigid


@pytest.fixture(scope="session")
def paper_trajectory(kin):
    """The paper's cycloidal manoeuvre 0 → 0.4 rad in 20 s."""
    return flexpin.CycloidalTrajectory.paper(kin)


@pytest.fixture(scope="session")
def arm():
    """The truth model: SRMS, links 2–3 flexible (6 modes each), 15 t paper payload."""
    return flexpin.srms(payload=flexpin.Payload.paper())


@pytest.fixture(scope="session")
def arm_light():
    """The same flexible SRMS carrying a light payload (15 kg, c_t and J_t scaled linearly)."""
    return flexpin.srms(payload=flexpin.Payload.paper().scaled(15.0))


@pytest.fixture(scope="session")
def arm_damped():
    """Flexible SRMS with 2 % modal damping (D ≠ 0) and the paper payload."""
    return flexpin.srms(payload=flexpin.Payload.paper(), damping_ratio=0.02)


@pytest.fixture(scope="session")
def arm_nopay():
    """The flexible SRMS without a payload."""
    return flexpin.srms()


def ur5_beam() -> flexpin.Beam:
    """The UR5 forearm (elbow_joint → wrist_1_joint, 0.39225 m) as an aluminium tube of outer
    radius 40 mm, wall 3 mm: A = 7.26e-4 m², I = 5.39e-7 m⁴, J = 2I; E = 70 GPa, G = 26 GPa,
    ρ = 2700 kg/m³.  ρA·L = 0.77 kg < the URDF link mass 2.275 kg (the rest stays rigid).
    Cantilever frequencies 3 169 / 19 862 rad/s (bending), 20 387 (stretch), 12 422 (torsion)."""
    return flexpin.Beam(
        length=0.39225,
        rho_A=1.96,
        EI_y=3.77e4,
        EI_z=3.77e4,
        EA=5.08e7,
        rho_J=2.91e-3,
        GJ=2.8e4,
        n_bending=2,
        stretch=True,
        torsion=True,
    )


@pytest.fixture(scope="session")
def ur5_urdf():
    """Path of example-robot-data's UR5 URDF (the loader returns a RobotWrapper with .urdf)."""
    import example_robot_data

    return example_robot_data.load("ur5").urdf


@pytest.fixture(scope="session")
def ur5_flex(ur5_urdf):
    """The UR5 with its forearm flexible (6 modes), no payload, ee frame tool0."""
    return flexpin.FlexibleArm.from_urdf(ur5_urdf, ee_frame="tool0", flexible={"forearm_link": ur5_beam()})


@pytest.fixture()
def rng():
    """A fresh, seeded generator per test (reproducible, order-independent)."""
    return np.random.default_rng(20240601)


def random_state(arm, rng, theta_scale=1.0, rate=0.05, elastic_energy=1.0, rigid_energy=None):
    """A random (q, v) with physically scaled elastic coordinates.

    θ uniform in ±``theta_scale`` rad, θ̇ normal with σ = ``rate`` rad/s; each elastic
    coordinate q_ek is normal with σ such that ½ k_k σ² = ``elastic_energy`` J (equipartition
    over the modes, so the 2 800 rad/s stretch modes are not a million times more energetic
    than the bending modes), and q̇_ek likewise with ½ m_kk σ² = ``elastic_energy`` J.
    With ``rigid_energy`` the joint rates are rescaled so that ½ θ̇ᵀ M_θθ θ̇ equals it.
    """
    nj, n = arm.n_joints, arm.nq
    k = np.diag(arm.stiffness)[nj:]
    q = np.concatenate(
        [rng.uniform(-theta_scale, theta_scale, nj), rng.standard_normal(n - nj) * np.sqrt(2.0 * elastic_energy / k)]
    )
    m = np.diag(arm.mass_matrix(q))[nj:]
    v = np.concatenate(
        [rng.standard_normal(nj) * rate, rng.standard_normal(n - nj) * np.sqrt(2.0 * elastic_energy / m)]
    )
    if rigid_energy is not None:
        Mtt = arm.mass_matrix(q)[:nj, :nj]
        v[:nj] *= np.sqrt(2.0 * rigid_energy / (v[:nj] @ Mtt @ v[:nj]))
    return q, v


def rel_err(a, b):
    """max |a − b| / max |b| (scale-free max-norm relative error)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.abs(a - b).max() / np.abs(b).max())


def payload_inertia_independent(payload: flexpin.Payload) -> pin.Inertia:
    """pin.Inertia of a payload from (m_t, c_t, J_t) about the ee origin, by the parallel-axis
    theorem written out here (not through Payload's own properties)."""
    m = payload.mass
    c = np.asarray(payload.first_moment, float) / m
    J = np.asarray(payload.inertia, float)
    I_com = J - m * (c @ c * np.eye(3) - np.outer(c, c))
    return pin.Inertia(m, c, I_com)
