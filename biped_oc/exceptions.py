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


class IdentityError(BipedOCError, ValueError):
    """Files that do not belong together: a gait made for another robot, a design made for
    another gait or robot. The message names both sides (which file, which digest).

    Attributes:
        expected, found: the two digests (or names) that disagree.
    """

    def __init__(self, message: str, expected: str = "", found: str = ""):
        super().__init__(message)
        self.expected = expected
        self.found = found


class FileFormatError(BipedOCError, ValueError):
    """A file that is missing, unreadable, not of the expected kind or incomplete."""


class OptimizationError(BipedOCError, RuntimeError):
    """An optimization that found no acceptable candidate (e.g. no stable output function)."""


class _Fall(Exception):
    """A fall inside a walk: its reason and time (a step's integration raises it at a phase of the
    step; :func:`~biped_oc.simulation.simulate` turns it into ``fell``, never lets it out)."""

    def __init__(self, reason: str, t: float):
        super().__init__(reason)
        self.reason, self.t = reason, t
