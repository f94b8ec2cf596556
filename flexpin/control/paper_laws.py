"""The three cases of the paper's §4: PD feedback alone (â ≡ 0), the fixed-parameter law (â ≡ a)
and the adaptive law (â(0) = 0), on the machinery of :class:`~flexpin.control.mu_tip.MuTipController`."""

from __future__ import annotations

import numpy as np

from .._checks import vector
from ..errors import InputError
from .gains import DivergenceBounds, PaperGains
from .mu_tip import MuTipController

__all__ = ["PDController", "FixedParameterController", "AdaptiveController", "CONTROLLERS", "make_controller"]


class PDController(MuTipController):
    """PD feedback alone, â ≡ 0: τ = −J_θᵀ(θ, 0) K_d s_μ (paper §4, Figs. 4–5).

    Parameters
    ----------
    kinematics, trajectory, gains, **kw
        As :class:`MuTipController`.
    """

    _packs_as_builtin = True  # (this class exactly: packed for the compiled closed loop)

    name = "pd"

    def __init__(self, kinematics, trajectory, gains: PaperGains, **kw):
        super().__init__(kinematics, trajectory, gains, **kw)
        self._zero_ff = True

    def a_hat_of(self, z):
        return np.zeros(10)


class FixedParameterController(MuTipController):
    """The fixed-parameter law, eq. (24) with â ≡ a (the true payload parameters).

    Parameters
    ----------
    a : array_like (10,), optional
        The parameters used in the feed-forward; defaults to ``gains.a_design``.
    """

    _packs_as_builtin = True  # (this class exactly: packed for the compiled closed loop)

    name = "fixed"

    def __init__(self, kinematics, trajectory, gains: PaperGains, a=None, **kw):
        super().__init__(kinematics, trajectory, gains, **kw)
        self.a = gains.a_design.copy() if a is None else vector(a, 10, "a")

    def a_hat_of(self, z):
        return self.a


class AdaptiveController(MuTipController):
    """The adaptive law: eq. (30) with â the state z, ż = â̇ = −Γ Wᵀ P_t(ρ_d) s_μ.

    Parameters
    ----------
    a_hat0 : array_like (10,), optional
        â(0); zero by default (the paper).
    """

    _packs_as_builtin = True  # (this class exactly: packed for the compiled closed loop)

    name = "adaptive"
    adaptive = True
    n_states = 10

    def __init__(self, kinematics, trajectory, gains: PaperGains, a_hat0=None, **kw):
        super().__init__(kinematics, trajectory, gains, **kw)
        self.a_hat0 = np.zeros(10) if a_hat0 is None else vector(a_hat0, 10, "a_hat0")

    def initial_state(self) -> np.ndarray:
        return self.a_hat0.copy()

    def a_hat_of(self, z):
        return np.asarray(z, dtype=float)


#: Controller names accepted by :func:`make_controller` (and ``flexpin run --controller``).
CONTROLLERS = {"pd": PDController, "fixed": FixedParameterController, "adaptive": AdaptiveController}


def make_controller(
    name: str, kinematics, trajectory, gains: PaperGains, *, a=None, a_hat0=None, bounds: DivergenceBounds | None = None
) -> MuTipController:
    """Build one of the paper's three controllers by name ("pd", "fixed", "adaptive").

    Parameters
    ----------
    name : {"pd", "fixed", "adaptive"}
    kinematics : RigidKinematics or FlexibleArm
        The rigid kinematics the law may use.
    trajectory : callable
        The prescribed motion, ``trajectory(t)`` → ρ_d, ρ̇_d, ρ̈_d.
    gains : PaperGains
    a : array_like (10,), optional
        The fixed law's parameters (default: the design payload's).
    a_hat0 : array_like (10,), optional
        â(0) of the adaptive law (default zero).
    bounds : DivergenceBounds, optional

    Returns
    -------
    MuTipController
    """
    if name not in CONTROLLERS:
        raise InputError(f"controller: must be one of {sorted(CONTROLLERS)}, got {name!r}")
    if name == "pd":
        return PDController(kinematics, trajectory, gains, bounds=bounds)
    if name == "fixed":
        return FixedParameterController(kinematics, trajectory, gains, a=a, bounds=bounds)
    return AdaptiveController(kinematics, trajectory, gains, a_hat0=a_hat0, bounds=bounds)
