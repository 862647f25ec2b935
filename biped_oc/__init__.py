"""biped_oc: output-function optimization for underactuated planar biped walking.

Implements, on Pinocchio, Gu, Yao and Lee, "Optimization of Output Functions with
Nonholonomic Virtual Constraints in Underactuated Bipedal Walking Control".
The viewer (:mod:`biped_oc.viz`) is not imported here.
"""

from .exceptions import (
    BipedOCError,
    FileFormatError,
    GaitError,
    IdentityError,
    IntegrationError,
    ModelError,
    OptimizationError,
    SingularMatrixError,
    StateError,
)
from .model import B, R, Biped, ImpactResult
from .robots import load_robot
from .gait import Gait
from .library import GaitLibrary
from .outputs import OutputFunction, Outputs
from .design import Design, DesignFile
from .controller import Controller
from .clf import CLFController  # registers the CLF-QP family of Controller.from_design
from .context import Context
from .simulation import Loop, SimulationResult, World, simulate
from .terrain import Terrain
from .stability import MonodromyResult, monodromy

__version__ = "0.1.0"

__all__ = [
    "B",
    "R",
    "Biped",
    "ImpactResult",
    "load_robot",
    "Gait",
    "GaitLibrary",
    "Design",
    "DesignFile",
    "Context",
    "Outputs",
    "OutputFunction",
    "Controller",
    "CLFController",
    "simulate",
    "SimulationResult",
    "Loop",
    "World",
    "Terrain",
    "monodromy",
    "MonodromyResult",
    "BipedOCError",
    "FileFormatError",
    "GaitError",
    "IdentityError",
    "IntegrationError",
    "ModelError",
    "OptimizationError",
    "SingularMatrixError",
    "StateError",
    "__version__",
]
