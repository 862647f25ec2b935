"""What a sampled controller sees: the sensors of a robot and the state estimate made from them.

A robot of this kind measures (:class:`Sensors`):

* the four actuated joints by **encoders** of ``encoder_bits`` bits per turn: the angle is
  quantized to ``2 pi / 2**bits`` [rad] (16 bits: 9.6e-5 rad);
* the torso's absolute pitch and pitch rate by an **IMU** (an attitude estimate and a gyro),
  each with white noise and a constant bias drawn once per walk, uniform within the given
  bound. The stance shin's absolute angle, the unactuated coordinate, is then
  ``q0 = theta_torso - q1 - q2`` and its rate ``v0 = omega_torso - v1 - v2``;
* touchdown by a **contact signal** at the swing foot: the controller learns of a landing at
  its first tick after it (:mod:`biped_oc.sampled`).

The joint velocities are estimated from the encoder samples (``velocity``):

* ``"difference"``: the backward difference ``d_k = (q_k - q_(k-1)) / dt``;
* ``"filter"``: that difference through a first-order low-pass filter of cutoff ``cutoff``
  [Hz], ``v_k = a v_(k-1) + (1 - a) d_k`` with ``a = exp(-2 pi cutoff dt)``: much less noise
  for a lag of about ``1 / (2 pi cutoff)`` (1.6 ms at 100 Hz, 0.1-0.2 rad/s in a walk);
* ``"observer"`` (default): the same filter predicting with the controller's model,
  ``v_k = a (v_(k-1) + dt a_(k-1)) + (1 - a) d_k``, ``a_(k-1)`` the model's forward dynamics
  under the torque applied over the last tick: the filter's lag is gone where the model is
  right, and its correction bounds the error where it is not.

A touchdown makes the velocities jump in a few milliseconds; a filter would lag the jump by
its time constant, and the controller would start its step (its post-impact correction) on the
pre-impact velocities. At the contact signal the estimator therefore resets its velocities
to the model's impact map of its last pre-impact estimate (``touchdown="impact"``, default;
``"none"``: no reset). The estimate is kept per physical joint: at a touchdown the legs swap
roles and the estimator's state is relabelled with them. It starts on the true state (a
controller that was already running). Every random draw comes from the seeded generator of
the walk, so a walk is reproducible.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from . import _validation as val
from .exceptions import StateError
from .model import NQ

VELOCITY_ESTIMATES = ("difference", "filter", "observer")
TOUCHDOWN_RESETS = ("impact", "none")


@dataclass(frozen=True)
class Sensors:
    """A robot's sensors and its velocity estimate (see the module docstring).

    Attributes:
        encoder_bits: encoder resolution, bits per turn (None: exact joint angles).
        imu_noise, imu_bias: the torso pitch's white noise (standard deviation) and the bound
            of its bias [rad].
        gyro_noise, gyro_bias: the same for the torso's pitch rate [rad/s].
        velocity: how joint velocities are estimated: ``"difference"``, ``"filter"`` or
            ``"observer"``.
        cutoff: the filter's cutoff frequency [Hz].
        touchdown: ``"impact"`` (reset the velocities by the model's impact map at the contact
            signal) or ``"none"``.
        seed: the seed of the walk's noise and biases.
    """

    encoder_bits: int | None = 16
    imu_noise: float = 1e-3
    imu_bias: float = 5e-3
    gyro_noise: float = 5e-3
    gyro_bias: float = 5e-3
    velocity: str = "observer"
    cutoff: float = 100.0
    touchdown: str = "impact"
    seed: int = 0

    def __post_init__(self):
        if self.encoder_bits is not None:
            object.__setattr__(self, "encoder_bits", val.integer(self.encoder_bits, "encoder bits", 4, 32))
        for name in ("imu_noise", "imu_bias", "gyro_noise", "gyro_bias"):
            object.__setattr__(self, name, val.scalar(getattr(self, name), name, -1e-300, 1.0))
        if self.velocity not in VELOCITY_ESTIMATES:
            raise StateError(f"velocity estimate must be one of {VELOCITY_ESTIMATES}, got {self.velocity!r}")
        object.__setattr__(self, "cutoff", val.scalar(self.cutoff, "velocity filter cutoff [Hz]", 0.0))
        if self.touchdown not in TOUCHDOWN_RESETS:
            raise StateError(f"touchdown reset must be one of {TOUCHDOWN_RESETS}, got {self.touchdown!r}")
        object.__setattr__(self, "seed", val.integer(self.seed, "sensor seed", 0))

    @classmethod
    def exact(cls, velocity: str = "observer") -> "Sensors":
        """Exact joint angles and IMU, the velocity still estimated from the samples."""
        return cls(None, 0.0, 0.0, 0.0, 0.0, velocity)

    def with_seed(self, seed: int) -> "Sensors":
        return Sensors(**{**asdict(self), "seed": seed})

    @property
    def resolution(self) -> float:
        """Encoder resolution [rad] (0: exact)."""
        return 0.0 if self.encoder_bits is None else 2.0 * math.pi / 2.0**self.encoder_bits

    def to_dict(self) -> dict:
        return {**asdict(self), "resolution": self.resolution, "label": self.label()}

    @classmethod
    def from_dict(cls, d: dict) -> "Sensors":
        return cls(**{k: d[k] for k in cls.__dataclass_fields__ if k in d})

    def label(self) -> str:
        enc = "exact encoders" if self.encoder_bits is None else f"{self.encoder_bits}-bit encoders"
        vel = {"difference": "velocity by backward difference",
               "filter": f"velocity by a {self.cutoff:g} Hz filtered difference",
               "observer": f"velocity by a {self.cutoff:g} Hz model-predicting filter"}[self.velocity]
        if self.touchdown == "impact":
            vel += ", reset by the impact map at touchdown"
        imu = (f"IMU noise {self.imu_noise:g} rad / {self.gyro_noise:g} rad/s, bias <= {self.imu_bias:g} rad / "
               f"{self.gyro_bias:g} rad/s" if any((self.imu_noise, self.imu_bias, self.gyro_noise, self.gyro_bias))
               else "exact IMU")
        return f"{enc}, {imu}, {vel}, seed {self.seed}"

    def estimator(self, dt: float, q: np.ndarray, v: np.ndarray, model) -> "Estimator":
        """An :class:`Estimator` at tick ``dt`` [s] started on the true state ``(q, v)``, computing
        with ``model`` (the controller's :class:`~biped_oc.model.Biped`)."""
        return Estimator(self, dt, q, v, model)


class Estimator:
    """The state a sampled controller computes with, from the :class:`Sensors`' readings."""

    def __init__(self, sensors: Sensors, dt: float, q: np.ndarray, v: np.ndarray, model):
        self.s, self.dt, self.model = sensors, float(dt), model
        self.last = (np.array(q, dtype=float), np.array(v, dtype=float))
        self.accel = None  # the model's acceleration over the last tick (the observer's prediction)
        self._reset = None  # the velocities of a touchdown's impact map, for the next reading
        self.rng = np.random.default_rng([sensors.seed, 0x5E75])
        b = self.rng.uniform(-1.0, 1.0, 2)
        self.bias = (sensors.imu_bias * b[0], sensors.gyro_bias * b[1])
        self.alpha = 0.0 if sensors.velocity == "difference" else math.exp(-2.0 * math.pi * sensors.cutoff * self.dt)
        # as if it had been running: the last sample one tick back along the current velocity
        # (the joint estimates are lists of floats: four numbers each, cheaper than numpy's calls)
        self.q_joints = self._encoders(q - self.dt * np.asarray(v))
        self.v_joints = np.asarray(v, dtype=float)[1:].tolist()

    def _encoders(self, q: np.ndarray) -> list:
        """The encoders' readings of the joints ``q[1:]`` (a list of four floats) [rad]."""
        res = self.s.resolution
        joints = np.asarray(q, dtype=float)[1:]
        return (joints if res == 0.0 else np.round(joints / res) * res).tolist()

    def applied(self, u: np.ndarray) -> None:
        """The torque ``u`` (4,) applied from this tick to the next (the observer's prediction)."""
        if self.s.velocity == "observer":
            q, v = self.last
            self.accel = self.model.aba(q, v, u)[1:].tolist()

    def touchdown(self) -> None:
        """The contact signal: the legs swap roles and the joint estimates follow their joints
        (``R``'s actuated block: ``q1+ = -q4``, ..., ``q4+ = -q1``); with ``touchdown="impact"`` the
        velocities jump to the model's impact map of the last estimate at the next reading."""
        self.q_joints = [-x for x in reversed(self.q_joints)]
        self.v_joints = [-x for x in reversed(self.v_joints)]
        self.accel = None
        self._reset = self.model.impact(*self.last).v[1:].tolist() if self.s.touchdown == "impact" else None

    def measure(self, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The estimate ``(q_hat, v_hat)`` ``(5,)`` each from the true state at this tick."""
        s, dt = self.s, self.dt
        qj = self._encoders(q)
        if self._reset is not None:  # after a touchdown: the impact map's velocities
            self.v_joints, self._reset = self._reset, None
        else:
            a, b = self.alpha, 1.0 - self.alpha
            acc = self.accel
            pred = self.v_joints if acc is None else [w + dt * x for w, x in zip(self.v_joints, acc)]
            self.v_joints = [a * p + b * ((x - x0) / dt) for p, x, x0 in zip(pred, qj, self.q_joints)]
        self.q_joints = qj
        vj = self.v_joints
        noise = self.rng.standard_normal(2).tolist() if (s.imu_noise or s.gyro_noise) else (0.0, 0.0)
        q0, q1, q2 = q[:3].tolist()
        v0, v1, v2 = v[:3].tolist()
        theta = q0 + q1 + q2 + self.bias[0] + s.imu_noise * noise[0]
        omega = v0 + v1 + v2 + self.bias[1] + s.gyro_noise * noise[1]
        q_hat = np.array([theta - qj[0] - qj[1]] + qj)
        v_hat = np.array([omega - vj[0] - vj[1]] + vj)
        self.last = (q_hat, v_hat)
        return q_hat, v_hat
