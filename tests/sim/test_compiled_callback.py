"""The derivative-pass callback of the compiled integration (flexpin.sim.compiled): exceptions
raised in it reach the caller, Pinocchio's matrices are shared not copied, the garbage collector
is off only inside the compiled steps."""

from __future__ import annotations

import gc
import sys

import numpy as np
import pytest

import flexpin
from flexpin.sim import compiled


# ---------------------------------------------------------------------------- the callback
def test_an_exception_in_the_derivative_pass_reaches_the_caller(monkeypatch):
    S = compiled

    arm = flexpin.srms(payload=flexpin.Payload.paper())
    traj = flexpin.CycloidalTrajectory.paper(arm.rigid)
    calls = [0]
    real = S._pinocchio_derivatives_fine

    def failing(*a):
        calls[0] += 1
        if calls[0] > 5:
            raise KeyboardInterrupt("stop")
        return real(*a)

    monkeypatch.setattr(S, "_pinocchio_derivatives_fine", failing)
    with pytest.raises(KeyboardInterrupt, match="stop"):
        flexpin.simulate(arm, flexpin.JointPDController(traj, 2e5, 2e6), 1.0)
    assert calls[0] == 6
    assert not S._DERIVATIVE_PASSES


def test_the_derivative_matrices_are_shared_not_copied(monkeypatch):
    """∂RNEA/∂q and ∂RNEA/∂q̇ reach the kernel as Pinocchio's own matrices (rewritten in place at
    every pass); a pass whose matrices moved stops the run with an explanation, not garbage."""
    S = compiled

    arm = flexpin.srms(payload=flexpin.Payload.paper())
    traj = flexpin.CycloidalTrajectory.paper(arm.rigid)
    x0 = np.zeros(2 * arm.nq)
    ent = S._DerivativeIO(arm, x0, np.zeros(arm.nq))
    assert ent.shared is not None
    assert ent.io[1].ctypes.data == ent.shared[0] and ent.io[2].ctypes.data == ent.shared[1]
    real = S._pinocchio_derivatives_fine
    calls = [0]

    def moved(*a):
        calls[0] += 1
        out = real(*a)
        return (out[0].copy(), out[1].copy(), *out[2:]) if calls[0] > 3 else out

    monkeypatch.setattr(S, "_pinocchio_derivatives_fine", moved)
    with pytest.raises(RuntimeError, match="moved its RNEA-derivative matrices"):
        flexpin.simulate(arm, flexpin.JointPDController(traj, 2e5, 2e6), 1.0)
    assert not S._DERIVATIVE_PASSES
    assert gc.isenabled()  # (off during the compiled steps only)


def test_the_collector_is_off_only_inside_the_compiled_steps():
    arm = flexpin.srms(payload=flexpin.Payload.paper())
    traj = flexpin.CycloidalTrajectory.paper(arm.rigid)
    seen = []
    res = flexpin.simulate(
        arm, flexpin.JointPDController(traj, 2e5, 2e6), 1.0, progress=lambda t: seen.append(gc.isenabled())
    )
    assert res.stats["compiled"] and res.status == "ok"
    assert seen and all(seen) and gc.isenabled()
    gc.disable()
    try:  # a caller's choice is kept
        flexpin.simulate(arm, flexpin.JointPDController(traj, 2e5, 2e6), 0.2)
        assert not gc.isenabled()
    finally:
        gc.enable()


def test_an_escaped_exception_is_recognised_by_its_traceback():
    """Python 3.13's ctypes reports object=None and names the function only in the message."""
    from types import SimpleNamespace

    S = compiled
    try:
        S._derivative_pass(-12345)  # (no such run: raises before the function's try)
    except KeyError as exc:
        err = exc
    ent = SimpleNamespace(error=None)
    with S._CallbackErrors(ent):
        sys.unraisablehook(
            SimpleNamespace(
                object=None,
                exc_value=err,
                exc_traceback=err.__traceback__,
                err_msg="Exception ignored on calling ctypes callback function",
            )
        )
    assert ent.error is err


def test_an_exception_that_escaped_the_callback_is_kept():
    """ctypes hands an exception raised before the callback's ``try`` (a signal handler on its
    first instruction) to sys.unraisablehook: the run keeps it for re-raising."""
    from types import SimpleNamespace

    S = compiled

    ent = SimpleNamespace(error=None)
    seen = []

    def keep(u):
        seen.append(u)

    prev = sys.unraisablehook
    sys.unraisablehook = keep
    try:
        with S._CallbackErrors(ent):
            sys.unraisablehook(SimpleNamespace(object=S._derivative_pass, exc_value=KeyboardInterrupt("x")))
            sys.unraisablehook(SimpleNamespace(object=print, exc_value=ValueError("other")))
        assert sys.unraisablehook is keep
    finally:
        sys.unraisablehook = prev
    assert isinstance(ent.error, KeyboardInterrupt)
    assert len(seen) == 1 and isinstance(seen[0].exc_value, ValueError)  # others: the previous hook
