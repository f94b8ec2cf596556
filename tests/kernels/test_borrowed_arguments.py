"""The kernels that see their arguments as borrowed (``flexpin._kernels.calls.unowned``: the step
loop ``integrate``, ``sample_outputs``, ``mu_tip_signals``) return only arrays of their own: an
array without an owner handed to Python would not keep its data alive.

Every law kind of the compiled loop is run for a short time with the three kernels wrapped; each
array they return must either be one of the arrays the caller passed in or carry numba's owner
(``base`` set).  An unowned one comes back with ``base`` None (``tests/kernels/test_calls.py``).
"""

from __future__ import annotations

import numpy as np
import pytest

import flexpin
from flexpin._kernels import closed_loop as CK
from flexpin._kernels import rosenbrock as RB
from flexpin.control import Controller
from flexpin.experiment import run_case
from flexpin.experiment.diagnostics import _TrueJacobianFixedLaw
from flexpin.sim.simulation import _as_controller


def _arrays(value):
    if isinstance(value, np.ndarray):
        yield value
    elif isinstance(value, tuple):
        for v in value:
            yield from _arrays(v)


def _watched(kernel, seen: list):
    def call(*args):
        out = kernel(*args)
        passed = {id(a) for a in _arrays(args)}
        for a in _arrays(out):
            seen.append((kernel.__name__, id(a) in passed or a.base is not None, a.shape))
        return out

    return call


@pytest.fixture
def watch(monkeypatch):
    seen: list = []
    monkeypatch.setattr(RB, "integrate", _watched(RB.integrate, seen))
    monkeypatch.setattr(CK, "sample_outputs", _watched(CK.sample_outputs, seen))
    monkeypatch.setattr(CK, "mu_tip_signals", _watched(CK.mu_tip_signals, seen))
    return seen


class _NumpyFixed(Controller):
    """A Controller with no packed form (kind PY_MEASURED): the fixed law's numpy reference."""

    def __init__(self, inner):
        self.inner = inner

    def output(self, t, y, z):
        return self.inner._output_numpy(t, y, z)


def _laws(arm):
    traj = flexpin.CycloidalTrajectory.paper(arm.rigid)
    gains = flexpin.PaperGains.design(arm.payload, traj)
    fixed = flexpin.make_controller("fixed", arm.rigid, traj, gains, a=arm.payload.params)
    zero = np.zeros(6)
    return {
        "joint_pd": flexpin.JointPDController(traj, 2e5, 2e6),
        "torque_function": lambda t, q, v: zero + 10.0 * np.sin(t),
        "numpy_controller": _NumpyFixed(fixed),
        "true_jacobian": _as_controller(_TrueJacobianFixedLaw(arm, fixed)),
    }


@pytest.mark.parametrize("controller", ["pd", "adaptive"])
def test_paper_runs_get_arrays_of_their_own(watch, controller):
    res = run_case(controller, t_final=0.3)
    assert res.status == "ok" and res.stats["compiled"]
    kinds = {k for k, _, _ in watch}
    assert {"integrate", "sample_outputs", "mu_tip_signals"} <= kinds, kinds
    assert all(owned for _, owned, _ in watch), [w for w in watch if not w[1]]


@pytest.mark.parametrize("law", ["joint_pd", "torque_function", "numpy_controller", "true_jacobian", "digital"])
def test_other_laws_get_arrays_of_their_own(watch, arm, law):
    if law == "digital":
        # (the μ-tip laws need about 8 kHz sampled: README, "Digital control")
        res = run_case("fixed", t_final=0.05, digital=flexpin.DigitalLoop(20000.0))
    else:
        res = flexpin.simulate(arm, _laws(arm)[law], 0.3)
    assert res.status == "ok" and res.stats["compiled"], res.message
    assert any(k == "integrate" for k, _, _ in watch)
    assert all(owned for _, owned, _ in watch), [w for w in watch if not w[1]]
