"""The project's Radau IIA (biped_oc.integrator): what it does when an integration cannot progress."""

from __future__ import annotations

import numpy as np

from biped_oc import integrator
from biped_oc.integrator import Radau5


def _decay(max_step=np.inf):
    """x' = -x on [0, 1] from 1, steps of at most ``max_step``."""
    return Radau5(lambda t, x: -x, lambda t, x, f: -np.eye(1), 1e-8, 1e-10, max_step).solve(0.0, np.ones(1), 1.0)


def test_a_stalled_integration_fails_with_a_reason(monkeypatch):
    """A right-hand side that chatters holds the step near 1e-10 s without underflowing (a probe of
    a regulator with a late swing-leg retraction did: 2e-10 s steps at t = 0.6417 s of a walking
    step, for minutes). The rule: the last STALL_STEPS steps advancing less than STALL_FRACTION
    of the span is a failure. Here it is scaled up to a smooth integration: ten steps of it
    advance less than half the span."""
    ok = _decay()
    assert ok.status == 0 and ok.t[-1] == 1.0 and np.isclose(ok.y[0, -1], np.exp(-1.0), rtol=1e-7)
    ten = ok.t[10] - ok.t[0]
    assert ten < 0.5
    monkeypatch.setattr(integrator, "STALL_STEPS", 10)
    monkeypatch.setattr(integrator, "STALL_FRACTION", 0.5)
    stalled = _decay()
    assert stalled.status == -1
    assert "step size collapsed" in stalled.message and "the last 10 steps advanced" in stalled.message
    assert stalled.t[-1] == ok.t[10]  # at the first check: the same steps before it
    monkeypatch.setattr(integrator, "STALL_FRACTION", 0.9 * ten)  # below the first ten steps: progress again
    assert _decay().status == 0


def test_steps_held_short_by_max_step_are_not_a_stall(monkeypatch):
    """A caller's small max_step makes short steps on purpose: ten steps of 1e-3 advance 1 % of
    the span, below a stall fraction of 50 %, and the integration still runs to its end."""
    monkeypatch.setattr(integrator, "STALL_STEPS", 10)
    monkeypatch.setattr(integrator, "STALL_FRACTION", 0.5)
    short = _decay(1e-3)
    assert short.status == 0 and short.t[-1] == 1.0 and np.max(np.diff(short.t)) <= 1e-3 + 1e-15
