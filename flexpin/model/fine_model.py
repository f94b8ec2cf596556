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
