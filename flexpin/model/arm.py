"""FlexibleArm: a URDF, flexible links and a payload → the exact dynamics of eq. (1).

    M(q) q̈ + D q̇ + K q = B τ + f_non(q, q̇),   q = col{θ, q_e}

How the inertial terms are computed
-----------------------------------
A flexible link is a uniform beam whose centreline displacement and cross-section rotation
are the assumed-modes field  u(x) = Φ(x) q_e,  ϑ(x) = Θ(x) q_e  in the link frame (floating
frame of reference, clamped at the inboard joint).  Its kinetic energy

    T = ½ ∫₀ᴸ ρA |ṙ(x)|² dx + ½ ∫₀ᴸ ρJ (e_x(x) · ω(x))² dx

is evaluated by Gauss–Legendre quadrature: the beam becomes ``n_quadrature`` point bodies at the
Gauss stations x_k (mass w_k ρA, polar inertia w_k ρJ about the section normal), each on a
6-dof joint (translation then ZYX rotation) of the link frame whose coordinates *are* the
modal field at x_k, and a massless tip body carrying the outboard joint, displaced by u(L) and
rotated by the tip slopes and twist.  All those joint coordinates are the fixed linear map

    q_fine = T q,   v_fine = T q̇

so Pinocchio's exact rigid-body algorithms (C++) on the fine model give the exact Lagrangian
dynamics of the modal model:  M = Tᵀ M_fine T,  h = Tᵀ h_fine,  with every inertial
nonlinearity (elastic configuration dependence of M, all velocity-quadratic terms).  The
quadrature is exact for mass, first and second moments of the undeformed rod (so q_e = 0 gives
the URDF's rigid model exactly) and converges spectrally for the modal integrals (relative
error < 1e-7 of the SRMS cantilever frequencies at the default 8 stations).

Elastic energy is the exact modal ½ q_eᵀ K_ee q_e, plus the strain energy of the nonlinear axial
strain on the beams with ``geometric_stiffening`` (:mod:`flexpin.model.stiffening`; the elastic
force is then K q + ∂V_geo/∂q and its tangent stiffness :meth:`FlexibleArm.tangent_stiffness`);
D = diag{0, D_ee}.  Gravity (``gravity=``, zero by default: the SRMS is in orbit) is the fine
model's: Pinocchio's bias terms and derivatives, and the compiled chain's RNEA, include it.
"""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path

import numpy as np
import pinocchio as pin

from .._checks import vector
from ..errors import InputError
from . import stiffening as _stiffening
from .beam import Beam
from .fine_model import (
    DEFAULT_QUADRATURE,
    FlexibleLink,
    _add_beam,
    _field_rows,
    _rotation_x_to,
    beam_rigid_inertia,
    residual_inertia,
)
from .kinematics import RigidKinematics, S_inv, rho_from_se3, rotation_321
from .packing import chain_data
from .payload import Payload
from .potentials import Potentials, _gravity
from .tip_frames import TipFrames
from .urdf_tags import beam_axis, read_beam_tags

__all__ = ["FlexibleArm", "FlexibleLink", "DEFAULT_QUADRATURE"]

#: flexpin._kernels.plant once imported (numba costs ~0.3 s to import: not at ``import flexpin``)
_KERNELS: list = [None]


class FlexibleArm(Potentials, TipFrames):
    """A serial manipulator with flexible links and a rigid payload: the truth model.

    Build it with :meth:`from_urdf` or :func:`flexpin.srms`.  Coordinates are
    q = col{θ (n_joints), q_e (n_modes)}, velocities v = q̇ (same layout).

    Parameters
    ----------
    urdf_model : pinocchio.Model
        The rigid model of the URDF (serial chain of 1-dof joints, nq = nv).
    ee_frame : str
        Frame F_{N+1} at which ρ is measured and the payload is clamped.
    flexible : dict[str, Beam], optional
        Link name → beam properties, the whole set (a model carries no ``<flexpin:beam>``
        elements: :meth:`from_urdf` reads them from the file).
    payload : Payload, optional
        Rigid payload clamped at ``ee_frame``.
    n_quadrature : int
        Gauss stations per flexible link.
    urdf_path : str, optional
        The file the model came from (kept in :meth:`describe`).
    gravity : array_like (3,), optional
        Gravitational acceleration in the world (base) frame, m/s²; zero by default (in orbit).
        E.g. ``[0, 0, -9.81]`` for an arm on the ground.

    Attributes
    ----------
    rigid : RigidKinematics
        F(θ), J_θ(θ, 0) of the rigid URDF model (what a controller may use).
    rigid_model : pinocchio.Model
        The URDF's rigid model with the payload attached (the q_e ≡ 0 limit).
    model : pinocchio.Model
        The fine model (links + Gauss-station bodies + tip bodies + payload).
    T : ndarray (model.nv, nq)
        q_fine = T q.
    links : list[FlexibleLink]
    stiffness, damping : ndarray (nq, nq)
        K = diag{0, K_ee}, D = diag{0, D_ee}.
    B : ndarray (nq, n_joints)
        Input matrix, Bᵀ = [1 0].
    compiled_dynamics : bool
        True (default): the integrator's hot path evaluates M, h and the tip state with the
        compiled chain kernels (:mod:`flexpin._kernels.chain`) when the arm is a serial chain of
        1-dof joints; False: with the fine Pinocchio model, which the kernels are tested against.
    """

    def __init__(
        self,
        urdf_model: pin.Model,
        ee_frame: str = "ee",
        flexible: dict | None = None,
        payload: Payload | None = None,
        n_quadrature: int = DEFAULT_QUADRATURE,
        urdf_path: str | None = None,
        gravity=None,
    ):
        flexible = dict(flexible or {})
        self.gravity = _gravity(gravity)
        if not isinstance(n_quadrature, (int, np.integer)) or n_quadrature < 2:
            raise InputError(f"n_quadrature: must be an integer >= 2, got {n_quadrature!r}")
        if payload is not None and not isinstance(payload, Payload):
            raise InputError(f"payload: expected a flexpin.Payload, got {type(payload).__name__}")
        self.urdf_path = urdf_path
        self.urdf_model = urdf_model
        self.rigid = RigidKinematics(urdf_model, ee_frame)  # validates ee_frame and nq == nv
        self.ee_frame = ee_frame
        self.payload = payload
        self.n_quadrature = int(n_quadrature)
        #: use the compiled chain dynamics (:mod:`flexpin._kernels.chain`, the same Lagrangian as
        #: the fine Pinocchio model) in the integrator's hot path when the arm is a serial chain;
        #: False forces the fine Pinocchio model everywhere (the reference the kernels are tested on)
        self.compiled_dynamics = True
        self.n_joints = urdf_model.nv
        rm = urdf_model

        # ---- which joint carries each flexible link, and its beam frame
        specs = []
        for name, beam in flexible.items():
            if not isinstance(beam, Beam):
                raise InputError(f"flexible[{name!r}]: expected a flexpin.Beam, got {type(beam).__name__}")
            j, d, what = beam_axis(rm, name, ee_frame, f"flexible[{name!r}]")
            what += " in the URDF"
            Ld = float(np.linalg.norm(d))
            if abs(Ld - beam.length) > 1e-6 * max(1.0, Ld):
                raise InputError(
                    f"flexible[{name!r}].length: {beam.length} m disagrees with {what}, {Ld:.9g} m: set length={Ld:.9g}"
                )
            specs.append((j, name, beam, pin.SE3(_rotation_x_to(d / Ld), np.zeros(3))))
        specs.sort(key=lambda s: s[0])
        flex_of_joint = {s[0]: s for s in specs}
        self.n_modes = sum(s[2].n_modes for s in specs)
        self.nq = self.n_joints + self.n_modes

        # ---- assemble the fine model
        fm = pin.Model()
        fm.name = rm.name + "_flexible"
        fine_joint = {0: 0}
        tip_of = {}  # rigid joint id → (fine tip joint id, tip placement in link frame)
        links = []
        e0 = self.n_joints
        for j in range(1, rm.njoints):
            pj = rm.parents[j]
            if pj in tip_of:
                parent, tip_pl = tip_of[pj]
                pl = tip_pl.inverse() * rm.jointPlacements[j]
            else:
                parent, pl = fine_joint[pj], rm.jointPlacements[j]
            jid = fm.addJoint(
                parent,
                rm.joints[j],
                pl,
                rm.names[j],
                rm.effortLimit[rm.idx_vs[j] : rm.idx_vs[j] + 1],
                rm.velocityLimit[rm.idx_vs[j] : rm.idx_vs[j] + 1],
                rm.lowerPositionLimit[rm.idx_qs[j] : rm.idx_qs[j] + 1],
                rm.upperPositionLimit[rm.idx_qs[j] : rm.idx_qs[j] + 1],
            )
            fine_joint[j] = jid
            if j in flex_of_joint:
                _, name, beam, B_pl = flex_of_joint[j]
                residual = residual_inertia(rm.inertias[j], beam_rigid_inertia(beam, B_pl), f"flexible[{name!r}]")
                fm.appendBodyToJoint(jid, residual, pin.SE3.Identity())
                nodes, (tip_first, tip), xs, ws = _add_beam(fm, jid, B_pl, beam, self.n_quadrature, name)
                tip_of[j] = (tip, B_pl * pin.SE3(np.eye(3), np.array([beam.length, 0.0, 0.0])))
                links.append(FlexibleLink(name, beam, j, B_pl, slice(e0, e0 + beam.n_modes), nodes, tip_first, xs, ws))
                e0 += beam.n_modes
            else:
                fm.appendBodyToJoint(jid, rm.inertias[j], pin.SE3.Identity())
        self.links = links

        # ---- frames (links, joints, ee): frames on a flexible link at its tip follow the tip
        frame_map = {0: 0}
        for fid in range(1, len(rm.frames)):
            f = rm.frames[fid]
            pj, pl = f.parentJoint, f.placement
            parent = fine_joint[pj]
            if pj in tip_of:
                tip, tip_pl = tip_of[pj]
                if np.linalg.norm(pl.translation - tip_pl.translation) < 1e-9 * max(
                    1.0, np.linalg.norm(tip_pl.translation)
                ):
                    parent, pl = tip, tip_pl.inverse() * pl
            frame_map[fid] = fm.addFrame(pin.Frame(f.name, parent, frame_map.get(f.parentFrame, 0), pl, f.type), False)
        self.ee_id = fm.getFrameId(ee_frame)

        # ---- payload, attached at the ee frame (to the fine model and to a rigid copy)
        self.rigid_model = pin.Model(rm)
        if payload is not None:
            ef = fm.frames[self.ee_id]
            fm.appendBodyToJoint(ef.parentJoint, payload.pinocchio_inertia(), ef.placement)
            rf = rm.frames[self.rigid.ee_id]
            self.rigid_model.appendBodyToJoint(rf.parentJoint, payload.pinocchio_inertia(), rf.placement)
        # gravity: zero (in orbit) unless given (Pinocchio's default is -9.81 m/s^2 along z)
        fm.gravity = pin.Motion(self.gravity, np.zeros(3))
        self.rigid_model.gravity = pin.Motion(self.gravity, np.zeros(3))
        self.model = fm
        self.data = pin.Data(fm)  # (Model.createData() costs 15–40 ms here, Data(model) 7 ms)
        self.rigid_data = pin.Data(self.rigid_model)

        # ---- the linear map q_fine = T q
        T = np.zeros((fm.nv, self.nq))
        for j in range(1, rm.njoints):
            T[fm.idx_vs[fine_joint[j]], rm.idx_vs[j]] = 1.0
        for lk in links:
            for jid, x in zip(lk.node_joints + (lk.tip_joint,), list(lk.stations) + [lk.beam.length]):
                T[fm.idx_vs[jid] : fm.idx_vs[jid] + 6, lk.coord_slice] = _field_rows(lk.beam, x)
        self.T = T
        self._Tt = np.ascontiguousarray(T.T)
        # Pinocchio's Python crba returns the full symmetric matrix in current releases; older
        # ones filled only the upper triangle.  Check once instead of symmetrising every call.
        Mf = pin.crba(fm, self.data, pin.neutral(fm))
        # crba(…, Convention.WORLD) (Pinocchio ≥ 3.x) leaves data.oMi current, which saves the hot
        # path a kinematics pass; older bindings take no convention argument
        try:
            pin.crba(fm, self.data, pin.neutral(fm), pin.Convention.WORLD)
            self._crba_world = True
        except (AttributeError, TypeError):
            self._crba_world = False
        self._crba_full = bool(np.allclose(Mf, Mf.T, rtol=0, atol=0))
        self.T = np.ascontiguousarray(T)
        # T by rows (CSR: pointers, columns, values) for the sparse projection Tᵀ A T of the
        # fine-model derivative matrices (flexpin._kernels.plant.project)
        nz = T != 0.0
        self._T_csr = (
            np.concatenate([[0], np.cumsum(nz.sum(axis=1))]).astype(np.int64),
            np.nonzero(nz)[1].astype(np.int64),
            np.ascontiguousarray(T[nz]),
        )

        # ---- K, D, B
        K = np.zeros((self.nq, self.nq))
        D = np.zeros((self.nq, self.nq))
        for lk in links:
            K[lk.coord_slice, lk.coord_slice] = lk.beam.modal_stiffness()
            D[lk.coord_slice, lk.coord_slice] = lk.beam.modal_damping()
        self.stiffness = K
        self.damping = D
        #: (first elastic index, tensors) of each beam with geometric stiffening
        self._stiff = [
            (lk.coord_slice.start, _stiffening.stiffening_of(lk.beam)) for lk in links if lk.beam.geometric_stiffening
        ]
        self.B = np.vstack([np.eye(self.n_joints), np.zeros((self.n_modes, self.n_joints))])
        self.total_link_mass = float(sum(rm.inertias[j].mass for j in range(1, rm.njoints)))

    # ================================================================== constructors
    @classmethod
    def from_urdf(
        cls,
        path,
        ee_frame: str = "ee",
        flexible: dict | bool | None = None,
        payload: Payload | None = None,
        n_quadrature: int = DEFAULT_QUADRATURE,
        *,
        tags: bool = True,
        gravity=None,
    ) -> "FlexibleArm":
        """Load a URDF (through Pinocchio) with its flexible links.

        The links that carry a ``<flexpin:beam>`` element (:mod:`flexpin.model.urdf_tags`) are
        flexible; ``flexible`` overrides them link by link.

        Parameters
        ----------
        path : str or Path
            URDF file.
        ee_frame : str
            Frame F_{N+1} at which ρ is measured and the payload is clamped.
        flexible : dict[str, Beam or None], False or None
            None, True or ``{}``: the URDF's tags as they are.  A dict: link name → beam, replacing the
            tag of that link or making an untagged link flexible; a value None makes that link
            rigid.  False: the rigid arm (the tags are not read).  The beam runs from the link's
            joint to its outboard joint (or to ``ee_frame`` on the last link); its length must
            match that offset.
        payload : Payload, optional
            Rigid payload clamped at ``ee_frame``.
        n_quadrature : int
            Gauss stations per flexible link.
        tags : bool
            False ignores the file's ``<flexpin:beam>`` elements: ``flexible`` is then the whole set.
        gravity : array_like (3,), optional
            Gravitational acceleration in the base frame (m/s²); zero by default.

        Returns
        -------
        FlexibleArm
        """
        path = Path(path)
        if not path.is_file():
            raise InputError(f"urdf: file not found: {path}")
        try:
            model = pin.buildModelFromUrdf(str(path))
        except Exception as exc:  # Pinocchio raises ValueError/RuntimeError with parser text
            raise InputError(f"urdf: cannot parse {path}: {str(exc).splitlines()[0] if str(exc) else exc}") from exc
        if flexible is False:
            beams = {}
        elif flexible is None or flexible is True or isinstance(flexible, dict):
            RigidKinematics(model, ee_frame)  # a bad ee_frame is named as such before a tag's beam needs it
            beams = read_beam_tags(path, model, ee_frame) if tags else {}
            for name, beam in (flexible if isinstance(flexible, dict) else {}).items():
                if beam is None:
                    links = [f.name for f in model.frames if f.type == pin.FrameType.BODY]
                    if name not in links:
                        raise InputError(f"flexible[{name!r}]: no link named {name!r} in the URDF; links are {links}")
                    beams.pop(name, None)
                else:
                    beams[name] = beam
        else:
            raise InputError(f"flexible: expected a dict of link name -> Beam, None or False, got {flexible!r}")
        return cls(model, ee_frame, beams, payload, n_quadrature, urdf_path=str(path), gravity=gravity)

    # ================================================================== description
    def describe(self) -> dict:
        """A JSON-able description from which :func:`arm_from_description` rebuilds this arm."""
        pl = None
        if self.payload is not None:
            p = self.payload
            pl = dict(
                mass=p.mass,
                first_moment=p.first_moment.tolist(),
                inertia=p.inertia.tolist(),
                length=p.length,
                radius=p.radius,
            )
        preset = getattr(self, "_preset", None)
        return dict(
            preset=preset,
            urdf=None if preset else self.urdf_path,
            ee_frame=self.ee_frame,
            flexible={lk.name: asdict(lk.beam) for lk in self.links},
            payload=pl,
            n_quadrature=self.n_quadrature,
            gravity=self.gravity.tolist(),
        )

    # ================================================================== helpers
    @property
    def joint_names(self) -> list[str]:
        """Names of the actuated joints, in θ order."""
        return [self.urdf_model.names[j] for j in range(1, self.urdf_model.njoints)]

    @property
    def coordinate_names(self) -> list[str]:
        """Names of the entries of q."""
        return self.joint_names + [f"{lk.name}.{m}" for lk in self.links for m in lk.beam.mode_labels()]

    def _q(self, q, name="q") -> np.ndarray:
        return vector(q, self.nq, name)

    def _fine(self, q) -> np.ndarray:
        return self.T @ q

    def split(self, q) -> tuple[np.ndarray, np.ndarray]:
        """(θ, q_e) of a coordinate vector."""
        return q[: self.n_joints], q[self.n_joints :]

    # ================================================================== dynamics
    @property
    def _kernels(self):
        """The compiled hot-path kernels (:mod:`flexpin._kernels.plant`; numba is imported on first use)."""
        k = _KERNELS[0]
        if k is None:
            from .._kernels import plant  # (deferred for start-up time: numba's import costs ~0.3 s)

            k = _KERNELS[0] = plant
        return k

    @property
    def _chain(self):
        """The compiled chain description (:func:`flexpin.model.packing.chain_data`), or None when
        the arm is not a serial chain of 1-dof joints or :attr:`compiled_dynamics` is False."""
        if not self.compiled_dynamics:
            return None
        cd = self.__dict__.get("_chain_cd", False)
        if cd is False:
            cd = self.__dict__["_chain_cd"] = chain_data(self)
        return cd

    # ---- unchecked kernels (the integrator's hot path; public methods validate then call these)
    def _mass(self, qf: np.ndarray) -> np.ndarray:
        Mf = pin.crba(self.model, self.data, qf)
        if not self._crba_full:
            Mf = np.triu(Mf) + np.triu(Mf, 1).T
        return self._Tt @ Mf @ self.T

    def _state_terms(self, q: np.ndarray, v: np.ndarray, explain: bool = True):
        """Everything one closed-loop evaluation needs from the plant, in two C++ passes.

        Returns (M, n, ρ, ρ̇) with n = h + D q̇ + K q, so that M q̈ = B τ − n.  At the 3-2-1 Euler
        singularity of the tip it raises :class:`SingularityError` explaining it, or with
        ``explain`` False returns ρ, ρ̇ with NaN angles (M and n are defined there).  The CRBA runs in
        the WORLD convention, which leaves ``data.oMi`` current (the tip placement), and the
        NLE leaves the LOCAL joint velocities ``data.v`` (the tip twist): no separate
        forward-kinematics pass.
        """
        K = self._kernels
        cd = self._chain
        if cd is not None:
            M, n, rho, rho_dot = K.chain_state_terms(cd, self.stiffness, self.damping, q, v)
            if explain and rho[4] != rho[4] and np.all(np.isfinite(q)):  # NaN: the kernel's mark of the singularity
                rho_from_se3(self.tip_placement(q))  # raises SingularityError with the explanation
            return M, n, rho, rho_dot
        m, d, T = self.model, self.data, self.T
        qf = T @ q
        if self._crba_world:
            Mf = pin.crba(m, d, qf, pin.Convention.WORLD)
        else:  # Pinocchio without the convention argument: its crba may leave oMi stale
            Mf = pin.crba(m, d, qf)
            pin.forwardKinematics(m, d, qf)
        if not self._crba_full:
            Mf = np.triu(Mf) + np.triu(Mf, 1).T
        M, n = K.modal_terms(Mf, pin.nonLinearEffects(m, d, qf, T @ v), T, self._Tt, self.stiffness, self.damping, q, v)
        if self._stiff:
            n += self._geometric_force(q)
        Mt = pin.updateFramePlacement(m, d, self.ee_id)
        R = np.ascontiguousarray(Mt.rotation)  # (Pinocchio's is column-major: the kernels' type is C)
        rho = K.rho_of(R, Mt.translation)
        if explain and rho[4] != rho[4]:  # NaN: the kernel's mark of the Euler singularity
            rho_from_se3(Mt)  # raises SingularityError with the explanation
        return M, n, rho, K.rho_dot_of(rho, R, pin.getFrameVelocity(m, d, self.ee_id, pin.LOCAL).vector)

    def _tip_derivatives_after_rnea(self, rho: np.ndarray, nu: np.ndarray | None = None):
        """(J, ∂ρ̇/∂q) from ``data`` filled by ``computeRNEADerivatives`` (or the forward-kinematics
        derivatives) at the same (q, q̇): that pass leaves the joint Jacobians and the velocity
        derivatives that ``getFrameVelocityDerivatives`` reads.  See :meth:`tip_state_derivatives`;
        compiled (:func:`flexpin._kernels.plant.tip_rate_jacobians`), the arithmetic of
        :meth:`_tip_derivatives_after_rnea_numpy`."""
        m, d = self.model, self.data
        Mt = pin.updateFramePlacement(m, d, self.ee_id)
        if nu is None:
            nu = pin.getFrameVelocity(m, d, self.ee_id, pin.LOCAL).vector
        dnu_dq, _ = pin.getFrameVelocityDerivatives(m, d, self.ee_id, pin.LOCAL)
        Jb = pin.getFrameJacobian(m, d, self.ee_id, pin.LOCAL)
        R = np.ascontiguousarray(Mt.rotation)  # (C order, the type the compiled step loop passes)
        return self._kernels.tip_rate_jacobians(rho, R, nu, Jb, dnu_dq, self._T_csr, self.nq)

    def _tip_derivatives_after_rnea_numpy(self, rho: np.ndarray, nu: np.ndarray | None = None):
        """Reference numpy implementation of :meth:`_tip_derivatives_after_rnea` (for the tests)."""
        m, d, T = self.model, self.data, self.T
        Mt = pin.updateFramePlacement(m, d, self.ee_id)
        if nu is None:
            nu = pin.getFrameVelocity(m, d, self.ee_id, pin.LOCAL).vector
        dnu_dq, _ = pin.getFrameVelocityDerivatives(m, d, self.ee_id, pin.LOCAL)
        Jb = pin.getFrameJacobian(m, d, self.ee_id, pin.LOCAL) @ T
        Pinv = np.zeros((6, 6))
        Pinv[:3, :3] = Mt.rotation
        Pinv[3:, 3:] = S_inv(rho[3:])
        J = Pinv @ Jb
        # ∂(P_t⁻¹(ρ) ν)/∂ψ at fixed ν, by central differences of the closed form
        D = np.zeros((6, 3))
        for i in range(3):
            h = 1e-6
            e = np.zeros(3)
            e[i] = h
            pp, pm = rho[3:] + e, rho[3:] - e
            D[:3, i] = (rotation_321(pp) - rotation_321(pm)) @ nu[:3] / (2 * h)
            D[3:, i] = (S_inv(pp) - S_inv(pm)) @ nu[3:] / (2 * h)
        return J, Pinv @ (dnu_dq @ T) + D @ J[3:]

    def _accel_and_mass(self, q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(q̈, M) without input checks: one CRBA, one NLE (C++), one 18×18 solve."""
        qf = self.T @ q
        M = self._mass(qf)
        rhs = self.stiffness @ q
        if self._stiff:
            rhs += self._geometric_force(q)
        rhs += self.damping @ v
        rhs += self._Tt @ pin.nonLinearEffects(self.model, self.data, qf, self.T @ v)
        rhs = -rhs
        rhs[: self.n_joints] += tau
        return np.linalg.solve(M, rhs), M

    def _accel(self, q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """q̈ without input checks."""
        return self._accel_and_mass(q, v, tau)[0]

    def mass_matrix(self, q) -> np.ndarray:
        """M(q) = Tᵀ M_fine(T q) T (symmetric, positive definite)."""
        q = self._q(q)
        return self._mass(self._fine(q))

    def bias(self, q, v) -> np.ndarray:
        """h(q, v) = −f_non(q, v): Coriolis, centrifugal and gravity terms, Tᵀ h_fine (gravity:
        :meth:`gravity_forces`, zero unless the arm was built with ``gravity``)."""
        q = self._q(q)
        v = self._q(v, "v")
        return self._Tt @ pin.nonLinearEffects(self.model, self.data, self._fine(q), self._fine(v))

    def coriolis_matrix(self, q, v) -> np.ndarray:
        """C(q, v) with C v = h − g(q) and Ṁ − 2C skew-symmetric (Tᵀ C_fine T, Pinocchio)."""
        q = self._q(q)
        v = self._q(v, "v")
        Cf = pin.computeCoriolisMatrix(self.model, self.data, self._fine(q), self._fine(v))
        return self._Tt @ Cf @ self.T

    def inverse_dynamics(self, q, v, a) -> np.ndarray:
        """Generalised force M a + h + D v + K q (+ ∂V_geo/∂q with geometric stiffening): its first
        n_joints entries are τ."""
        q = self._q(q)
        v = self._q(v, "v")
        a = self._q(a, "a")
        tf = pin.rnea(self.model, self.data, self._fine(q), self._fine(v), self._fine(a))
        out = self._Tt @ tf + self.damping @ v + self.stiffness @ q
        if self._stiff:
            out += self._geometric_force(q)
        return out

    def forward_dynamics(self, q, v, tau) -> np.ndarray:
        """q̈ = M⁻¹ (B τ − h − D v − K q − ∂V_geo/∂q)."""
        q = self._q(q)
        v = self._q(v, "v")
        tau = vector(tau, self.n_joints, "tau")
        return self._accel(q, v, tau)

    def energy(self, q, v) -> tuple[float, float]:
        """(kinetic ½ vᵀ M v, potential): the potential is the strain energy :meth:`elastic_energy`
        (½ qᵀ K q without geometric stiffening) plus :meth:`gravity_energy` (zero without gravity),
        so that their sum is conserved in free undamped motion."""
        q = self._q(q)
        v = self._q(v, "v")
        return 0.5 * float(v @ self.mass_matrix(q) @ v), self.elastic_energy(q) + self.gravity_energy(q)

    # ================================================================== modal checks
    def cantilever_frequencies(self, assembled: bool = False) -> dict[str, np.ndarray]:
        """Clamped-free natural frequencies (rad/s) of each flexible link.

        Parameters
        ----------
        assembled : bool
            False: from the analytic modal mass and stiffness matrices of the beam.
            True: from the discretised model — the link's Gauss-station bodies assembled by
            Pinocchio (CRBA) into a clamped model, eigenvalues of (K_ee, M_ee).
        """
        out = {}
        for lk in self.links:
            if not assembled:
                out[lk.name] = lk.beam.cantilever_frequencies()
                continue
            out[lk.name] = np.sort(
                np.sqrt(
                    np.linalg.eigvals(np.linalg.solve(self.clamped_modal_mass(lk.name), lk.beam.modal_stiffness())).real
                )
            )
        return out

    def clamped_modal_mass(self, link: str, n_quadrature: int | None = None) -> np.ndarray:
        """M_ee of one link clamped at its root, assembled by Pinocchio from its Gauss bodies."""
        lk = self._link(link)
        n = self.n_quadrature if n_quadrature is None else n_quadrature
        m = pin.Model()
        nodes, (tip, _), xs, _ = _add_beam(m, 0, pin.SE3.Identity(), lk.beam, n, lk.name)
        Tm = np.zeros((m.nv, lk.beam.n_modes))
        for jid, x in zip(nodes + (tip,), list(xs) + [lk.beam.length]):
            Tm[m.idx_vs[jid] : m.idx_vs[jid] + 6] = _field_rows(lk.beam, x)
        Mf = pin.crba(m, pin.Data(m), np.zeros(m.nq))
        Mf = np.triu(Mf) + np.triu(Mf, 1).T
        return Tm.T @ Mf @ Tm
