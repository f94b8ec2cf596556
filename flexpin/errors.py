"""Exceptions raised by flexpin, each naming the offending field and the fix."""
from __future__ import annotations


class FlexpinError(Exception):
    """Base class of every error flexpin raises on purpose."""


class InputError(FlexpinError, ValueError):
    """Bad user input: a wrong size, a non-finite or out-of-range value, an unknown name."""


class SingularityError(FlexpinError, ValueError):
    """A configuration at a kinematic or Euler-angle singularity."""


class SimulationDiverged(FlexpinError, RuntimeError):
    """A simulation blew up; carries the time and status of the failure."""

    def __init__(self, message: str, t: float):
        super().__init__(message)
        self.t = t
