"""Prescribed joint motion (flexpin.sim.prescribed): simulate(arm, None, t_final, prescribed=path).

The physics checks:
* a torque-driven run fed the torques the prescribed run recorded must reproduce it — the joints
  on the path and the same boom response — to within the two runs' integration errors, which
  must fall with the tolerance (a modelling mismatch, e.g. a wrong block or sign of M or n, would
  not);
* on a rigid arm the torques are the inverse dynamics of the path, Pinocchio's rnea(θ, θ̇, θ̈);
* the work of the joint torques equals the change of kinetic plus elastic energy (undamped).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from scipy.integrate import cumulative_simpson
from scipy.interpolate import CubicSpline

import flexpin
from flexpin import viz
from flexpin.errors import InputError, SingularityError
from flexpin.sim.prescribed import _PrescribedElastic

# a two-joint arm whose outer link is flexible (2 bending modes per plane, stretch and torsion):
# cantilever frequencies 40 / 49 (bending), 253 / 310, 331 (torsion), 1 912 rad/s (stretch)
TWO_LINK_URDF = """<?xml version="1.0"?>
<robot name="two_link">
  <link name="base"/>
  <link name="l1"><inertial><origin xyz="0.5 0 0"/><mass value="10"/>
    <inertia ixx="0.05" ixy="0" ixz="0" iyy="0.9" iyz="0" izz="0.9"/></inertial></link>
  <link name="l2"><inertial><origin xyz="0.75 0 0"/><mass value="6"/>
    <inertia ixx="0.02" ixy="0" ixz="0" iyy="1.2" iyz="0" izz="1.2"/></inertial></link>
  <link name="ee"/>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/>
    <axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
  <joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/>
    <origin xyz="1 0 0"/><axis xyz="0 1 0"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
  <joint name="ee_fixed" type="fixed"><parent link="l2"/><child link="ee"/><origin xyz="1.5 0 0"/></joint>
</robot>
"""


def _two_link(path, flexible=True, damping_ratio=0.0):
    beam = flexpin.Beam(
        length=1.5,
        rho_A=3.0,
        EI_y=2e3,
        EI_z=3e3,
        EA=1e7,
        rho_J=0.01,
        GJ=1e3,
        n_bending=2,
        stretch=True,
        torsion=True,
        damping_ratio=damping_ratio,
    )
    payload = flexpin.Payload(2.0, np.array([0.2, 0.0, 0.0]), np.diag([0.01, 0.05, 0.05]))
    return flexpin.FlexibleArm.from_urdf(path, "ee", {"l2": beam} if flexible else False, payload)


@pytest.fixture(scope="module")
def two_link_urdf(tmp_path_factory):
    p = tmp_path_factory.mktemp("two_link") / "two_link.urdf"
    p.write_text(TWO_LINK_URDF)
    return p


@pytest.fixture(scope="module")
def small(two_link_urdf):
    return _two_link(two_link_urdf)


@pytest.fixture(scope="module")
def small_path(small):
    return flexpin.CycloidalTrajectory(small.rigid, [0.6, -0.5], 1.0)


def _replay(arm, path, t_final, rtol, dt_tau=2e-3, every=10):
    """(prescribed run, torque-driven run, max differences): the torque-driven run is fed the
    prescribed run's torques (samples every ``dt_tau``) by cubic splines, one on each side of the
    end of the cycloid T, where θ⃛ and so τ̇ jump (one spline across that kink would limit the
    agreement to its O(dt_tau²) error); compared every ``every`` samples."""
    # (the unit error norm: these checks measure the formulation's consistency, at tolerances
    # calibrated on every state's error, fast modes included)
    pres = flexpin.simulate(arm, None, t_final, prescribed=path, dt_out=dt_tau, rtol=rtol, atol="unit")
    assert pres.ok, pres.message
    T = path.T
    i = int(np.searchsorted(pres.t, T - 1e-12))
    before = CubicSpline(pres.t[: i + 1], pres.tau[: i + 1])
    after = CubicSpline(pres.t[i:], pres.tau[i:]) if len(pres.t) - i >= 2 else before

    def torque(t, q, v):
        return before(t) if t <= T else after(t)

    driven = flexpin.simulate(arm, torque, t_final, dt_out=dt_tau * every, rtol=rtol, atol="unit")
    assert driven.ok, driven.message
    nj = arm.n_joints
    q, v = pres.q[::every], pres.v[::every]
    assert len(q) == len(driven.q)
    return (
        pres,
        driven,
        dict(
            theta=np.abs(driven.q[:, :nj] - q[:, :nj]).max(),
            q_e=np.abs(driven.q[:, nj:] - q[:, nj:]).max(),
            v_e=np.abs(driven.v[:, nj:] - v[:, nj:]).max(),
        ),
    )


def test_small_arm_torque_driven_replay_agrees_and_converges(small, small_path):
    """Two-link arm, 1.2 s (the 1 s cycloid, then at rest): the torque-driven replay stays on the
    path and has the prescribed run's boom response.  The difference is the sum of both runs'
    integration errors (atol = rtol in m, rad, m/s, the global error a small multiple of it): at
    rtol 1e-8 within one rtol in θ and q_e (measured 6.5e-10 rad, 9.6e-10) and 2e-6 m/s in
    q̇_e (1.5e-7, of 0.09 m/s; the stretch and torsion ripple), and it falls by more than 30x from
    rtol 1e-6 (measured 110-440x), as integration errors do and a modelling mismatch would not."""
    pres, _, loose = _replay(small, small_path, 1.2, 1e-6)
    _, _, tight = _replay(small, small_path, 1.2, 1e-8)
    nj = small.n_joints
    # the path itself, and a boom response that is there to compare (mm-scale bending)
    th = np.array([small_path.joint(t)[0] for t in pres.t])
    np.testing.assert_allclose(pres.q[:, :nj], th, rtol=0, atol=1e-15)
    assert np.abs(pres.q[:, nj:]).max() > 1e-3
    assert tight["theta"] < 1e-8 and tight["q_e"] < 1e-8 and tight["v_e"] < 2e-6, tight
    for k in ("theta", "q_e", "v_e"):
        assert loose[k] > 30 * tight[k], (k, loose, tight)


def test_srms_torque_driven_replay_agrees(arm):
    """SRMS with 15 t: the first 0.5 s of a 0.1 rad cycloid in 2 s (the booms' stretch and torsion
    modes at 1 100-2 900 rad/s in the model; q_e up to 0.03, q̇_e up to 0.15).  rtol 1e-8: measured
    differences 2.9e-10 rad (θ), 2.5e-10 (q_e), 1.9e-7 m/s (q̇_e); bounds 10x those, and the rtol
    1e-6 differences are more than 30x larger (measured 100-300x)."""
    path = flexpin.CycloidalTrajectory(arm.rigid, np.full(6, 0.1), 2.0)
    _, _, loose = _replay(arm, path, 0.5, 1e-6)
    pres, _, tight = _replay(arm, path, 0.5, 1e-8)
    assert np.abs(pres.tau).max() > 1e4  # the 15 t payload needs large torques
    assert np.abs(pres.q[:, arm.n_joints :]).max() > 1e-2
    assert tight["theta"] < 3e-9 and tight["q_e"] < 3e-9 and tight["v_e"] < 2e-6, tight
    for k in ("theta", "q_e", "v_e"):
        assert loose[k] > 30 * tight[k], (k, loose, tight)


@pytest.mark.parametrize("which", ["srms", "two_link"])
def test_rigid_arm_torques_are_the_inverse_dynamics(which, two_link_urdf, paper_trajectory):
    """No flexible link: nothing to integrate, τ = rnea(θ, θ̇, θ̈) of the rigid model (1e-12)."""
    if which == "srms":
        rig = flexpin.srms(payload=flexpin.Payload.paper(), flexible=False)
        path = paper_trajectory
    else:
        rig = _two_link(two_link_urdf, flexible=False)
        path = flexpin.CycloidalTrajectory(rig.rigid, [0.6, -0.5], 1.5)
    res = flexpin.simulate(rig, None, 2.5, prescribed=path, dt_out=0.05)
    assert res.ok and res.stats["n_steps"] == 0
    data = pin.Data(rig.rigid_model)
    ref = np.array([pin.rnea(rig.rigid_model, data, *path.joint(t)) for t in res.t])
    assert np.abs(ref).max() > 1.0
    assert np.abs(res.tau - ref).max() <= 1e-12 * np.abs(ref).max()
    # the tip is the rigid tip path
    rho_d = np.array([path(t).rho for t in res.t])
    np.testing.assert_allclose(res.tip_pose, rho_d, rtol=0, atol=1e-12)


def test_work_of_the_torques_is_the_energy_change(small, small_path):
    """Undamped: ∫ τ·θ̇ dt = Δ(½ q̇ᵀ M q̇ + ½ q_eᵀ K q_e) along the run, to 2e-8 of the energy
    change (32 J): Simpson's rule on 1 ms samples is good to 1.3e-7 J here (measured against
    a rtol 1e-9 run), the rtol 1e-8 integration adds about as much (1.5e-7 J in all)."""
    res = flexpin.simulate(small, None, 1.2, prescribed=small_path, dt_out=1e-3, rtol=1e-8, atol="unit")
    nj = small.n_joints
    power = np.einsum("ij,ij->i", res.tau, res.v[:, :nj])
    work = cumulative_simpson(power, x=res.t, initial=0.0)
    energy = np.array([sum(small.energy(q, v)) for q, v in zip(res.q, res.v)])
    scale = np.abs(energy - energy[0]).max()
    assert scale > 10.0
    assert np.abs(work - (energy - energy[0])).max() < 2e-8 * scale


def test_pinocchio_path_radau_and_damping(two_link_urdf):
    """The fine Pinocchio model (compiled_dynamics False) gives the compiled run's samples; scipy's
    Radau agrees with RODAS4 to the tolerance.  Once the joints stop, the boom's vibration energy
    is conserved without damping (to 1e-6, rtol 1e-7: measured 3e-8) and with 5 % modal damping
    decays at least as fast as the slowest mode of the clamped elastic system allows,
    E(t)/E(T) ≤ exp(−2σ_min (t − T)) (σ_min = 0.62 s⁻¹, from the eigenvalues of (M_ee, D_ee, K_ee)
    at the final pose; measured 0.143 against 0.155 after 1.5 s, the test runs 1 s of rest)."""
    arm = _two_link(two_link_urdf)
    path = flexpin.CycloidalTrajectory(arm.rigid, [0.6, -0.5], 0.5)
    a = flexpin.simulate(arm, None, 0.5, prescribed=path, rtol=1e-6, atol="unit")
    arm.compiled_dynamics = False
    try:
        b = flexpin.simulate(arm, None, 0.5, prescribed=path, rtol=1e-6, atol="unit")
    finally:
        arm.compiled_dynamics = True
    assert a.stats["n_steps"] == b.stats["n_steps"]
    np.testing.assert_allclose(b.q, a.q, rtol=0, atol=1e-12)
    np.testing.assert_allclose(b.tau, a.tau, rtol=1e-10, atol=1e-10 * np.abs(a.tau).max())
    c = flexpin.simulate(arm, None, 0.5, prescribed=path, rtol=1e-6, atol="unit", method="radau")
    assert c.ok and c.stats["method"] == "radau"
    assert np.abs(c.q - a.q).max() < 1e-5  # (two integrations to rtol = atol = 1e-6)
    damped = _two_link(two_link_urdf, damping_ratio=0.05)
    nj, T, t_final = arm.n_joints, path.T, 1.5
    energies = []
    for a in (arm, damped):
        r = flexpin.simulate(a, None, t_final, prescribed=path, rtol=1e-7, atol="unit")
        rest = r.t >= T - 1e-12
        energies.append(np.array([sum(a.energy(q, v)) for q, v in zip(r.q[rest], r.v[rest])]))
    free, decaying = energies
    assert free[0] > 0.1 and np.abs(free - free[0]).max() < 1e-6 * free[0]
    q = np.concatenate([path.theta_final, np.zeros(damped.n_modes)])
    M, D, K = damped.mass_matrix(q)[nj:, nj:], damped.damping[nj:, nj:], damped.stiffness[nj:, nj:]
    ne = M.shape[0]
    A = np.block([[np.zeros((ne, ne)), np.eye(ne)], [-np.linalg.solve(M, K), -np.linalg.solve(M, D)]])
    sigma = -np.linalg.eigvals(A).real.max()
    assert 0.3 < sigma < 1.0
    assert np.all(np.diff(decaying) <= 1e-9 * decaying[0])
    assert decaying[-1] / decaying[0] <= np.exp(-2.0 * sigma * (t_final - T))


def test_result_is_a_full_result(small, small_path, tmp_path):
    """Shapes, the initial elastic state, progress, files and the arm description of the viewer."""
    nj, n = small.n_joints, small.nq
    q0 = np.zeros(n)
    q0[nj] = 1e-3  # the boom starts bent (θ(0) = 0, as the path)
    seen = []
    res = flexpin.simulate(small, None, 0.3, q0=q0, prescribed=small_path.joint, dt_out=0.01, progress=seen.append)
    assert res.ok and res.t_end == pytest.approx(0.3)
    m = len(res.t)
    assert m == 31 and res.q.shape == (m, n) and res.v.shape == (m, n) and res.z.shape == (m, 0)
    assert res.tau.shape == (m, nj) and res.tip_pose.shape == (m, 6) and res.tip_quaternion.shape == (m, 4)
    assert res.q[0, nj] == 1e-3 and seen and seen[-1] == pytest.approx(0.3)
    assert res.meta["drive"] == "prescribed" and res.stats["drive"] == "prescribed"
    back = flexpin.load_result(res.save(tmp_path / "p.npz"))
    np.testing.assert_array_equal(back.tau, res.tau)
    np.testing.assert_array_equal(back.q, res.q)
    rebuilt = flexpin.arm_from_description(back.meta["arm"])
    assert rebuilt.nq == n
    np.testing.assert_allclose(rebuilt.tip_pose(res.q[-1]), res.tip_pose[-1], rtol=0, atol=1e-12)
    # the viewer replays it from the file alone (the arm rebuilt from meta["arm"])
    info = viz.export_html(tmp_path / "p.npz", tmp_path / "p.html", strain=True)
    assert info["frames"] >= 2 and (tmp_path / "p.html").stat().st_size > 1000


def test_divergence_and_failure_keep_the_data(small, small_path):
    """An elastic bound crossed: "diverged"; a path that raises a flexpin error: "failed" — both
    with the samples up to the last good time, never an exception from the samples."""
    res = flexpin.simulate(small, None, 2.0, prescribed=small_path, elastic_bound=1e-4)
    assert res.status == "diverged" and "elastic coordinate exceeded" in res.message
    assert 0.0 < res.t_end < 2.0 and res.t[-1] <= res.t_end + 1e-12

    def path(t):
        if t > 0.25:
            raise SingularityError("the path reaches a singularity")
        return small_path.joint(t)

    res = flexpin.simulate(small, None, 1.0, prescribed=path)
    assert res.status == "failed" and "singularity" in res.message
    assert 0.2 <= res.t_end <= 0.25 and np.all(np.isfinite(res.tau))


def test_bad_input_is_named(small, small_path):
    nj, n = small.n_joints, small.nq
    with pytest.raises(InputError, match=r"^prescribed: give either"):
        flexpin.simulate(small, lambda t, q, v: np.zeros(nj), 1.0, prescribed=small_path)
    with pytest.raises(InputError, match=r"^torque: got None"):
        flexpin.simulate(small, None, 1.0)
    with pytest.raises(InputError, match=r"^prescribed: expected a callable"):
        flexpin.simulate(small, None, 1.0, prescribed=3.0)
    with pytest.raises(InputError, match=r"^prescribed: path\(t\) must return"):
        flexpin.simulate(small, None, 1.0, prescribed=lambda t: np.zeros(nj))
    with pytest.raises(InputError, match=r"theta_dot of shape \(3,\)"):
        flexpin.simulate(small, None, 1.0, prescribed=lambda t: (np.zeros(nj), np.zeros(3), np.zeros(nj)))
    with pytest.raises(InputError, match=r"non-finite theta_ddot at t = 0.5 s"):
        flexpin.simulate(
            small, None, 1.0, prescribed=lambda t: (np.zeros(nj), np.zeros(nj), np.full(nj, np.nan if t >= 0.5 else 0))
        )

    def inconsistent(t):
        th, thd, thdd = small_path.joint(t)
        return th, thd, 2.0 * thdd

    with pytest.raises(InputError, match=r"theta_ddot that is not the time derivative of its theta_dot"):
        flexpin.simulate(small, None, 1.0, prescribed=inconsistent)
    with pytest.raises(InputError, match=r"theta_dot that is not the time derivative of its theta "):
        flexpin.simulate(small, None, 1.0, prescribed=lambda t: (np.full(nj, t), np.zeros(nj), np.zeros(nj)))
    with pytest.raises(InputError, match=r"^q0: its joint entries"):
        flexpin.simulate(small, None, 1.0, q0=np.full(n, 0.1), prescribed=small_path)
    with pytest.raises(InputError, match=r"^v0: expected shape"):
        flexpin.simulate(small, None, 1.0, v0=np.zeros(3), prescribed=small_path)
    with pytest.raises(InputError, match=r"^atol: expected"):
        flexpin.simulate(small, None, 1.0, prescribed=small_path, atol=np.ones(5))
    with pytest.raises(InputError, match=r"^method:"):
        flexpin.simulate(small, None, 1.0, prescribed=small_path, method="euler")


@pytest.mark.parametrize("which", ["two_link", "srms"])
def test_jacobian_is_the_derivative_of_f(which, small, small_path, arm, rng):
    """∂f/∂y and ∂f/∂t of the elastic subsystem (Pinocchio's RNEA derivatives, θ⃛ by a forward
    difference) against central differences of f itself, mid-manoeuvre at a deflected state
    (measured on the SRMS: 7.8e-7 relative in ∂f/∂t, the differences' truncation error)."""
    if which == "srms":
        a, path, t = arm, flexpin.CycloidalTrajectory(arm.rigid, np.full(6, 0.4), 4.0), 1.3
    else:
        a, path, t = small, small_path, 0.3
    f = _PrescribedElastic(a, path.joint)
    y = np.concatenate([rng.normal(size=a.n_modes) * 1e-2, rng.normal(size=a.n_modes) * 1e-1])
    J, dfdt = f.jacobian_and_time_derivative(t, y)
    Jn = np.empty_like(J)
    for i in range(y.size):
        h = 1e-6 * max(1.0, abs(y[i]))
        e = np.zeros(y.size)
        e[i] = h
        Jn[:, i] = (f(t, y + e) - f(t, y - e)) / (2 * h)
    ht = 1e-4  # (f's stiff terms, K q_e ~ 1e7 on the SRMS, cancel: a smaller step loses to rounding)
    dn = (f(t + ht, y) - f(t - ht, y)) / (2 * ht)
    assert np.abs(J - Jn).max() <= 1e-6 * np.abs(Jn).max()
    assert np.abs(dfdt - dn).max() <= 1e-5 * max(np.abs(dn).max(), 1e-300) and np.abs(dn).max() > 0


def test_a_prescribed_run_passes_the_euler_singularity_of_the_tip_angles(small):
    """θ2: 0 → 2 rad turns the tip's pitch through ψ2 = π/2, where the 3-2-1 angles (outputs here)
    are undefined: the run goes on, the torques and the tip quaternion stay finite."""
    path = flexpin.CycloidalTrajectory(small.rigid, [0.3, 2.0], 1.0)
    res = flexpin.simulate(small, None, 1.0, prescribed=path, dt_out=5e-3)
    assert res.ok and np.isfinite(res.tau).all() and np.isfinite(res.tip_quaternion).all()
    R = [small.tip_placement(q).rotation for q in res.q]
    c2 = np.array([np.hypot(r[0, 0], r[1, 0]) for r in R])  # cos ψ2
    assert c2.min() < 1e-2 and c2[-1] > 0.3  # it went through pi/2 and beyond
