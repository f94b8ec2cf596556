"""Linear analysis of a model (and a law) at a state: no simulation.

* :mod:`.linearize` — :func:`linearize`: A, B, C, D about a state, analytic (Pinocchio's RNEA
  derivatives projected by T, a controller's Jacobian chained through its measurement), with
  names, and :meth:`LinearSystem.to_control` for python-control;
* :mod:`.modal` — :func:`modes`: natural frequencies and shapes of the loaded arm, joints free or
  locked (the paper's six zero-frequency rigid modes, §2);
* :mod:`.passivity` — :func:`passivity`: the μ-tip map J_θ⁻ᵀτ → ρ̇_μ checked for positive realness
  on a frequency grid, its index and :func:`mu_star` (§2, eqs. 2, 6–7);
* :mod:`.closed_loop` — frozen-time closed-loop eigenvalues of the laws along the manoeuvre.
"""

from .linearisation import LinearSystem, linearize
from .modal import Modes, modes
from .positive_real import PassivityResult, mu_star, passivity

__all__ = ["LinearSystem", "linearize", "Modes", "modes", "PassivityResult", "mu_star", "passivity"]
