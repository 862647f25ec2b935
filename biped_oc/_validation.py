"""Small input checks shared by the modules (never ``assert``: it vanishes under ``-O``)."""

from __future__ import annotations

import numpy as np

from .exceptions import SingularMatrixError, StateError

COND_MAX = 1e8
"""Largest condition number accepted for a matrix that must be invertible (H_Tp, H_Tv, the
decoupling matrix Y M^-1 B): beyond it a solve loses more than half of the 16 digits of
double precision, so the control law and its Jacobians are no longer trustworthy."""


def _no_bools(x, name: str) -> None:
    if np.asarray(x).dtype == bool or isinstance(x, (bool, np.bool_)):
        raise StateError(f"{name} must be numbers, got booleans: {x!r}")


def vector(x, n: int, name: str) -> np.ndarray:
    """Return ``x`` as a finite float array of shape ``(n,)`` or raise :class:`StateError`."""
    _no_bools(x, name)
    try:
        a = np.asarray(x, dtype=float)
    except (TypeError, ValueError) as exc:
        raise StateError(f"{name} must be an array of {n} numbers, got {x!r}") from exc
    if a.shape != (n,):
        raise StateError(f"{name} must have shape ({n},), got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise StateError(f"{name} has non-finite entries: {a}")
    return a


def matrix(x, shape: tuple[int, int], name: str) -> np.ndarray:
    """Return ``x`` as a finite float array of the given 2-D shape or raise :class:`StateError`."""
    _no_bools(x, name)
    try:
        a = np.asarray(x, dtype=float)
    except (TypeError, ValueError) as exc:
        raise StateError(f"{name} must be a {shape} array of numbers") from exc
    if a.shape != shape:
        raise StateError(f"{name} must have shape {shape}, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise StateError(f"{name} has non-finite entries")
    return a


def scalar(x, name: str, lo: float = -np.inf, hi: float = np.inf) -> float:
    """Return ``x`` as a finite float inside the open interval (lo, hi) or raise :class:`StateError`."""
    if isinstance(x, (bool, np.bool_, str, bytes)):
        raise StateError(f"{name} must be a number, got {x!r}")
    try:
        v = float(x)
    except (TypeError, ValueError) as exc:
        raise StateError(f"{name} must be a number, got {x!r}") from exc
    if not np.isfinite(v):
        raise StateError(f"{name} must be finite, got {v}")
    if not (lo < v < hi):
        raise StateError(f"{name} = {v} is outside the allowed open interval ({lo}, {hi})")
    return v


def integer(x, name: str, lo: int | None = None, hi: int | None = None) -> int:
    """Return ``x`` as an int in ``[lo, hi]`` (closed) or raise :class:`StateError`."""
    if isinstance(x, (bool, np.bool_)) or not isinstance(x, (int, np.integer)):
        if not (isinstance(x, (float, np.floating)) and float(x).is_integer()):
            raise StateError(f"{name} must be a whole number, got {x!r}")
    v = int(x)
    if (lo is not None and v < lo) or (hi is not None and v > hi):
        rng = f"[{'-inf' if lo is None else lo}, {'inf' if hi is None else hi}]"
        raise StateError(f"{name} = {v} is outside the allowed range {rng}")
    return v


def nonsingular(A: np.ndarray, name: str, hint: str = "") -> float:
    """Raise :class:`SingularMatrixError` if ``cond(A) > COND_MAX``; return the condition number."""
    c = float(np.linalg.cond(A))
    if not np.isfinite(c) or c > COND_MAX:
        raise SingularMatrixError(f"{name} is singular or nearly so (condition number {c:.3g} > {COND_MAX:g}){hint}",
                                  cond=c, where=name)
    return c
