"""flexpin.viz.multi without a browser: several runs in one scene, the CLI, the live server.
(The same scenes in Chromium: test_report_browser.py::test_two_runs_in_one_scene.)"""

from __future__ import annotations

import re
import urllib.request

import numpy as np
import pytest

import flexpin
from flexpin import viz
from flexpin.viz import multi as viz_multi
from flexpin.cli import main
from flexpin.viz.meshcat_server import RecordingWindow, import_meshcat

from test_viz import make_run


@pytest.fixture(scope="module")
def two(tmp_path_factory):
    d = tmp_path_factory.mktemp("multi")
    out = []
    for name, theta in (("a", 0.05), ("b", 0.1)):
        r = make_run(theta=theta)
        r.meta.update(name=name, controller="joint PD")
        out.append(flexpin.save_result(r, d / f"{name}.npz"))
    return out


def _draw(paths, layout, **kw):
    runs = viz_multi._load_all(paths, 30.0, kw.pop("magnification", None), 10, kw.pop("strain", False))
    vis = import_meshcat().Visualizer(window=RecordingWindow())
    return viz_multi.draw_many(vis, runs, layout=layout), runs, vis


def test_offset_and_overlay(two):
    info, runs, _ = _draw(two, "offset")
    per_run = 2 * (6 + 20 + 1) + 3  # pose tracks + trail visibility
    assert info["n_tracks"] == 2 * per_run
    assert info["duration"] == pytest.approx(1.5)
    assert np.linalg.norm(info["offsets"][0]) == 0 and np.linalg.norm(info["offsets"][1]) > 10
    assert info["labels"] == ["a: joint PD, payload 15000 kg", "b: joint PD, payload 15000 kg"]
    # one magnification for both: the smaller of their defaults
    own = [
        viz.default_magnification(flexpin.arm_from_description(r.meta["arm"]), r.q)
        for r in map(flexpin.load_result, two)
    ]
    assert info["magnification"] == min(own) == runs[1][1].magnification
    info2, _, _ = _draw(two, "overlay")
    assert all(np.linalg.norm(o) == 0 for o in info2["offsets"])


def test_one_strain_scale_for_all_runs(two):
    info, runs, _ = _draw(two, "overlay", strain=True)
    fields = [f for *_, f in runs]
    assert fields[0].vmax == fields[1].vmax == info["vmax"] == max(f.peak for f in fields)
    assert info["n_tracks"] == 2 * (2 * 27 + 3 + 20)  # + one colour track per segment


def test_bad_layout(two):
    with pytest.raises(flexpin.InputError, match="layout"):
        _draw(two, "stacked")


def test_cli_two_runs_html(two, tmp_path, capsys):
    out = tmp_path / "two.html"
    assert main(["view", str(two[0]), str(two[1]), "--html", str(out), "--layout", "overlay", "--strain"]) == 0
    msg = capsys.readouterr().out
    assert re.search(r"wrote .*two\.html \(\d+\.\d\d MB, 2 runs, overlay, deflections ×\d+", msg)
    page = out.read_text(encoding="utf-8")
    assert "a: joint PD, payload 15000 kg" in page and "flexpin-legend" in page


def test_cli_one_run_is_unchanged(two, tmp_path, capsys):
    """`flexpin view A.npz --html` prints what it always did and draws no strain unless asked."""
    out = tmp_path / "one.html"
    assert main(["view", str(two[0]), "--html", str(out)]) == 0
    msg = capsys.readouterr().out
    assert re.fullmatch(
        r"wrote \S+one\.html \(\d+\.\d\d MB, 46 keyframes at 30/s, deflections ×\d+, "
        r"plays 1\.50 s\)\n",
        msg,
    )
    assert "flexpin-legend" not in out.read_text(encoding="utf-8")


def test_live_server_for_two_runs(two):
    live = viz_multi.play_many(two, layout="offset")
    try:
        assert live.url.startswith("http://127.0.0.1:")
        with urllib.request.urlopen(live.url, timeout=10) as r:
            assert r.status == 200
        assert live.info["n_tracks"] == 2 * (2 * 27 + 3)
    finally:
        live.close()
