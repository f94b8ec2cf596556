"""The kernels of a first run compiled on their own, for a cold cache's first use in two processes.

A kernel calls its large callees through their addresses (:mod:`flexpin._kernels.calls`), so each
kernel is compiled once, for itself; but a caller's compilation still waits for its callees'
(numba types a call by compiling the callee, or loading it from its on-disk cache).  Two processes
share the work (:mod:`flexpin.sim.precompile`) along the calls' dependencies:

- :func:`plant_side`: the μ-tip law's Jacobian (a leaf of the other side's longer chain of calls),
  the chain's dynamics, which :func:`~flexpin._kernels.closed_loop.closed_loop_f` calls (that
  process compiles it next), and the true-Jacobian terms; then the step loop
  :func:`~flexpin._kernels.rosenbrock.integrate`, whose call of the step is typed by a declared
  return type (it compiles no step), and the μ-tip signals;
- :func:`step_side`: the law's kernels (which the closed loop then loads), the Jacobian's and the
  step's divergence checks; then, once the closed loop is cached, the step
  (``_advance``, by :func:`advance_signature`) beside the other side's ``integrate``, and the
  output sampling.

Measured on the 2-core machine (a cold cache, a quick phase of it, inside a first
``flexpin reproduce``): the closed loop's side ended at 41.6 s (``integrate`` at 39.7 s), the
step's at 43.2 s (``_advance`` at 41.0 s); 54 s and 66 s before the frame helpers were inlined by
LLVM (:mod:`flexpin._kernels.frames`) and the step compiled beside ``integrate``.

The types are those of sample values: the packed plant and law and the derivative pass's arrays
as the caller passes them to ``integrate``, C-contiguous float64 arrays for the arrays the kernels
create, float64 times and int64 sizes, and the literal flags of the call sites.  A signature that
differed from a call site's would only be compiled once more (by its caller), never used wrongly.
"""

from __future__ import annotations

import os

import numba
import numpy as np
from numba import typeof, types

from . import chain as ch
from . import closed_loop as cl
from . import mu_tip as mt
from . import plant as pl
from . import rosenbrock as rb


def step_loop_cached() -> bool:
    """True when numba's on-disk cache holds ``closed_loop_f`` and ``integrate`` (compiled for some
    signature: every packed law has the same types).  Reads the cache files' paths from numba's
    cache objects; False when they cannot be read, True when numba's JIT is disabled (nothing to
    compile)."""
    if numba.config.DISABLE_JIT:
        return True
    for kernel in (cl.closed_loop_f, rb.integrate):
        try:
            index = kernel._cache._cache_file._index_path
        except AttributeError:
            return False
        if not os.path.isfile(index):
            return False
    return True


def plant_side(plant, K, D, law, x) -> list:
    """(kernel, argument types) of the μ-tip law's Jacobian and of the chain's dynamics that
    :func:`~flexpin._kernels.closed_loop.closed_loop_f` calls, in the order to compile them.

    Parameters
    ----------
    plant, K, D, law
        The kernel arguments of the closed loop (``_ClosedLoop.use_compiled``).
    x : ndarray
        A state of the closed loop, col{q, q̇, z}.

    Returns
    -------
    list of (Dispatcher, tuple of numba types)
    """
    q = np.zeros(plant.nq)
    nj = plant.jtype.shape[0]
    z0 = np.zeros
    j, r, v3, m3, m6, a = z0(nj), z0(6), z0(3), z0((3, 3)), z0((6, 6)), z0(x.size - 2 * plant.nq)
    if a.size == 0:  # (â: the state's copy for an adaptive law, else law.a_fixed; both C-contiguous)
        a = law.a_fixed
    mu_tip = (j, r, r, v3, m3, z0((6, nj)), r, r, r, m6, m6, law.mu, law.Lam, law.Kd, law.Gam, a)
    calls = [  # the μ-tip Jacobian first: a leaf of the other half's (long) chain to the step
        (mt.mu_tip_jacobian, mu_tip + (law.zero_ff, law.adaptive, law.as_printed)),
        (ch.inverse_dynamics, (plant, q, q, q)),
        (ch.mass_matrix, (plant, q)),
        # the true-Jacobian terms (the other side's Jacobian calls them; the law's output they
        # call is in the cache by now, from the other side) and the tip state the output sampling
        # calls too
        (pl.chain_tip_state, (plant, q, q)),
        (cl._truth_torque_derivatives, (plant, law, 0.0, q, q, j, 0.0)),
    ]
    return _typed(calls)


def step_side(plant, K, D, law, T_csr, io, x, est_scale) -> list:
    """(kernel, argument types) of the law's kernels, the Jacobian's and the step's checks, in the
    order to compile them (the tip Jacobian first: the other process's closed loop needs it
    early).

    Parameters
    ----------
    plant, K, D, law
        The kernel arguments of the closed loop (``_ClosedLoop.use_compiled``).
    T_csr : tuple
        The arm's fine-coordinate projection (``FlexibleArm._T_csr``).
    io : tuple
        The derivative pass's arrays (``_DerivativeIO.io``).
    x : ndarray
        A state of the closed loop, col{q, q̇, z}.
    est_scale : ndarray
        The estimate scale of the divergence check.

    Returns
    -------
    list of (Dispatcher, tuple of numba types)
    """
    n = plant.nq
    nj = plant.jtype.shape[0]
    nz = x.size - 2 * n
    ny = 2 * nj + 12
    _, dtau_q, dtau_v, R_tip, nu_tip, Jb_tip, dnu_dq, _ = io
    ptr, col, val = T_csr
    z0 = np.zeros
    q, j, r, z, e = z0(n), z0(nj), z0(6), z0(nz), z0(0)
    M = z0((n, n))
    calls = [
        (ch.tip_jacobian, (law.fcd, q)),
        (cl._law_output, (law, 0.0, j, j, r, r, z, q, q)),
        (cl._law_jacobian, (law, 0.0, j, j, r, r, z, j, z, 0.0, q, q)),
        (pl.tangent_stiffness, (plant, K, q)),
        (cl._python_jacobian, (law, 0.0, q, q, e, r, r, j, z)),
        (pl.tip_rate_jacobians, (r, R_tip, nu_tip, Jb_tip, dnu_dq, T_csr, n)),
        (pl._chain, (z0((nj, ny)), z0((6, n)), z0((6, n)), nj, types.literal(True))),
        (pl._chain, (z0((nj, ny)), z0((6, n)), z0((6, n)), nj, types.literal(False))),
        (pl.project, (dtau_q, ptr, col, val, n)),
        (
            pl.closed_loop_jacobian,
            (M, M, M, M, D, z0((nj, n)), z0((nj, n)), z0((nj, nz)), j, z0((nz, n)), z0((nz, n))) + (z0((nz, nz)), z),
        ),
        (
            cl._jacobian,
            (plant, K, D, law, 0.0, x, M, j, z, r, r, dtau_q, dtau_v, T_csr, R_tip, nu_tip, Jb_tip, dnu_dq, 0.0),
        ),
        (cl.python_law, (law, np.int64(0), 0.0, q, q, z, r, r)),
        (cl.tip_divergence, (law.tcd, law.th0, law.thT, law.T, 0.0, j, j, r, r, z, est_scale)),
    ]
    return _typed(calls)


def advance_signature(integrate_types: tuple) -> tuple:
    """The argument types of :func:`~flexpin._kernels.rosenbrock._advance` at its call in
    :func:`~flexpin._kernels.rosenbrock.integrate`, for integrate's argument types (the tuples it
    packs of its arguments, t_stop, the state and dt as float64).

    Parameters
    ----------
    integrate_types : tuple of numba types
        Of ``integrate``'s arguments, in its order.

    Returns
    -------
    tuple of numba types
    """
    s = integrate_types
    pack = types.BaseTuple.from_types
    io, end, f64 = s[36].types, s[25], types.float64
    tab, ctl = pack(s[4:14]), pack((*s[14:18], *s[19:22]))
    deriv = pack((io[1], io[2], s[22], io[3], io[4], io[5], io[6]))
    checks = pack(s[30:34])
    return (*s[:4], tab, ctl, deriv, checks, f64, f64, s[24], end.types[0], end, f64, f64, s[27], s[28], s[29])


def _typed(calls) -> list:
    return [(f, tuple(a if isinstance(a, types.Type) else typeof(a) for a in args)) for f, args in calls]


def compile_kernels(calls) -> int:
    """Compile (or load from numba's cache) the kernels of :func:`plant_side` or :func:`step_side`,
    in their order; returns how many signatures were compiled or loaded.

    Parameters
    ----------
    calls : list of (Dispatcher, tuple of numba types)

    Returns
    -------
    int
    """
    for f, sig in calls:
        f.compile(sig)
    return len(calls)
