"""Objectives of the output optimization, evaluated on one candidate (a worker function).

* ``paper``: ``lambda_s``, the largest step-map eigenvalue modulus, with A1-A3 enforced
  (:data:`PENALTY_UNSTABLE` plus ``lambda_s`` when they fail, :data:`PENALTY_INVALID` when
  the candidate is not a valid controller, e.g. a singular decoupling matrix).
* ``robust``: ``max(lambda_s, floor) + w_gain log10(sigma_max(D P_scaled)) +
  w_cond log10(cond_max / COND_REF)_+``, where ``D P_scaled`` is the step-map Jacobian
  with velocities scaled by the step time (a dimensionless transient gain) and
  ``cond_max`` the worst decoupling-matrix conditioning along the orbit; the search then
  ranks its best candidates by their basin measure ``s*`` (walks of the full simulation).
* ``physical``: the robust value for a design that may also search its gain ``K_p`` and
  post-impact correction (the design's other options, e.g. the constrained controller, are
  fixed); a constraint of the constrained controller active on the orbit counts as a failed
  A2 (the monodromy would not describe it); the best candidates are ranked by ``s*`` in the
  physical world (contact checks, torque bound).
* ``robot``: the physical value plus ``w_robot (1 - score)``, ``score`` the walks of a
  :class:`RobotTrial`: a fixed ensemble of robots drawn around the model, each walked from
  the Fig. 2 errors in a robot's sampled loop (1 kHz and 500 Hz, one tick of delay, encoders,
  IMU and the velocity observer) in the physical world; a walk that settles scores 1, one
  that falls half the fraction of its steps. The monodromy cannot see what this objective is
  for: on the model the step map does not depend on ``K_p`` (the correction holds the outputs
  on their blend), while on a drawn robot the gain is what rejects the model's error, and the
  sampled loop bounds it (:mod:`biped_oc.sampled`). With ``w_flip`` a negative step-map
  eigenvalue left of -:data:`FLIP_FLOOR` costs too (a drawn robot's walk limps when one reaches -1).

A candidate is a :class:`~biped_oc.design.Design` built by :class:`Parameterization` from the
parameter vector: the output parameters, and with ``gains`` also ``log10 K_p`` and the
correction (each clipped to its range), on top of a template of fixed options.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

from ..context import Context
from ..controller import Controller
from ..exceptions import BipedOCError, StateError
from ..model import NQ, NU
from ..outputs import Outputs
from .parameterization import case1_outputs, case2_outputs

OBJECTIVES = ("paper", "robust", "physical", "robot")
PENALTY_INVALID = 100.0
"""Objective of a candidate that is not a controller (singular matrices, non-finite monodromy)."""
PENALTY_UNSTABLE = 10.0
"""Added to ``min(lambda_s, LAMBDA_CAP)`` when A1-A3 fail: above every stable value (< ~2)."""
LAMBDA_CAP = 1e3
"""Cap of lambda_s inside the unstable penalty (keeps CMA-ES's ranking finite)."""
COND_REF = 100.0
"""Decoupling-matrix conditioning below which the robust objective adds no penalty."""
LOG_KP_RANGE = (1.0, 5.0)
"""Searched K_p between 10 and 1e5 [1/s or 1/s^2] (log10): beyond, the output dynamics are either
slower than a step or stiffer than the integrators need."""
CORRECTION_RANGE = (0.0, 0.8)
"""Searched post-impact correction length, as a fraction of T."""
CLF_C_RANGE = (0.05, 4.0)
"""Searched CLF-QP decay ``c`` (:class:`~biped_oc.design.CLFParameters`): from a tenth of
Case 1's ``c_max`` (0.586 at ``K_d = 2 sqrt(K_p)``) to twice Case 2's (2)."""
LOG_WEIGHT_RANGE = (0.0, 6.0)
"""Searched ``log10`` of the CLF-QP's relaxation weight."""
FLIP_FLOOR = 0.25
"""A step-map eigenvalue left of ``-FLIP_FLOOR`` costs ``w_flip`` per unit (``w_flip`` 0: no cost): on
a robot that is not the model such an eigenvalue moves to -1 first, and the walk limps (a period-2
gait: a flip). The paper robot's time-phase Case 1 designs have one at -0.52 to -0.57."""


@dataclass(frozen=True)
class Parameterization:
    """How a parameter vector becomes a design: Case 1 (a null direction, 5 numbers) or
    Case 2 with ``H_Tp`` fixed (the 20 entries of ``H H_Tv``), with ``gains`` two more
    numbers, ``log10 K_p`` and the correction, and with ``clf`` two more, the CLF-QP's decay
    ``c`` and ``log10`` of its relaxation weight (:data:`CLF_C_RANGE`, :data:`LOG_WEIGHT_RANGE`).
    ``template``: the design's fixed fields (``Kp``, ``correction``, ``controller``,
    ``extension``, ``phase``, ``clf``). With ``H_Tv`` given (Case 2; Case 1 with ``fixed``) the
    output function itself is fixed, ``H_Tp`` and ``H_Tv``, and the vector holds only the gains
    and the CLF-QP's numbers (a controller family searched on another family's outputs)."""

    case: int
    H_Tp: tuple | None = None
    gains: bool = False
    template: tuple = ()
    clf: bool = False
    H_Tv: tuple | None = None
    fixed: bool = False

    def __post_init__(self):
        if self.case not in (1, 2):
            raise StateError(f"case must be 1 or 2, got {self.case!r}")
        if self.case == 2 and self.H_Tp is None:
            raise StateError("Case 2 needs the fixed H_Tp (the Case 1 result): the paper's two-step procedure")
        if self.fixed and (self.H_Tp is None or (self.case == 2) != (self.H_Tv is not None)):
            raise StateError("fixed outputs need H_Tp, and H_Tv in Case 2 only")
        for name in ("H_Tp", "H_Tv"):
            if getattr(self, name) is not None:
                object.__setattr__(self, name, tuple(map(tuple, np.asarray(getattr(self, name), dtype=float))))
        object.__setattr__(self, "template", tuple(sorted(dict(self.template).items())))

    @property
    def n_outputs(self) -> int:
        if self.fixed:
            return 0
        return NQ if self.case == 1 else NU * NQ

    @property
    def size(self) -> int:
        return self.n_outputs + 2 * self.gains + 2 * self.clf

    def outputs(self, x, name: str = ""):
        x = np.asarray(x, dtype=float)[: self.n_outputs]
        if self.fixed:
            return Outputs(np.array(self.H_Tp), None if self.H_Tv is None else np.array(self.H_Tv), name)
        if self.case == 1:
            return case1_outputs(x, name)
        return case2_outputs(np.array(self.H_Tp), x, name)

    def parameters(self, design) -> np.ndarray:
        """The parameter vector of ``design`` (the inverse of :meth:`design`: a search's start)."""
        from .parameterization import case1_parameters

        out = design.outputs()
        x = np.zeros(0) if self.fixed else case1_parameters(out) if self.case == 1 else out.Yv.ravel()
        if self.gains:
            x = np.r_[x, np.log10(design.Kp[0]), design.correction]
        if self.clf:
            x = np.r_[x, design.clf.c, np.log10(design.clf.weight)]
        return np.asarray(x, dtype=float)

    def design(self, x, name: str = "candidate"):
        """The :class:`~biped_oc.design.Design` of the parameter vector ``x``."""
        from ..design import Design

        out = self.outputs(x)
        fields = dict(self.template)
        if self.gains:
            x = np.asarray(x, dtype=float)
            fields["Kp"] = 10.0 ** float(np.clip(x[self.n_outputs], *LOG_KP_RANGE))
            fields["correction"] = float(np.clip(x[self.n_outputs + 1], *CORRECTION_RANGE))
            fields.pop("Kd", None)
        if self.clf:
            from ..design import CLFParameters

            i = self.n_outputs + 2 * self.gains
            nominal = fields["clf"].nominal if fields.get("clf") is not None else "io"
            fields["clf"] = CLFParameters(float(np.clip(x[i], *CLF_C_RANGE)),
                                          10.0 ** float(np.clip(x[i + 1], *LOG_WEIGHT_RANGE)), nominal)
        return Design(name, self.case, out.H_Tp, out.H_Tv if self.case == 2 else None, **fields)


@dataclass(frozen=True)
class RobotTrial:
    """The walks of the ``robot`` objective (see the module docstring).

    Attributes:
        n: robots drawn around the model (:func:`biped_oc.plants.draw_plants`, seed ``seed``,
            :meth:`~biped_oc.plants.ModelSpread.percent` of ``100 spread``: masses and inertias
            x U(1 -+ spread), armature x U(0.7, 1.3), centres of mass +-2 cm); robot ``i`` walks
            at ``rates[i % len(rates)]``.
        steps: steps of each walk (from the Fig. 2 errors).
        rates: control rates [Hz]; delay: ticks of delay; sensors: with the robot's sensors
            (:class:`~biped_oc.sensing.Sensors`) or on the exact state.
        weight: ``w_robot``, the weight of ``1 - score`` in the objective.
        scales: the model itself is walked too, from these multiples of the Fig. 2 errors, at
            ``rates[0]`` with one tick of delay on the exact state (the basin the drawn robots do
            not measure: s* in the sampled loop); each such walk counts as one robot.
        terrains: terrains (:class:`~biped_oc.terrain.Terrain` string forms or records) the model
            walks ``terrain_steps`` steps on from the orbit, blind, in the physical world's
            continuous loop; each counts as one robot (1 if it walked them all).
    """

    n: int = 8
    steps: int = 10
    seed: int = 1000
    spread: float = 0.2
    rates: tuple = (1000.0, 500.0)
    delay: int = 1
    sensors: bool = True
    weight: float = 1.0
    scales: tuple = ()
    terrains: tuple = ()
    terrain_steps: int = 15

    def loops(self):
        from ..sensing import Sensors
        from ..simulation import Loop

        return [Loop(r, self.delay, Sensors() if self.sensors else None) for r in self.rates]

    def plants(self, robot, gait=None):
        return _trial_plants(robot, self.n, self.seed, self.spread, gait)


def _trial_plants(robot, n, seed, spread, gait):
    """The trial's drawn robots, once per process (they are the same for every candidate)."""
    key = (robot.digest(), n, seed, spread)
    if key not in _PLANTS:
        from ..plants import ModelSpread, draw_plants

        _PLANTS.clear()
        _PLANTS[key] = draw_plants(robot, n, seed, ModelSpread.percent(100.0 * spread), gait)
    return _PLANTS[key]


_PLANTS: dict = {}


def robot_score(controller, trial: RobotTrial) -> tuple[float, list]:
    """The ``robot`` objective's score of a controller (1: every walk settled) and each walk's outcome."""
    from ..simulation import World
    from ..studies import E_Q, E_V, WalkJob, WalkOptions, walk

    from ..simulation import Loop

    loops = trial.loops()
    outcomes = []
    for i, plant in enumerate(trial.plants(controller.robot, controller.gait)):
        opts = WalkOptions(world=World.physical(), loop=loops[i % len(loops)].with_seed(i), plant=plant)
        outcomes.append(walk(WalkJob(controller, E_Q, E_V, trial.steps, opts)))
    model = WalkOptions(world=World.physical(), loop=Loop.sampled(trial.rates[0], trial.delay))
    for s in trial.scales:
        outcomes.append(walk(WalkJob(controller, s * E_Q, s * E_V, trial.steps, model, scale=s)))
    scores = [_credit(o.ok, o.steps, trial.steps) for o in outcomes]
    if trial.terrains:
        from ..studies import TerrainJob, terrain_walk

        for spec in trial.terrains:
            o = terrain_walk(TerrainJob(controller, spec, trial.terrain_steps))
            outcomes.append(o)
            scores.append(_credit(o.walked, o.steps, trial.terrain_steps))
    return float(np.mean(scores)), outcomes


def _credit(ok: bool, steps: int, total: int) -> float:
    """One walk's share of the robot score: 1 if it succeeded, else half its fraction of steps."""
    return 1.0 if ok else 0.5 * steps / total


@dataclass(frozen=True)
class Objective:
    """Which objective, with its constants (see the module docstring)."""

    kind: str = "paper"
    intervals: int = 80
    lambda_floor: float = 0.3
    w_gain: float = 0.1
    w_cond: float = 0.2
    robot: RobotTrial | None = None
    w_flip: float = 0.0

    def __post_init__(self):
        if self.kind not in OBJECTIVES:
            raise StateError(f"objective must be one of {OBJECTIVES}, got {self.kind!r}")
        if self.kind == "robot" and self.robot is None:
            object.__setattr__(self, "robot", RobotTrial())

    def value(self, lam: float, gain: float, cond: float, stable: bool, eigenvalues=()) -> float:
        """The objective of a candidate from its monodromy's measures (``eigenvalues``: the step
        map's, for the flip term ``w_flip max(0, -min Re lambda - FLIP_FLOOR)``)."""
        if not stable:
            return PENALTY_UNSTABLE + min(lam, LAMBDA_CAP)
        if self.kind == "paper":
            return lam
        # robust, physical and robot (whose walks are added by evaluate)
        flip = 0.0
        if self.w_flip and len(eigenvalues):
            flip = self.w_flip * max(0.0, -float(np.min(np.real(eigenvalues))) - FLIP_FLOOR)
        return (max(lam, self.lambda_floor) + self.w_gain * np.log10(max(gain, 1.0))
                + self.w_cond * max(0.0, np.log10(cond / COND_REF)) + flip)


@dataclass(frozen=True)
class Candidate:
    """One evaluated parameter vector (what checkpoints store)."""

    x: list
    f: float
    lambda_s: float | None = None
    gain: float | None = None
    cond: float | None = None
    stable: bool = False
    monodromy_moduli: list = field(default_factory=list)
    step_moduli: list = field(default_factory=list)
    unit_distance: float | None = None
    error: str | None = None
    robot_score: float | None = None

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "Candidate":
        return cls(**{k: d[k] for k in cls.__dataclass_fields__ if k in d})


def scaled_gain(DP: np.ndarray, T: float) -> float:
    """Largest singular value of the step-map Jacobian with velocities scaled by T (dimensionless)."""
    S = np.diag(np.r_[np.ones(NQ), np.full(NQ, T)])
    return float(np.linalg.norm(S @ DP @ np.linalg.inv(S), 2))


def evaluate(context: Context, param: Parameterization, objective: Objective, x, intervals: int | None = None) -> Candidate:
    """Objective of one candidate ``x`` on the context's robot and gait (a worker function)."""
    from ..stability import monodromy

    x = np.asarray(x, dtype=float)
    try:
        c = Controller.from_design(context.robot, context.gait, param.design(x))
        m = monodromy(c, intervals or objective.intervals)
    except (BipedOCError, np.linalg.LinAlgError) as exc:
        return Candidate(x.tolist(), PENALTY_INVALID, error=str(exc))
    gain = scaled_gain(m.step_map, context.gait.T)
    lam = m.lambda_s
    if not np.isfinite(lam) or not np.isfinite(gain):
        return Candidate(x.tolist(), PENALTY_INVALID, error="non-finite monodromy")
    stable = m.a1_ok and m.a2_ok and m.a3_ok
    f = float(objective.value(lam, gain, m.decoupling_cond, stable, m.step_eigenvalues))
    score = None
    if objective.kind == "robot" and stable:
        score, _ = robot_score(c, objective.robot)
        f += objective.robot.weight * (1.0 - score)
    return Candidate(x.tolist(), f, lam, gain, m.decoupling_cond, bool(m.stable), np.abs(m.eigenvalues).tolist(),
                     np.abs(m.step_eigenvalues).tolist(), m.unit_distance, robot_score=score)
