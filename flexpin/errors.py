"""Exceptions raised by flexpin, each naming the offending field and the fix, and the exit codes
of the ``flexpin`` command."""

from __future__ import annotations

#: Exit codes of every ``flexpin`` subcommand: 0 ok, 1 a run was unstable/diverged, 2 bad input.
EXIT_OK, EXIT_UNSTABLE, EXIT_BAD_INPUT = 0, 1, 2


class FlexpinError(Exception):
    """Base class of every error flexpin raises on purpose."""


class InputError(FlexpinError, ValueError):
    """Bad user input: a wrong size, a non-finite or out-of-range value, an unknown name."""


class SingularityError(FlexpinError, ValueError):
    """A configuration at a kinematic or Euler-angle singularity."""


class SimulationDiverged(FlexpinError, RuntimeError):
    """A simulation blew up; carries the time of the failure.

    Parameters
    ----------
    message : str
        What diverged, and where.
    t : float
        Simulated time of the failure (s).
    """

    def __init__(self, message: str, t: float):
        super().__init__(message)
        self.t = t
