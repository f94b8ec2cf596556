"""Runs for the tests of tests/viz: a short SRMS run under joint PD (tests/test_viz.py) and a
synthetic UR5 run (the viewer only needs t, q and meta; no simulation of the 3 000 rad/s forearm)."""

from __future__ import annotations

import os
import shutil

import numpy as np

import flexpin

CHROMIUM = shutil.which("chromium") or ("/usr/bin/chromium" if os.path.exists("/usr/bin/chromium") else None)
FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--enable-unsafe-swiftshader",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]


def browser_missing() -> str | None:
    """Why the browser tests cannot run here (None when they can)."""
    if CHROMIUM is None:
        return "Debian's chromium is not installed (bash .ci/install-browser.sh)"
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        return "Playwright's Python package is not installed (pip install -e '.[test]')"
    return None


def launch_browser(tmp_path_factory, height: int):
    """A headless Chromium context on a fresh profile, for a module-scoped fixture to yield
    (skipped where there is no browser, failed in CI); ``close()`` it after."""
    import pytest

    why = browser_missing()
    if why:
        if os.environ.get("CI") == "true":
            pytest.fail(f"browser tests must run in CI: {why}")
        pytest.skip(why)
    from playwright.sync_api import sync_playwright

    profile = tmp_path_factory.mktemp("chromium-profile")
    p = sync_playwright().start()
    # a persistent context on a fresh, empty profile folder = a fresh --user-data-dir
    ctx = p.chromium.launch_persistent_context(
        str(profile), executable_path=CHROMIUM, args=FLAGS, headless=True, viewport={"width": 1280, "height": height}
    )
    return ctx, p


def ur5_run(urdf_path: str, t_final: float = 2.0, n: int = 41) -> flexpin.Result:
    """A made-up UR5 motion with its forearm flexible: joints ramp by 0.6 rad, the forearm's
    first bending modes swing at 2 Hz (amplitudes of a few mm, magnified by the viewer)."""
    from conftest import ur5_beam  # (tests/conftest.py, on pytest's pythonpath)

    arm = flexpin.FlexibleArm.from_urdf(urdf_path, ee_frame="tool0", flexible={"forearm_link": ur5_beam()})
    t = np.linspace(0.0, t_final, n)
    q = np.zeros((n, arm.nq))
    s = t / t_final
    q[:, : arm.n_joints] = 0.6 * (s - np.sin(2 * np.pi * s) / (2 * np.pi))[:, None] * np.array([1, -0.5, 0.8, 0, 1, 0])
    q[:, arm.n_joints] = 2e-3 * np.sin(2 * np.pi * 2.0 * t)  # v_1
    q[:, arm.n_joints + 2] = 1e-3 * np.cos(2 * np.pi * 2.0 * t)  # w_1
    z = np.zeros((n, 2 * arm.nq))
    tip = np.array([arm.tip_pose(qq) for qq in q])
    return flexpin.Result(
        t=t,
        q=q,
        v=np.zeros_like(q),
        z=z,
        tau=np.zeros((n, arm.n_joints)),
        tip_pose=tip,
        tip_velocity=np.zeros((n, 6)),
        t_end=float(t[-1]),
        meta={"arm": arm.describe(), "name": "ur5-synthetic", "controller": "none (kinematic)"},
    )
