"""The walking studies and their workers (Fig. 2 walk, s*, basin maps, ramps), run serially.

Walks are 1-3 steps at the studies' tolerances (rtol 1e-6), ~0.3-0.5 s per step.
"""

from __future__ import annotations

import pickle

import numpy as np
import pytest

from biped_oc import StateError
from biped_oc.simulation import load_result
from biped_oc.studies import (E_Q, E_V, Basin, RampJob, RecordedWalkJob, SerialExecutor, WalkJob, WalkOptions,
                              WalkOutcome, basin_map, converged, ramp, recorded_walk, s_star, walk)


@pytest.fixture(scope="module")
def c2(ctx):
    return ctx.controller(2, "paper")  # the paper's controller (ideal world; lambda_s 0.032): the studies' machinery


def test_jobs_pickle_with_their_context(c2):
    job = WalkJob(c2, 0.1 * E_Q, 0.1 * E_V, 2)
    back = pickle.loads(pickle.dumps(job))
    assert back.controller.gait.digest() == c2.gait.digest() and back.controller.design == c2.design


def test_walk_from_the_orbit_converges(c2):
    out = walk(WalkJob(c2, np.zeros(5), np.zeros(5), 2))
    assert isinstance(out, WalkOutcome)
    assert out.ok and out.reason == "" and out.steps == 2 and out.final_distance < 1e-6


def test_walk_that_does_not_converge_in_time_is_not_a_success(c2):
    out = walk(WalkJob(c2, 0.5 * E_Q, 0.5 * E_V, 1, tol=1e-9))
    assert not out.ok and out.reason == "did not converge" and out.steps == 1  # one step: only tol counts


def test_a_walk_converges_by_its_distance_or_by_its_decay(c2):
    """Converged: the last post-impact distance below tol, or below `fraction` of the first."""
    assert converged(np.array([0.5, 1e-4])) and not converged(np.array([0.5, 0.2]))
    assert converged(np.array([0.5, 0.02])) and not converged(np.array([0.5, 0.02]), fraction=0.01)
    assert not converged(np.array([0.02])) and not converged(np.zeros(0))  # one step: only the tolerance
    far = walk(WalkJob(c2, 0.5 * E_Q, 0.5 * E_V, 4, tol=1e-12))  # decays ~lambda_s = 0.03 per step
    assert far.ok and far.final_distance > 1e-12
    assert not walk(WalkJob(c2, 0.5 * E_Q, 0.5 * E_V, 4, tol=1e-12, fraction=1e-6)).ok


def test_walk_from_under_the_ground_is_a_failure_with_its_reason(c2):
    dq = np.array([-1.5, 0.0, 0.0, 0.0, 0.0])  # the stance shin tipped back: the knee under the ground
    out = walk(WalkJob(c2, dq, np.zeros(5), 2))
    assert not out.ok and "under the ground" in out.reason and out.steps == 0


def test_s_star_brackets_the_boundary(c2):
    """With 2-step walks that must converge to 0.05, a small s walks and a large one does not."""
    b = s_star(c2, SerialExecutor(), s_max=2.0, tol=0.6, steps=2, options=WalkOptions(), workers=2)
    assert isinstance(b, Basin) and not b.capped
    lo, hi = b.bracket
    assert b.s_star == lo and hi - lo <= 0.6
    for t in b.trials:  # monotone along the evaluated points: every success below every failure
        assert t.ok == (t.scale <= lo)
    d = b.to_dict()
    assert d["s_star"] == lo and len(d["trials"]) == len(b.trials)


def test_s_star_capped_when_s_max_walks(c2):
    b = s_star(c2, SerialExecutor(), s_max=0.01, tol=0.005, steps=3)
    assert b.capped and b.s_star == 0.01 and b.bracket == (0.01, None) and len(b.trials) == 1


def test_basin_map_shape(c2):
    m = basin_map(c2, [0.0, 3.0], [0.0], 1, SerialExecutor())
    assert np.array(m["ok"]).shape == (1, 2) and len(m["reasons"]) == 2
    assert m["ok"][0][0] == 1 and m["ok"][0][1] == 0


def test_ramp_worker(c2):
    out = ramp(RampJob(c2, "force", 0.5, 2))
    assert out.steps == 2 and not out.fell and out.values == [0.5, 1.0] and len(out.speeds) == 2
    assert out.to_dict()["kind"] == "force"
    with pytest.raises(StateError, match="ramp kind must be 'force' or 'slope'"):
        ramp(RampJob(c2, "wind", 0.5, 2))


def test_recorded_walk_saves_the_trajectory(c2, tmp_path):
    r = recorded_walk(RecordedWalkJob(c2, 0.1, 1, str(tmp_path / "w.npz")))
    assert r["steps"] == 1 and not r["fell"] and r["lambda_s"] == pytest.approx(0.0323, abs=0.001)
    res = load_result(tmp_path / "w.npz")
    assert len(res.steps) == 1 and res.settings["robot"]["name"] == "paper"


def test_bounded_map_keeps_order_and_its_limit():
    """bounded_map returns map's results in order and never has more than `limit` jobs
    submitted and not done; it raises the first error in order."""
    import threading
    import time
    from concurrent.futures import ThreadPoolExecutor

    from biped_oc.studies import bounded_map

    class Counting(ThreadPoolExecutor):
        def __init__(self):
            super().__init__(4)
            self.out, self.most, self.lock = 0, 0, threading.Lock()

        def submit(self, fn, *a):
            with self.lock:
                self.out += 1
                self.most = max(self.most, self.out)
            f = super().submit(fn, *a)
            f.add_done_callback(lambda _: self._done())
            return f

        def _done(self):
            with self.lock:
                self.out -= 1

    def slow_square(x):
        time.sleep(0.002 * (x % 3))
        return x * x

    for limit in (1, 2, 3):
        with Counting() as ex:
            assert bounded_map(ex, slow_square, range(20), limit) == [x * x for x in range(20)]
            assert 1 <= ex.most <= limit
    with Counting() as ex:  # the counter sees what map does: every job submitted at once
        assert list(ex.map(slow_square, range(20))) == [x * x for x in range(20)]
        assert ex.most > 3
    with ThreadPoolExecutor(2) as ex:
        with pytest.raises(ZeroDivisionError):
            bounded_map(ex, lambda x: 1 / (x - 3), range(6), 2)
