"""Several runs in one meshcat scene: ``flexpin view A.npz B.npz [--layout offset|overlay]``.

Every run is drawn as :mod:`flexpin.viz` draws one, below its own node ``flexpin/run<i>`` (so
``flexpin/run<i>/links/<link>``, ``flexpin/run<i>/booms/<link>/seg<k>``, ``flexpin/run<i>/payload``,
``flexpin/run<i>/tip_trail/piece<k>``); one ``Animation`` holds all their tracks, so meshcat's
single time slider and play button drive every run together (a run that ends earlier — e.g. a
diverged one — stays at its last pose).

Layouts
-------
``offset`` (default)  each run on its own base, side by side across the screen (the spacing is the
                      widest run's width + 15 %); its label (controller, payload) above it, and the
                      desired tip path under each run.
``overlay``           every run on the same base; the first opaque, the others transparent and
                      tinted; the desired tip path drawn once; one label line per run.

All runs share one deflection magnification (the smallest of their defaults), so the bending
compares, and with ``strain`` one colour scale (the largest peak |M| of all the runs).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import EXIT_OK, InputError
from ..sim.files import atomic_write_text
from ..sim.result import load_result
from . import viewer as viz
from .frames import _arm_for, _positive, prepare
from .anim import TrackAnimation
from .meshcat_server import LiveServer, RecordingWindow, import_meshcat
from .meshes import set_visual
from .report_html import run_label
from .scene import VIEW_ROTATION, default_magnification
from .strain import legend_html, strain_field
from .viewer import LiveView, serve

__all__ = ["draw_many", "export_html_many", "play_many", "view_many_cli", "LAYOUTS"]

#: The layouts of :func:`draw_many`.
LAYOUTS = ("offset", "overlay")
#: Boom tints of runs 2, 3, … in the overlay layout (run 1 keeps the URDF's colours).
_TINTS = (0xE07020, 0x2080E0, 0x20B050, 0xB040C0, 0xC0A020)
#: Opacity of runs 2, 3, … in the overlay layout.
OVERLAY_OPACITY = 0.4


def _load_all(results, fps: float, magnification: float | None, n_segments: int, strain: bool):

    loaded = []
    for r in results:
        res = load_result(r) if isinstance(r, (str, Path)) else r
        name = Path(r).stem if isinstance(r, (str, Path)) else f"run{len(loaded) + 1}"
        arm = _arm_for(res, None)
        short = run_label(res, name, with_name=False).replace("payload ", "")  # scene text: short
        loaded.append((res, arm, run_label(res, name), f"{(res.meta or {}).get('name') or name}: {short}"))
    if len(loaded) < 1:
        raise InputError("results: give at least one result file")
    if magnification is None:
        magnification = min(default_magnification(arm, np.asarray(res.q, float)) for res, arm, _, _ in loaded)
    runs = []
    for res, arm, label, short in loaded:
        drawing, frames = prepare(res, arm, fps, magnification, n_segments)
        field = None
        if strain and drawing.booms:
            field = strain_field(arm, res.t, res.q, frames.times, n_segments)
        if res.status != "ok":
            label += f" ({res.status} at t = {res.t_end:.3g} s)"
            short += f", {res.status} at {res.t_end:.3g} s"
        drawing.short_label = short  # for the scene's text (the full label goes on the page)
        runs.append((drawing, frames, label, field))
    fields = [f for *_, f in runs if f is not None]
    if fields:
        vmax = max(f.vmax for f in fields)
        for f in fields:
            f.vmax = vmax
    return runs


def _short(drawing, label: str) -> str:
    return getattr(drawing, "short_label", None) or label


def draw_many(vis, runs: list, layout: str = "offset", speed: float = 1.0) -> dict:
    """Put several prepared runs into one meshcat scene with one shared animation.

    Parameters
    ----------
    vis : meshcat.Visualizer
    runs : list of (ArmDrawing, Frames, label, StrainField or None)
        From :func:`flexpin.viz.frames.prepare` (one magnification for all) and
        :func:`flexpin.viz.strain.strain_field`.
    layout : {"offset", "overlay"}
    speed : float
        Playback speed (× real time).

    Returns
    -------
    dict
        ``offsets`` (arm-frame offset of each run, m), ``n_tracks``, ``duration`` (playing time,
        s), ``labels``, ``magnification``, ``vmax`` (N·m or None).
    """
    import meshcat.geometry as mg

    if layout not in LAYOUTS:
        raise InputError(f"layout: must be one of {', '.join(LAYOUTS)}, got {layout!r}")
    speed = _positive(speed, "speed", 1000.0)
    # ---- where each run goes: side by side across the screen (offset) or all at the base
    cam_d = viz.CAMERA_DIRECTION / np.linalg.norm(viz.CAMERA_DIRECTION)
    right_w = np.cross(-cam_d, [0.0, 0.0, 1.0])
    right_w /= np.linalg.norm(right_w)
    right = VIEW_ROTATION.T @ right_w  # screen-right in the arm base frame
    extents = []
    for drawing, frames, _, _ in runs:
        pts = np.vstack(
            [drawing.extent_points(p) for p in frames.poses[:: max(1, len(frames.poses) // 100)]]
            + [frames.tip]
            + ([frames.desired] if frames.desired is not None else [])
        )
        extents.append(pts)
    width = max(float(np.ptp(p @ right)) for p in extents)
    offsets = [(i * 1.15 * width * right if layout == "offset" else np.zeros(3)) for i in range(len(runs))]
    allpts = np.vstack([p + o for p, o in zip(extents, offsets)])
    world = allpts @ VIEW_ROTATION.T
    lo, hi = world.min(axis=0), world.max(axis=0)
    centre = 0.5 * (lo + hi)
    root = np.eye(4)
    root[:3, :3] = VIEW_ROTATION
    root[:3, 3] = -centre
    cam, far = viz._camera(world - centre)
    fl = vis["flexpin"]
    fl.set_transform(root)
    anim = TrackAnimation(default_framerate=speed)
    desired_drawn = False
    labels = [lab for _, _, lab, _ in runs]
    for i, ((drawing, frames, label, field), off) in enumerate(zip(runs, offsets)):
        node = fl[f"run{i}"]
        T_off = np.eye(4)
        T_off[:3, 3] = off
        node.set_transform(T_off)
        faded = layout == "overlay" and i > 0
        extra = dict(opacity=OVERLAY_OPACITY, transparent=True) if faded else {}
        for v in drawing.visuals:
            obj = viz._visual_object(v.geometry)
            if obj is None:
                continue
            n = node["links"][v.link][f"visual{v.index}"]
            set_visual(n, obj, mg.MeshPhongMaterial(color=viz._color(v.geometry.meshColor), **extra), override=faded)
            n.set_transform(v.offset @ np.diag([*np.asarray(v.geometry.meshScale, float), 1.0]))
        for b in drawing.booms:
            seg = viz._cylinder_along_x(b.length / b.n_segments, b.radius)
            base = _TINTS[(i - 1) % len(_TINTS)] if faded else viz._color(b.color)
            for k in range(b.n_segments):
                c = base if field is None else viz._color(field.colors(b.link)[0, k])
                node["booms"][b.link][f"seg{k}"].set_object(seg, mg.MeshPhongMaterial(color=c, **extra))
        if drawing.payload is not None:
            L, r = drawing.payload
            node["payload"].set_object(
                viz._cylinder_along_x(L, r, start_at_origin=True),
                mg.MeshPhongMaterial(color=0xC8CCD8, opacity=0.85 if not faded else OVERLAY_OPACITY, transparent=True),
            )
        mine = {p: "flexpin/" + f"run{i}/" + p[len("flexpin/") :] for p in frames.poses[0]}
        for p, T in frames.poses[0].items():
            vis[mine[p]].set_transform(T)
        if frames.desired is not None and len(frames.desired) > 1 and (layout == "offset" or not desired_drawn):
            node["desired_path"].set_object(
                mg.Line(mg.PointsGeometry(frames.desired.T.astype(np.float32)), mg.LineBasicMaterial(color=0x22DD55))
            )
            desired_drawn = True
        trail = [f"flexpin/run{i}/{p[len('flexpin/') :]}" for p in viz._draw_trail(node, frames)]
        node["base_axes"].set_object(mg.triad(min(2.0, 0.1 * float(np.ptp(world, axis=0).max()))))  # 2 m on the SRMS
        if layout == "offset":
            # above the run's own centre: _draw_label centres its text at the world origin of the
            # frame it is given, so hand it one moved there (W_s: world shift to this run's centre)
            c = (
                0.5 * ((extents[i] + off) @ VIEW_ROTATION.T).min(axis=0)
                + 0.5 * ((extents[i] + off) @ VIEW_ROTATION.T).max(axis=0)
                - centre
            )
            W_s = np.eye(4)
            W_s[:2, 3] = c[:2]
            viz._draw_label(node, frames, _short(drawing, label), np.linalg.inv(W_s) @ root @ T_off, hi - centre, cam)
        t0 = frames.times[0]
        kt = frames.times - t0
        for p in frames.poses[0]:
            anim.add_poses(vis[mine[p]].path.lower(), kt, np.array([ps[p] for ps in frames.poses]))
        for path, (t_on, _) in zip(trail, viz._trail_pieces(frames)):
            anim.add_track(
                vis[path].path.lower(),
                "visible",
                "boolean",
                [0.0, t_on - t0, frames.duration],
                [bool(t_on <= t0 + 1e-12), True, True],
            )
        if field is not None:
            for b in drawing.booms:
                rgb = field.colors(b.link)
                for k in range(b.n_segments):
                    anim.add_track(
                        vis[f"flexpin/run{i}/booms/{b.link}/seg{k}/<object>"].path.lower(),
                        "material.color",
                        "color",
                        kt,
                        rgb[:, k],
                    )
    if layout == "overlay":
        names = [f"{'solid' if i == 0 else 'faded'}: {_short(d, lab)}" for i, (d, _, lab, _) in enumerate(runs)]
        viz._draw_label(fl, runs[0][1], "\n".join(names), root, hi - centre, cam)
    vis["/Axes"].set_property("visible", False)
    grid = np.diag([2.0, 2.0, 2.0, 1.0])
    grid[2, 3] = lo[2] - centre[2] - 0.5
    vis["/Grid"].set_transform(grid)
    camera = vis["/Cameras/default/rotated/<object>"]
    camera.set_property("position", [float(cam[0]), float(cam[2]), float(-cam[1])])
    camera.set_property("fov", viz.CAMERA_FOV)
    camera.set_property("far", float(far))
    vis.set_animation(anim, play=True, repetitions=1)
    fields = [f for *_, f in runs if f is not None]
    return dict(
        offsets=offsets,
        n_tracks=anim.n_tracks,
        labels=labels,
        duration=max(fr.duration for _, fr, _, _ in runs) / speed,
        magnification=runs[0][1].magnification,
        vmax=fields[0].vmax if fields else None,
    )


def export_html_many(
    results,
    path,
    layout: str = "offset",
    fps: float = 30.0,
    magnification: float | None = None,
    n_segments: int = 10,
    speed: float = 1.0,
    strain: bool = False,
) -> dict:
    """Write one self-contained HTML page playing several runs in one scene.

    Parameters
    ----------
    results : list of Result or path
    path : str or Path
        Output ``.html``.
    layout : {"offset", "overlay"}
    fps, magnification, n_segments
        As :func:`flexpin.viz.frames.prepare` (one magnification for all runs; default the smallest of
        their own defaults).
    speed : float
        Playback speed.
    strain : bool
        Colour the booms by bending moment on one scale for all runs (legend on the page).

    Returns
    -------
    dict
        ``path``, ``bytes`` and what :func:`draw_many` returns.
    """

    runs = _load_all(results, fps, magnification, n_segments, strain)
    vis_cls = import_meshcat().Visualizer
    caption = " | ".join(f"{i + 1}: {lab}" for i, (_, _, lab, _) in enumerate(runs))
    vmax = next((f.vmax for *_, f in runs if f is not None), None)
    legend = ""
    if vmax is not None:
        legend = legend_html(vmax)
    window = RecordingWindow(
        title="flexpin: " + ", ".join(Path(str(r)).stem for r in results),
        caption=f"{caption} — deflections ×{runs[0][1].magnification:g}",
        overlay_html=legend,
    )
    vis = vis_cls(window=window)
    info = draw_many(vis, runs, layout=layout, speed=speed)
    out = atomic_write_text(path, vis.static_html())
    return dict(path=str(out), bytes=out.stat().st_size, **info)


def play_many(
    results,
    layout: str = "offset",
    port: int | None = None,
    fps: float = 30.0,
    magnification: float | None = None,
    n_segments: int = 10,
    speed: float = 1.0,
    strain: bool = False,
    open_browser: bool = False,
):
    """Serve several runs in one scene on a loopback meshcat server.

    Parameters
    ----------
    results : list of Result or path
    layout, fps, magnification, n_segments, speed, strain
        As :func:`export_html_many`.
    port : int, optional
        First port tried.
    open_browser : bool

    Returns
    -------
    flexpin.viz.LiveView
        ``info`` is the dict of :func:`draw_many`.
    """

    runs = _load_all(results, fps, magnification, n_segments, strain)
    server = LiveServer(port)
    try:
        info = draw_many(server.visualizer, runs, layout=layout, speed=speed)
    except BaseException:
        server.close()
        raise
    if open_browser:
        import webbrowser

        webbrowser.open(server.url, new=2)
    return LiveView(server.url, server, info)


def view_many_cli(args) -> int:
    """``flexpin view A.npz B.npz …``: the runs in one scene, as a page (``--html``) or served.

    Parameters
    ----------
    args : argparse.Namespace
        ``flexpin view``'s arguments (``result`` a list of two or more files).

    Returns
    -------
    int
        The exit code (0).
    """
    import sys

    for r in args.result:
        res = load_result(r)
        if res.status != "ok":
            print(
                f"flexpin view: note: {r} is {res.status} at t = {res.t_end:.4g} s; drawing it up to there",
                file=sys.stderr,
            )
    kw = dict(
        layout=args.layout,
        fps=args.fps,
        magnification=args.magnification,
        n_segments=args.segments,
        speed=args.speed,
        strain=args.strain,
    )
    if args.html:
        out = export_html_many(args.result, args.html, **kw)
        print(
            f"wrote {out['path']} ({out['bytes'] / 1e6:.2f} MB, {len(args.result)} runs, {args.layout}, "
            f"deflections ×{out['magnification']:g}, plays {out['duration']:.2f} s)"
        )
        return EXIT_OK
    live = play_many(args.result, port=args.port, open_browser=args.open, **kw)
    serve(live, f"{len(args.result)} runs, {args.layout}, plays {live.info['duration']:.2f} s", args.hold)
    return EXIT_OK
