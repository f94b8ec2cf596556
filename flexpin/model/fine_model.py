"""The fine Pinocchio model of a flexible link: Gauss-station bodies on 6-dof joints.

A flexible link's kinetic energy is evaluated by Gauss–Legendre quadrature: the beam becomes
``n_quadrature`` point bodies at the Gauss stations x_k (mass w_k ρA, polar inertia w_k ρJ about
the section normal), each on a 6-dof joint of the link frame whose coordinates are the modal
field at x_k, and a massless tip body carrying the outboard joint (see :mod:`flexpin.model.arm`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ..errors import InputError
from .beam import Beam
from .kinematics import S_inv

#: Default number of Gauss stations per flexible link.
DEFAULT_QUADRATURE = 8


def _add_six_dof(model: pin.Model, parent: int, placement: pin.SE3, name: str) -> tuple[int, int]:
    """Translation (3) then rotations about z, y, x: q = [u_x, u_y, u_z, ϑ_z, ϑ_y, ϑ_x], q̇ = v.

    Built as a chain of basic joints with massless intermediate bodies rather than a composite
    or ``SphericalZYX`` joint: Pinocchio's RNEA derivatives and Coriolis matrix are wrong for
    those (measured: errors of order 1 against finite differences), and correct for basic joints.
    Returns (first joint id, last joint id); their velocity indices are contiguous.
    """
    first = model.addJoint(parent, pin.JointModelTranslation(), placement, f"{name}_t")
    j = first
    for axis, jm in (("rz", pin.JointModelRZ()), ("ry", pin.JointModelRY()), ("rx", pin.JointModelRX())):
        j = model.addJoint(j, jm, pin.SE3.Identity(), f"{name}_{axis}")
    return first, j


def _rotation_x_to(d: np.ndarray) -> np.ndarray:
    """Smallest rotation taking e_x to the unit vector ``d`` (the beam frame's orientation)."""
    ex = np.array([1.0, 0.0, 0.0])
    c = float(ex @ d)
    axis = np.cross(ex, d)
    s = np.linalg.norm(axis)
    if s < 1e-12:
        if c > 0:
            return np.eye(3)
        return np.diag([-1.0, -1.0, 1.0])  # rotation by π about z
    return pin.exp3(axis / s * np.arctan2(s, c))


def _field_rows(beam: Beam, x: float) -> np.ndarray:
    """6 × n_modes map q_e → [u_x, u_y, u_z, ϑ_z, ϑ_y, ϑ_x] at station x (ZYX joint order)."""
    Phi, Th = beam.shapes([x])
    return np.vstack([Phi[0], Th[0][[2, 1, 0]]])


@dataclass(frozen=True)
class FlexibleLink:
    """Where one flexible link lives inside the assembled models."""

    name: str
    beam: Beam
    rigid_joint: int  #: joint index (rigid model) whose body is this link
    beam_placement: pin.SE3  #: beam frame in that joint's frame (x along the beam)
    coord_slice: slice  #: its elastic coordinates inside q
    node_joints: tuple  #: fine-model ids of the first joint of each Gauss station
    tip_joint: int  #: fine-model id of the first joint of the (massless) tip body
    stations: np.ndarray  #: Gauss stations x_k (m)
    weights: np.ndarray  #: Gauss weights w_k (m)


def _add_beam(model: pin.Model, parent: int, placement: pin.SE3, beam: Beam, n_quadrature: int, prefix: str):
    """Add a beam's Gauss-station bodies and tip body under joint ``parent``.

    Returns (first joint ids of the stations, (first, last) joint ids of the tip, stations,
    weights); the tip's last joint carries the outboard chain.
    """
    t, w = np.polynomial.legendre.leggauss(n_quadrature)
    L = beam.length
    xs, ws = 0.5 * L * (t + 1.0), 0.5 * L * w
    nodes = []
    for k, (x, wk) in enumerate(zip(xs, ws)):
        pl = placement * pin.SE3(np.eye(3), np.array([x, 0.0, 0.0]))
        first, last = _add_six_dof(model, parent, pl, f"{prefix}_node{k}")
        model.appendBodyToJoint(
            last, pin.Inertia(wk * beam.rho_A, np.zeros(3), np.diag([wk * beam.rho_J, 0.0, 0.0])), pin.SE3.Identity()
        )
        nodes.append(first)
    tip_pl = placement * pin.SE3(np.eye(3), np.array([L, 0.0, 0.0]))
    tip_first, tip = _add_six_dof(model, parent, tip_pl, f"{prefix}_tip")
    return tuple(nodes), (tip_first, tip), xs, ws


def beam_rigid_inertia(beam: Beam, placement: pin.SE3) -> pin.Inertia:
    """Rigid inertia of the undeformed uniform beam, expressed in the link joint frame."""
    m, L = beam.mass, beam.length
    I_beam = pin.Inertia(m, np.array([L / 2, 0.0, 0.0]), np.diag([beam.rho_J * L, m * L * L / 12, m * L * L / 12]))
    return placement.act(I_beam)


def rho_dot_from_twist_unchecked(rho: np.ndarray, nu: np.ndarray, R: np.ndarray) -> np.ndarray:
    """ρ̇ = P_t⁻¹ ν_t with the closed-form S⁻¹ (no checks; R is the frame rotation)."""
    return np.concatenate([R @ nu[:3], S_inv(rho[3:]) @ nu[3:]])


def _zyx(z: float, y: float, x: float) -> np.ndarray:
    cz, sz, cy, sy, cx, sx = np.cos(z), np.sin(z), np.cos(y), np.sin(y), np.cos(x), np.sin(x)
    Rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1.0]])
    Ry = np.array([[cy, 0, sy], [0, 1.0, 0], [-sy, 0, cy]])
    Rx = np.array([[1.0, 0, 0], [0, cx, -sx], [0, sx, cx]])
    return Rz @ Ry @ Rx


#: Relative mass tolerance of the residual link body: a URDF mass that equals ρA·L in its 7th
#: significant digit (a mass printed as 269.4252 for 269.4252026 kg) is the beam's mass.
RESIDUAL_MASS_RTOL = 5e-7


def residual_inertia(link: pin.Inertia, beam: pin.Inertia, where: str) -> pin.Inertia:
    """The URDF link inertia minus the beam's rigid inertia: what the link carries besides the beam.

    The residual must be a physical body.  When its mass is within
    :data:`RESIDUAL_MASS_RTOL` of zero (relative to the link mass) it is taken to be exactly zero —
    mass, first moment and rotational inertia together, since a massless body has neither — after
    checking that the URDF's first moment and rotational inertia (about the joint origin) also
    match the beam's to the same rounding (1e-5 relative: a 7-digit mass times a 7-digit centre of
    mass).  Otherwise the residual mass must be positive and its rotational inertia about its own
    centre of mass that of a non-negative mass distribution (second moment ½ tr(I) 1 − I positive
    semi-definite, i.e. the triangle inequalities), round-off below 1e-6 of the link's inertia clipped.

    Parameters
    ----------
    link : pinocchio.Inertia
        The URDF's inertia of the link (joint frame).
    beam : pinocchio.Inertia
        The undeformed beam's rigid inertia (joint frame), :func:`beam_rigid_inertia`.
    where : str
        Prefix of the error messages (``"flexible['link2']"``).

    Returns
    -------
    pinocchio.Inertia
        The residual body (``pin.Inertia.Zero()`` when clamped).
    """
    m_l, m_b = link.mass, beam.mass
    h_l, h_b = m_l * link.lever, m_b * beam.lever
    # rotational inertia about the joint origin: I_c + m (|c|² 1 − c cᵀ)
    I_l = link.inertia + m_l * (link.lever @ link.lever * np.eye(3) - np.outer(link.lever, link.lever))
    I_b = beam.inertia + m_b * (beam.lever @ beam.lever * np.eye(3) - np.outer(beam.lever, beam.lever))
    m_r = m_l - m_b
    tol = RESIDUAL_MASS_RTOL * max(m_l, m_b)
    if m_r < -tol:
        raise InputError(
            f"{where}.rho_A: the beam mass rho_A*L = {m_b:.9g} kg exceeds the URDF mass of the link, "
            f"{m_l:.9g} kg: lower rho_A or fix the URDF"
        )
    if m_r <= tol:
        h_scale = max(np.linalg.norm(h_b), np.linalg.norm(h_l), 1e-300)
        I_scale = max(np.linalg.norm(I_b), np.linalg.norm(I_l), 1e-300)
        if np.linalg.norm(h_l - h_b) > 1e-5 * h_scale:
            raise InputError(
                f"{where}: the URDF mass of the link is the beam's, rho_A*L = {m_b:.9g} kg, but its centre of mass "
                f"{np.round(link.lever, 9).tolist()} m is not the beam's mid-span {np.round(beam.lever, 9).tolist()} m"
            )
        if np.linalg.norm(I_l - I_b) > 1e-5 * I_scale:
            raise InputError(
                f"{where}: the URDF mass of the link is the beam's, rho_A*L = {m_b:.9g} kg, but its rotational "
                f"inertia differs from the uniform beam's (relative {np.linalg.norm(I_l - I_b) / I_scale:.2g}): "
                "make the URDF inertia the beam's (transverse m L^2/12 about mid-span, axial rho_J*L)"
            )
        return pin.Inertia.Zero()
    c_r = (h_l - h_b) / m_r
    I_c = I_l - I_b - m_r * (c_r @ c_r * np.eye(3) - np.outer(c_r, c_r))
    I_c = 0.5 * (I_c + I_c.T)
    # physically consistent: a non-negative mass distribution has a positive semi-definite second
    # moment Σ = ½ tr(I) 1 − I about its centre of mass (⇔ I ⪰ 0 and the triangle inequalities)
    ev, V = np.linalg.eigh(0.5 * np.trace(I_c) * np.eye(3) - I_c)
    if ev[0] < -1e-6 * max(np.linalg.norm(I_l), 1e-300):
        raise InputError(
            f"{where}: the URDF inertia of the link minus the beam's leaves a residual body of {m_r:.6g} kg whose "
            f"rotational inertia no mass distribution has (second moment eigenvalue {ev[0]:.3g} kg m^2 about its "
            "centre of mass): fix the URDF inertia or the beam properties"
        )
    # round-off below the tolerance: the nearest consistent inertia (Σ clipped to Σ ⪰ 0)
    S = (V * np.maximum(ev, 0.0)) @ V.T
    I_c = np.trace(S) * np.eye(3) - S
    return pin.Inertia(m_r, c_r, I_c)
