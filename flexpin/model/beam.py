"""Assumed modes of a uniform clamped-free beam: shapes, modal mass and stiffness.

Link-local axes: x along the undeformed beam (from the inboard joint to the outboard one);
``EI_z`` is bending about local z (deflection v along y), ``EI_y`` bending about local y
(deflection w along z).  Elastic coordinates of one beam, in this order:

    [v_1 .. v_nb,  w_1 .. w_nb,  u_1 .. u_ns (stretch),  φ (torsion)]

(ns = ``n_stretch`` axial modes when ``stretch`` is True, 1 by default.)  Every shape is normalised
so that ∫₀ᴸ ψ² dx = L, hence the modal masses are ρA·L (bending, stretch) and ρJ·L (torsion), and
bending shapes have |ψ(L)| = 2.

Bending: exact clamped-free eigenfunctions
    ψ(x) = cosh βx − cos βx − σ (sinh βx − sin βx),  σ = (cosh βL + cos βL)/(sinh βL + sin βL),
with β_k L the roots of cos βL cosh βL = −1, ω_k = β_k² √(EI/ρA).
Stretch: ψ_m(x) = √2 sin((2m − 1)πx/2L), ω_m = ((2m − 1)π/2L) √(EA/ρA), m = 1 … ns.
Torsion: ψ(x) = √2 sin(πx/2L), ω = (π/2L) √(GJ/ρJ).

Geometric stiffening (``geometric_stiffening=True``, :mod:`flexpin.model.stiffening`) adds the
axial-load-dependent bending stiffness through the nonlinear axial strain
ε = u′ + (v′² + w′²)/2, its axial field condensed onto the stretch modes.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from .._checks import positive
from ..errors import InputError


@lru_cache(maxsize=None)
def beta_L(k: int) -> float:
    """k-th root (k = 1, 2, …) of cos(βL)·cosh(βL) = −1 (1.8751041, 4.6940911, …)."""
    if k < 1:
        raise InputError(f"mode index k must be >= 1, got {k}")
    # Newton's method on f(β) = cos β cosh β + 1 from 1.875 (k = 1) or (k − ½)π, which the roots
    # approach like e^{−(k − ½)π}; quadratic convergence, a dozen iterations at most (no scipy.optimize
    # import at ``import flexpin``: it costs 0.5 s)
    b = 1.875 if k == 1 else (k - 0.5) * np.pi
    for _ in range(50):
        step = (np.cos(b) * np.cosh(b) + 1.0) / (np.cos(b) * np.sinh(b) - np.sin(b) * np.cosh(b))
        b -= step
        if abs(step) <= 4e-16 * b:
            break
    return float(b)


def _bending(x: np.ndarray, L: float, k: int, deriv: int) -> np.ndarray:
    b = beta_L(k) / L
    bl = beta_L(k)
    sig = (np.cosh(bl) + np.cos(bl)) / (np.sinh(bl) + np.sin(bl))
    bx = b * x
    if deriv == 0:
        return np.cosh(bx) - np.cos(bx) - sig * (np.sinh(bx) - np.sin(bx))
    if deriv == 1:
        return b * (np.sinh(bx) + np.sin(bx) - sig * (np.cosh(bx) - np.cos(bx)))
    if deriv == 2:
        return b * b * (np.cosh(bx) + np.cos(bx) - sig * (np.sinh(bx) + np.sin(bx)))
    raise ValueError(deriv)


def _sine(x: np.ndarray, L: float, deriv: int, m: int = 1) -> np.ndarray:
    """√2 sin((2m − 1)πx/2L) (deriv 0) or its x-derivative (deriv 1)."""
    a = (2 * m - 1) * np.pi / (2.0 * L)
    if deriv == 0:
        return np.sqrt(2.0) * np.sin(a * x)
    if deriv == 1:
        return np.sqrt(2.0) * a * np.cos(a * x)
    raise ValueError(deriv)


@dataclass(frozen=True)
class Beam:
    """Uniform Euler–Bernoulli beam properties of one flexible link.

    Parameters
    ----------
    length : float
        L (m); must equal the distance from the link's joint to its outboard joint.
    rho_A : float
        Mass per unit length ρA (kg/m).
    EI_y, EI_z : float
        Bending stiffness about local y (deflection along z) and about local z (deflection
        along y), N m².
    EA : float
        Axial stiffness (N); used when ``stretch`` is True.
    rho_J : float
        Polar mass moment of inertia per unit length ρJ (kg m); used for torsion and for the
        axial inertia of the rigid link.
    GJ : float
        Torsional stiffness (N m²); used when ``torsion`` is True.
    n_bending : int
        Bending modes per transverse plane (0 … 6).
    stretch, torsion : bool
        Whether axial (``n_stretch`` of them) / the first torsional mode are modelled.
    damping_ratio : float
        Modal damping ratio ζ ≥ 0 of every mode (D_ee = diag 2ζωm); 0 in the paper.
    geometric_stiffening : bool
        Add the axial-load-dependent bending stiffness (centrifugal stiffening, buckling under
        compression, foreshortening coupling of stretch and bending): the strain energy of the
        nonlinear axial strain ε = u′ + (v′² + w′²)/2 (:mod:`flexpin.model.stiffening`).  Needs
        ``stretch`` and bending modes.  False (the paper's linear plant) by default.
    n_stretch : int
        Axial modes (1 … 6) when ``stretch`` is True; 1 in the paper.  The axial force of the
        stiffening term is their Galerkin approximation: the first rotating-beam (Southwell)
        coefficient is 4.6 % low with one, 0.45 % with two, 0.15 % with three.
    """

    length: float
    rho_A: float
    EI_y: float
    EI_z: float
    EA: float = 1.0
    rho_J: float = 1.0
    GJ: float = 1.0
    n_bending: int = 2
    stretch: bool = True
    torsion: bool = True
    damping_ratio: float = 0.0
    geometric_stiffening: bool = False
    n_stretch: int = 1

    def __post_init__(self):
        for name in ("length", "rho_A", "EI_y", "EI_z", "EA", "rho_J", "GJ"):
            positive(getattr(self, name), f"Beam.{name}")
        if not isinstance(self.n_bending, (int, np.integer)) or not 0 <= self.n_bending <= 6:
            raise InputError(f"Beam.n_bending: must be an integer 0..6, got {self.n_bending!r}")
        z = self.damping_ratio
        if not (np.isfinite(z) and 0.0 <= z < 1.0):
            raise InputError(f"Beam.damping_ratio: must be in [0, 1), got {z!r}")
        if not isinstance(self.n_stretch, (int, np.integer)) or not 1 <= self.n_stretch <= 6:
            raise InputError(f"Beam.n_stretch: must be an integer 1..6, got {self.n_stretch!r}")
        if not isinstance(self.geometric_stiffening, (bool, np.bool_)):
            raise InputError(f"Beam.geometric_stiffening: must be True or False, got {self.geometric_stiffening!r}")
        if self.n_modes == 0:
            raise InputError("Beam: no elastic modes selected (n_bending=0, stretch=False, torsion=False)")
        if self.geometric_stiffening and not self.stretch:
            raise InputError(
                "Beam.geometric_stiffening: needs the stretch mode, which carries the axial force: set stretch=True "
                "(and give EA)"
            )
        if self.geometric_stiffening and self.n_bending < 1:
            raise InputError("Beam.geometric_stiffening: needs bending modes (n_bending >= 1) to stiffen")

    # ------------------------------------------------------------------ bookkeeping
    @property
    def n_modes(self) -> int:
        """Number of elastic coordinates of this beam."""
        return 2 * self.n_bending + self.n_axial + int(self.torsion)

    @property
    def n_axial(self) -> int:
        """Number of axial (stretch) coordinates: ``n_stretch`` with stretch, else 0."""
        return int(self.n_stretch) if self.stretch else 0

    @property
    def mass(self) -> float:
        """ρA·L (kg)."""
        return self.rho_A * self.length

    def mode_labels(self) -> list[str]:
        """Names of the elastic coordinates, in order."""
        lab = [f"bend_y{k}" for k in range(1, self.n_bending + 1)]
        lab += [f"bend_z{k}" for k in range(1, self.n_bending + 1)]
        if self.stretch:
            lab += ["stretch"] + [f"stretch{m}" for m in range(2, self.n_stretch + 1)]
        if self.torsion:
            lab.append("torsion")
        return lab

    # ------------------------------------------------------------------ shapes
    def shapes(self, x) -> tuple[np.ndarray, np.ndarray]:
        """Displacement and section-rotation shape matrices at stations ``x``.

        Returns
        -------
        Phi : ndarray, shape (len(x), 3, n_modes)
            u(x) = Phi(x) q_e: displacement of the centreline (local x, y, z).
        Theta : ndarray, shape (len(x), 3, n_modes)
            Small rotation of the cross-section about local (x, y, z):
            (φ, −w′, v′) = Theta(x) q_e.
        """
        x = np.atleast_1d(np.asarray(x, dtype=float))
        L, nb = self.length, self.n_bending
        Phi = np.zeros((x.size, 3, self.n_modes))
        Th = np.zeros_like(Phi)
        for k in range(1, nb + 1):
            s, ds = _bending(x, L, k, 0), _bending(x, L, k, 1)
            iv, iw = k - 1, nb + k - 1
            Phi[:, 1, iv] = s  # v along y
            Th[:, 2, iv] = ds  # rotation about z = v'
            Phi[:, 2, iw] = s  # w along z
            Th[:, 1, iw] = -ds  # rotation about y = -w'
        i = 2 * nb
        for m in range(1, self.n_axial + 1):
            Phi[:, 0, i] = _sine(x, L, 0, m)
            i += 1
        if self.torsion:
            Th[:, 0, i] = _sine(x, L, 0)
        return Phi, Th

    # ------------------------------------------------------------------ modal matrices
    def _omegas(self) -> np.ndarray:
        L = self.length
        w = [beta_L(k) ** 2 / L**2 * np.sqrt(self.EI_z / self.rho_A) for k in range(1, self.n_bending + 1)]
        w += [beta_L(k) ** 2 / L**2 * np.sqrt(self.EI_y / self.rho_A) for k in range(1, self.n_bending + 1)]
        a = np.pi / (2.0 * L)
        w += [(2 * m - 1) * a * np.sqrt(self.EA / self.rho_A) for m in range(1, self.n_axial + 1)]
        if self.torsion:
            w.append(a * np.sqrt(self.GJ / self.rho_J))
        return np.array(w)

    def modal_mass(self) -> np.ndarray:
        """Cantilever modal mass matrix (diagonal: ρA·L, ρJ·L for torsion), from ∫ρA ψ² = ρA L."""
        m = np.full(self.n_modes, self.rho_A * self.length)
        if self.torsion:
            m[-1] = self.rho_J * self.length
        return np.diag(m)

    def modal_stiffness(self) -> np.ndarray:
        """Modal stiffness K_ee from the strain-energy integrals of the exact shapes.

        Bending EI ∫ψ″² = EI β⁴ L; stretch EA ∫ψ_m′² = EA ((2m − 1)π/2L)² L; torsion GJ (π/2L)² L.
        """
        L = self.length
        k = [self.EI_z * (beta_L(j) / L) ** 4 * L for j in range(1, self.n_bending + 1)]
        k += [self.EI_y * (beta_L(j) / L) ** 4 * L for j in range(1, self.n_bending + 1)]
        a = np.pi / (2.0 * L)
        k += [self.EA * ((2 * m - 1) * a) ** 2 * L for m in range(1, self.n_axial + 1)]
        if self.torsion:
            k.append(self.GJ * a * a * L)
        return np.diag(k)

    def modal_damping(self) -> np.ndarray:
        """D_ee = diag(2 ζ ω_k m_k)."""
        return 2.0 * self.damping_ratio * np.diag(self._omegas() * np.diag(self.modal_mass()))

    def cantilever_frequencies(self) -> np.ndarray:
        """Clamped-free natural frequencies (rad/s) from the modal mass and stiffness matrices."""
        return np.sqrt(np.diag(self.modal_stiffness()) / np.diag(self.modal_mass()))


def required_properties(stretch: bool = True, torsion: bool = True) -> list[str]:
    """The :class:`Beam` properties a flexible link must give (scenario files, URDF tags).

    Parameters
    ----------
    stretch, torsion : bool
        Whether the beam has its stretch and torsion modes (which need EA, and ρJ and GJ).

    Returns
    -------
    list of str
        ``rho_A, EI_y, EI_z`` always, ``EA`` with stretch, ``rho_J, GJ`` with torsion.
    """
    return ["rho_A", "EI_y", "EI_z"] + (["EA"] if stretch else []) + (["rho_J", "GJ"] if torsion else [])


def srms_beams(**overrides) -> dict[str, Beam]:
    """The two SRMS booms of SPEC §4 (links 2 and 3), six modes each.

    Parameters
    ----------
    **overrides
        Beam fields for both booms (e.g. ``damping_ratio=0.01``, or a property such as ``EI_y``).

    Returns
    -------
    dict[str, Beam]
        ``{"link2": …, "link3": …}``.
    """
    from dataclasses import fields

    unknown = sorted(set(overrides) - {f.name for f in fields(Beam)})
    if unknown:
        raise InputError(f"srms_beams: unknown Beam field(s) {unknown}; fields are {[f.name for f in fields(Beam)]}")
    common = dict(n_bending=2, stretch=True, torsion=True)
    props = {
        "link2": dict(
            length=6.37, rho_A=25.0782, EI_y=4.61712e6, EI_z=4.61712e6, EA=3.21259e9, rho_J=7.20845e-2, GJ=2.32679e6
        ),
        "link3": dict(
            length=7.06, rho_A=14.1950, EI_y=3.40130e6, EI_z=3.40130e6, EA=1.41832e9, rho_J=6.80825e-2, GJ=1.71291e6
        ),
    }
    return {name: Beam(**{**p, **common, **overrides}) for name, p in props.items()}
