"""Designs: everything that defines a controller, shipped by name and tied to its robot and gait.

A :class:`Design` bundles the output matrices ``H_Tp``, ``H_Tv`` of eq. (6), the gains
``K_p`` (and ``K_d`` in Case 1) of the imposed output dynamics and the record of how it
was made (objective, measured ``lambda_s`` and ``s*``, the world it was measured in). It
stores the digest of the robot description and of the gait it was optimized on: a
design is meaningless on another gait, and :meth:`Design.check` refuses the mix.

Designs travel in *design files* (format ``biped_oc.designs/1``)::

    {"format": "biped_oc.designs/1",
     "robot": {"name", "urdf", "digest"}, "gait_digest": "...",
     "aliases": {"default": "robust"},
     "designs": {"robust": {"note": "...", "case1": {...}, "case2": {...}}, "paper": {...}, ...}}

One file is shipped per shipped robot (``biped_oc/data/designs/<robot>.json``); ``biped-oc
optimize`` writes files of the same format. A named set is addressed by ``which``
(``"default"``, ``"paper"``, ``"robust"``, ``"hand_picked"``, ...) and a case (1 or 2).
"""

from __future__ import annotations

import json
import warnings
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path

import numpy as np

from . import _validation as val
from .exceptions import FileFormatError, IdentityError, StateError
from .model import NQ, NU
from .outputs import Outputs

FORMAT = "biped_oc.designs/1"
LEGACY_FORMAT = "biped_oc.outputs/1"
DEFAULT_KP = 40000.0
"""K_p = diag(40000) [1/s in Case 2, 1/s^2 in Case 1] as in Section IV."""


def gains(K, name: str) -> np.ndarray:
    """A positive diagonal gain as its ``(4,)`` diagonal (from a scalar, a vector or a diagonal matrix)."""
    val._no_bools(K, name)
    try:
        k = np.asarray(K, dtype=float)
    except (TypeError, ValueError) as exc:
        raise StateError(f"{name} must be a positive number, a (4,) vector or a diagonal matrix, got {K!r}") from exc
    if isinstance(k, np.ndarray) and k.ndim == 0:
        k = np.full(NU, float(k))
    if isinstance(k, np.ndarray) and k.ndim == 2:
        if k.shape != (NU, NU) or np.any(k != np.diag(np.diag(k))):
            raise StateError(f"{name} must be a scalar, a (4,) vector or a diagonal (4, 4) matrix, got shape {k.shape}")
        k = np.diag(k)
    k = val.vector(k, NU, name)
    if np.any(k <= 0):
        raise StateError(f"{name} must be positive definite, got diag {k}")
    return k.copy()  # never an alias of the caller's array


CONTROLLERS = ("io", "qp", "clf")
"""Control laws: ``"io"`` the paper's input-output linearization (eq. 12), unconstrained;
``"qp"`` the constrained one (torque bound, unilateral contact, friction; equal to ``"io"``
wherever no constraint is active); ``"clf"`` the rapidly exponentially stabilizing CLF-QP
(:mod:`biped_oc.clf`) under the same limits."""


CLF_NOMINALS = ("io", "zero")
"""What the CLF-QP's torque stays closest to: ``"io"`` the IO law (the output residual Phi),
``"zero"`` the output-zeroing feedforward (the outputs' highest derivative, Ames et al.'s
min-norm form)."""


@dataclass(frozen=True)
class CLFParameters:
    """The CLF-QP's own parameters (:class:`biped_oc.clf.CLFController`); its ``eps`` is the
    design's gains' (``K_p = 1 / eps^2``, Case 1; ``1 / eps``, Case 2).

    Attributes:
        c: the decay asked of ``V``: ``dV/dt <= -(c / eps) V + delta``; at most
            :func:`biped_oc.clf.c_max` for the IO law itself to satisfy it (then the CLF-QP is
            the IO law wherever no limit is active).
        weight: ``p`` of the relaxation's cost ``p delta^2`` (per ``(N m)^2`` of the torque-sized
            cost): large, the decay is kept unless the limits forbid it.
        nominal: :data:`CLF_NOMINALS`.
    """

    c: float = 1.0
    weight: float = 1e3
    nominal: str = "io"

    def __post_init__(self):
        val.scalar(self.c, "CLF decay c", 0.0)
        val.scalar(self.weight, "CLF relaxation weight", 0.0)
        if self.nominal not in CLF_NOMINALS:
            raise StateError(f"CLF nominal must be one of {CLF_NOMINALS}, got {self.nominal!r}")

    def to_dict(self) -> dict:
        return {"c": self.c, "weight": self.weight, "nominal": self.nominal}


@dataclass(frozen=True)
class ControlLimits:
    """What the constrained controller knows of the physical world (its margins included).

    Attributes:
        torque: ``|u_i|`` bound [N m] (the motors').
        mu: friction coefficient the controller keeps the stance foot within (below the
            ground's, a margin for the unknown push and slope).
        normal_force: least normal ground force the controller keeps [N] (> 0: a margin
            against the stance foot lifting).
    """

    torque: float = 100.0
    mu: float = 0.6
    normal_force: float = 20.0

    def __post_init__(self):
        val.scalar(self.torque, "torque limit [N m]", 0.0)
        val.scalar(self.mu, "controller friction coefficient mu", 0.0)
        val.scalar(self.normal_force, "least normal force [N]", -1e-12)

    def to_dict(self) -> dict:
        return {"torque": self.torque, "mu": self.mu, "normal_force": self.normal_force}


@dataclass(frozen=True, eq=False)
class Design:
    """Everything that defines a controller (see the module docstring).

    Attributes:
        name: the named set it belongs to (``"robust"``, ``"paper"``, ...).
        case: 1 (``H_Tv = 0``, relative degree 2) or 2 (both nonsingular, relative degree 1).
        H_Tp, H_Tv: ``(5, 5)`` output matrices of eq. (6) (``H_Tv`` None in Case 1).
        Kp: proportional gain, ``(4,)`` diagonal.
        Kd: derivative gain ``(4,)`` (Case 1 only; None means ``2 sqrt(K_p)``).
        correction: the post-impact correction's length as a fraction of T (0: none, the
            paper's controller): the outputs start each step from their measured value and
            are blended to zero by ``correction * T`` instead of being driven there at the
            rate K_p (:meth:`biped_oc.controller.Controller.correction_coefficients`).
        controller: ``"io"`` (the paper's law), ``"qp"`` (constrained, with ``limits``) or ``"clf"``
            (the CLF-QP, with ``limits`` and ``clf``).
        extension: the reference beyond T (:data:`biped_oc.gait.EXTENSIONS`: ``"polynomial"``,
            the Bezier polynomials continued, or ``"hold"``, a smooth stop).
        phase: the phase variable of the reference (:data:`biped_oc.phase.PHASES`): ``"time"``,
            the paper's rho (eq. 16), or ``"state"``, the hip angle tau(q).
        regulator: the gain k [s] of the event-based speed regulator (0: none, the paper's
            controller): each step leans the torso by ``k`` times the post-impact hip rate's
            shortfall (:class:`biped_oc.controller.SpeedRegulator`).
        limits: the constrained controller's :class:`ControlLimits` (None for ``"io"``).
        clf: the CLF-QP's :class:`CLFParameters` (``"clf"`` only).
        robot_digest, gait_digest: what it was made for (None: not recorded, not checked).
        record: how it was made and what it measured (free-form, JSON-able).
    """

    name: str
    case: int
    H_Tp: np.ndarray
    H_Tv: np.ndarray | None = None
    Kp: np.ndarray = field(default_factory=lambda: np.full(NU, DEFAULT_KP))
    Kd: np.ndarray | None = None
    correction: float = 0.0
    controller: str = "io"
    limits: ControlLimits | None = None
    clf: CLFParameters | None = None
    extension: str = "polynomial"
    phase: str = "time"
    regulator: float = 0.0
    robot_digest: str | None = None
    gait_digest: str | None = None
    record: dict = field(default_factory=dict)

    def __post_init__(self):
        if self.case not in (1, 2):
            raise StateError(f"design case must be 1 or 2, got {self.case!r}")
        object.__setattr__(self, "H_Tp", val.matrix(self.H_Tp, (NQ, NQ), "H_Tp").copy())
        if self.H_Tv is not None:
            object.__setattr__(self, "H_Tv", val.matrix(self.H_Tv, (NQ, NQ), "H_Tv").copy())
        if (self.case == 2) != (self.H_Tv is not None and bool(np.any(self.H_Tv))):
            raise StateError(f"design {self.name!r}: case {self.case} {'needs' if self.case == 2 else 'has no'} H_Tv")
        object.__setattr__(self, "Kp", gains(self.Kp, "Kp"))
        if self.Kd is not None:
            if self.case == 2:
                raise StateError("Kd is a Case 1 gain (relative degree 2); Case 2 imposes dy/dt = -Kp y (eq. 14)")
            object.__setattr__(self, "Kd", gains(self.Kd, "Kd"))
        object.__setattr__(self, "correction", val.scalar(self.correction, "correction (fraction of T)", -1e-15, 1.0 + 1e-15))
        object.__setattr__(self, "regulator", val.scalar(self.regulator, "regulator gain [s]", -1e-15))
        if self.controller not in CONTROLLERS:
            raise StateError(f"controller must be one of {CONTROLLERS}, got {self.controller!r}")
        if isinstance(self.limits, dict):
            unknown = set(self.limits) - set(ControlLimits.__dataclass_fields__)
            if unknown:
                raise StateError(f"unknown controller limits {sorted(unknown)}; the limits are "
                                 f"{list(ControlLimits.__dataclass_fields__)}")
            object.__setattr__(self, "limits", ControlLimits(**self.limits))
        if self.controller in ("qp", "clf") and self.limits is None:
            object.__setattr__(self, "limits", ControlLimits())
        if self.controller == "io" and self.limits is not None:
            raise StateError("limits belong to the constrained controllers (controller='qp' or 'clf')")
        if isinstance(self.clf, dict):
            unknown = set(self.clf) - set(CLFParameters.__dataclass_fields__)
            if unknown:
                raise StateError(f"unknown CLF parameters {sorted(unknown)}; they are {list(CLFParameters.__dataclass_fields__)}")
            object.__setattr__(self, "clf", CLFParameters(**self.clf))
        if self.controller == "clf" and self.clf is None:
            object.__setattr__(self, "clf", CLFParameters())
        if self.controller != "clf" and self.clf is not None:
            raise StateError("clf parameters belong to the CLF-QP (controller='clf')")
        from .gait import EXTENSIONS

        if self.extension not in EXTENSIONS:
            raise StateError(f"extension must be one of {EXTENSIONS}, got {self.extension!r}")
        from .phase import PHASES

        if self.phase not in PHASES:
            raise StateError(f"phase must be one of {PHASES}, got {self.phase!r}")

    def __eq__(self, other) -> bool:
        return isinstance(other, Design) and json.dumps(self.to_dict(), sort_keys=True, default=str) == json.dumps(
            other.to_dict(), sort_keys=True, default=str)

    def __hash__(self) -> int:
        return hash(json.dumps(self.to_dict(), sort_keys=True, default=str))

    # ------------------------------------------------------------------ what it makes
    def outputs(self) -> Outputs:
        """The output function of eq. (6)."""
        return Outputs(self.H_Tp, self.H_Tv, self.label)

    @property
    def label(self) -> str:
        return f"{self.name} case {self.case}"

    def world_label(self) -> str:
        """What the controller assumes: the paper's unconstrained law, or its limits."""
        if self.controller == "io":
            return "IO-linearizing (unconstrained)"
        lim = self.limits
        bounds = f"|u| <= {lim.torque:g} N m, mu {lim.mu:g}, F_n >= {lim.normal_force:g} N"
        if self.controller == "clf":
            k = self.clf
            return f"CLF-QP (c {k.c:g}, weight {k.weight:g}, nominal {k.nominal}; {bounds})"
        return f"constrained QP ({bounds})"

    def with_(self, **changes) -> "Design":
        """A copy with some fields changed (e.g. ``design.with_(Kp=100.0)``)."""
        return replace(self, **changes)

    # ------------------------------------------------------------------ identity
    def check(self, robot, gait, *, allow_mismatch: bool = False) -> None:
        """Raise :class:`IdentityError` unless the design was made for this robot and gait."""
        for what, mine, theirs, who in (("robot", self.robot_digest, robot.digest(), f"robot {robot.name!r}"),
                                        ("gait", self.gait_digest, gait.digest(), "the gait in use")):
            if mine is not None and mine != theirs:
                msg = (f"design {self.label!r} was made for another {what} (digest {mine[:12]}) than {who} "
                       f"(digest {theirs[:12]})")
                if not allow_mismatch:
                    raise IdentityError(msg + ": use a design made for it, or pass allow_mismatch=True",
                                        expected=theirs, found=mine)
                warnings.warn(msg, stacklevel=3)

    # ------------------------------------------------------------------ files
    def to_dict(self) -> dict:
        return {
            "name": self.name, "case": self.case, "H_Tp": self.H_Tp.tolist(),
            "H_Tv": None if self.H_Tv is None else self.H_Tv.tolist(),
            "Kp": self.Kp.tolist(), "Kd": None if self.Kd is None else self.Kd.tolist(),
            "correction": self.correction, "controller": self.controller, "extension": self.extension,
            "phase": self.phase, **({"regulator": self.regulator} if self.regulator else {}),
            "limits": None if self.limits is None else self.limits.to_dict(),
            **({"clf": self.clf.to_dict()} if self.clf is not None else {}),
            "robot_digest": self.robot_digest, "gait_digest": self.gait_digest, "record": self.record,
        }

    @classmethod
    def from_dict(cls, d: dict, *, name: str | None = None, robot_digest=None, gait_digest=None) -> "Design":
        """From :meth:`to_dict` (file-level digests fill in what an entry does not record)."""
        if not isinstance(d, dict) or "H_Tp" not in d:
            raise FileFormatError(f"a design entry must be an object with H_Tp, got {type(d).__name__}")
        H_Tv = d.get("H_Tv")
        known = {"name", "case", "H_Tp", "H_Tv", "Kp", "Kd", "correction", "controller", "limits", "clf", "extension",
                 "phase", "regulator", "robot_digest", "gait_digest", "record"}
        record = dict(d.get("record") or {}, **{k: v for k, v in d.items() if k not in known})
        H_Tv_arr = None if H_Tv is None else np.array(H_Tv, dtype=float)
        case = d.get("case", 2 if H_Tv_arr is not None and np.any(H_Tv_arr) else 1)
        if H_Tv_arr is not None and not np.any(H_Tv_arr):
            H_Tv_arr = None
        return cls(
            name=name or d.get("name", ""), case=int(case), H_Tp=np.array(d["H_Tp"], dtype=float), H_Tv=H_Tv_arr,
            Kp=d.get("Kp", DEFAULT_KP), Kd=d.get("Kd"), correction=d.get("correction", 0.0),
            controller=d.get("controller", "io"), limits=d.get("limits"), clf=d.get("clf"), extension=d.get("extension", "polynomial"),
            phase=d.get("phase", "time"), regulator=d.get("regulator", 0.0),
            robot_digest=d.get("robot_digest") or robot_digest,
            gait_digest=d.get("gait_digest") or gait_digest, record=record,
        )


@dataclass
class DesignFile:
    """The content of a design file: named sets of designs for one robot and gait."""

    robot: dict = field(default_factory=dict)
    gait_digest: str | None = None
    sets: dict = field(default_factory=dict)  # which -> {"note": str, "case1": Design, "case2": Design}
    aliases: dict = field(default_factory=dict)
    source: str = "design file"

    def names(self) -> list[str]:
        return sorted(set(self.sets) | set(self.aliases))

    def get(self, which: str = "default", case: int = 2) -> Design:
        """The design ``which`` for ``case`` (raises :class:`StateError` naming what exists)."""
        if case not in (1, 2):
            raise StateError(f"case must be 1 or 2, got {case!r}")
        name = self.aliases.get(which, which)
        entry = self.sets.get(name)
        if entry is None or f"case{case}" not in entry:
            have = ", ".join(f"{n} ({'/'.join(k[-1] for k in self.sets[self.aliases.get(n, n)] if k.startswith('case'))})"
                             for n in self.names() if self.aliases.get(n, n) in self.sets)
            raise StateError(f"{self.source} has no design {which!r} for case {case}; it has: {have or 'none'}")
        return entry[f"case{case}"]

    def put(self, design: Design, note: str | None = None) -> None:
        """Add or replace ``design`` under its name and case."""
        entry = self.sets.setdefault(design.name, {})
        entry[f"case{design.case}"] = design
        if note is not None:
            entry["note"] = note

    def to_dict(self) -> dict:
        from .io import versions

        sets = {n: {k: (v.to_dict() if isinstance(v, Design) else v) for k, v in e.items()} for n, e in self.sets.items()}
        return {"format": FORMAT, "robot": self.robot, "gait_digest": self.gait_digest, "aliases": self.aliases,
                "designs": sets, "versions": versions()}

    def save(self, path) -> Path:
        from .io import write_json_atomic

        return write_json_atomic(path, self.to_dict())

    @classmethod
    def from_dict(cls, d: dict, source: str = "design file") -> "DesignFile":
        fmt = d.get("format")
        if fmt == LEGACY_FORMAT:  # the output files of version 0.1: sets at the top level
            sets = {k: v for k, v in d.items() if isinstance(v, dict) and any(c in v for c in ("case1", "case2"))}
            d = {"format": FORMAT, "robot": {}, "gait_digest": d.get("gait_digest"), "designs": sets, "aliases": {}}
        elif fmt != FORMAT:
            raise FileFormatError(f"{source} is not a biped_oc design file (format {fmt!r}, expected {FORMAT!r})")
        robot = d.get("robot") or {}
        out = cls(robot=robot, gait_digest=d.get("gait_digest"), aliases=dict(d.get("aliases") or {}), source=source)
        for name, entry in (d.get("designs") or {}).items():
            if not isinstance(entry, dict):
                raise FileFormatError(f"{source}: design set {name!r} must be an object, got {type(entry).__name__}")
            for key, value in entry.items():
                if key.startswith("case"):
                    try:
                        out.put(Design.from_dict(value, name=name, robot_digest=robot.get("digest"),
                                                 gait_digest=d.get("gait_digest")))
                    except (StateError, TypeError, ValueError) as exc:
                        raise FileFormatError(f"{source}: design {name!r} {key} is malformed: {exc}") from exc
                else:
                    out.sets[name][key] = value
        return out

    @classmethod
    def load(cls, path) -> "DesignFile":
        from .io import read_json

        return cls.from_dict(read_json(path, "design file"), source=f"design file {path}")


def designs_dir() -> Path:
    """Folder of the shipped design files (one per shipped robot)."""
    return Path(str(resources.files("biped_oc") / "data" / "designs"))


def shipped_designs(robot=None) -> DesignFile:
    """The design file shipped for ``robot`` (by digest; default: the paper's robot).

    Raises:
        StateError: no designs are shipped for this robot description.
    """
    from .robots import load_robot

    robot = load_robot() if robot is None else robot
    for path in sorted(designs_dir().glob("*.json")):
        d = json.loads(path.read_text())
        if (d.get("robot") or {}).get("digest") == robot.digest():
            return DesignFile.from_dict(d, source=f"shipped design file {path.name}")
    raise StateError(f"no designs are shipped for robot {robot.name!r} (digest {robot.digest()[:12]}): "
                     "optimize some with `biped-oc optimize --robot ... --gait ...` and pass the file (--design FILE)")


def resolve(spec="default", case: int = 2, robot=None) -> Design:
    """A design from a name (shipped for ``robot``), a design file path, a :class:`Design` or a
    ``path:which`` string (the command line's ``--design NAME|FILE[:WHICH]``)."""
    if isinstance(spec, Design):
        return spec
    text = str(spec)
    path, which = text, "default"
    if ":" in text and not Path(text).exists():
        path, which = text.rsplit(":", 1)
    if Path(path).suffix.lower() == ".json" or Path(path).is_file():
        return DesignFile.load(path).get(which, case)
    return shipped_designs(robot).get(text, case)


def shipped_outputs(case: int = 2, which: str = "robust", robot=None) -> Outputs:
    """The shipped output matrices of design ``which`` for Case 1 or Case 2 (``robot``: default
    the paper's robot).

    Only the matrices: a design's gains, controller, correction and phase are not included.
    The default ``"robust"`` set is made for the IO law at the paper's ``K_p = 40000``,
    the :class:`~biped_oc.controller.Controller` default, so ``Controller(robot, gait,
    shipped_outputs(case))`` is a stable controller of the ideal world. The shipped
    ``"default"`` design (the robot family) needs its own ``K_p`` and correction: build it
    with ``Controller.from_design(robot, gait, case)``.
    """
    return shipped_designs(robot).get(which, case).outputs()


def load_outputs(path, case: int, which: str = "default") -> Outputs:
    """The output matrices of design ``which`` for ``case`` from a design file."""
    return DesignFile.load(path).get(which, case).outputs()
