"""The meshcat viewer: a run of a flexible arm, its bending booms and its payload, live or as one
self-contained HTML file.

    from flexpin import viz
    viz.export_html("run.npz", "run.html")      # no server, no browser, no network
    live = viz.play("run.npz", speed=2.0)       # meshcat server on 127.0.0.1; live.url; live.close()

* :mod:`.scene` — what is drawn, as plain data (parts and poses over a run);
* :mod:`.meshcat_server` — the loopback meshcat server and the offline recorder;
* :mod:`.meshes` — ``package://`` meshes of any URDF (a missing one drawn as a stand-in shape);
* :mod:`.strain` — booms coloured by their bending moment M = EI·w'' from the modal curvature;
* :mod:`.anim` — the animation as whole arrays;
* :mod:`.viewer` — the scene drawn in meshcat, the HTML export, the live player;
* :mod:`.multi` — several runs in one scene on one time slider;
* :mod:`.report_html` — ``report.html``: the report with inline figures and a replay per run;
* :mod:`.commands` — ``flexpin view``.

The viewer reads a :class:`~flexpin.sim.Result` (or its file) and a model description; it knows
nothing of control.
"""

from .scene import default_magnification
from .commands import add_cli
from .frames import DEFAULT_FPS, DEFAULT_SEGMENTS, Frames, prepare
from .viewer import LiveView, SceneInfo, draw, export_html, play

__all__ = [
    "Frames",
    "SceneInfo",
    "LiveView",
    "prepare",
    "draw",
    "export_html",
    "play",
    "default_magnification",
    "add_cli",
    "DEFAULT_FPS",
    "DEFAULT_SEGMENTS",
]
