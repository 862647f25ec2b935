"""An output schedule over the gait library's slope axis: the design's outputs re-tuned for each slope gait.

Beyond the paper. The gait library (:mod:`biped_oc.library`) gives each step a reference
designed for the slope read from the step before, but the design's output function was
optimized for the flat gait only, and on the library's steep gaits its orbits are unstable:
the paper robot's Case 1 ``default`` has ``lambda_s`` 1.49 on the +4 deg gait, 2.94 at +6, 5.03
at +8 (Case 2: 0.60, 2.30, 4.47), RABBIT's 1.38 / 1.27 at -6 deg and 2.38 / 2.36 at -10 (Case 1 /
2). Started on its own orbit, on its own slope, the paper's +8 deg gait's errors grow 4.5 times
per step and the robot falls within 14 steps, whatever the estimate.

The schedule keeps the design's output function wherever its ``lambda_s`` on a library gait is
at most :data:`CAP`, and elsewhere replaces it by the nearest one (in the design's effective
parameters, :mod:`~biped_oc.optimization.parameterization`) whose ``lambda_s`` there is at
most ``CAP`` (:func:`biped_oc.optimization.schedule.design_schedule`: a Nelder-Mead search on
``|x - x_0|^2 / |x_0|^2 + 10 max(0, lambda_s - CAP + 0.02)``, each node started from its tuned neighbour nearer to 0). The gains, the correction, the
controller family and its limits stay the design's. A step on the library's reference for the
slope ``gamma`` takes the parameters interpolated linearly between the two nearest nodes
(clamped at the ends), as the reference is; at slope 0 they are the design's own, so the
nominal orbit, its monodromy and every walk without a library are unchanged.

Case 1's parameter is the unit null direction ``n`` of ``H H_Tp`` (signs aligned with the
design's, so that the interpolation never passes through 0); Case 2's the 20 entries of
``Y_v = H H_Tv`` with ``H_Tp`` the design's. Schedules are shipped in
``biped_oc/data/designs/<robot>_schedules.json`` (made by ``python apps/gait_library.py
--schedule``), tied to the library's gaits and to the design by digests.
"""

from __future__ import annotations

import copy
import hashlib
import json
import math
from pathlib import Path

import numpy as np

from .exceptions import FileFormatError, StateError
from .outputs import Outputs, null_direction, null_direction_outputs, velocity_row_outputs

FORMAT = "biped_oc.output_schedule/1"
CAP = 0.7
"""Largest ``lambda_s`` a scheduled node keeps: nodes above it are re-tuned to reach it
(:func:`biped_oc.optimization.schedule.design_schedule`)."""


def with_outputs(controller, outputs):
    """A shallow copy of the controller with another output function of the same relative degree."""
    if outputs.relative_degree != controller.relative_degree:
        raise StateError(f"the scheduled outputs have relative degree {outputs.relative_degree}, the controller "
                         f"{controller.relative_degree}")
    out = copy.copy(controller)
    out.outputs = outputs
    return out


def design_parameters(design) -> np.ndarray:
    """The effective output parameters of a design: Case 1 ``n`` (5,), Case 2 ``Y_v`` (20,)."""
    return null_direction(design.outputs()) if design.case == 1 else design.outputs().Yv.ravel()


def parameter_outputs(design, x) -> Outputs:
    """The output function of the parameters ``x`` on ``design``'s structure (Case 2: its ``H_Tp``)."""
    if design.case == 1:
        return null_direction_outputs(x)
    return velocity_row_outputs(design.outputs().H_Tp, x)


class OutputSchedule:
    """The design's output parameters at the nodes of a library's slope axis (module docstring).

    Args:
        design: the :class:`~biped_oc.design.Design` whose outputs are scheduled.
        slopes: the nodes [rad], increasing ``(N,)``, including 0.
        params: ``(N, p)`` parameters at the nodes (the design's own at 0).
        info: what the tuning measured (``lambda_s`` before and after at each node).
    """

    def __init__(self, design, slopes, params, info: dict | None = None):
        self.design = design
        self.slopes = np.asarray(slopes, dtype=float)
        self.params = np.asarray(params, dtype=float)
        self.info = dict(info or {})
        x0 = design_parameters(design)
        if self.slopes.ndim != 1 or self.params.shape != (self.slopes.size, x0.size):
            raise StateError(f"a schedule needs {x0.size} parameters at each of its nodes, got {self.params.shape} "
                             f"for {self.slopes.shape} slopes")
        if self.slopes.size < 2 or np.any(np.diff(self.slopes) <= 0) or 0.0 not in self.slopes:
            raise StateError("a schedule's slopes must increase, with at least two nodes, 0 among them")
        if not np.all(np.isfinite(self.params)):
            raise StateError("a schedule's parameters must be finite")
        if design.case == 1:  # one sign for every direction: the interpolation never crosses 0
            norms = np.linalg.norm(self.params, axis=1, keepdims=True)
            if not np.all(norms > 0):
                raise StateError("a Case 1 schedule's null directions must be nonzero")
            self.params = self.params / norms
            self.params *= np.where(self.params @ x0 < 0.0, -1.0, 1.0)[:, None]
        self._x0 = x0
        i0 = int(np.flatnonzero(self.slopes == 0.0)[0])
        if not np.allclose(self.params[i0], x0, rtol=0, atol=1e-12):
            raise StateError("a schedule's parameters at slope 0 must be the design's own (the nominal orbit's outputs)")
        self.params.flags.writeable = False
        self._cache: dict = {}

    def parameters(self, slope: float) -> np.ndarray:
        """The parameters at ``slope`` [rad]: linear between the two nearest nodes, clamped at the ends."""
        s = min(max(float(slope), self.slopes[0]), self.slopes[-1])
        i = min(int(np.searchsorted(self.slopes, s, side="right")) - 1, self.slopes.size - 2)
        w = (s - self.slopes[i]) / (self.slopes[i + 1] - self.slopes[i])
        return (1.0 - w) * self.params[i] + w * self.params[i + 1]

    def outputs(self, slope: float) -> Outputs:
        """The output function of a step on the library's reference for ``slope`` [rad]."""
        if not math.isfinite(slope):
            raise StateError(f"slope must be finite, got {slope!r}")
        key = float(min(max(float(slope), self.slopes[0]), self.slopes[-1]))
        out = self._cache.get(key)
        if out is None:
            x = self.parameters(key)
            # where the parameters are the design's (slope 0, or between untuned nodes): its own outputs
            out = self.design.outputs() if np.allclose(x, self._x0, rtol=0, atol=1e-12) else parameter_outputs(self.design, x)
            if len(self._cache) >= 16:
                self._cache.pop(next(iter(self._cache), None), None)
            self._cache[key] = out
        return out

    def tuned(self) -> list[float]:
        """The nodes [rad] whose parameters are not the design's."""
        return [float(s) for s, x in zip(self.slopes, self.params) if not np.allclose(x, self._x0, rtol=0, atol=1e-12)]

    def summary(self) -> dict:
        """What a result file records: the design, the nodes [deg] re-tuned and their ``lambda_s``."""
        after = self.info.get("lambda_after") or [None] * self.slopes.size
        tuned = set(self.tuned())
        return {"design": self.design.name, "case": self.design.case, "design_digest": design_digest(self.design),
                "tuned": {f"{math.degrees(s):+g} deg": after[i] for i, s in enumerate(self.slopes) if float(s) in tuned}}

    # ------------------------------------------------------------------ files
    def to_dict(self) -> dict:
        return {"design": self.design.name, "case": self.design.case, "design_digest": design_digest(self.design),
                "slopes": self.slopes.tolist(), "params": self.params.tolist(), "info": self.info}

    @classmethod
    def from_dict(cls, d: dict, design, *, source: str = "output schedule") -> "OutputSchedule":
        try:
            if d["design_digest"] != design_digest(design):
                raise FileFormatError(f"{source} was tuned for another {d['design']!r} Case {d['case']} design "
                                      f"({d['design_digest']}), not for {design_digest(design)}")
            return cls(design, d["slopes"], d["params"], d.get("info"))
        except (KeyError, TypeError, ValueError, StateError) as exc:
            raise FileFormatError(f"{source} is incomplete or malformed ({type(exc).__name__}: {exc})") from exc


def design_digest(design) -> str:
    """A digest of what defines the design's closed loop (its record, name and identity digests
    left out): outputs, gains, correction, controller family, limits, extension, phase."""
    d = {k: v for k, v in design.to_dict().items() if k not in ("name", "record", "robot_digest", "gait_digest")}
    return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()[:16]


# --------------------------------------------------------------------------- shipped files
def schedules_path(robot) -> Path:
    from .design import designs_dir

    return designs_dir() / f"{robot.name}_schedules.json"


def save_schedules(path, robot, library, schedules: list) -> Path:
    """Write schedules of one robot's designs around its library (atomically, with the versions)."""
    from .io import versions, write_json_atomic

    rec = {"format": FORMAT, "robot": robot.identity(), "library": library_digest(library),
           "schedules": [s.to_dict() for s in schedules], "versions": versions()}
    return write_json_atomic(path, rec)


def library_digest(library) -> str:
    """A digest of the library's slope axis: its nodes and their gaits (any extension)."""
    slopes, gaits = library.slopes, library.slope_gaits
    blob = [library.base.digest()] + [[float(s), g.digest()] for s, g in zip(slopes, gaits)]
    return hashlib.sha256(json.dumps(blob).encode()).hexdigest()[:16]


_SHIPPED: dict = {}


def schedule_records(path, library) -> list[dict]:
    """The schedule records a file holds around ``library`` (none: no file, or a file made for
    another library); read once per file content. Raises :class:`FileFormatError` for a file
    that is not a schedule file."""
    path = Path(path)
    if not path.is_file():
        return []
    st = path.stat()
    key = (str(path), st.st_mtime_ns, st.st_size, st.st_ino)
    if key not in _SHIPPED:
        try:
            _SHIPPED[key] = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise FileFormatError(f"cannot read the output schedules {path}: {exc}") from exc
    rec = _SHIPPED[key]
    if rec.get("format") != FORMAT:
        raise FileFormatError(f"{path} is not a biped_oc output schedule file (format {rec.get('format')!r})")
    return list(rec.get("schedules", [])) if rec.get("library") == library_digest(library) else []


def shipped_schedule(controller, library):
    """The shipped schedule of the controller's design around ``library``, or None (no file, or
    none for this design, or a file made for another library or design)."""
    design = getattr(controller, "design", None)
    if design is None:
        return None
    path = schedules_path(controller.robot)
    digest = design_digest(design)
    for d in schedule_records(path, library):
        if d.get("design_digest") == digest and d.get("case") == design.case:
            return OutputSchedule.from_dict(d, design, source=str(path))
    return None
