"""A law packed for the compiled kernels: one :class:`~flexpin._kernels.layouts.LawData` type for
every law, so the step loop is compiled once.

Each kind of law fills the fields it uses (the μ-tip gains, the joint PD's gains, a Python law's
callback buffers); :func:`pack_law` fills the others with placeholders of the same types.
"""

from __future__ import annotations

import numpy as np

from .._kernels.layouts import ChainData, LawData, RigidChain, no_callback


def pack_law(
    kind: int,
    rcd: RigidChain,
    tcd: RigidChain,
    fcd: ChainData,
    *,
    path: tuple | None = None,
    mu: float = 0.0,
    Lam: np.ndarray | None = None,
    Kd: np.ndarray | None = None,
    Gam: np.ndarray | None = None,
    a_fixed: np.ndarray | None = None,
    zero_ff: bool = True,
    adaptive: bool = False,
    as_printed: bool = False,
    Kp_joint: np.ndarray | None = None,
    Kd_joint: np.ndarray | None = None,
    callback: tuple | None = None,
) -> LawData:
    """A :class:`~flexpin._kernels.layouts.LawData`, the fields a law does not use as placeholders.

    Parameters
    ----------
    kind : int
        MU_TIP, JOINT_PD, TRUE_JACOBIAN or a Python law's PY_STATE, PY_MEASURED, PY_HELD.
    rcd, tcd : RigidChain
        The controller's rigid chain (F(θ), Ĵ_θ) and the trajectory's (ρ_d).
    fcd : ChainData
        The arm's chain (read by TRUE_JACOBIAN; any chain otherwise).
    path : (θ(0), θ(T), T), optional
        The cycloidal joint path (default: zeros and T = 1, unused).
    mu, Lam, Kd, Gam, a_fixed, zero_ff, adaptive, as_printed
        The μ-tip law's μ, Λ, K_d, Γ, fixed â, and flags (defaults: a law without feed-forward).
    Kp_joint, Kd_joint : ndarray (6, 6), optional
        The joint PD's gains.
    callback : (cb, cb_in, cb_out, cb_jac), optional
        A Python law's buffers (:mod:`flexpin.sim.python_law`; default: none, a built-in law).

    Returns
    -------
    LawData
    """
    zero66 = np.zeros((6, 6))
    if path is None:
        nj = rcd.jtype.shape[0]
        path = (np.zeros(nj), np.zeros(nj), 1.0)
    th0, thT, T = path

    def _or(a, default):
        return default if a is None else a

    return LawData(
        kind,
        rcd,
        tcd,
        th0,
        thT,
        float(T),
        float(mu),
        _or(Lam, zero66),
        _or(Kd, zero66),
        _or(Gam, zero66),
        _or(a_fixed, np.zeros(10)),
        bool(zero_ff),
        bool(adaptive),
        bool(as_printed),
        _or(Kp_joint, zero66),
        _or(Kd_joint, zero66),
        fcd,
        *(no_callback() if callback is None else callback),
    )
