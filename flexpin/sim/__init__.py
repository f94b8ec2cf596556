"""Integration of the truth model under a law: :func:`simulate`, its :class:`Result` and files.

* :mod:`.integrators` — the Rosenbrock methods (RODAS4 by default) and their step-size control;
* :mod:`.closed_loop` — f(t, x) of the closed loop and its exact Jacobian, evaluated from Python;
* :mod:`.derivatives` — Pinocchio's derivative pass on the fine model;
* :mod:`.compiled` — the built-in laws' step loop, compiled (:mod:`flexpin._kernels.rosenbrock`);
* :mod:`.simulate` — :func:`simulate`: divergence checks, failure reasons, output samples;
* :mod:`.prescribed` — ``simulate(arm, None, t, prescribed=path)``: the joints along a path, only
  the elastic coordinates integrated, the torques the path needs recorded;
* :mod:`.result`, :mod:`.files` — :class:`Result`, its ``.npz`` file, atomic writes.
"""

from .integrators import RODAS4, RODAS5P, ROS4, Rosenbrock
from .result import Result, load_result, save_result
from .simulation import simulate

__all__ = ["RODAS4", "RODAS5P", "ROS4", "Rosenbrock", "Result", "load_result", "save_result", "simulate"]
