"""Stand-ins for flexpin.experiment.cases.run_case/write_case used by the scenario/fault tests.

The fakes return a small but complete Result so that the plumbing (validation, files, exit
codes, signals) is tested without simulating; tests that need the real controllers skip when
flexpin.experiment is missing.
"""

from __future__ import annotations

import importlib

import numpy as np

from flexpin.sim.files import atomic_write_text
from flexpin.sim.result import Result, save_result


def fake_result(
    arm, t_end: float = 1.0, status: str = "ok", message: str = "", dt: float = 0.1, name: str = "fake"
) -> Result:
    """A Result of the right shapes for ``arm`` with samples 0 … t_end."""
    t = np.arange(0.0, t_end + 0.5 * dt, dt)
    n, nj = arm.nq, arm.n_joints
    q = np.zeros((len(t), n))
    q[:, :nj] = np.outer(t, np.full(nj, 0.01))
    return Result(
        t,
        q,
        np.zeros_like(q),
        np.zeros((len(t), 10)),
        np.zeros((len(t), nj)),
        np.zeros((len(t), 6)),
        np.zeros((len(t), 6)),
        status,
        message,
        float(t[-1]),
        {"n_steps": len(t)},
        {"name": name, "arm": arm.describe()},
    )


class FakeExperiment:
    """Records run_case calls; ``behaviour(kwargs) -> Result`` decides what a run returns."""

    def __init__(self):
        self.calls = []
        self.behaviour = lambda kw: fake_result(kw["arm"], min(kw["t_final"], 1.0), name=kw["name"])

    def run_case(self, controller, **kw):
        kw["controller"] = controller
        self.calls.append(kw)
        return self.behaviour(kw)

    def write_case(self, result, out_dir, name):
        from pathlib import Path

        out_dir = Path(out_dir)
        npz = save_result(result, out_dir / f"{name}.npz")
        rows = ["t,ex"] + [f"{ti:.6g},0" for ti in result.t]
        csv = atomic_write_text(out_dir / f"{name}_errors.csv", "\n".join(rows) + "\n")
        return {"npz": npz, "csv": csv}


def install(monkeypatch, gains_check: bool = False) -> FakeExperiment:
    """Route flexpin.experiment.run_case/write_case to a FakeExperiment (module faked if absent).

    ``gains_check`` False also skips the up-front design of the paper's gains (≈ 1 s per case,
    the controllers' own validation, tested where it matters) to keep the plumbing tests fast.
    """
    fake = FakeExperiment()
    if not gains_check:
        # (the module, not the function ``flexpin.scenario.checks`` that the package exports)
        monkeypatch.setattr(importlib.import_module("flexpin.scenario.checks"), "_check_gains", lambda *a, **k: None)
    # flexpin.scenario's runs call run_case/write_case through the module flexpin.experiment.cases
    cases = importlib.import_module("flexpin.experiment.cases")
    monkeypatch.setattr(cases, "run_case", fake.run_case)
    monkeypatch.setattr(cases, "write_case", fake.write_case)
    return fake


def has_experiment() -> bool:
    """True (kept for the tests that asked before flexpin.experiment existed)."""
    return True
