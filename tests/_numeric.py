"""Numerical references shared by the tests."""

from __future__ import annotations

import numpy as np

from flexpin.control.base import Measurement


def central_jacobian(ctrl, t, y: Measurement, z):
    """(∂τ/∂y, ∂τ/∂z, ∂ż/∂y, ∂ż/∂z) of ``ctrl.output`` by central differences (steps
    1e-7·max(1, |x|)): the reference for analytic controller Jacobians (second-order accurate,
    where the base class's default is forward differences)."""
    yv = y.as_vector()
    n = y.theta.size
    z = np.asarray(z, dtype=float)
    tau0, zd0 = ctrl.output(t, y, z)
    out = [np.zeros((np.size(tau0), yv.size)), np.zeros((np.size(tau0), z.size))]
    out += [np.zeros((np.size(zd0), yv.size)), np.zeros((np.size(zd0), z.size))]
    for i in range(yv.size):
        h = 1e-7 * max(1.0, abs(yv[i]))
        yp, ym = yv.copy(), yv.copy()
        yp[i] += h
        ym[i] -= h
        tp, zp = ctrl.output(t, Measurement.from_vector(yp, n), z)
        tm, zm = ctrl.output(t, Measurement.from_vector(ym, n), z)
        out[0][:, i] = (tp - tm) / (2 * h)
        out[2][:, i] = (zp - zm) / (2 * h)
    for i in range(z.size):
        h = 1e-7 * max(1.0, abs(z[i]))
        zp_, zm_ = z.copy(), z.copy()
        zp_[i] += h
        zm_[i] -= h
        tp, zp = ctrl.output(t, y, zp_)
        tm, zm = ctrl.output(t, y, zm_)
        out[1][:, i] = (tp - tm) / (2 * h)
        out[3][:, i] = (zp - zm) / (2 * h)
    return tuple(out)
