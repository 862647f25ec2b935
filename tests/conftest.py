"""Shared fixtures: the paper's robot and seeded random states.

Every random draw goes through ``rng`` (``numpy.random.default_rng(seed)``). A test
that wants several states parametrizes ``seed`` directly, which overrides the
``seed`` fixture below::

    @pytest.mark.parametrize("seed", range(4))
    def test_something(robot, draw_state):
        q, v = draw_state()
"""

from __future__ import annotations

import numpy as np
import pytest

from biped_oc import Biped

#: Ranges of the random states: absolute link angles stay within +-MAX_LINK_ANGLE of
#: the vertical so the stance leg and the torso point up and the hip is above the foot.
ANGLE = 0.5
"""Half-width of the uniform draw of each coordinate q[i] [rad]."""
MAX_LINK_ANGLE = 1.0
"""Bound on the absolute angle of the stance shin and thigh and the torso [rad]."""
RATE = 1.5
"""Half-width of the uniform draw of each velocity v[i] [rad/s]."""


def random_state(rng: np.random.Generator, angle: float = ANGLE, rate: float = RATE) -> tuple[np.ndarray, np.ndarray]:
    """A plausible random single-support state ``(q, v)``, each ``(5,)`` [rad], [rad/s].

    Each ``q[i]`` is uniform in ``(-angle, angle)``; draws are repeated until the
    absolute angles of the stance shin (``q0``), stance thigh (``q0 + q1``) and torso
    (``q0 + q1 + q2``) are within ``MAX_LINK_ANGLE`` of the vertical, so the stance leg
    is up. ``v[i]`` is uniform in ``(-rate, rate)``.
    """
    while True:
        q = rng.uniform(-angle, angle, 5)
        if np.all(np.abs(np.cumsum(q)[:3]) < MAX_LINK_ANGLE):
            break
    v = rng.uniform(-rate, rate, 5)
    return q, v


def contact_state(a: float, torso: float = 0.1, slope: float = 0.0) -> np.ndarray:
    """A double-support pose ``q`` (5,) [rad]: both legs straight, both feet on the ground.

    The legs are symmetric about the ground normal through the hip: the stance leg leans
    forward by ``a`` from the normal and the swing leg reaches forward by ``a``, so the
    swing foot is ``4 l sin(a)`` ahead along a ground of slope ``slope`` [rad]. ``torso``
    is the torso's absolute angle [rad].
    """
    stance, swing = a - slope, -a - slope  # absolute angles of the two legs
    return np.array([stance, 0.0, torso - stance, swing - torso, 0.0])


@pytest.fixture(scope="session")
def robot() -> Biped:
    """The paper's robot on level ground, no push (shared: a Biped is immutable)."""
    return Biped.default()


@pytest.fixture(scope="session")
def gait(robot):
    """The shipped default gait (``Gait.default()``) on the shared robot (immutable; ~1.3 s to build)."""
    from biped_oc.gait import Gait

    return Gait.default(robot)


@pytest.fixture(scope="session")
def ctx(robot, gait):
    """The context of the shipped robot, gait and designs."""
    from biped_oc.context import Context

    return Context.load(robot, gait)


@pytest.fixture
def seed() -> int:
    """Default seed; parametrize ``seed`` in a test to draw several states."""
    return 12345


@pytest.fixture
def rng(seed) -> np.random.Generator:
    """Seeded generator (``numpy.random.default_rng(seed)``)."""
    return np.random.default_rng(seed)


@pytest.fixture
def draw_state(rng):
    """Callable ``draw_state(angle=0.5, rate=1.5) -> (q, v)`` drawing from ``rng``."""

    def draw(angle: float = ANGLE, rate: float = RATE):
        return random_state(rng, angle, rate)

    return draw


