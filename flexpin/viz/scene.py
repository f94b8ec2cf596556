"""What :mod:`flexpin.viz` draws, as plain data: the parts of an arm and their poses over a run.

Nothing here talks to meshcat's server; :mod:`flexpin.viz` turns these poses into meshcat
objects, transforms and an ``Animation``.

Scene paths (all below meshcat's root ``/meshcat``; ``<link>`` is a URDF link name)
-------------------------------------------------------------------------------------
``flexpin``                       scene root: a fixed transform that turns the arm's +y axis
                                  (shoulder-yaw axis) up on screen and centres the run at the
                                  origin, where meshcat's orbit camera looks.  Every node below it
                                  is expressed in the arm's base frame.
``flexpin/links/<link>``          the link's body frame (animated); its URDF visuals hang below
                                  it as ``visual<k>`` (fixed offsets).  On a flexible link the
                                  visual that pictures the beam itself is left out: the beam is
                                  drawn by the segments below.
``flexpin/booms/<link>/seg<k>``   segment k = 0 … N−1 of a flexible link (animated): origin at the
                                  midpoint of the chord between stations kL/N and (k+1)L/N of the
                                  *drawn* (magnified) deformed centreline, x axis along that chord.
``flexpin/payload``               the end-effector frame (animated); the payload cylinder runs from
                                  its origin along +x (SPEC §3).
``flexpin/desired_path``          the desired tip path ρ_d (static line), when the result has it.
``flexpin/tip_trail/piece<k>``    the drawn tip path, in pieces that appear as the run reaches them.
``flexpin/label``                 the magnification label.
``flexpin/base_axes``             a triad at the arm base.

Magnification
-------------
The drawn configuration is q_draw = col{θ, M·q_e}: the elastic coordinates are multiplied by M
and the whole chain (booms, outboard links, payload, tip trail) follows from the exact kinematics
of q_draw, so the picture stays connected.  M = 1 draws the true configuration.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from ..errors import InputError
from ..model.arm import FlexibleArm
from .meshes import build_visual_model, collision_lib

#: Rotation taking the arm's frame to meshcat's world: arm +y (shoulder-yaw axis) → screen up (+z).
VIEW_ROTATION = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])

#: Fraction of the shortest boom length that the largest drawn deflection reaches by default.
DEFAULT_DEFLECTION_FRACTION = 0.08

#: Seconds of run per piece of the tip trail.
TRAIL_PIECE_SECONDS = 0.5


@dataclass(frozen=True)
class RigidVisual:
    """One URDF visual, fixed to a link frame."""

    link: str  #: URDF link (body frame) name
    index: int  #: k in ``links/<link>/visual<k>``
    geometry: object  #: pinocchio.GeometryObject
    offset: np.ndarray  #: 4×4 placement of the visual in the link frame


@dataclass(frozen=True)
class BoomDrawing:
    """How a flexible link is drawn: N cylinder segments along its centreline."""

    link: str
    length: float
    n_segments: int
    radius: float
    color: tuple  #: rgba in [0, 1]

    @property
    def stations(self) -> np.ndarray:
        """Segment end stations x_k = k L / N, k = 0 … N."""
        return np.linspace(0.0, self.length, self.n_segments + 1)


@dataclass
class ArmDrawing:
    """The drawable parts of a :class:`~flexpin.model.arm.FlexibleArm`.

    Build it with :func:`arm_drawing`.
    """

    arm: FlexibleArm
    links: dict  #: link name → fine-model frame id of its body frame
    visuals: list  #: [RigidVisual]
    booms: list  #: [BoomDrawing]
    payload: tuple | None  #: (length, radius) of the payload cylinder, or None
    _data: object = field(default=None, repr=False)
    _beam_cache: dict = field(default=None, repr=False)

    # ------------------------------------------------------------------ paths
    def link_path(self, link: str) -> str:
        return f"flexpin/links/{link}"

    def segment_path(self, link: str, k: int) -> str:
        return f"flexpin/booms/{link}/seg{k}"

    @property
    def animated_paths(self) -> list[str]:
        """Every node whose transform is animated (relative to ``/meshcat``)."""
        paths = [self.link_path(n) for n in self.links]
        paths += [self.segment_path(b.link, k) for b in self.booms for k in range(b.n_segments)]
        if self.payload is not None:
            paths.append("flexpin/payload")
        return paths

    # ------------------------------------------------------------------ kinematics
    def poses(self, q_draw) -> tuple[dict[str, np.ndarray], np.ndarray]:
        """4×4 poses (arm base frame) of every animated node for one drawn configuration.

        Parameters
        ----------
        q_draw : array_like (nq,)
            The configuration to draw (already magnified, see :func:`magnified`).

        Returns
        -------
        poses : dict[str, ndarray (4, 4)]
            Path (see :attr:`animated_paths`) → pose.
        tip : ndarray (3,)
            The drawn end-effector position.
        """
        arm = self.arm
        q_draw = np.asarray(q_draw, dtype=float)
        if self._data is None:
            self._data = pin.Data(arm.model)
        data = self._data
        pin.framesForwardKinematics(arm.model, data, arm.T @ q_draw)
        out = {}
        for name, fid in self.links.items():
            out[self.link_path(name)] = data.oMf[fid].homogeneous.copy()
        for b in self.booms:
            p, R = self._centreline(q_draw, b)
            T = _segment_poses(p, R)
            for k in range(b.n_segments):
                out[self.segment_path(b.link, k)] = T[k]
        if self.payload is not None:
            out["flexpin/payload"] = data.oMf[arm.ee_id].homogeneous.copy()
        return out, data.oMf[arm.ee_id].translation.copy()

    def poses_many(self, q_draw) -> tuple[list[dict], np.ndarray]:
        """:meth:`poses` of many configurations (rows of ``q_draw``), the beam parts vectorised.

        Parameters
        ----------
        q_draw : array_like (F, nq)

        Returns
        -------
        poses : list of F dicts (path → 4×4 pose)
        tips : ndarray (F, 3)
        """
        arm = self.arm
        Q = np.atleast_2d(np.asarray(q_draw, dtype=float))
        if self._data is None:
            self._data = pin.Data(arm.model)
        data = self._data
        F = len(Q)
        links = {self.link_path(n): np.empty((F, 4, 4)) for n in self.links}
        roots = {b.link: np.empty((F, 4, 4)) for b in self.booms}
        ee, tips = np.empty((F, 4, 4)), np.empty((F, 3))
        for f, qd in enumerate(Q):
            pin.framesForwardKinematics(arm.model, data, arm.T @ qd)
            for name, fid in self.links.items():
                links[self.link_path(name)][f] = data.oMf[fid].homogeneous
            for b in self.booms:
                lk, jid, _, _ = self._beam(b)
                roots[b.link][f] = (data.oMi[jid] * lk.beam_placement).homogeneous
            ee[f] = data.oMf[arm.ee_id].homogeneous
        tips[:] = ee[:, :3, 3]
        segs = {}
        for b in self.booms:
            lk, _, Phi, Th = self._beam(b)
            qe = Q[:, lk.coord_slice]
            u, r = np.einsum("sij,fj->fsi", Phi, qe), np.einsum("sij,fj->fsi", Th, qe)
            u[..., 0] += b.stations
            Rr, tr = roots[b.link][:, :3, :3], roots[b.link][:, :3, 3]
            p = np.einsum("fij,fsj->fsi", Rr, u) + tr[:, None, :]
            R = np.einsum("fij,fsjk->fsik", Rr, _zyx_stack(r[..., 2], r[..., 1], r[..., 0]))
            T = _segment_poses(p, R)
            for k in range(b.n_segments):
                segs[self.segment_path(b.link, k)] = T[:, k]
        out = []
        for f in range(F):
            d = {path: arr[f] for path, arr in links.items()}
            d.update({path: arr[f] for path, arr in segs.items()})
            if self.payload is not None:
                d["flexpin/payload"] = ee[f]
            out.append(d)
        return out, tips

    def _beam(self, b: BoomDrawing) -> tuple:
        """(FlexibleLink, fine-model joint id, Φ and Θ at the boom's stations), cached."""
        if self._beam_cache is None:
            self._beam_cache = {}
        if b.link not in self._beam_cache:
            arm = self.arm
            lk = next(lk for lk in arm.links if lk.name == b.link)
            jid = arm.model.getJointId(arm.urdf_model.names[lk.rigid_joint])
            Phi, Th = lk.beam.shapes(b.stations)
            self._beam_cache[b.link] = (lk, jid, Phi, Th)
        return self._beam_cache[b.link]

    def _centreline(self, q_draw: np.ndarray, b: BoomDrawing) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`FlexibleArm.link_centreline` at the boom's stations, vectorised over them, from
        the forward kinematics :meth:`poses` has just run (``self._data``)."""
        lk, jid, Phi, Th = self._beam(b)
        root = self._data.oMi[jid] * lk.beam_placement
        qe = q_draw[lk.coord_slice]
        u, r = Phi @ qe, Th @ qe  # (S, 3): displacement, (φ, −w′, v′)
        local = u.copy()
        local[:, 0] += b.stations
        p = local @ root.rotation.T + root.translation
        return p, root.rotation @ _zyx_stack(r[:, 2], r[:, 1], r[:, 0])

    def extent_points(self, poses: dict) -> np.ndarray:
        """Points whose bounding box contains the drawn arm and payload (for the camera)."""
        pts = [T[:3, 3] for T in poses.values()]
        for b in self.booms:
            for k in (0, b.n_segments - 1):
                T = poses[self.segment_path(b.link, k)]
                half = 0.5 * b.length / b.n_segments
                pts += [T[:3, 3] - half * T[:3, 0], T[:3, 3] + half * T[:3, 0]]
        if self.payload is not None:
            L, r = self.payload
            T = poses["flexpin/payload"]
            for x in (0.0, L):
                c = T[:3, 3] + x * T[:3, 0]
                for s in (-r, r):
                    pts += [c + s * T[:3, 1], c + s * T[:3, 2]]
        return np.array(pts)


def _segment_pose(p0: np.ndarray, p1: np.ndarray, R0: np.ndarray) -> np.ndarray:
    """Frame at the chord midpoint, x along the chord, y from the section's y axis."""
    c = p1 - p0
    n = np.linalg.norm(c)
    x = c / n if n > 1e-12 else R0[:, 0]
    y = R0[:, 1] - (R0[:, 1] @ x) * x
    ny = np.linalg.norm(y)
    y = y / ny if ny > 1e-9 else R0[:, 2] - (R0[:, 2] @ x) * x
    y = y / np.linalg.norm(y)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2] = x, y, np.cross(x, y)
    T[:3, 3] = 0.5 * (p0 + p1)
    return T


def _zyx_stack(z: np.ndarray, y: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Rz(z) Ry(y) Rx(x) for arrays of angles: (S, 3, 3) (as ``flexpin.model.fine_model._zyx``)."""
    cz, sz, cy, sy, cx, sx = np.cos(z), np.sin(z), np.cos(y), np.sin(y), np.cos(x), np.sin(x)
    R = np.empty(z.shape + (3, 3))
    R[..., 0, 0], R[..., 0, 1], R[..., 0, 2] = cz * cy, cz * sy * sx - sz * cx, cz * sy * cx + sz * sx
    R[..., 1, 0], R[..., 1, 1], R[..., 1, 2] = sz * cy, sz * sy * sx + cz * cx, sz * sy * cx - cz * sx
    R[..., 2, 0], R[..., 2, 1], R[..., 2, 2] = -sy, cy * sx, cy * cx
    return R


def _segment_poses(p: np.ndarray, R: np.ndarray) -> np.ndarray:
    """:func:`_segment_pose` of every segment at once: (..., N, 4, 4) from stations p (..., N + 1, 3)
    and section rotations R (..., N + 1, 3, 3)."""
    c = p[..., 1:, :] - p[..., :-1, :]
    n = np.linalg.norm(c, axis=-1, keepdims=True)
    x = np.where(n > 1e-12, c / np.where(n > 1e-12, n, 1.0), R[..., :-1, :, 0])
    y0, z0 = R[..., :-1, :, 1], R[..., :-1, :, 2]
    y = y0 - np.sum(y0 * x, axis=-1, keepdims=True) * x
    ny = np.linalg.norm(y, axis=-1, keepdims=True)
    yz = z0 - np.sum(z0 * x, axis=-1, keepdims=True) * x
    y = np.where(ny > 1e-9, y, yz)
    y = y / np.linalg.norm(y, axis=-1, keepdims=True)
    T = np.zeros(c.shape[:-1] + (4, 4))
    T[..., :3, 0], T[..., :3, 1], T[..., :3, 2] = x, y, np.cross(x, y)
    T[..., :3, 3] = 0.5 * (p[..., 1:, :] + p[..., :-1, :])
    T[..., 3, 3] = 1.0
    return T


def _is_beam_picture(geom_obj, beam_axis: np.ndarray, length: float) -> bool:
    """Is this visual the picture of the beam itself (a cylinder along the beam, ≥ half its length)?"""
    coal = collision_lib()
    g = geom_obj.geometry
    if not isinstance(g, coal.Cylinder):
        return False
    axis = geom_obj.placement.rotation[:, 2]  # coal cylinders lie along their z axis
    return abs(abs(axis @ beam_axis) - 1.0) < 1e-6 and 2.0 * g.halfLength >= 0.5 * length


def arm_drawing(arm: FlexibleArm, n_segments: int = 10) -> ArmDrawing:
    """Collect what to draw for ``arm``: URDF visuals (via Pinocchio), booms, payload.

    Parameters
    ----------
    arm : FlexibleArm
        Must have been built from a URDF file (``arm.urdf_path``), whose visual geometry is used.
    n_segments : int
        Cylinder segments per flexible link (1 … 200).

    Raises
    ------
    InputError
        If ``n_segments`` is out of range or the arm has no URDF file to take visuals from.
    """
    if not isinstance(n_segments, (int, np.integer)) or isinstance(n_segments, bool) or not 1 <= n_segments <= 200:
        raise InputError(f"n_segments: must be an integer in 1 … 200, got {n_segments!r}")
    if not isinstance(arm, FlexibleArm):
        raise InputError(f"arm: expected a flexpin.FlexibleArm, got {type(arm).__name__}")
    if not arm.urdf_path:
        raise InputError(
            "arm.urdf_path: the arm was not built from a URDF file, so it has no visual "
            "geometry to draw; build it with FlexibleArm.from_urdf or flexpin.srms"
        )
    rm = arm.urdf_model

    gm = build_visual_model(rm, arm.urdf_path)  # package:// resolved; a missing mesh → a stand-in shape
    flex = {lk.name: lk for lk in arm.links}
    links, visuals, counts = {}, [], {}
    boom_style = {}
    for go in gm.geometryObjects:
        frame = rm.frames[go.parentFrame]
        name = frame.name
        if name in flex:
            lk = flex[name]
            axis = lk.beam_placement.rotation[:, 0]
            if name not in boom_style and _is_beam_picture(go, axis, lk.beam.length):
                boom_style[name] = (float(go.geometry.radius), tuple(float(c) for c in go.meshColor))
                continue
        if not arm.model.existFrame(name):  # pragma: no cover - every URDF frame is copied
            continue
        links.setdefault(name, arm.model.getFrameId(name))
        k = counts.get(name, 0)
        counts[name] = k + 1
        offset = (frame.placement.inverse() * go.placement).homogeneous
        visuals.append(RigidVisual(name, k, go, offset))
    booms = []
    for lk in arm.links:
        radius, color = boom_style.get(lk.name, (0.025 * lk.beam.length, (0.85, 0.85, 0.8, 1.0)))
        booms.append(BoomDrawing(lk.name, float(lk.beam.length), int(n_segments), radius, color))
    payload = None
    if arm.payload is not None:
        p = arm.payload
        L = p.length if p.length else 2.0 * float(np.linalg.norm(p.com)) or 1.0
        r = p.radius if p.radius else 0.2 * L
        payload = (float(L), float(r))
    return ArmDrawing(arm, links, visuals, booms, payload)


# ====================================================================== run → frames
def magnified(arm: FlexibleArm, q, magnification: float) -> np.ndarray:
    """q_draw = col{θ, M q_e} for one configuration or a stack of them (rows)."""
    q = np.array(q, dtype=float, copy=True)
    q[..., arm.n_joints :] *= magnification
    return q


def peak_deflection(arm: FlexibleArm, q) -> float:
    """Largest centreline displacement |Φ(x) q_e| (m) over the rows of ``q`` and 21 stations per link."""
    q = np.atleast_2d(np.asarray(q, dtype=float))
    peak = 0.0
    for lk in arm.links:
        Phi, _ = lk.beam.shapes(np.linspace(0.0, lk.beam.length, 21))
        u = np.einsum("sij,tj->tsi", Phi, q[:, lk.coord_slice])
        if u.size:
            peak = max(peak, float(np.sqrt((u**2).sum(axis=-1)).max()))
    return peak


def default_magnification(arm: FlexibleArm, q, fraction: float = DEFAULT_DEFLECTION_FRACTION) -> float:
    """A deflection magnification that makes the run's bending visible.

    The largest drawn deflection becomes about ``fraction`` × the shortest boom length (8 % by
    default, about half a metre on the SRMS, three boom radii); M is rounded down to 1, 2 or 5
    × 10ⁿ and is never below 1 (a run that already bends that much is drawn as it is).

    Parameters
    ----------
    arm : FlexibleArm
    q : array_like (N, nq)
        The run's coordinates.
    fraction : float
        Target drawn deflection / shortest boom length.
    """
    if not arm.links:
        return 1.0
    peak = peak_deflection(arm, q)
    if not np.isfinite(peak) or peak <= 1e-12:
        return 1.0
    target = fraction * min(lk.beam.length for lk in arm.links)
    raw = target / peak
    if raw <= 1.0:
        return 1.0
    e = np.floor(np.log10(raw))
    mant = raw / 10**e
    nice = 5.0 if mant >= 5 else 2.0 if mant >= 2 else 1.0
    return float(min(nice * 10**e, 1e4))


def frame_times(t0: float, t_end: float, fps: float) -> np.ndarray:
    """Sample times t0, t0 + 1/fps, … and t_end itself (so the animation lasts the whole run)."""
    n = int(np.floor((t_end - t0) * fps + 1e-9))
    times = t0 + np.arange(n + 1) / fps
    if t_end - times[-1] > 1e-9:
        times = np.append(times, t_end)
    return times


def interpolate_rows(t_src: np.ndarray, values: np.ndarray, t_new: np.ndarray) -> np.ndarray:
    """Linear interpolation of each column of ``values`` (rows at ``t_src``) onto ``t_new``."""
    values = np.asarray(values, dtype=float)
    return np.column_stack([np.interp(t_new, t_src, values[:, j]) for j in range(values.shape[1])])
