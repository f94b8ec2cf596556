"""Strain colouring for :mod:`flexpin.viz`: the bending moment along each flexible link.

For a beam with elastic coordinates q_e = [v_1..v_nb, w_1..w_nb, u, φ] (see :mod:`flexpin.modes`)
the transverse deflections are v(x) = Σ ψ_k(x) v_k (along local y) and w(x) = Σ ψ_k(x) w_k
(along local z), and the bending moments are

    M_z(x) = EI_z v''(x),   M_y(x) = EI_y w''(x),   |M|(x) = sqrt(M_y² + M_z²),

with ψ_k'' the second derivatives of the clamped-free shapes (:func:`flexpin.model.beam._bending`).
Stretch and torsion do not enter.  Each boom segment k of N is coloured by |M| at its midpoint
x = (k + ½) L / N, on one colour scale 0 … max over the whole run, so colours compare across
time; the peak over the run (finer stations, every output sample) is reported with its link,
station x and time t.
"""

from __future__ import annotations

import html
from dataclasses import dataclass

import numpy as np

from ..model.beam import Beam, _bending

__all__ = [
    "curvature_shapes",
    "bending_moment",
    "StrainField",
    "strain_field",
    "colormap",
    "format_moment",
    "legend_html",
    "add_strain_tracks",
    "PEAK_STATIONS",
]

#: Stations per link at which the run's peak |M| is searched (both ends included).
PEAK_STATIONS = 41

#: The colour scale: viridis at five stops (dark violet = 0 … yellow = the run's peak |M|).
_STOPS = np.array(
    [[0.267, 0.005, 0.329], [0.229, 0.322, 0.546], [0.128, 0.567, 0.551], [0.369, 0.789, 0.383], [0.993, 0.906, 0.144]]
)


def curvature_shapes(beam: Beam, x) -> np.ndarray:
    """Curvature shape matrix: (v''(x), w''(x)) = C(x) q_e.

    Parameters
    ----------
    beam : Beam
    x : array_like (S,)
        Stations along the beam (m), 0 … L.

    Returns
    -------
    ndarray (S, 2, n_modes)
        Row 0 gives v'' (deflection along local y), row 1 gives w'' (along local z), 1/m per unit
        coordinate.
    """
    x = np.atleast_1d(np.asarray(x, dtype=float))
    nb = beam.n_bending
    C = np.zeros((x.size, 2, beam.n_modes))
    for k in range(1, nb + 1):
        d2 = _bending(x, beam.length, k, 2)
        C[:, 0, k - 1] = d2
        C[:, 1, nb + k - 1] = d2
    return C


def bending_moment(beam: Beam, q_e, x) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Bending moments of one beam at stations ``x`` for one or many coordinate vectors.

    Parameters
    ----------
    beam : Beam
    q_e : array_like (..., n_modes)
        The beam's elastic coordinates (``q[link.coord_slice]``).
    x : array_like (S,)
        Stations (m).

    Returns
    -------
    M_z, M_y, M_abs : ndarray (..., S)
        EI_z v'', EI_y w'' and sqrt(M_y² + M_z²), N·m.
    """
    C = curvature_shapes(beam, x)
    q_e = np.asarray(q_e, dtype=float)
    curv = np.einsum("sij,...j->...si", C, q_e)
    Mz = beam.EI_z * curv[..., 0]
    My = beam.EI_y * curv[..., 1]
    return Mz, My, np.hypot(Mz, My)


@dataclass
class StrainField:
    """|M| of every boom segment at every keyframe, and the run's peak.

    Attributes
    ----------
    values : dict[str, ndarray (F, N)]
        Link name → |M| (N·m) at the N segment midpoints for each of the F keyframes.
    vmax : float
        Top of the colour scale: the largest |M| over the run (N·m); 0 … vmax maps to the colours.
    peak, peak_link, peak_x, peak_t : float, str, float, float
        The run's peak |M| (N·m), on which link, at which station x (m) and time t (s).
    """

    values: dict
    vmax: float
    peak: float
    peak_link: str
    peak_x: float
    peak_t: float

    def colors(self, link: str) -> np.ndarray:
        """(F, N, 3) RGB in [0, 1] of the segments of ``link``."""
        return colormap(self.values[link], self.vmax)

    def label(self) -> str:
        """Two lines for the scene's label: the peak value, then where and when."""
        return (
            f"peak |M| {format_moment(self.peak)}\n{self.peak_link}  x = {self.peak_x:.2f} m  t = {self.peak_t:.2f} s"
        )


def strain_field(arm, t, q, frame_times, n_segments: int) -> StrainField:
    """Bending moments of a run for drawing.

    Parameters
    ----------
    arm : FlexibleArm
    t : array_like (K,)
        The run's output times.
    q : array_like (K, nq)
        Its coordinates (true, not magnified).
    frame_times : array_like (F,)
        Keyframe times; q is interpolated linearly onto them (|M| is linear in q).
    n_segments : int
        Segments per boom.

    Returns
    -------
    StrainField
    """
    t = np.asarray(t, dtype=float)
    q = np.atleast_2d(np.asarray(q, dtype=float))
    frame_times = np.asarray(frame_times, dtype=float)
    values = {}
    peak, where = -1.0, ("", 0.0, 0.0)
    for lk in arm.links:
        L = lk.beam.length
        qe = q[:, lk.coord_slice]
        qf = (
            np.column_stack([np.interp(frame_times, t, qe[:, j]) for j in range(qe.shape[1])])
            if len(t) > 1
            else np.repeat(qe, len(frame_times), axis=0)
        )
        mid = (np.arange(n_segments) + 0.5) * L / n_segments
        values[lk.name] = bending_moment(lk.beam, qf, mid)[2]
        xs = np.linspace(0.0, L, PEAK_STATIONS)
        M = bending_moment(lk.beam, qe, xs)[2]
        i, s = np.unravel_index(int(np.argmax(M)), M.shape)
        if M[i, s] > peak:
            peak, where = float(M[i, s]), (lk.name, float(xs[s]), float(t[i]))
    peak = max(peak, 0.0)
    vmax = max([peak] + [float(v.max()) for v in values.values() if v.size])
    return StrainField(values, vmax, peak, *where)


def colormap(values, vmax: float) -> np.ndarray:
    """Colours of ``values`` on the scale 0 … vmax (viridis, five stops, linear between them).

    Parameters
    ----------
    values : array_like
    vmax : float
        Value drawn in the top colour (≤ 0: everything in the bottom colour).

    Returns
    -------
    ndarray (..., 3)
        RGB in [0, 1].
    """
    v = np.asarray(values, dtype=float)
    s = np.clip(v / vmax, 0.0, 1.0) if vmax > 0 else np.zeros_like(v)
    pos = s * (len(_STOPS) - 1)
    i = np.minimum(pos.astype(int), len(_STOPS) - 2)
    f = (pos - i)[..., None]
    return (1 - f) * _STOPS[i] + f * _STOPS[i + 1]


def format_moment(m: float) -> str:
    """``12.3 kN·m`` style (N·m, kN·m or MN·m, three significant figures)."""
    m = float(m)
    for scale, unit in ((1e6, "MN·m"), (1e3, "kN·m")):
        if abs(m) >= scale:
            return f"{m / scale:.3g} {unit}"
    return f"{m:.3g} N·m"


def legend_html(vmax: float, title: str = "bending moment |M|") -> str:
    """An HTML colour bar 0 … vmax with three ticks (inline CSS, no script, no network).

    Parameters
    ----------
    vmax : float
        Top of the scale (N·m).
    title : str

    Returns
    -------
    str
        A ``<div class="flexpin-legend">``.
    """
    grad = ", ".join(
        f"rgb({int(255 * r)},{int(255 * g)},{int(255 * b)}) {100 * k / (len(_STOPS) - 1):.0f}%"
        for k, (r, g, b) in enumerate(_STOPS)
    )
    ticks = "".join(
        f'<span style="position:absolute;left:{50 * k:.0f}%;transform:translateX(-50%);'
        f'white-space:nowrap">{html.escape(format_moment(vmax * k / 2) if k else "0")}</span>'
        for k in range(3)
    )
    return (
        '<div class="flexpin-legend" style="font:12px sans-serif;width:240px;padding:4px 30px 18px 14px;">'
        f"<div>{html.escape(title)}</div>"
        f'<div style="height:12px;background:linear-gradient(to right, {grad});border:1px solid #555"></div>'
        f'<div style="position:relative;height:14px">{ticks}</div></div>'
    )


def add_strain_tracks(anim, vis, drawing, times, field: StrainField) -> int:
    """Add one ``material.color`` track per boom segment to a :class:`~flexpin.viz.anim.TrackAnimation`.

    Parameters
    ----------
    anim : flexpin.viz.anim.TrackAnimation
    vis : meshcat.Visualizer
        The visualizer whose ``flexpin/booms/<link>/seg<k>`` hold the segment meshes (each with
        its own material).
    drawing : ArmDrawing
    times : ndarray (F,)
        Keyframe times of ``field`` (the track times are ``times - times[0]``).
    field : StrainField

    Returns
    -------
    int
        Tracks added.
    """
    n = 0
    kt = np.asarray(times, dtype=float) - float(times[0])
    for b in drawing.booms:
        rgb = field.colors(b.link)
        for k in range(b.n_segments):
            node = vis[f"{drawing.segment_path(b.link, k)}/<object>"].path.lower()
            anim.add_track(node, "material.color", "color", kt, rgb[:, k])
            n += 1
    return n
