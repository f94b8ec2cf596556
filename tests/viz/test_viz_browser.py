"""flexpin.viz in a real headless Chromium: the exported HTML over file://, the live page over loopback.

Chromium is Debian's /usr/bin/chromium driven by Playwright (never a downloaded browser); see
.ci/install-browser.sh.  Without Chromium or Playwright these tests are skipped, except in CI
(CI=true), where they fail.  Screenshots go to $FLEXPIN_REPORT_DIR (default: a temporary folder).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

import flexpin
from flexpin import viz
from flexpin.viz.scene import interpolate_rows, magnified

from _viz_runs import launch_browser
from test_viz import RUN_T, make_run

pytestmark = pytest.mark.browser

MAG = 5.0  # explicit magnification, so the expected positions below do not depend on the default
N_SEG = 10
T_LATE = 1.2  # a late keyframe time of the run (s of simulated time; 36 keyframes at 30/s)


@pytest.fixture(scope="module")
def browser(tmp_path_factory):
    ctx, p = launch_browser(tmp_path_factory, 800)
    yield ctx
    ctx.close()
    p.stop()


@pytest.fixture(scope="module")
def run():
    return make_run()


@pytest.fixture(scope="module")
def run_file(run, tmp_path_factory):
    return flexpin.save_result(run, tmp_path_factory.mktemp("vizb") / "run.npz")


@pytest.fixture(scope="module")
def report_dir(tmp_path_factory):
    d = os.environ.get("FLEXPIN_REPORT_DIR")
    path = Path(d) if d else tmp_path_factory.mktemp("report")
    path.mkdir(parents=True, exist_ok=True)
    return path


# ---------------------------------------------------------------------------- page helpers
EXPECTED = (
    [f"meshcat/flexpin/links/link{k}/visual0" for k in range(1, 7)]
    + [f"meshcat/flexpin/booms/link{j}/seg{k}" for j in (2, 3) for k in range(N_SEG)]
    + ["meshcat/flexpin/payload", "meshcat/flexpin/desired_path", "meshcat/flexpin/label"]
    + [f"meshcat/flexpin/tip_trail/piece{k}" for k in range(3)]
)

JS_MISSING = """(paths) => paths.filter(p => {
    let n = viewer.scene_tree;
    for (const k of p.split('/')) { n = n.children[k]; if (n === undefined) return true; }
    const o = n.children['<object>'];
    return !(o && o.object && (o.object.isMesh || o.object.isLine));
})"""

JS_ANIMATION = """() => ({
    duration: viewer.animator.duration,
    clips: viewer.animator.actions.length,
    tracks: viewer.animator.actions.reduce((s, a) => s + a._clip.tracks.length, 0),
})"""

JS_POSE_AT = """([t, path]) => {
    viewer.animator.pause();
    viewer.animator.seek(t);
    viewer.scene.updateMatrixWorld(true);
    let root = viewer.scene_tree, n = viewer.scene_tree;
    for (const k of ['meshcat', 'flexpin']) root = root.children[k];
    for (const k of path.split('/')) n = n.children[k];
    return [root.object.matrixWorld.elements, n.object.matrixWorld.elements];
}"""

JS_VISIBLE_AT = """([t, paths]) => {
    viewer.animator.pause();
    viewer.animator.seek(t);
    return paths.map(p => { let n = viewer.scene_tree; for (const k of p.split('/')) n = n.children[k]; return n.object.visible; });
}"""

JS_FRAME_DRAWN = "() => new Promise(r => requestAnimationFrame(() => requestAnimationFrame(() => r(true))))"


def _pose_in_arm_frame(page, t_play: float, path: str) -> np.ndarray:
    root, node = page.evaluate(JS_POSE_AT, [t_play, path])
    R = np.array(root).reshape(4, 4).T  # three.js stores matrices column by column
    N = np.array(node).reshape(4, 4).T
    return np.linalg.solve(R, N)


def _expected_segment(run, arm, t: float, link: str, k: int, deformed: bool = True) -> np.ndarray:
    """Midpoint of segment k of ``link`` at time t, from the result file alone."""
    q = interpolate_rows(run.t, run.q, np.array([t]))[0]
    q = magnified(arm, q, MAG if deformed else 0.0)
    L = next(lk.beam.length for lk in arm.links if lk.name == link)
    p, _ = arm.link_centreline(q, link, [k * L / N_SEG, (k + 1) * L / N_SEG])
    return 0.5 * (p[0] + p[1])


def _check_scene(page, run, arm, speed: float) -> None:
    missing = page.evaluate(JS_MISSING, EXPECTED)
    assert missing == [], f"objects missing from the page: {missing}"
    anim = page.evaluate(JS_ANIMATION)
    n_animated = 6 + 2 * N_SEG + 1
    n_trail = 3  # ceil(1.5 s / 0.5 s)
    assert anim["clips"] == n_animated + n_trail
    assert anim["tracks"] == 2 * n_animated + n_trail  # position + quaternion; one visibility each
    assert anim["duration"] == pytest.approx(RUN_T / speed, rel=1e-6)

    path = f"meshcat/flexpin/booms/link3/seg{N_SEG - 1}"  # the outermost segment bends the most
    first = _pose_in_arm_frame(page, 0.0, path)[:3, 3]
    late = _pose_in_arm_frame(page, T_LATE / speed, path)[:3, 3]
    exp_first = _expected_segment(run, arm, 0.0, "link3", N_SEG - 1)
    exp_late = _expected_segment(run, arm, T_LATE, "link3", N_SEG - 1)
    np.testing.assert_allclose(first, exp_first, atol=2e-3)
    np.testing.assert_allclose(late, exp_late, atol=2e-3)
    assert np.linalg.norm(late - first) > 0.1  # it moved ...
    np.testing.assert_allclose(late - first, exp_late - exp_first, atol=2e-3)
    trail = [f"meshcat/flexpin/tip_trail/piece{k}" for k in range(3)]  # appear at 0.5, 1.0, 1.5 s
    assert page.evaluate(JS_VISIBLE_AT, [0.0, trail]) == [False, False, False]
    assert page.evaluate(JS_VISIBLE_AT, [T_LATE / speed, trail]) == [True, True, False]
    assert page.evaluate(JS_VISIBLE_AT, [RUN_T / speed, trail]) == [True, True, True]
    rigid = _expected_segment(run, arm, T_LATE, "link3", N_SEG - 1, deformed=False)
    assert np.linalg.norm(late - rigid) > 0.05  # ... and it is bent, as the file says
    np.testing.assert_allclose(late - rigid, exp_late - rigid, atol=2e-3)


# ---------------------------------------------------------------------------- tests
def test_exported_html_over_file_url(browser, run, run_file, tmp_path, report_dir):
    out = tmp_path / "run.html"
    viz.export_html(run_file, out, magnification=MAG, n_segments=N_SEG)
    arm = flexpin.arm_from_description(run.meta["arm"])
    page = browser.new_page()
    requests, errors = [], []
    page.on("request", lambda r: requests.append(r.url))
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.route("**/*", lambda route: route.continue_() if route.request.url.startswith("file:") else route.abort())
    page.goto(out.as_uri())
    page.wait_for_function("window.flexpin_loaded === true && viewer.animator.actions.length > 0", timeout=30_000)
    assert errors == []
    assert [u for u in requests if not u.startswith(("file:", "data:"))] == []  # no network at all
    _check_scene(page, run, arm, speed=1.0)
    for t, name in ((0.0, "viz_html_t0.png"), (RUN_T, "viz_html_tend.png")):
        page.evaluate("(t) => { viewer.animator.pause(); viewer.animator.seek(t); viewer.set_dirty(); }", t)
        page.evaluate(JS_FRAME_DRAWN)
        page.screenshot(path=str(report_dir / name))
        assert (report_dir / name).stat().st_size > 10_000
    page.close()


def test_live_page_over_loopback(browser, run, run_file):
    import socket

    arm = flexpin.arm_from_description(run.meta["arm"])
    speed = 2.0
    with socket.socket() as busy:  # the requested port is taken: the CLI moves on
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        proc = subprocess.Popen(
            [
                sys.executable,
                "-X",
                "faulthandler",  # (SIGABRT on a hang below dumps every thread's stack to stderr)
                "-m",
                "flexpin.cli",
                "view",
                str(run_file),
                "--port",
                str(port),
                "--speed",
                str(speed),
                "--magnification",
                str(MAG),
                "--segments",
                str(N_SEG),
                "--hold",
                "120",
            ],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        lines, errors, url = [], [], None
        try:
            got_url = threading.Event()

            def read():
                for line in proc.stdout:
                    lines.append(line)
                    if "open http://" in line:
                        got_url.set()

            def read_errors():  # (a full stderr pipe would block the process's exit)
                for line in proc.stderr:
                    errors.append(line)

            threading.Thread(target=read, daemon=True).start()
            threading.Thread(target=read_errors, daemon=True).start()
            assert got_url.wait(60), f"no URL printed: {lines} / {''.join(errors)}"
            url = lines[-1].split("open ", 1)[1].split()[0]
            assert url.startswith("http://127.0.0.1:") and not url.startswith(f"http://127.0.0.1:{port}/")
            assert any(f"port {port} is in use" in x for x in lines)
            page = browser.new_page()
            page.goto(url)
            # the scene arrives over the websocket: wait until all of it is there
            page.wait_for_function(
                "([paths, n]) => window.viewer && viewer.animator.actions.length === n && ("
                + JS_MISSING
                + ")(paths).length === 0",
                arg=[EXPECTED, 6 + 2 * N_SEG + 1 + 3],
                timeout=30_000,
            )
            _check_scene(page, run, arm, speed=speed)
            page.close()
        finally:
            proc.send_signal(signal.SIGINT)  # Ctrl-C: the CLI stops its server and exits 0
            try:
                rc = proc.wait(20)
            except subprocess.TimeoutExpired:
                proc.send_signal(signal.SIGABRT)  # the stacks of the hang, then the process ends
                try:
                    rc = proc.wait(10)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    rc = proc.wait()
    time.sleep(0.2)  # (the reader threads' last lines)
    assert rc == 0, f"flexpin view exited with {rc} after Ctrl-C; its stderr:\n{''.join(errors)[-6000:]}"


def test_paper_length_run_screenshots(browser, report_dir, tmp_path):
    """The paper's manoeuvre (every joint 0 → 0.4 rad in 20 s) under joint PD: t = 0 and t = 20 s.

    Joint PD stands in for the paper's controllers here; the pictures are the point.
    """
    run = make_run(t_final=20.0, T=20.0, theta=0.4)
    out = tmp_path / "paper.html"
    info = viz.export_html(run, out, title="paper manoeuvre, joint PD")
    page = browser.new_page()
    page.goto(out.as_uri())
    page.wait_for_function("window.flexpin_loaded === true && viewer.animator.actions.length > 0", timeout=30_000)
    assert page.evaluate("viewer.animator.duration") == pytest.approx(20.0)
    for t, name in ((0.0, "viz_paper_t0.png"), (20.0, "viz_paper_t20.png")):
        page.evaluate("(t) => { viewer.animator.pause(); viewer.animator.seek(t); viewer.set_dirty(); }", t)
        page.evaluate(JS_FRAME_DRAWN)
        page.screenshot(path=str(report_dir / name))
    page.close()
    assert info["frames"] == 601
