"""Every law packed for the kernels has one numba type (:mod:`flexpin.control.law_packing`): the
step loop and its callees are compiled once, whichever law runs — the paper's three μ-tip laws,
the joint PD, the true-Jacobian diagnostic, and the Python laws (a torque function, a
controller, a digital law)."""

from __future__ import annotations

import numba
import numpy as np
import pytest

import flexpin
from flexpin._kernels.layouts import JOINT_PD, MU_TIP, PY_HELD, PY_MEASURED, PY_STATE, TRUE_JACOBIAN
from flexpin.control.paper_laws import make_controller
from flexpin.experiment.cases import _design_gains
from flexpin.sim.digital import held_plant_law
from flexpin.sim.python_law import pack_python_law


class _Hold(flexpin.Controller):
    name = "hold"

    def output(self, t, y, z):
        return np.zeros(6), np.zeros(0)


@pytest.fixture(scope="module")
def packed(arm):
    """(kind, LawData) of every law that runs on the compiled step loop."""
    traj = flexpin.CycloidalTrajectory.paper(arm.rigid)
    gains = _design_gains(None, arm.payload, traj)
    laws = [make_controller(name, arm, traj, gains)._law_data() for name in ("pd", "fixed", "adaptive")]
    laws.append(laws[1]._replace(kind=TRUE_JACOBIAN, fcd=arm._chain))  # (experiment.diagnostics)
    laws.append(flexpin.JointPDController(traj, 2e5, 2e6)._law_data())
    laws.append(pack_python_law(arm, flexpin.TorqueFunction(lambda t, q, v: np.zeros(6))).law_data())
    laws.append(pack_python_law(arm, _Hold()).law_data())
    sampled, held = held_plant_law(_Hold(), flexpin.DigitalLoop(rate=100.0), arm.n_joints, arm.nq)
    laws.append(pack_python_law(arm, held, sampled).law_data())
    return laws


def test_every_packed_law_has_the_kind_it_declares(packed):
    kinds = [law.kind for law in packed]
    assert kinds == [MU_TIP, MU_TIP, MU_TIP, TRUE_JACOBIAN, JOINT_PD, PY_STATE, PY_MEASURED, PY_HELD]


def test_every_packed_law_has_one_numba_type(packed):
    # one type: numba compiles integrate, closed_loop_f and the law kernels once for all of them
    types = [numba.typeof(law) for law in packed]
    for t in types[1:]:
        assert t == types[0]


def test_the_mu_tip_fields_hold_the_laws_gains(packed, arm):
    pd, fixed, adaptive = packed[:3]
    assert pd.zero_ff and not pd.adaptive
    assert not fixed.zero_ff and not fixed.adaptive
    assert adaptive.adaptive and not adaptive.zero_ff
    np.testing.assert_array_equal(fixed.a_fixed, arm.payload.params)
    np.testing.assert_array_equal(adaptive.a_fixed, np.zeros(10))  # (â is the state)
    assert fixed.Gam.shape == (10, 10) and fixed.Lam.shape == (6, 6)
    pd_joint = packed[4]
    np.testing.assert_array_equal(pd_joint.Kp_joint, 2e5 * np.eye(6))
    assert pd_joint.T == 20.0 and pd_joint.th0.shape == (6,)
