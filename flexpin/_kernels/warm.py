"""The step loop's callees compiled on their own, for a cold cache's first use in two processes.

numba compiles a kernel's callees while it types the kernel, one after the other:
:func:`~flexpin._kernels.rosenbrock.integrate` waits for :func:`~flexpin._kernels.closed_loop.closed_loop_f`
and then for the Jacobian's callees before its own compilation starts.  Compiled beforehand (and
cached on disk), they are loaded instead.  :func:`compile_step_callees` compiles them for the types
``integrate`` passes, while another process compiles ``closed_loop_f``; ``integrate`` then only
compiles itself (see :mod:`flexpin.experiment.warmup`).

Two processes share law_output's callees (the built-in laws' kernels, which ``closed_loop_f``
and the true-Jacobian law's ``_truth_torque`` inline): ``closed_loop_f`` reaches them after the
chain's inverse dynamics and mass matrix (about 40 s), so the other process compiles them first,
by way of ``_truth_torque_derivatives``, and the first loads them.

The types are those of sample values: the packed plant and law and the derivative pass's arrays
as the caller passes them to ``integrate``, C-contiguous float64 arrays for the arrays ``integrate``
creates, float64 times and int64 sizes, and the literal flags of the call sites.  A signature that
differed from a call site's would only be compiled once more (by ``integrate``), never used wrongly.
"""

from __future__ import annotations

import os

import numba
import numpy as np
from numba import typeof, types

from . import closed_loop as cl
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


def step_callees(plant, K, D, law, T_csr, io, x, est_scale) -> list:
    """(kernel, argument types) of the kernels :func:`~flexpin._kernels.rosenbrock.integrate` calls
    besides :func:`~flexpin._kernels.closed_loop.closed_loop_f`.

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
    calls = [  # (the first compiles law_output's callees, which closed_loop_f shares: see the module)
        (cl._truth_torque_derivatives, (plant, law, 0.0, q, q, j, 0.0)),
        (cl.law_jacobian, (law, 0.0, j, j, r, r, z, j, z, 0.0, q, q)),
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
        (cl.python_law, (law, np.int64(0), 0.0, q, q, z, r, r)),
        (cl.tip_divergence, (law.tcd, law.th0, law.thT, law.T, 0.0, j, j, r, r, z, est_scale)),
    ]
    return [(f, tuple(a if isinstance(a, types.Type) else typeof(a) for a in args)) for f, args in calls]


def compile_step_callees(plant, K, D, law, T_csr, io, x, est_scale, names=None, skip=()) -> int:
    """Compile (and cache) :func:`step_callees`, in their order; returns how many signatures were
    compiled or loaded.

    Parameters
    ----------
    plant, K, D, law, T_csr, io, x, est_scale
        As for :func:`step_callees`.
    names : collection of str, optional
        Only the kernels of these names (default: all).
    skip : collection of str
        Not the kernels of these names.

    Returns
    -------
    int
    """
    done = 0
    for f, sig in step_callees(plant, K, D, law, T_csr, io, x, est_scale):
        name = f.py_func.__name__
        if (names is None or name in names) and name not in skip:
            f.compile(sig)
            done += 1
    return done
