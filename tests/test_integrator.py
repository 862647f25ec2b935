"""The project's Radau IIA (biped_oc.integrator): what it does when an integration cannot progress."""

from __future__ import annotations

import numpy as np

from biped_oc import integrator
from biped_oc.integrator import Radau5


def _decay(max_step):
    """x' = -x on [0, 1] from 1, steps of at most ``max_step``."""
    return Radau5(lambda t, x: -x, lambda t, x, f: -np.eye(1), 1e-8, 1e-10, max_step).solve(0.0, np.ones(1), 1.0)


def test_a_stalled_integration_fails_with_a_reason(monkeypatch):
    """A right-hand side that chatters holds the step near 1e-10 s without underflowing (a probe of
    a regulator with a late swing-leg retraction did: 2e-10 s steps at t = 0.6417 s of a walking
    step, for minutes). The rule: the last STALL_STEPS steps advancing less than STALL_FRACTION
    of the span is a failure. Here the rule is scaled to a smooth integration with small steps:
    ten steps advance 0.89-1 % of the span, and it fails once that is a stall."""
    ok = _decay(1e-3)
    assert ok.status == 0 and ok.t[-1] == 1.0 and np.isclose(ok.y[0, -1], np.exp(-1.0), rtol=1e-7)
    monkeypatch.setattr(integrator, "STALL_STEPS", 10)
    monkeypatch.setattr(integrator, "STALL_FRACTION", 0.011)
    stalled = _decay(1e-3)
    assert stalled.status == -1
    assert "step size collapsed" in stalled.message and "the last 10 steps advanced" in stalled.message
    assert np.isclose(stalled.t[-1], 0.0089)  # at the first check (the first step is 1e-4)
    monkeypatch.setattr(integrator, "STALL_FRACTION", 0.008)  # 0.89 % (the first ten, from the first step of 1e-4) is progress
    assert _decay(1e-3).status == 0
