"""Small input checks shared by the modules (never ``assert``: it vanishes under ``-O``)."""

from __future__ import annotations

import numpy as np

from .exceptions import StateError


def vector(x, n: int, name: str) -> np.ndarray:
    """Return ``x`` as a finite float array of shape ``(n,)`` or raise :class:`StateError`."""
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
    try:
        v = float(x)
    except (TypeError, ValueError) as exc:
        raise StateError(f"{name} must be a number, got {x!r}") from exc
    if not np.isfinite(v):
        raise StateError(f"{name} must be finite, got {v}")
    if not (lo < v < hi):
        raise StateError(f"{name} = {v} is outside the allowed open interval ({lo}, {hi})")
    return v
