"""Output-function optimization (Section III-B): the paper's two-step search, a robust and a physical objective.

* :mod:`~biped_oc.optimization.parameterization`: the effective parameters of Case 1 and
  Case 2 outputs (the gauge the paper does not state),
* :mod:`~biped_oc.optimization.objectives`: the paper's objective ``lambda_s`` and the
  robust one, evaluated on one candidate (a worker function),
* :mod:`~biped_oc.optimization.search`: CMA-ES with seeded restarts, checkpoints and
  resume, through any ``concurrent.futures.Executor``.
"""

from .objectives import Candidate, Objective, evaluate, scaled_gain
from .parameterization import case1_outputs, case1_parameters, case2_outputs, case2_start
from .search import PHYSICAL_OPTIONS, OptimizationResult, Settings, optimize

__all__ = [
    "Candidate", "Objective", "evaluate", "scaled_gain",
    "case1_outputs", "case1_parameters", "case2_outputs", "case2_start",
    "OptimizationResult", "PHYSICAL_OPTIONS", "Settings", "optimize",
]
