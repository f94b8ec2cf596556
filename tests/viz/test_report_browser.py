"""report.html, several runs in one scene and the UR5's meshes in a real headless Chromium, offline.

Chromium is Debian's /usr/bin/chromium driven by Playwright over file:// URLs with every other
request aborted (see tests/test_viz_browser.py); without it these tests are skipped, except in CI
(CI=true), where they fail.  Screenshots go to $FLEXPIN_REPORT_DIR (default: a temporary folder).
"""

from __future__ import annotations

import io
import os
import warnings
from pathlib import Path

import numpy as np
import pytest

import flexpin
from flexpin import viz
from flexpin.viz import multi as viz_multi
from flexpin.viz import report_html as viz_report
from flexpin.viz.scene import interpolate_rows, magnified
from flexpin.viz.strain import strain_field

from _viz_runs import launch_browser, ur5_run
from test_viz import make_run

pytestmark = pytest.mark.browser

N_SEG = viz.DEFAULT_SEGMENTS


# ---------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def browser(tmp_path_factory):
    ctx, p = launch_browser(tmp_path_factory, 900)
    yield ctx
    ctx.close()
    p.stop()


@pytest.fixture(scope="module")
def report_dir(tmp_path_factory):
    d = os.environ.get("FLEXPIN_REPORT_DIR")
    path = Path(d) if d else tmp_path_factory.mktemp("report")
    path.mkdir(parents=True, exist_ok=True)
    return path


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """Two short SRMS runs under joint PD (0.05 and 0.1 rad manoeuvres), saved with a controller name."""
    d = tmp_path_factory.mktemp("runs")
    out = []
    for name, theta in (("small", 0.05), ("large", 0.1)):
        r = make_run(theta=theta)
        r.meta.update(name=name, controller="joint PD")
        out.append((r, flexpin.save_result(r, d / f"{name}.npz")))
    return out


@pytest.fixture(scope="module")
def report(runs, tmp_path_factory):
    """report.html of a small Markdown report: a table, one figure, the two runs replayed under it."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    d = tmp_path_factory.mktemp("rep")
    r = runs[0][0]
    fig, ax = plt.subplots(figsize=(6, 3))
    ax.plot(r.t, r.tip_pose[:, :3] - r.extra["rho_d"][:, :3])
    fig.savefig(d / "fig_err.png", dpi=80)
    plt.close(fig)
    md = (
        "# A report\n\nSome **text** with `code`.\n\n| run | x (m) |\n|---|---|\n| `small` | 0.1 |\n\n"
        "![The errors](fig_err.png)\n\n*The errors.*\n\n## After\n\nThe end.\n"
    )
    info = viz_report.write_report_html(d / "report.html", md, d, {"fig_err.png": [p for _, p in runs]})
    return d / "report.html", info


def _open(browser, path: Path):
    page = browser.new_page()
    requests, errors = [], []
    page.on("request", lambda r: requests.append(r.url))
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.route("**/*", lambda route: route.continue_() if route.request.url.startswith("file:") else route.abort())
    page.goto(path.as_uri())
    page.wait_for_function("window.flexpin_loaded === true", timeout=60_000)
    assert errors == []
    assert [u for u in requests if not u.startswith(("file:", "data:"))] == []  # no network at all
    return page


def _not_blank(png: bytes, min_colors: int = 40) -> None:
    from PIL import Image

    img = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=float)
    colors = len(np.unique(img.reshape(-1, 3), axis=0))
    assert colors >= min_colors and img.std() > 5.0, f"blank image: {colors} colours, std {img.std():.1f}"


JS_FRAME_DRAWN = "() => new Promise(r => requestAnimationFrame(() => requestAnimationFrame(() => r(true))))"

JS_SEG = """([i, root, link, k, t]) => {
    const r = flexpin_replays[i];
    if (t !== null) r.seek(t);
    r.viewer.scene.updateMatrixWorld(true);
    let n = r.viewer.scene_tree;
    for (const p of root.concat(['booms', link, 'seg' + k])) n = n.children[p];
    const c = n.children['<object>'].object.material.color;
    return [c.r, c.g, c.b];
}"""

JS_CURSOR = "(i) => parseFloat(document.querySelector('#replay-' + i + ' line.cursor').getAttribute('x1'))"


# ---------------------------------------------------------------------------- report.html
def _check_every_figure_and_replay(page, n_figs: int, n_replays: int, report_dir: Path, tag: str) -> None:
    figs = page.locator("figure.fig img")
    assert figs.count() == n_figs
    for k in range(n_figs):
        img = figs.nth(k)
        assert img.evaluate("(e) => e.complete && e.naturalWidth > 100 && e.src.startsWith('data:image/png')")
        img.scroll_into_view_if_needed()
        _not_blank(img.screenshot())
    assert page.evaluate("flexpin_replays.length") == n_replays
    assert page.locator("section.replay").count() == n_replays
    for i in range(n_replays):
        pane = page.locator(f"#replay-{i} .replay-pane")
        pane.scroll_into_view_if_needed()
        page.evaluate("(i) => flexpin_replays[i].seek(flexpin_replays[i].spec.duration * 0.6)", i)
        page.evaluate(JS_FRAME_DRAWN)
        shot = page.locator(f"#replay-{i}").screenshot(path=str(report_dir / f"{tag}_replay{i}.png"))
        _not_blank(pane.screenshot(), min_colors=200)
        assert len(shot) > 10_000


def test_report_html_renders_offline(browser, report, runs, report_dir):
    path, info = report
    assert info["figures"] == 1 and [r["name"] for r in info["replays"]] == ["small", "large"]
    page = _open(browser, path)
    assert page.locator("h1").inner_text() == "A report"
    assert page.locator("table td code").first.inner_text() == "small"
    _check_every_figure_and_replay(page, 1, 2, report_dir, "report")
    # each replay comes right after the figure, labelled with the run's controller
    heads = page.locator(".replay-head").all_inner_texts()
    assert "small: joint PD" in heads[0] and "large: joint PD" in heads[1]
    assert page.locator(".replay-legend .flexpin-legend").count() == 2
    # one viewer bundle for the page, not one per replay
    from flexpin.viz.meshcat_server import viewer_js

    js = viewer_js()
    assert path.read_text(encoding="utf-8").count(js[1000:1200]) == 1
    page.close()


def test_strain_colours_follow_the_run(browser, report, runs):
    """The colour of a boom segment at two keyframes is the colour map of its |M| at those times."""
    path, _ = report
    run, _ = runs[1]
    arm = flexpin.arm_from_description(run.meta["arm"])
    _, frames = viz.prepare(run, arm, fps=viz_report.REPORT_FPS)
    field = strain_field(arm, run.t, run.q, frames.times, N_SEG)
    page = _open(browser, path)
    got = {}
    for kf in (3, len(frames.times) // 2):
        t = float(frames.times[kf] - frames.times[0])
        for link, k in (("link2", 0), ("link3", 4)):
            rgb = page.evaluate(JS_SEG, [1, ["meshcat", "flexpin"], link, k, t])
            np.testing.assert_allclose(rgb, field.colors(link)[kf, k], atol=2e-3)
            got[(kf, link, k)] = rgb
    a, b = got[(3, "link2", 0)], got[(len(frames.times) // 2, "link2", 0)]
    assert np.abs(np.subtract(a, b)).max() > 0.05, "the strain colours do not change over time"
    page.close()


def test_slider_moves_the_replay_and_the_plot_cursor(browser, report, runs, report_dir):
    path, _ = report
    run, _ = runs[0]
    page = _open(browser, path)
    sel = "#replay-0"
    page.locator(sel).scroll_into_view_if_needed()
    axis = page.evaluate("flexpin_replays[0].spec.axis")
    x_start = page.evaluate(JS_CURSOR, 0)
    assert x_start == pytest.approx(axis["x0"], abs=0.01)
    arm = flexpin.arm_from_description(run.meta["arm"])
    poses = []
    for t in (0.4, 1.2):
        page.locator(f"{sel} input.time").fill(str(t))  # a user's drag: 'input' events
        x = page.evaluate(JS_CURSOR, 0)
        assert x == pytest.approx(axis["x0"] + axis["w"] * (t - axis["t0"]) / (axis["t1"] - axis["t0"]), abs=0.02)
        assert page.evaluate("flexpin_replays[0].viewer.animator.actions[0].time") == pytest.approx(t, abs=1e-6)
        assert page.locator(f"{sel} .tlabel").inner_text() == f"t = {t:.2f} s"
        poses.append(
            page.evaluate("""() => { const v = flexpin_replays[0].viewer; v.scene.updateMatrixWorld(true);
            let n = v.scene_tree; for (const p of ['meshcat','flexpin','booms','link3','seg9']) n = n.children[p];
            return Array.from(n.object.matrixWorld.elements.slice(12, 15)); }""")
        )
    assert np.linalg.norm(np.subtract(poses[1], poses[0])) > 0.05  # the arm moved with the slider
    # and the replay's position at t = 1.2 s is the run's (magnification of the replay)
    mag = page.evaluate("""() => parseFloat(document.querySelector('#replay-0 .replay-head').innerText
                            .split('×')[1])""")
    q = magnified(arm, interpolate_rows(run.t, run.q, np.array([1.2]))[0], mag)
    L = arm.links[1].beam.length
    p, _ = arm.link_centreline(q, "link3", [0.9 * L, L])
    root = np.array(
        page.evaluate("""() => { const v = flexpin_replays[0].viewer;
        return Array.from(v.scene_tree.children['meshcat'].children['flexpin'].object.matrixWorld.elements); }""")
    )
    R = root.reshape(4, 4).T
    np.testing.assert_allclose(np.linalg.solve(R, np.r_[poses[1], 1.0])[:3], 0.5 * (p[0] + p[1]), atol=3e-3)
    page.locator(f"{sel}").screenshot(path=str(report_dir / "report_slider_t1.2.png"))
    # playing moves the cursor by itself
    page.locator(f"{sel} input.time").fill("0")
    page.locator(f"{sel} button.play").click()
    page.wait_for_timeout(700)
    assert page.evaluate(JS_CURSOR, 0) > axis["x0"] + 5
    assert float(page.locator(f"{sel} input.time").input_value()) > 0.1
    page.close()


def test_reproduce_writes_report_html(browser, tmp_path, report_dir):
    """The hook: `reproduce` (0.3 s runs, no diagnostics) writes report.html with every figure (the
    paper's and the linear analysis') and a replay of each of the five paper runs."""
    from flexpin import experiment

    from flexpin.experiment.passivity_report import FIGURES

    summary = experiment.reproduce(tmp_path, t_final=0.3, jobs=1, progress=False, diagnostics=False)
    path = tmp_path / "report.html"
    assert path.is_file()
    page = _open(browser, path)
    # the paper's six figures (each with a replay of its runs) and the four of "Passivity and modes"
    assert len(summary["figures"]) == 6 and len(FIGURES) == 4
    _check_every_figure_and_replay(page, 10, 5, report_dir, "reproduce")
    assert page.locator("table").count() >= 4
    assert "The paper's claims" in page.locator("h2").first.inner_text()
    page.close()


# ---------------------------------------------------------------------------- several runs
JS_POSE = """([path, t]) => {
    viewer.animator.pause(); viewer.animator.seek(t); viewer.scene.updateMatrixWorld(true);
    let root = viewer.scene_tree.children['meshcat'].children['flexpin'], n = viewer.scene_tree;
    for (const k of path.split('/')) n = n.children[k];
    return [root.object.matrixWorld.elements, n.object.matrixWorld.elements];
}"""


@pytest.mark.parametrize("layout", ["offset", "overlay"])
def test_two_runs_in_one_scene(browser, runs, tmp_path, report_dir, layout):
    from flexpin.cli import main

    (ra, pa), (rb, pb) = runs
    out = tmp_path / f"two_{layout}.html"
    assert main(["view", str(pa), str(pb), "--html", str(out), "--layout", layout, "--magnification", "5"]) == 0
    page = _open(browser, out)
    anim = page.evaluate("() => ({n: viewer.animator.actions.length, d: viewer.animator.duration})")
    per_run = 6 + 2 * N_SEG + 1 + 3  # links, segments, payload; 3 trail pieces
    assert anim["n"] == 2 * per_run and anim["d"] == pytest.approx(1.5, rel=1e-6)  # one shared animation
    arm = flexpin.arm_from_description(ra.meta["arm"])
    info_offsets = []
    for i, run in enumerate((ra, rb)):
        root, node = page.evaluate(JS_POSE, [f"meshcat/flexpin/run{i}/booms/link3/seg{N_SEG - 1}", 1.2])
        T = np.linalg.solve(np.array(root).reshape(4, 4).T, np.array(node).reshape(4, 4).T)
        q = magnified(arm, interpolate_rows(run.t, run.q, np.array([1.2]))[0], 5.0)
        L = arm.links[1].beam.length
        p, _ = arm.link_centreline(q, "link3", [(N_SEG - 1) * L / N_SEG, L])
        info_offsets.append(T[:3, 3] - 0.5 * (p[0] + p[1]))
    np.testing.assert_allclose(info_offsets[0], 0.0, atol=3e-3)
    if layout == "overlay":
        np.testing.assert_allclose(info_offsets[1], 0.0, atol=3e-3)  # same base
        faded = page.evaluate("""() => viewer.scene_tree.children['meshcat'].children['flexpin'].children['run1']
            .children['booms'].children['link2'].children['seg0'].children['<object>'].object.material.opacity""")
        assert faded == pytest.approx(viz_multi.OVERLAY_OPACITY)
        n_desired = page.evaluate("""() => ['run0', 'run1'].filter(r => viewer.scene_tree.children['meshcat']
            .children['flexpin'].children[r].children['desired_path'] !== undefined).length""")
        assert n_desired == 1  # the desired path drawn once
    else:
        assert np.linalg.norm(info_offsets[1]) > 10.0  # side by side
        np.testing.assert_allclose(info_offsets[1][1], 0.0, atol=3e-3)  # on the same level
    page.evaluate("viewer.set_dirty()")
    page.evaluate(JS_FRAME_DRAWN)
    page.screenshot(path=str(report_dir / f"two_runs_{layout}.png"))
    _not_blank(page.screenshot(), min_colors=200)
    assert "small: joint PD" in page.locator("#flexpin-caption").inner_text()
    page.close()


# ---------------------------------------------------------------------------- any robot's meshes
JS_MESHES = """(links) => links.map(l => {
    let n = viewer.scene_tree.children['meshcat'].children['flexpin'].children['links'].children[l];
    if (!n) return 0;
    let c = 0;
    n.object.traverse(o => { if (o.isMesh) c++; });
    return c;
})"""

UR5_LINKS = [
    "base_link",
    "shoulder_link",
    "upper_arm_link",
    "forearm_link",
    "wrist_1_link",
    "wrist_2_link",
    "wrist_3_link",
]


def test_ur5_meshes_in_chromium(browser, ur5_urdf, tmp_path, report_dir):
    from flexpin.cli import main

    run = flexpin.save_result(ur5_run(ur5_urdf), tmp_path / "ur5.npz")
    out = tmp_path / "ur5.html"
    assert main(["view", str(run), "--html", str(out), "--strain"]) == 0
    page = _open(browser, out)
    page.wait_for_function(f"({JS_MESHES})({UR5_LINKS!r}).every(c => c > 0)", timeout=60_000)
    page.evaluate("(t) => { viewer.animator.pause(); viewer.animator.seek(t); viewer.set_dirty(); }", 1.0)
    page.evaluate(JS_FRAME_DRAWN)
    page.screenshot(path=str(report_dir / "ur5_view.png"))
    _not_blank(page.screenshot(), min_colors=200)
    page.close()


def test_ur5_with_a_missing_mesh_in_chromium(browser, ur5_urdf, tmp_path, report_dir):
    text = Path(ur5_urdf).read_text().replace("meshes/ur5/visual/wrist1.dae", "meshes/ur5/visual/GONE.dae")
    urdf = tmp_path / "ur5_gone.urdf"
    urdf.write_text(text)
    run = flexpin.save_result(ur5_run(str(urdf)), tmp_path / "ur5_gone.npz")
    out = tmp_path / "ur5_gone.html"
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        viz.export_html(run, out)
    mine = [w for w in rec if "GONE.dae" in str(w.message)]
    assert len(mine) == 1
    page = _open(browser, out)
    page.wait_for_function(f"({JS_MESHES})({UR5_LINKS!r}).every(c => c > 0)", timeout=60_000)
    page.evaluate(JS_FRAME_DRAWN)
    page.screenshot(path=str(report_dir / "ur5_missing_mesh.png"))
    page.close()
