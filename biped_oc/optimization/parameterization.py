"""Effective parameters of the output functions (a structural fact the paper does not state).

With ``K_p`` (and ``K_d``) multiples of the identity, replacing the four output rows
``Y = H H_T`` by ``S Y`` (``S`` invertible 4 x 4) leaves the closed loop unchanged
(verified in the tests).

* Case 1: the closed loop depends only on the null space of ``Y_p = H H_Tp``, a
  direction ``n`` in R^5 (4 effective parameters; the first row of ``H_Tp`` never
  matters). We search ``n`` and build ``H_Tp = [n; N]`` with ``N`` an orthonormal basis
  of ``n``'s complement (an orthogonal, hence nonsingular, matrix).
* Case 2 (the paper's second step, ``H_Tp`` fixed): ``Y_p`` fixed leaves no gauge, so the
  20 entries of ``Y_v = H H_Tv`` are searched; ``H_Tv``'s first row is the unit null
  vector of ``Y_v`` (nonsingular whenever ``Y_v`` has rank 4). The search starts at
  ``Y_v = Y_p / k`` (``y = Y_p (e + de/dt / k)``).
"""

from __future__ import annotations

import numpy as np

from ..model import NQ, NU
from ..outputs import H, Outputs, null_direction, null_direction_outputs, velocity_row_outputs

CASE2_START_K = 20.0
"""Start of the Case 2 search, ``Y_v = Y_p / k`` [1/s]: the velocity error enters with a time
constant 1/k = 50 ms, a tenth of the step, small enough to leave the Case 1 zero dynamics
nearly unchanged at the start."""


def case1_outputs(x, name: str = "") -> Outputs:
    """Case 1 outputs from a null direction ``x`` (5,) of ``H H_Tp`` (any nonzero scale)."""
    return null_direction_outputs(x, name)


def case1_parameters(out: Outputs) -> np.ndarray:
    """The unit null direction of ``H H_Tp`` (inverse of :func:`case1_outputs` up to sign)."""
    return null_direction(out)


def case2_outputs(H_Tp, x, name: str = "") -> Outputs:
    """Case 2 outputs with fixed ``H_Tp`` and ``H H_Tv = x.reshape(4, 5)``."""
    return velocity_row_outputs(H_Tp, x, name)


def case2_start(H_Tp, k: float = CASE2_START_K) -> np.ndarray:
    """Start of the Case 2 search: ``Y_v = Y_p / k``."""
    return (H @ np.asarray(H_Tp, dtype=float) / k).ravel()
