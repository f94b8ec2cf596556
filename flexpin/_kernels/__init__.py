"""Compiled (numba) arithmetic of flexpin's hot path: arrays in, arrays out.

The bottom layer of the package: it imports nothing from the layers above.  The layouts of its
inputs are :mod:`.layouts` (a packed chain, a packed law); :mod:`flexpin.model.packing` and the
controllers of :mod:`flexpin.control` fill them.

* :mod:`.chain` (with :mod:`.frames`): Newton–Euler inverse dynamics, mass matrix and tip
  kinematics of a serial chain with assumed-modes links, in the modal coordinates;
* :mod:`.plant`: M, h, q̈ and the tip state of the truth model, the Jacobian projections, small
  dense products;
* :mod:`.mu_tip`: the μ-tip laws' output and analytic Jacobian (eqs. 28–30, 25);
* :mod:`.closed_loop`: a packed law's torque, the closed loop f(t, x) and its Jacobian;
* :mod:`.rosenbrock`: whole Rosenbrock steps and whole runs of the closed loop.

Compiled on first use and cached on disk by numba (``cache=True``).  Importing this package runs
:func:`._cache.ensure_fresh` first, which clears numba's cached kernels when any kernel source has
changed (numba's own check sees only the file that defines a function).
"""

from ._cache import ensure_fresh

ensure_fresh()
