"""The tip orientation of a run's samples as quaternions (kept beside the 3-2-1 angles, which are
an output convention and undefined at ψ2 = ±π/2)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ..model.arm import FlexibleArm
from ..model.kinematics import quaternion_321


def tip_quaternions(arm: FlexibleArm, Q: np.ndarray, rho: np.ndarray) -> np.ndarray:
    """The tip orientation of every sample as [x, y, z, w] (w ≥ 0): from the 3-2-1 angles where
    they are defined, from the kinematics where they are not (NaN only where q itself is not
    finite).

    Parameters
    ----------
    arm : FlexibleArm
    Q : ndarray (m, nq)
        The samples' coordinates.
    rho : ndarray (m, 6)
        Their tip poses [x y z ψ1 ψ2 ψ3] (NaN angles where undefined).

    Returns
    -------
    ndarray (m, 4)
    """
    quat = quaternion_321(rho[:, 3:])
    for i in np.flatnonzero(~np.isfinite(quat).all(axis=1)):
        if np.all(np.isfinite(Q[i])):
            quat[i] = pin.Quaternion(arm.tip_placement(Q[i]).rotation).coeffs()
            if quat[i, 3] < 0:
                quat[i] = -quat[i]
    return quat
