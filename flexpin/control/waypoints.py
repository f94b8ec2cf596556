"""Joint waypoints joined by rest-to-rest cycloidal segments (the paper's profile per segment).

Segment k runs from waypoint θ_k to θ_{k+1} in ``durations[k]`` seconds with
θ(t) = θ_k + (θ_{k+1} − θ_k)·[τ/d − sin(2πτ/d)/(2π)], τ = t − t_k, so the arm is at rest at
every waypoint; ρ_d, ρ̇_d, ρ̈_d come from the rigid kinematics exactly as for the paper's path.
"""

from __future__ import annotations

import numpy as np

from .._checks import positive, vector
from ..errors import InputError
from ..model.kinematics import RigidKinematics
from .trajectory import CycloidalTrajectory


class WaypointTrajectory(CycloidalTrajectory):
    """Rest-to-rest cycloidal blends through joint waypoints.

    Behaves like :class:`~flexpin.control.trajectory.CycloidalTrajectory` (same ``T``, ``theta_start``,
    ``theta_final``, ``joint``, ``__call__`` and ``sample``), with ``T`` the total duration.

    Parameters
    ----------
    kinematics : RigidKinematics
        Rigid F(θ) and J_θ used to form ρ_d.
    waypoints : array_like (K, n)
        θ at the end of each segment (rad).
    durations : array_like (K,)
        Duration of each segment (s), all > 0.
    theta_start : array_like (n,), optional
        θ(0), zero by default.
    """

    def __init__(self, kinematics: RigidKinematics, waypoints, durations, theta_start=None):
        n = kinematics.n
        wp = [vector(w, n, f"trajectory.waypoints[{i}]") for i, w in enumerate(waypoints)]
        d = [positive(x, f"trajectory.durations[{i}]") for i, x in enumerate(durations)]
        if not wp:
            raise InputError("trajectory.waypoints: give at least one waypoint")
        if len(d) != len(wp):
            raise InputError(f"trajectory.durations: expected one duration per waypoint ({len(wp)}), got {len(d)}")
        super().__init__(kinematics, wp[-1], float(sum(d)), theta_start)
        self.waypoints = np.array([self.theta_start] + wp)
        self.durations = np.array(d)
        self.t_knots = np.concatenate([[0.0], np.cumsum(d)])

    def joint(self, t: float):
        """θ(t), θ̇(t), θ̈(t); at rest at every waypoint and after the last one."""
        z = np.zeros(self.kinematics.n)
        if t <= 0.0:
            return self.waypoints[0].copy(), z, z.copy()
        if t >= self.T:
            return self.waypoints[-1].copy(), z, z.copy()
        k = int(np.searchsorted(self.t_knots, t, side="right") - 1)
        k = min(max(k, 0), len(self.durations) - 1)
        d = self.durations[k]
        tau = t - self.t_knots[k]
        delta = self.waypoints[k + 1] - self.waypoints[k]
        w = 2.0 * np.pi / d
        s = tau / d - np.sin(w * tau) / (2.0 * np.pi)
        sd = (1.0 - np.cos(w * tau)) / d
        sdd = w * np.sin(w * tau) / d
        return self.waypoints[k] + delta * s, delta * sd, delta * sdd
