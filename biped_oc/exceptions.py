"""Exceptions of biped_oc.

Every error raised on bad input derives from :class:`BipedOCError` and from the
matching built-in class (``ValueError`` for bad input, ``RuntimeError`` for a
numerical failure), so ``except ValueError`` keeps working for callers that do not
know this package.
"""

from __future__ import annotations


class BipedOCError(Exception):
    """Base class of all errors raised by biped_oc."""


class ModelError(BipedOCError, ValueError):
    """A robot description (URDF) that is not a planar 5-link biped of the expected topology."""


class StateError(BipedOCError, ValueError):
    """A state, input or parameter with the wrong shape, a non-finite entry or a value out of range."""


class SingularMatrixError(BipedOCError, ValueError):
    """A matrix that must be invertible is singular or nearly so.

    Attributes:
        cond: condition number that was found (``inf`` if exactly singular).
        where: free-form description of where it happened (state, phase, ...).
    """

    def __init__(self, message: str, cond: float = float("inf"), where: str = ""):
        super().__init__(message)
        self.cond = cond
        self.where = where


class GaitError(BipedOCError, ValueError):
    """A gait request that cannot be met, or a gait evaluated outside its domain."""


class IntegrationError(BipedOCError, RuntimeError):
    """An ODE integrator failed (step-size underflow, non-finite right-hand side, ...)."""
