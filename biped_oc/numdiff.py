"""Central finite differences, used by the tests to check every analytic derivative.

The step follows the usual rule for central differences: the truncation error is
O(h^2) and the round-off error O(eps / h), balanced at ``h ~ eps**(1/3)``.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

DEFAULT_STEP = np.finfo(float).eps ** (1.0 / 3.0)


def jacobian(f: Callable[[np.ndarray], np.ndarray], x: np.ndarray, h: float = DEFAULT_STEP) -> np.ndarray:
    """Central-difference Jacobian of ``f`` at ``x``.

    Args:
        f: map from ``(n,)`` to ``(m,)`` (or a scalar).
        x: point, shape ``(n,)``.
        h: step, relative to ``max(1, |x_i|)``.

    Returns:
        ``(m, n)`` array (``(n,)`` for a scalar ``f``).
    """
    x = np.asarray(x, dtype=float)
    cols = []
    for i in range(x.size):
        hi = h * max(1.0, abs(x[i]))
        e = np.zeros_like(x)
        e[i] = hi
        cols.append((np.asarray(f(x + e), dtype=float) - np.asarray(f(x - e), dtype=float)) / (2 * hi))
    return np.stack(cols, axis=-1)
