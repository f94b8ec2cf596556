"""The meshcat viewer: a run of a flexible arm, its bending booms and its payload, live or as one
self-contained HTML file.

    from flexpin import viz
    viz.export_html("run.npz", "run.html")      # no server, no browser, no network
    live = viz.play("run.npz", speed=2.0)       # meshcat server on 127.0.0.1; live.url; live.close()

or ``flexpin view RUN.npz [--html OUT] [--speed S] [--port P] [--strain]``.

Around it: :mod:`flexpin.viz.frames` (the run sampled for drawing: :func:`prepare`),
:mod:`flexpin.viz.strain` (booms coloured by bending moment, ``--strain``),
:mod:`flexpin.viz.multi` (``flexpin view A.npz B.npz``: several runs in one scene),
:mod:`flexpin.viz.report_html` (``report.html``: the report with a replay of every run),
:mod:`flexpin.viz.meshes` (``package://`` meshes of any URDF), :mod:`flexpin.viz.anim` (the
animation as whole arrays) and :mod:`flexpin.viz.commands` (the command line).

The viewer knows nothing of control: it reads a :class:`~flexpin.sim.result.Result` (or its file)
and rebuilds the arm from ``result.meta["arm"]`` (:func:`flexpin.arm_from_description`).

What is drawn, and where (scene paths below ``/meshcat``; see :mod:`flexpin.viz.scene`):
rigid links from the URDF's visual geometry (``flexpin/links/<link>``), each flexible link as a
chain of N cylinder segments along its deformed centreline (``flexpin/booms/<link>/seg<k>``), the
payload cylinder (``flexpin/payload``), the desired tip path ρ_d (``flexpin/desired_path``), the tip
trail (``flexpin/tip_trail/piece<k>``) and a label with the deflection magnification
(``flexpin/label``).  The animation's keyframes are sampled from the run at ``fps`` frames per
second of simulated time (default 30) and linearly interpolated; it plays ``speed`` times faster
than real time, so it lasts ``t_end / speed`` seconds.
"""

from __future__ import annotations

import math
import signal
import sys
import time
from dataclasses import dataclass

import numpy as np

from ..model.arm import FlexibleArm
from ..sim.files import atomic_write_text
from .anim import TrackAnimation
from .meshcat_server import LiveServer, RecordingWindow, import_meshcat
from .meshes import meshcat_object, set_visual
from .strain import add_strain_tracks, legend_html, strain_field
from .frames import DEFAULT_FPS, DEFAULT_SEGMENTS, Frames, _positive, _result, prepare
from .scene import (
    TRAIL_PIECE_SECONDS,
    VIEW_ROTATION,
    ArmDrawing,
    default_magnification,
)

__all__ = [
    "SceneInfo",
    "LiveView",
    "draw",
    "export_html",
    "play",
    "default_magnification",
]

#: Vertical field of view of the default camera (degrees).
CAMERA_FOV = 40.0
#: Direction from the scene centre to the default camera (meshcat world, z up).
CAMERA_DIRECTION = np.array([0.45, -1.0, 0.5])


# ====================================================================== scene
@dataclass
class SceneInfo:
    """What :func:`draw` put in the scene (for callers and tests).

    Attributes
    ----------
    root : ndarray (4, 4)
        Transform of ``/meshcat/flexpin`` (arm base frame → meshcat world).
    animated_paths : list[str]
        Nodes with a pose track each (position + quaternion).
    trail_paths : list[str]
        Tip-trail pieces (one visibility track each).
    n_tracks : int
        Tracks in the animation.
    duration : float
        Playing time of the animation (s) = simulated time / speed.
    magnification, fps, speed : float
    """

    root: np.ndarray
    animated_paths: list
    trail_paths: list
    n_tracks: int
    duration: float
    magnification: float
    fps: float
    speed: float
    camera_position: np.ndarray


def _color(rgba) -> int:
    r, g, b = (int(round(255 * min(max(float(c), 0.0), 1.0))) for c in rgba[:3])
    return (r << 16) | (g << 8) | b


def _cylinder_along_x(length: float, radius: float, start_at_origin: bool = False):
    import meshcat.geometry as mg

    # three.js cylinders lie along y: turn y → x
    M = np.array([[0.0, 1.0, 0.0, 0.0], [-1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]])
    if start_at_origin:
        M[0, 3] = 0.5 * length
    # meshcat flattens this matrix row by row and three.js reads it column by column: pass Mᵀ
    cls = type("CylinderAlongX", (mg.Cylinder,), {"intrinsic_transform": lambda self: M.T.copy()})
    return cls(length, radius)


def _visual_object(geom_obj):
    """meshcat geometry of a URDF visual (:func:`flexpin.viz.meshes.meshcat_object`)."""
    return meshcat_object(geom_obj)


def _camera(points: np.ndarray, aspect: float = 1.3) -> tuple[np.ndarray, float]:
    """Camera position (meshcat world; it looks at the origin) that frames every point.

    The camera sits along CAMERA_DIRECTION at the smallest distance for which each point lies
    inside the vertical field of view CAMERA_FOV and a horizontal one for ``aspect`` (a page
    narrower than that still shows the whole height), plus 10 %.  Also returns a far plane.
    """
    d = CAMERA_DIRECTION / np.linalg.norm(CAMERA_DIRECTION)
    up = np.array([0.0, 0.0, 1.0])
    fwd = -d
    right = np.cross(fwd, up)
    right /= np.linalg.norm(right)
    cup = np.cross(right, fwd)
    tv = np.tan(np.radians(CAMERA_FOV) / 2)
    x, y, depth = points @ right, points @ cup, points @ fwd
    dist = max(1.0, float(np.max(np.maximum(np.abs(y) / tv, np.abs(x) / (aspect * tv)) - depth)))
    dist *= 1.1
    radius = float(np.linalg.norm(points, axis=1).max())
    return dist * d, 10.0 * (dist + radius)


def _plane(width: float, height: float):
    """A three.js PlaneGeometry, width × height in its x-y plane (meshcat 0.3.2 has no class for it)."""
    import meshcat.geometry as mg

    class Plane(mg.Geometry):
        def lower(self, object_data):
            return {"uuid": self.uuid, "type": "PlaneGeometry", "width": width, "height": height}

    return Plane()


def draw(vis, drawing: ArmDrawing, frames: Frames, speed: float = 1.0, title: str = "", strain=None) -> SceneInfo:
    """Put the arm, its run and an ``Animation`` into a meshcat visualizer.

    Parameters
    ----------
    vis : meshcat.Visualizer
        Live (server) or offline (:class:`~flexpin.viz.meshcat_server.RecordingWindow`).
    drawing, frames
        From :func:`prepare`.
    speed : float
        Playback speed (× real time); sets the clips' frame rate (keyframes carry simulated time).
    title : str
        Shown on the label above the magnification (one line per ``\n``).
    strain : flexpin.viz.strain.StrainField, optional
        Colour each boom segment by its bending moment (one colour track per segment); its peak
        goes on the label.

    Returns
    -------
    SceneInfo
    """
    import_meshcat()
    import meshcat.geometry as mg

    speed = _positive(speed, "speed", 1000.0)
    # ---- framing: scene centre → origin, arm +y up
    pts = np.vstack(
        [drawing.extent_points(p) for p in frames.poses[:: max(1, len(frames.poses) // 200)]]
        + [drawing.extent_points(frames.poses[-1]), frames.tip]
        + ([frames.desired] if frames.desired is not None else [])
    )
    world = pts @ VIEW_ROTATION.T
    lo, hi = world.min(axis=0), world.max(axis=0)
    centre = 0.5 * (lo + hi)
    root = np.eye(4)
    root[:3, :3] = VIEW_ROTATION
    root[:3, 3] = -centre
    cam, far = _camera(world - centre)
    fl = vis["flexpin"]
    fl.set_transform(root)

    # ---- static objects
    for v in drawing.visuals:
        obj = _visual_object(v.geometry)
        if obj is None:
            continue
        node = fl["links"][v.link][f"visual{v.index}"]
        set_visual(node, obj, mg.MeshPhongMaterial(color=_color(v.geometry.meshColor)))
        node.set_transform(v.offset @ np.diag([*np.asarray(v.geometry.meshScale, float), 1.0]))  # URDF mesh scale
    for b in drawing.booms:
        seg = _cylinder_along_x(b.length / b.n_segments, b.radius)
        mat = mg.MeshPhongMaterial(color=_color(b.color))
        for k in range(b.n_segments):  # with strain colours: a material of its own per segment
            m = mat if strain is None else mg.MeshPhongMaterial(color=_color(strain.colors(b.link)[0, k]))
            fl["booms"][b.link][f"seg{k}"].set_object(seg, m)
    if drawing.payload is not None:
        L, r = drawing.payload
        fl["payload"].set_object(
            _cylinder_along_x(L, r, start_at_origin=True), mg.MeshPhongMaterial(color=0xC8CCD8, opacity=0.85)
        )
    for path, T in frames.poses[0].items():
        vis[path].set_transform(T)
    if frames.desired is not None and len(frames.desired) > 1:
        fl["desired_path"].set_object(
            mg.Line(mg.PointsGeometry(frames.desired.T.astype(np.float32)), mg.LineBasicMaterial(color=0x22DD55))
        )
    trail_paths = _draw_trail(fl, frames)
    fl["base_axes"].set_object(mg.triad(min(2.0, 0.1 * float(np.ptp(world, axis=0).max()))))  # 2 m on the SRMS
    if strain is not None:
        title = "\n".join(x for x in (title, strain.label()) if x)
    _draw_label(fl, frames, title, root, hi - centre, cam)

    # ---- camera (meshcat's own paths; the camera looks at the world origin = scene centre)
    vis["/Axes"].set_property("visible", False)
    grid = np.diag([2.0, 2.0, 2.0, 1.0])
    grid[2, 3] = lo[2] - centre[2] - 0.5
    vis["/Grid"].set_transform(grid)
    camera = vis["/Cameras/default/rotated/<object>"]
    camera.set_property("position", [float(cam[0]), float(cam[2]), float(-cam[1])])  # three.js y-up
    camera.set_property("fov", CAMERA_FOV)
    camera.set_property("far", float(far))

    # ---- animation: keyframe "frame" = simulated time, clip fps = speed
    anim = TrackAnimation(default_framerate=speed)  # whole-array tracks (see flexpin.viz.anim)
    t0 = frames.times[0]
    kt = frames.times - t0
    for path in frames.poses[0]:
        anim.add_poses(vis[path].path.lower(), kt, np.array([p[path] for p in frames.poses]))
    for path, (t_on, _) in zip(trail_paths, _trail_pieces(frames)):
        anim.add_track(
            vis[path].path.lower(),
            "visible",
            "boolean",
            [0.0, t_on - t0, frames.duration],
            [bool(t_on <= t0 + 1e-12), True, True],
        )
    if strain is not None:
        add_strain_tracks(anim, vis, drawing, frames.times, strain)
    vis.set_animation(anim, play=True, repetitions=1)
    animated = drawing.animated_paths
    return SceneInfo(
        root,
        ["meshcat/" + p for p in animated],
        ["meshcat/" + p for p in trail_paths],
        anim.n_tracks,
        frames.duration / speed,
        frames.magnification,
        frames.fps,
        speed,
        cam,
    )


def _trail_pieces(frames: Frames) -> list[tuple[float, np.ndarray]]:
    """(time it appears, keyframe indices) of each piece of the tip trail.

    Piece k covers [k, k+1] × TRAIL_PIECE_SECONDS of the run (with the keyframes on either side,
    so the pieces join up) and appears when the run has reached its end: the trail only shows
    where the tip has been.
    """
    t, t0, t1 = frames.times, frames.times[0], frames.times[-1]
    n = max(1, int(np.ceil((t1 - t0) / TRAIL_PIECE_SECONDS - 1e-9)))
    pieces = []
    for k in range(n):
        ts, te = t0 + k * TRAIL_PIECE_SECONDS, min(t0 + (k + 1) * TRAIL_PIECE_SECONDS, t1)
        i0 = max(0, int(np.searchsorted(t, ts + 1e-9)) - 1)
        i1 = min(len(t) - 1, int(np.searchsorted(t, te - 1e-9)))
        idx = np.arange(i0, max(i1, i0 + 1) + 1) if len(t) > 1 else np.array([0, 0])
        pieces.append((te, np.minimum(idx, len(t) - 1)))
    return pieces


def _draw_trail(fl, frames: Frames) -> list[str]:
    """The drawn tip path, in pieces of TRAIL_PIECE_SECONDS (see :func:`_trail_pieces`)."""
    import meshcat.geometry as mg

    paths = []
    mat = mg.LineBasicMaterial(color=0xFF5533)
    for k, (_, idx) in enumerate(_trail_pieces(frames)):
        node = fl["tip_trail"][f"piece{k}"]
        node.set_object(mg.Line(mg.PointsGeometry(frames.tip[idx].T.astype(np.float32)), mat))
        paths.append(f"flexpin/tip_trail/piece{k}")
    return paths


def _draw_label(fl, frames: Frames, title: str, root: np.ndarray, top: np.ndarray, cam: np.ndarray) -> None:
    """A text plane above the scene, facing the default camera: 'deflections ×M'."""
    import meshcat.geometry as mg

    text = f"deflections ×{frames.magnification:g}"
    lines = (title.split("\n") if title else []) + [text]
    h = np.array([cam[0], cam[1], 0.0])
    h = h / np.linalg.norm(h)
    up = np.array([0.0, 0.0, 1.0])
    R_world = np.column_stack([np.cross(up, h), up, h])  # box x right, y up, z → camera
    size = 8.0
    names = ["title" if i == 0 else f"title{i + 1}" for i in range(len(lines) - 1)] + ["label"]
    for i, (name, line) in enumerate(zip(names, lines)):
        tex = mg.GenericTexture({"type": "_text", "text": line, "font_size": 40, "font_face": "sans-serif"})
        T_world = np.eye(4)
        T_world[:3, :3] = R_world
        T_world[2, 3] = top[2] + 1.0 + 1.6 * (len(lines) - 1 - i)
        # not coplanar (overlapping transparent planes z-fight): the higher a line, the nearer the
        # camera, so depth agrees with three.js's far-to-near drawing order of transparent objects
        T_world[:3, 3] += 0.25 * (len(lines) - 1 - i) * h
        node = fl[name]
        node.set_object(_plane(size, size), mg.MeshBasicMaterial(map=tex, transparent=True, side=0))
        node.set_transform(np.linalg.inv(root) @ T_world)  # given in the flexpin frame


# ====================================================================== outputs
def export_html(
    result,
    path,
    arm: FlexibleArm | None = None,
    fps: float = DEFAULT_FPS,
    magnification: float | None = None,
    n_segments: int = DEFAULT_SEGMENTS,
    speed: float = 1.0,
    title: str | None = None,
    strain: bool = False,
) -> dict:
    """Write one self-contained HTML file that replays the run (no server, no network).

    Parameters
    ----------
    result : Result or path
    path : str or Path
        Output ``.html`` (written atomically).
    arm, fps, magnification, n_segments
        See :func:`prepare`.
    speed : float
        Playback speed (× real time).
    title : str, optional
        Page title and caption; default the result file's name.
    strain : bool
        Colour the booms by bending moment (:mod:`flexpin.viz.strain`), with a legend on the page.

    Returns
    -------
    dict
        ``path``, ``bytes`` (file size), ``frames``, ``fps``, ``magnification``, ``duration``
        (playing time, s), ``n_tracks``.
    """
    Visualizer = import_meshcat().Visualizer

    res, stem = _result(result)
    title = stem if title is None else str(title)
    drawing, frames = prepare(res, arm, fps, magnification, n_segments)
    caption = (
        f"{title} — elastic deflections ×{frames.magnification:g} — "
        f"{frames.duration:.2f} s at {speed:g}× — {frames.fps:g} keyframes/s"
    )
    field = None
    if strain:
        field = strain_field(
            drawing.arm, res.t, res.q, frames.times, drawing.booms[0].n_segments if drawing.booms else n_segments
        )
    window = RecordingWindow(
        title=f"flexpin: {title}", caption=caption, overlay_html=legend_html(field.vmax) if field is not None else ""
    )
    vis = Visualizer(window=window)
    info = draw(vis, drawing, frames, speed=speed, strain=field)
    page = vis.static_html()
    out = atomic_write_text(path, page)
    import os

    umask = os.umask(0)
    os.umask(umask)
    os.chmod(out, 0o666 & ~umask)  # a page for anyone to open, not a private temp file
    return dict(
        path=str(out),
        bytes=out.stat().st_size,
        frames=len(frames.times),
        fps=frames.fps,
        magnification=frames.magnification,
        duration=info.duration,
        n_tracks=info.n_tracks,
    )


@dataclass
class LiveView:
    """A run playing in a live meshcat server (see :func:`play`).

    Attributes
    ----------
    url : str
        Page to open in a browser.
    server : flexpin.viz.meshcat_server.LiveServer
    info : SceneInfo
    """

    url: str
    server: object
    info: SceneInfo

    def close(self) -> None:
        """Stop the server."""
        self.server.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def play(
    result,
    arm: FlexibleArm | None = None,
    speed: float = 1.0,
    port: int | None = None,
    fps: float = DEFAULT_FPS,
    magnification: float | None = None,
    n_segments: int = DEFAULT_SEGMENTS,
    open_browser: bool = False,
    title: str = "",
) -> LiveView:
    """Start a meshcat server on 127.0.0.1 and play the run in it.

    The animation starts when a browser opens :attr:`LiveView.url` (and again on reload); it
    lasts ``t_end / speed`` seconds.  The server runs until :meth:`LiveView.close` (or exit).

    Parameters
    ----------
    result : Result or path
    arm, fps, magnification, n_segments
        See :func:`prepare`.
    speed : float
        Playback speed (× real time).
    port : int, optional
        First web port tried (default 7000); a busy port moves on to the next free one.
    open_browser : bool
        Also open the page with :mod:`webbrowser`.
    title : str
        Shown on the label.
    """
    speed = _positive(speed, "speed", 1000.0)
    drawing, frames = prepare(result, arm, fps, magnification, n_segments)
    server = LiveServer(port)
    try:
        info = draw(server.visualizer, drawing, frames, speed=speed, title=title)
    except BaseException:
        server.close()
        raise
    if open_browser:
        import webbrowser

        webbrowser.open(server.url, new=2)
    return LiveView(server.url, server, info)


#: how often a live viewer's main thread wakes to notice Ctrl-C (s)
_WAKE_S = 0.2


def _raise_interrupt(signum, frame):
    """SIGINT and SIGTERM handler of a live viewer: stop the server (KeyboardInterrupt)."""
    raise KeyboardInterrupt


def serve(live, what: str, hold: float | None = None) -> None:
    """Keep a live viewer up until Ctrl-C, SIGTERM or ``hold`` seconds, then close it.

    Parameters
    ----------
    live : LiveView
        From :func:`play` (or :func:`flexpin.viz.multi.play_many`).
    what : str
        What plays, for the line that gives the URL (e.g. "plays 30.00 s at 1×").
    hold : float, optional
        Serve for this long (s); until interrupted by default.
    """
    # Ctrl-C and `kill PID` stop the server, also in a process started with SIGINT ignored (a
    # shell's background job inherits that, and Python then installs no KeyboardInterrupt), as
    # `flexpin run` handles both; the previous handlers come back afterwards
    old = {s: signal.signal(s, _raise_interrupt) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        if live.server.moved:
            print(f"port {live.server.requested_port} is in use; using {live.server.port}")
        print(f"flexpin view: open {live.url}  ({what}; Ctrl-C to stop)", flush=True)
        # Short sleeps: a signal the OS hands to another thread (a pipe reader) only sets a flag
        # in Python, which this thread reads when it wakes; one long sleep would outlast it
        end = math.inf if hold is None else time.monotonic() + hold
        while (left := end - time.monotonic()) > 0:
            time.sleep(min(left, _WAKE_S))
    except KeyboardInterrupt:
        print("flexpin view: stopped", file=sys.stderr)
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        live.close()
