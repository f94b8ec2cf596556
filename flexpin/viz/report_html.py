"""``report.html``: the report, its figures and a meshcat replay of every run, in one offline page.

:func:`write_report_html` takes plain data — the report as Markdown (``report.md``), the folder
its figures are in, and which result files to replay under which figure — and writes one
self-contained HTML file: no network, no server; it opens from a ``file://`` URL.

* The Markdown subset of ``report.md`` (headings, pipe tables, paragraphs, numbered lists,
  ``**bold**``, ``*italic*``, ```code```, ``![caption](figure.png)``) becomes HTML; figures are
  inlined as ``data:`` PNGs.
* Each replay is a meshcat scene recorded offline (:class:`flexpin.viz.meshcat_server.RecordingWindow`)
  with the booms coloured by bending moment (:mod:`flexpin.viz.strain`, legend beside it).  The
  page carries meshcat's viewer bundle **once** and starts one ``MeshCat.Viewer`` per replay.
* Under each replay an inline SVG plots the run's tip position errors ρ − ρ_d (x, y, z); a time
  slider of the page's own drives the replay (``animator.seek``) and a cursor on the plot, and while
  the replay plays the cursor and slider follow the animation's time.

This module knows nothing of control or of the experiment: it reads result files (``t``, ``q``,
``tip_pose``, ``extra["rho_d"]``, ``meta``).
"""

from __future__ import annotations

import base64
import html
import json
import re
import time
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..model.presets import arm_from_description
from ..sim.files import atomic_write_text
from ..sim.result import load_result
from . import viewer as viz
from .frames import DEFAULT_SEGMENTS, prepare
from .meshcat_server import RecordingWindow, import_meshcat, viewer_js
from .scene import arm_drawing
from .strain import legend_html, strain_field

__all__ = ["write_report_html", "markdown_to_html", "run_label", "error_svg", "REPORT_FPS"]

#: Keyframes per simulated second of the report's replays (the SRMS's slowest visible motion is
#: the ≈ 0.1–0.5 Hz boom bending; 15/s keeps every swing and halves the file against 30/s).
REPORT_FPS = 15.0
#: Points per curve of the error plots (the run is resampled evenly in time).
PLOT_POINTS = 600
_PLOT_W, _PLOT_H, _PAD_L, _PAD_R, _PAD_T, _PAD_B = 900.0, 170.0, 64.0, 12.0, 10.0, 24.0
_COLORS = ("#d62728", "#2ca02c", "#1f77b4")


# ====================================================================== labels
def run_label(result, fallback: str = "run", with_name: bool = True) -> str:
    """``<name>: <controller>, payload <m> kg`` from a result's metadata (what is known of it).

    Parameters
    ----------
    result : flexpin.simulate.Result
    fallback : str
        Name used when ``meta["name"]`` is missing.
    with_name : bool
        False: only ``<controller>, payload <m> kg`` (the name when nothing else is known).

    Returns
    -------
    str
    """
    meta = result.meta or {}
    parts = []
    if meta.get("controller"):
        parts.append(str(meta["controller"]))
    pl = (meta.get("arm") or {}).get("payload") if isinstance(meta.get("arm"), dict) else None
    if isinstance(pl, dict) and pl.get("mass") is not None:
        parts.append(f"payload {float(pl['mass']):g} kg")
    elif isinstance(meta.get("arm"), dict):
        parts.append("no payload")
    name = str(meta.get("name") or fallback)
    if not with_name and parts:
        return ", ".join(parts)
    return f"{name}: {', '.join(parts)}" if parts else name


# ====================================================================== markdown
def _inline(text: str) -> str:
    out = html.escape(text, quote=False)
    out = re.sub(r"`([^`]+)`", r"<code>\1</code>", out)
    out = re.sub(r"\*\*(.+?)\*\*", r"<strong>\1</strong>", out)
    out = re.sub(r"(?<![\w*])\*(?!\s)(.+?)(?<!\s)\*(?![\w*])", r"<em>\1</em>", out)
    return out


def markdown_to_html(md: str, image=None, after_image=None) -> str:
    """The Markdown subset of ``report.md`` as HTML.

    Parameters
    ----------
    md : str
    image : callable(src) -> str, optional
        The ``src`` to use for ``![alt](src)`` (default: ``src`` itself).
    after_image : callable(src) -> str, optional
        HTML put right after the figure (and its caption line, ``*...*``).

    Returns
    -------
    str
    """
    lines = md.splitlines()
    out: list[str] = []
    i = 0
    while i < len(lines):
        ln = lines[i]
        s = ln.strip()
        if not s:
            i += 1
            continue
        m = re.match(r"^(#{1,6})\s+(.*)$", s)
        if m:
            n = len(m.group(1))
            out.append(f"<h{n}>{_inline(m.group(2))}</h{n}>")
            i += 1
            continue
        m = re.match(r"^!\[(.*?)\]\((.*?)\)$", s)
        if m:
            alt, src = m.group(1), m.group(2)
            cap = ""
            j = i + 1
            while j < len(lines) and not lines[j].strip():
                j += 1
            if j < len(lines) and re.match(r"^\*[^*].*\*$", lines[j].strip()):
                cap = lines[j].strip()[1:-1]
                i = j
            href = image(src) if image else src
            out.append(
                f'<figure class="fig"><img src="{html.escape(href)}" alt="{html.escape(alt)}">'
                + (f"<figcaption>{_inline(cap)}</figcaption>" if cap else "")
                + "</figure>"
            )
            if after_image:
                out.append(after_image(src))
            i += 1
            continue
        if s.startswith("|"):
            rows = []
            while i < len(lines) and lines[i].strip().startswith("|"):
                rows.append([c.strip() for c in lines[i].strip().strip("|").split("|")])
                i += 1
            head, body = rows[0], [r for r in rows[1:] if not all(re.fullmatch(r":?-+:?", c) for c in r)]
            t = ["<table><thead><tr>" + "".join(f"<th>{_inline(c)}</th>" for c in head) + "</tr></thead><tbody>"]
            t += ["<tr>" + "".join(f"<td>{_inline(c)}</td>" for c in r) + "</tr>" for r in body]
            out.append("\n".join(t) + "</tbody></table>")
            continue
        if re.match(r"^\d+\.\s", s):
            items = []
            while i < len(lines) and re.match(r"^\d+\.\s", lines[i].strip()):
                items.append(re.sub(r"^\d+\.\s+", "", lines[i].strip()))
                i += 1
            out.append("<ol>" + "".join(f"<li>{_inline(x)}</li>" for x in items) + "</ol>")
            continue
        para = []
        while i < len(lines) and lines[i].strip() and not re.match(r"^(#|\||!\[|\d+\.\s)", lines[i].strip()):
            para.append(lines[i].strip())
            i += 1
        out.append(f"<p>{_inline(' '.join(para))}</p>")
    return "\n".join(out)


# ====================================================================== error plot
def error_svg(result, plot_id: str) -> tuple[str, dict]:
    """An inline SVG of the tip position errors ρ − ρ_d (x, y, z) with a time cursor.

    Parameters
    ----------
    result : flexpin.simulate.Result
        Needs ``extra["rho_d"]`` (else the plot shows the tip position ρ itself).
    plot_id : str
        ``id`` of the ``<svg>``.

    Returns
    -------
    svg : str
    axis : dict
        ``t0``, ``t1`` (s), ``x0``, ``w`` (SVG units of the time axis): cursor x = x0 + w (t − t0)/(t1 − t0).
    """
    t = np.asarray(result.t, dtype=float)
    rho = np.asarray(result.tip_pose, dtype=float)[:, :3]
    rho_d = (result.extra or {}).get("rho_d")
    if rho_d is not None and np.shape(rho_d)[0] == len(t):
        e, what = rho - np.asarray(rho_d, dtype=float)[:, :3], "tip position error ρ − ρ_d (m)"
    else:
        e, what = rho - rho[0], "tip displacement ρ − ρ(0) (m)"
    t0, t1 = float(t[0]), float(t[-1]) if t[-1] > t[0] else float(t[0]) + 1.0
    ts = np.linspace(t0, t1, PLOT_POINTS)
    es = np.column_stack([np.interp(ts, t, e[:, j]) for j in range(3)])
    finite = es[np.isfinite(es)]
    lim = float(np.abs(finite).max()) if finite.size else 1.0
    lim = lim if lim > 0 else 1.0
    x0, w = _PAD_L, _PLOT_W - _PAD_L - _PAD_R
    y0, h = _PAD_T, _PLOT_H - _PAD_T - _PAD_B

    def X(tt):
        return x0 + w * (tt - t0) / (t1 - t0)

    def Y(v):
        return y0 + h * (0.5 - 0.5 * v / lim)

    parts = [
        f'<svg id="{plot_id}" class="errplot" viewBox="0 0 {_PLOT_W:g} {_PLOT_H:g}" '
        f'preserveAspectRatio="none" xmlns="http://www.w3.org/2000/svg">',
        f'<rect x="{x0:g}" y="{y0:g}" width="{w:g}" height="{h:g}" fill="#fff" stroke="#999"/>',
        f'<line x1="{x0:g}" x2="{x0 + w:g}" y1="{Y(0):.1f}" y2="{Y(0):.1f}" stroke="#ccc"/>',
    ]
    for v in (lim, -lim):
        txt = f"{v:+.3g}" if 1e-2 <= abs(v) < 1e3 else f"{v:+.2e}"  # fits in the left margin
        parts.append(f'<text x="{x0 - 4:g}" y="{Y(v) + 4:.1f}" text-anchor="end" font-size="11">{txt}</text>')
    step = 5.0 if t1 - t0 > 12 else 1.0 if t1 - t0 > 2 else 0.25
    for tk in np.arange(np.ceil(t0 / step) * step, t1 + 1e-9, step):
        parts.append(f'<text x="{X(tk):.1f}" y="{_PLOT_H - 8:g}" text-anchor="middle" font-size="11">{tk:g}</text>')
    for j, (c, name) in enumerate(zip(_COLORS, "xyz")):
        pts = " ".join(f"{X(a):.1f},{Y(b):.1f}" for a, b in zip(ts, es[:, j]) if np.isfinite(b))
        parts.append(f'<polyline fill="none" stroke="{c}" stroke-width="1.2" points="{pts}"/>')
        parts.append(f'<text x="{x0 + 8 + 22 * j:g}" y="{y0 + 14:g}" fill="{c}" font-size="12">{name}</text>')
    parts.append(
        f'<text x="{x0 + w - 4:g}" y="{y0 + 14:g}" text-anchor="end" font-size="11">{html.escape(what)}, t (s)</text>'
    )
    parts.append(
        f'<line class="cursor" x1="{x0:g}" x2="{x0:g}" y1="{y0:g}" y2="{y0 + h:g}" '
        'stroke="#000" stroke-width="1.5"/></svg>'
    )
    return "".join(parts), dict(t0=t0, t1=t1, x0=x0, w=w)


# ====================================================================== replays
def record_replay(
    result, fps: float = REPORT_FPS, strain: bool = True, title: str = "", cache: dict | None = None
) -> tuple[list[str], dict]:
    """A run's meshcat scene as base64 commands (no page), and what was drawn.

    Parameters
    ----------
    result : Result or path
    fps : float
        Keyframes per simulated second.
    strain : bool
        Colour the booms by bending moment.
    title : str
        First line of the scene's label.
    cache : dict, optional
        Shared between calls: arms and drawings rebuilt from identical ``meta["arm"]`` are reused.

    Returns
    -------
    commands : list[str]
    info : dict
        ``duration`` (s of simulated time), ``t0``, ``magnification``, ``vmax`` (N·m, or None),
        ``peak`` (label text, or ""), ``n_tracks``.
    """

    res = load_result(result) if isinstance(result, (str, Path)) else result
    cache = {} if cache is None else cache
    key = json.dumps((res.meta or {}).get("arm"), sort_keys=True, default=str)
    if key not in cache:
        arm = arm_from_description(res.meta["arm"]) if isinstance((res.meta or {}).get("arm"), dict) else None
        cache[key] = (arm, arm_drawing(arm, DEFAULT_SEGMENTS) if arm is not None else None)
    arm, drawing = cache[key]
    if arm is None:
        raise InputError("result.meta['arm']: missing, so the file does not say which arm made it")
    _, frames = prepare(res, arm, fps=fps, n_segments=DEFAULT_SEGMENTS)
    field = None
    if strain and drawing.booms:
        field = strain_field(arm, res.t, res.q, frames.times, DEFAULT_SEGMENTS)
    window = RecordingWindow()
    vis = import_meshcat().Visualizer(window=window)
    info = viz.draw(vis, drawing, frames, speed=1.0, title=title, strain=field)
    return window.commands(), dict(
        duration=frames.duration,
        t0=float(frames.times[0]),
        magnification=frames.magnification,
        n_tracks=info.n_tracks,
        vmax=None if field is None else field.vmax,
        peak="" if field is None else field.label().replace("\n", ", "),
    )


def _replay_block(i: int, label: str, info: dict, svg: str) -> str:

    legend = legend_html(info["vmax"]) if info["vmax"] is not None else ""
    peak = f" — {html.escape(info['peak'])}" if info["peak"] else ""
    return (
        f'<section class="replay" id="replay-{i}">'
        f'<div class="replay-head"><b>Replay</b> {html.escape(label)} — deflections ×{info["magnification"]:g}'
        f"{peak}</div>"
        f'<div class="replay-pane"><div class="meshcat-pane"></div>'
        f'<div class="replay-legend">{legend}</div></div>'
        f'<div class="replay-controls"><button class="play">play</button>'
        f'<input class="time" type="range" min="0" max="{info["duration"]:.6g}" step="0.01" value="0">'
        f'<span class="tlabel">t = 0.00 s</span></div>{svg}</section>'
    )


def write_report_html(
    path,
    markdown: str,
    figures_dir,
    replays: dict | None = None,
    *,
    title: str = "flexpin report",
    fps: float = REPORT_FPS,
    strain: bool = True,
) -> dict:
    """Write ``report.html``: the Markdown report with inline figures and a replay per run.

    Parameters
    ----------
    path : str or Path
        Output file (written atomically).
    markdown : str
        The report (``report.md``'s text).
    figures_dir : str or Path
        Folder that the Markdown's image paths are relative to.
    replays : dict[str, list[path]], optional
        Figure file name (as in the Markdown) → result files to replay under it.  A run listed
        under several figures is replayed once, under the first.
    title : str
        The page's ``<title>``.
    fps : float
        Keyframes per simulated second of the replays.
    strain : bool
        Colour the booms by bending moment.

    Returns
    -------
    dict
        ``path``, ``bytes``, ``seconds`` (time to write it), ``replays`` (list of dicts with
        ``name``, ``label``, ``bytes`` of its scene data, ``seconds``), ``figures`` (count).

    Raises
    ------
    InputError
        A figure or result file is missing or unreadable.
    """

    t_start = time.perf_counter()
    fdir = Path(figures_dir)
    seen: set = set()
    order: dict[str, list[Path]] = {}
    for fig, runs in (replays or {}).items():
        for r in runs:
            rp = Path(r)
            if rp.resolve() not in seen:
                seen.add(rp.resolve())
                order.setdefault(str(fig), []).append(rp)
    specs, stats, cache, n_fig = [], [], {}, [0]

    def image(src: str) -> str:
        p = fdir / src
        try:
            data = p.read_bytes()
        except OSError as exc:
            raise InputError(f"figure {src}: cannot read {p}: {exc}") from exc
        n_fig[0] += 1
        mime = (
            "image/png"
            if p.suffix.lower() == ".png"
            else "image/svg+xml"
            if p.suffix.lower() == ".svg"
            else "image/jpeg"
        )
        return f"data:{mime};base64," + base64.b64encode(data).decode("ascii")

    def after(src: str) -> str:
        blocks = []
        for rp in order.pop(src, []) + order.pop(Path(src).name, []):
            t0 = time.perf_counter()
            res = load_result(rp)
            i = len(specs)
            label = run_label(res, rp.stem)
            if res.status != "ok":
                label += f" ({res.status} at t = {res.t_end:.3g} s)"
            cmds, info = record_replay(res, fps=fps, strain=strain, cache=cache)  # label: in the page
            svg, axis = error_svg(res, f"errplot-{i}")
            specs.append(dict(id=f"replay-{i}", commands=cmds, duration=info["duration"], t0=info["t0"], axis=axis))
            blocks.append(_replay_block(i, label, info, svg))
            stats.append(
                dict(
                    name=rp.stem,
                    label=label,
                    bytes=sum(len(c) for c in cmds) + len(svg),
                    seconds=time.perf_counter() - t0,
                )
            )
        return "\n".join(blocks)

    body = markdown_to_html(markdown, image=image, after_image=after)
    leftovers = [str(p) for v in order.values() for p in v]
    if leftovers:  # runs whose figure is not in the report: replay them at the end
        body += "\n<h2>Replays</h2>\n"
        for key in list(order):
            body += after(key)
    data = ",\n".join(json.dumps(s) for s in specs)
    page = _PAGE.format(title=html.escape(title), body=body, mainminjs=viewer_js() if specs else "", specs=data, js=_JS)
    out = atomic_write_text(path, page)
    return dict(
        path=str(out), bytes=out.stat().st_size, seconds=time.perf_counter() - t_start, replays=stats, figures=n_fig[0]
    )


_JS = r"""
function flexpinBytes(b64) {
  const s = atob(b64), bytes = new Uint8Array(s.length);
  for (let j = 0; j < s.length; j++) bytes[j] = s.charCodeAt(j);
  return bytes;
}
function flexpinReplay(spec) {
  const el = document.getElementById(spec.id);
  const pane = el.querySelector('.meshcat-pane');
  const viewer = new MeshCat.Viewer(pane);
  // meshcat sizes its canvas to the window's height: size it to the pane instead, on every call
  const setSize = viewer.set_3d_pane_size;
  viewer.set_3d_pane_size = (w, h) => setSize.call(viewer, w === undefined ? pane.offsetWidth : w,
                                                    h === undefined ? pane.offsetHeight : h);
  viewer.set_3d_pane_size();
  for (const c of spec.commands) viewer.handle_command_bytearray(flexpinBytes(c));
  spec.commands = null;
  const anim = viewer.animator, slider = el.querySelector('input.time'), button = el.querySelector('button.play');
  const tlabel = el.querySelector('.tlabel'), cursor = el.querySelector('line.cursor'), ax = spec.axis;
  anim.pause(); anim.seek(0);
  const now = () => anim.actions.reduce((m, a) => Math.max(m, a.time), 0);
  function show(t) {                       // t: replay time = simulated time - t0 (speed 1)
    const ts = spec.t0 + t, f = Math.max(0, Math.min(1, (ts - ax.t0) / (ax.t1 - ax.t0)));
    const x = (ax.x0 + ax.w * f).toFixed(2);
    cursor.setAttribute('x1', x); cursor.setAttribute('x2', x);
    tlabel.textContent = 't = ' + ts.toFixed(2) + ' s';
  }
  function seek(t) { anim.pause(); anim.seek(t); slider.value = t; show(t); button.textContent = 'play'; }
  slider.addEventListener('input', () => seek(parseFloat(slider.value)));
  button.addEventListener('click', () => {
    if (anim.playing) { seek(now()); return; }
    const t = parseFloat(slider.value);
    if (t >= spec.duration - 1e-3) { anim.reset(); }
    else { anim.actions.forEach(a => { a.paused = false; a.enabled = true; }); anim.seek(t); }
    anim.play(); button.textContent = 'pause';
  });
  (function tick() {
    if (anim.playing) {
      const t = now(); slider.value = t; show(t);
      if (t >= spec.duration - 1e-6) { anim.pause(); button.textContent = 'play'; }
    }
    requestAnimationFrame(tick);
  })();
  show(0);
  return {viewer: viewer, element: el, seek: seek, time: () => parseFloat(slider.value), spec: spec};
}
window.flexpin_replays = FLEXPIN_SPECS.map(flexpinReplay);
window.flexpin_loaded = true;
"""

_PAGE = """<!DOCTYPE html>
<html>
<head><meta charset="utf-8"><title>{title}</title>
<style>
body {{ font: 15px/1.45 system-ui, sans-serif; margin: 0; color: #222; background: #fafafa; }}
main {{ max-width: 1180px; margin: 0 auto; padding: 8px 24px 60px; }}
table {{ border-collapse: collapse; margin: 8px 0 16px; font-size: 13px; }}
th, td {{ border: 1px solid #ccc; padding: 3px 7px; text-align: left; vertical-align: top; }}
th {{ background: #eee; }}
code {{ background: #eee; padding: 0 3px; border-radius: 3px; }}
figure.fig {{ margin: 12px 0; }}
figure.fig img {{ max-width: 100%; border: 1px solid #ddd; background: #fff; }}
figcaption {{ font-style: italic; color: #555; }}
section.replay {{ border: 1px solid #bbb; border-radius: 6px; margin: 10px 0 26px; padding: 8px; background: #fff; }}
.replay-pane {{ position: relative; height: 440px; overflow: hidden; }}
.meshcat-pane {{ width: 100%; height: 100%; }}
.replay-legend {{ position: absolute; left: 6px; bottom: 6px; background: rgba(255,255,255,0.85);
  border-radius: 4px; }}
.replay-controls {{ display: flex; gap: 10px; align-items: center; margin: 6px 0; }}
.replay-controls input.time {{ flex: 1; }}
.tlabel {{ font-variant-numeric: tabular-nums; min-width: 7em; }}
svg.errplot {{ width: 100%; height: 170px; display: block; }}
</style></head>
<body>
<main>
{body}
</main>
<script>
{mainminjs}
</script>
<script>
var FLEXPIN_SPECS = [
{specs}
];
if (FLEXPIN_SPECS.length === 0) {{ window.flexpin_replays = []; window.flexpin_loaded = true; }}
else {{
{js}
}}
</script>
</body>
</html>
"""
