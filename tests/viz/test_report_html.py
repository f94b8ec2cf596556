"""flexpin.viz.report_html without a browser: the Markdown subset, the error plot, the page's parts and
its size (the page in Chromium: test_report_browser.py)."""

from __future__ import annotations

import re

import numpy as np
import pytest

import flexpin
from flexpin.viz import report_html as viz_report
from flexpin.viz.meshcat_server import viewer_js

from test_viz import make_run


@pytest.fixture(scope="module")
def run_file(tmp_path_factory):
    r = make_run()
    r.meta.update(controller="joint PD")
    return flexpin.save_result(r, tmp_path_factory.mktemp("rh") / "run.npz")


def test_markdown_subset():
    md = (
        "# T\n\nA *b* **c** `d`.\n\n| h1 | h2 |\n|---|---|\n| `x` | 1 |\n\n1. **one** first\n2. two\n\n"
        "![Cap](f.png)\n\n*Cap.*\n\nafter\n"
    )
    out = viz_report.markdown_to_html(md, image=lambda s: "data:" + s, after_image=lambda s: f"<i>{s}</i>")
    assert "<h1>T</h1>" in out
    assert "<p>A <em>b</em> <strong>c</strong> <code>d</code>.</p>" in out
    assert "<thead><tr><th>h1</th><th>h2</th></tr></thead>" in out and "<td><code>x</code></td>" in out
    assert "<ol><li><strong>one</strong> first</li><li>two</li></ol>" in out
    assert re.search(
        r'<figure class="fig"><img src="data:f.png" alt="Cap"><figcaption>Cap.</figcaption></figure>\s*'
        r"<i>f.png</i>",
        out,
    )
    assert "<p>after</p>" in out
    assert "<p><script>" not in viz_report.markdown_to_html("<script>x</script>")  # escaped


def test_error_plot_axis_and_cursor(run_file):
    r = flexpin.load_result(run_file)
    svg, axis = viz_report.error_svg(r, "p0")
    assert svg.startswith('<svg id="p0"') and svg.count("<polyline") == 3 and 'class="cursor"' in svg
    assert axis["t0"] == 0.0 and axis["t1"] == pytest.approx(1.5) and axis["w"] > 0
    # the plotted extreme is the run's largest position error component
    e = r.tip_pose[:, :3] - r.extra["rho_d"][:, :3]
    lim = np.abs(e).max()
    assert (f"{lim:+.3g}" if 1e-2 <= lim < 1e3 else f"{lim:+.2e}") in svg


def test_page_parts_and_size(run_file, tmp_path):
    png = tmp_path / "f.png"
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(2, 1))
    fig.savefig(png)
    plt.close(fig)
    md = "# R\n\n![F](f.png)\n\n*F.*\n"
    other = tmp_path / "other.npz"
    other.write_bytes(run_file.read_bytes())
    info = viz_report.write_report_html(
        tmp_path / "r.html", md, tmp_path, {"f.png": [run_file, run_file], "nofig.png": [other]}
    )
    page = (tmp_path / "r.html").read_text(encoding="utf-8")
    assert [r["name"] for r in info["replays"]] == ["run", "other"]  # the repeated run once
    assert "<h2>Replays</h2>" in page  # a run without its figure: at the end
    assert page.count(viewer_js()[2000:2300]) == 1  # one viewer bundle
    assert info["bytes"] == (tmp_path / "r.html").stat().st_size
    assert "viz-test: joint PD, payload 15000 kg" in page  # meta name, controller, payload
    # nothing is fetched: no src/href other than data: URIs and in-page anchors
    assert not re.findall(r'(?:src|href)="(?!data:|#)[^"]*"', page)
    with pytest.raises(flexpin.InputError, match="missing.png"):
        viz_report.write_report_html(tmp_path / "x.html", "![M](missing.png)", tmp_path)


def test_run_label():
    r = make_run(t_final=0.1)
    assert viz_report.run_label(r) == "viz-test: payload 15000 kg"
    r.meta["controller"] = "pd"
    assert viz_report.run_label(r, with_name=False) == "pd, payload 15000 kg"
    r.meta = {}
    assert viz_report.run_label(r, "file") == "file"
