"""Finite differences: the one helper behind every numerical Jacobian of the package.

The tests check every analytic derivative against :func:`jacobian` (central differences:
truncation O(h^2), round-off O(eps / h), balanced at ``h ~ eps**(1/3)``). Gait design uses
:func:`forward_jacobian` (one evaluation per column) inside SLSQP, and the stability
module's independent check differentiates the full simulation with :func:`jacobian` and an
absolute step.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

DEFAULT_STEP = np.finfo(float).eps ** (1.0 / 3.0)
"""Relative step of central differences, eps^(1/3) ~ 6e-6."""


def _steps(x: np.ndarray, h: float, relative: bool) -> np.ndarray:
    return h * np.maximum(1.0, np.abs(x)) if relative else np.full(x.shape, float(h))


def jacobian(f: Callable[[np.ndarray], np.ndarray], x, h: float = DEFAULT_STEP, *, relative: bool = True) -> np.ndarray:
    """Central-difference Jacobian of ``f`` at ``x``.

    Args:
        f: map from ``(n,)`` to ``(m,)`` (or a scalar).
        x: point, shape ``(n,)``.
        h: step; relative to ``max(1, |x_i|)`` unless ``relative=False``.

    Returns:
        ``(m, n)`` array (``(n,)`` for a scalar ``f``).
    """
    x = np.asarray(x, dtype=float)
    steps = _steps(x, h, relative)
    cols = []
    for i in range(x.size):
        e = np.zeros_like(x)
        e[i] = steps[i]
        cols.append((np.asarray(f(x + e), dtype=float) - np.asarray(f(x - e), dtype=float)) / (2 * steps[i]))
    return np.stack(cols, axis=-1)


def forward_jacobian(f: Callable[[np.ndarray], np.ndarray], x, h: float = 1e-7, f0=None, *, values=None) -> np.ndarray:
    """Forward-difference Jacobian ``(m, n)`` with the absolute step ``h`` (``f0 = f(x)`` if known).

    ``values(points)``, if given, returns ``f`` at each of the ``n`` shifted points (e.g. on a
    process pool); by default they are evaluated here, one after the other.
    """
    x = np.asarray(x, dtype=float)
    f0 = np.atleast_1d(np.asarray(f(x) if f0 is None else f0, dtype=float))
    points = [x + h * e for e in np.eye(x.size)]
    fs = values(points) if values is not None else [f(xi) for xi in points]
    J = np.empty((f0.size, x.size))
    for i, fi in enumerate(fs):
        J[:, i] = (np.atleast_1d(np.asarray(fi, dtype=float)) - f0) / h
    return J
