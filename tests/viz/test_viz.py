"""flexpin.viz without a browser: what is drawn where, the HTML file, the CLI's errors, the server."""

from __future__ import annotations

import re
import socket
import urllib.request

import numpy as np
import pytest

import flexpin
from flexpin import viz
from flexpin.cli import main
from flexpin.viz.scene import arm_drawing, default_magnification, frame_times, magnified, peak_deflection

#: The test run: every joint 0 → 0.05 rad in 1.5 s (a quick manoeuvre that bends the booms).
RUN_T, RUN_THETA = 1.5, 0.05


def make_run(t_final: float = RUN_T, T: float = RUN_T, theta: float = RUN_THETA) -> flexpin.Result:
    """A short SRMS run under joint PD, written the way experiment runs are (meta arm, rho_d)."""
    arm = flexpin.srms(payload=flexpin.Payload.paper())
    traj = flexpin.CycloidalTrajectory(arm.rigid, np.full(6, theta), T)
    Kp, Kd = 1e5, 1e6

    def torque(t, q, v):
        th, thd, _ = traj.joint(t)
        return Kp * (th - q[:6]) + Kd * (thd - v[:6])

    r = flexpin.simulate(arm, torque, t_final, meta={"arm": arm.describe(), "name": "viz-test"})
    r.extra["rho_d"] = np.array([traj(t).rho for t in r.t])
    assert r.ok, r.message
    return r


@pytest.fixture(scope="module")
def run():
    return make_run()


@pytest.fixture(scope="module")
def run_file(run, tmp_path_factory):
    return flexpin.save_result(run, tmp_path_factory.mktemp("viz") / "run.npz")


@pytest.fixture(scope="module")
def arm(run):
    return flexpin.arm_from_description(run.meta["arm"])


# ---------------------------------------------------------------------------- scene content
def test_drawing_has_every_link_segment_and_payload(arm):
    d = arm_drawing(arm, n_segments=7)
    assert list(d.links) == [f"link{k}" for k in range(1, 7)]
    assert d.animated_paths == (
        [f"flexpin/links/link{k}" for k in range(1, 7)]
        + [f"flexpin/booms/link2/seg{k}" for k in range(7)]
        + [f"flexpin/booms/link3/seg{k}" for k in range(7)]
        + ["flexpin/payload"]
    )
    # the boom cylinders of the URDF are replaced by the segments (radius taken from them);
    # the joint housings of links 2-3 stay as rigid visuals
    assert {(v.link, v.index) for v in d.visuals if v.link in ("link2", "link3")} == {("link2", 0), ("link3", 0)}
    assert [b.radius for b in d.booms] == pytest.approx([0.1651, 0.1651])
    assert d.payload == (10.0, 2.0)


def test_segments_follow_the_deformed_centreline(arm, run):
    d = arm_drawing(arm, n_segments=10)
    q = run.q[-1]
    poses, tip = d.poses(q)
    for b in d.booms:
        p, _ = arm.link_centreline(q, b.link, b.stations)
        for k in range(b.n_segments):
            T = poses[f"flexpin/booms/{b.link}/seg{k}"]
            np.testing.assert_allclose(T[:3, 3], 0.5 * (p[k] + p[k + 1]), atol=1e-12)
            chord = (p[k + 1] - p[k]) / np.linalg.norm(p[k + 1] - p[k])
            np.testing.assert_allclose(T[:3, 0], chord, atol=1e-12)
            np.testing.assert_allclose(T[:3, :3].T @ T[:3, :3], np.eye(3), atol=1e-12)
    # the payload frame is the end effector, which is where the result says the tip is
    np.testing.assert_allclose(poses["flexpin/payload"][:3, 3], run.tip_pose[-1, :3], atol=1e-9)
    np.testing.assert_allclose(tip, run.tip_pose[-1, :3], atol=1e-9)
    # the outboard link hangs on the tip of the last boom
    np.testing.assert_allclose(
        poses["flexpin/links/link4"][:3, 3], arm.link_centreline(q, "link3", [7.06])[0][0], atol=1e-9
    )


def test_magnification_scales_the_deflection_only(arm, run):
    d = arm_drawing(arm, n_segments=4)
    q = run.q[-1]
    rigid = q.copy()
    rigid[6:] = 0
    base = d.poses(rigid)[0]["flexpin/booms/link3/seg3"][:3, 3]
    one = d.poses(magnified(arm, q, 1.0))[0]["flexpin/booms/link3/seg3"][:3, 3] - base
    two = d.poses(magnified(arm, q, 2.0))[0]["flexpin/booms/link3/seg3"][:3, 3] - base
    assert np.linalg.norm(one) > 1e-3
    # the drawn deflection doubles, up to the second-order (foreshortening) terms of the kinematics
    assert np.linalg.norm(two - 2 * one) < 0.1 * np.linalg.norm(two)
    np.testing.assert_array_equal(magnified(arm, q, 3.0)[:6], q[:6])


def test_default_magnification(arm, run):
    q = run.q
    M = default_magnification(arm, q)
    peak = peak_deflection(arm, q)
    assert M in (1, 2, 5, 10, 20, 50, 100, 200, 500, 1000)
    assert M * peak <= 0.08 * 6.37 + 1e-12 or M == 1
    small = q.copy()
    small[:, 6:] *= 1e-3  # millimetre bending → a large magnification ...
    Ms = default_magnification(arm, small)
    assert Ms >= 100 * M
    assert 0.08 * 6.37 / 10 < Ms * peak_deflection(arm, small) <= 0.08 * 6.37  # ... drawn at 0.05–0.5 m
    rigid = q.copy()
    rigid[:, 6:] = 0
    assert default_magnification(arm, rigid) == 1.0


def test_frame_times_cover_the_run():
    np.testing.assert_allclose(frame_times(0.0, 1.0, 4), [0, 0.25, 0.5, 0.75, 1.0])
    np.testing.assert_allclose(frame_times(0.0, 1.1, 4), [0, 0.25, 0.5, 0.75, 1.0, 1.1])


def test_prepare_interpolates_to_the_stated_rate(run):
    drawing, frames = viz.prepare(run, fps=20, magnification=1.0)
    assert frames.times[0] == 0 and frames.times[-1] == pytest.approx(RUN_T)
    np.testing.assert_allclose(np.diff(frames.times), 0.05, atol=1e-12)
    # at magnification 1 and on the result's own samples the drawn tip is the result's tip
    k = np.searchsorted(run.t, 1.0)
    np.testing.assert_allclose(frames.tip[20], run.tip_pose[k, :3], atol=1e-9)
    np.testing.assert_allclose(frames.desired, run.extra["rho_d"][:, :3])


def test_tip_trail_pieces_show_where_the_tip_has_been(run):
    from flexpin.viz.viewer import _trail_pieces

    for fps in (30, 3, 1):
        _, frames = viz.prepare(run, fps=fps, magnification=1.0)
        pieces = _trail_pieces(frames)
        assert [t for t, _ in pieces] == pytest.approx([0.5, 1.0, 1.5])
        n = len(frames.times)
        assert pieces[0][1][0] == 0 and pieces[-1][1][-1] == n - 1  # the whole run ...
        for (_, a), (_, b) in zip(pieces, pieces[1:]):
            assert a[-1] >= b[0] and len(a) >= 2  # ... in joined pieces
        for t_on, idx in pieces:  # none runs ahead by a keyframe
            assert frames.times[idx[-2]] < t_on + 1e-9


# ---------------------------------------------------------------------------- HTML file
def test_html_is_one_self_contained_file(run_file, tmp_path):
    out = tmp_path / "run.html"
    info = viz.export_html(run_file, out, fps=30, speed=2.0)
    text = out.read_text(encoding="utf-8")
    assert info["bytes"] == out.stat().st_size < 3e6
    assert info["frames"] == 46 and info["duration"] == pytest.approx(RUN_T / 2)
    assert info["n_tracks"] == 2 * (6 + 20 + 1) + 3  # pose tracks + 3 trail pieces
    assert "var viewer = new MeshCat.Viewer" in text
    # nothing is fetched: no external scripts, styles or URLs to load
    assert not re.search(r"<script[^>]+src=|<link[^>]+href=|@import", text)
    assert "ws://" not in text.split("var viewer =")[1]
    assert f"×{info['magnification']:g}" in text  # the caption states it
    assert oct(out.stat().st_mode & 0o044) == oct(0o044)  # readable by a browser of any user


def test_html_of_a_30_s_run_stays_small(arm, tmp_path):
    """Size at the paper's 30 s (synthetic smooth motion; the size does not depend on the physics)."""
    t = np.arange(0, 30.0 + 1e-9, 0.01)
    q = np.zeros((len(t), arm.nq))
    q[:, :6] = 0.4 * (t / 30)[:, None]
    q[:, 6:] = 0.01 * np.sin(np.outer(t, np.arange(1, 13)))
    z = np.zeros((len(t), 0))
    res = flexpin.Result(
        t,
        q,
        q * 0,
        z,
        np.zeros((len(t), 6)),
        np.zeros((len(t), 6)),
        np.zeros((len(t), 6)),
        meta={"arm": arm.describe()},
    )
    info = viz.export_html(res, tmp_path / "30s.html")
    assert info["frames"] == 901
    assert info["bytes"] < 20e6
    assert info["bytes"] < 5e6  # measured 3.3 MB at 30 keyframes/s


# ---------------------------------------------------------------------------- CLI and errors
def test_cli_writes_html(run_file, tmp_path, capsys):
    out = tmp_path / "cli.html"
    assert main(["view", str(run_file), "--html", str(out), "--fps", "10", "--magnification", "7"]) == 0
    said = capsys.readouterr().out
    assert out.is_file() and "16 keyframes at 10/s" in said and "×7" in said


@pytest.mark.parametrize("content", [None, b"not an npz", b"PK\x03\x04broken zip"])
def test_cli_missing_or_corrupt_result_is_exit_2(tmp_path, capsys, content):
    path = tmp_path / "bad.npz"
    if content is not None:
        path.write_bytes(content)
    assert main(["view", str(path), "--html", str(tmp_path / "x.html")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("flexpin: error: result:") and str(path) in err and err.count("\n") == 1
    assert not (tmp_path / "x.html").exists()


@pytest.mark.parametrize(
    "opt, field",
    [
        (["--speed", "0"], "speed"),
        (["--speed", "nan"], "speed"),
        (["--fps", "-1"], "fps"),
        (["--magnification", "-2"], "magnification"),
        (["--segments", "0"], "n_segments"),
    ],
)
def test_cli_bad_options_are_exit_2(run_file, tmp_path, capsys, opt, field):
    assert main(["view", str(run_file), "--html", str(tmp_path / "x.html")] + opt) == 2
    assert capsys.readouterr().err.startswith(f"flexpin: error: {field}:")


def test_result_without_arm_description_is_a_clear_error(run, tmp_path, capsys):
    bare = flexpin.Result(run.t, run.q, run.v, run.z, run.tau, run.tip_pose, run.tip_velocity, meta={})
    path = flexpin.save_result(bare, tmp_path / "bare.npz")
    assert main(["view", str(path), "--html", str(tmp_path / "x.html")]) == 2
    assert "result.meta['arm']" in capsys.readouterr().err
    # ... and the arm can be given in code instead
    viz.export_html(path, tmp_path / "x.html", arm=flexpin.srms(payload=flexpin.Payload.paper()))


def test_result_that_does_not_fit_the_arm(run):
    with pytest.raises(flexpin.InputError, match=r"result.q: expected shape \(N, 6\)"):
        viz.prepare(run, arm=flexpin.srms(flexible=False))


# ---------------------------------------------------------------------------- live server
def test_busy_port_moves_to_the_next_free_one_on_loopback(run):
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        with viz.play(run, port=port, fps=5) as live:
            assert live.server.moved and live.server.requested_port == port and live.server.port > port
            assert live.url == f"http://127.0.0.1:{live.server.port}/static/"
            with urllib.request.urlopen(live.url, timeout=10) as r:
                assert r.status == 200 and b"MeshCat.Viewer" in r.read()
            assert live.info.duration == pytest.approx(RUN_T)
        assert live.server.process.poll() is not None  # closed with the context


_SERVE_WITH_A_SIGNAL_TO_ANOTHER_THREAD = """
import signal, sys, threading, time
from types import SimpleNamespace
from flexpin.viz.viewer import serve
signal.signal(signal.SIGINT, signal.SIG_IGN)  # as a shell's background job inherits it: serve sets its own
closed = []
live = SimpleNamespace(url="http://127.0.0.1:1/", server=SimpleNamespace(moved=False), close=lambda: closed.append(1))
def interrupt():  # SIGINT delivered to this helper thread, as Linux may deliver a Ctrl-C
    time.sleep(0.5)
    signal.pthread_kill(threading.get_ident(), signal.SIGINT)
    time.sleep(60)
threading.Thread(target=interrupt, daemon=True).start()
t0 = time.monotonic()
serve(live, "test")
print("stopped after", round(time.monotonic() - t0, 2), "s; closed", len(closed), file=sys.stderr)
"""


def test_serve_stops_on_an_interrupt_delivered_to_another_thread():
    """The live viewer stops on SIGINT within a moment also when the OS hands the signal to a helper
    thread (Python runs handlers only in the main thread, so its wait must wake often: one 3600 s
    sleep outlasted it) and when the process started with SIGINT ignored, as a shell's background
    job does (serve installs its own handler: Python installs none for an ignored SIGINT)."""
    import subprocess
    import sys

    r = subprocess.run(
        [sys.executable, "-c", _SERVE_WITH_A_SIGNAL_TO_ANOTHER_THREAD], capture_output=True, text=True, timeout=30
    )
    assert r.returncode == 0, r.stderr
    took = float(re.search(r"stopped after ([0-9.]+) s; closed 1", r.stderr).group(1))
    assert 0.5 <= took < 2.0, r.stderr


def test_no_free_port_is_an_input_error(run, monkeypatch):
    from flexpin.viz import meshcat_server as viz_meshcat

    monkeypatch.setattr(viz_meshcat, "PORT_TRIES", 1)
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        with pytest.raises(flexpin.InputError, match=f"port: no free port in {port} … {port} on 127.0.0.1"):
            viz.play(run, port=port, fps=5)


def test_bad_port_is_an_input_error(run):
    with pytest.raises(flexpin.InputError, match="port:"):
        viz.play(run, port=80)
