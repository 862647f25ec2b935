"""Terrain (biped_oc.terrain): the profile's geometry against brute force, and walks on it
against the library's own ground line where both describe the same ground."""

from __future__ import annotations

import numpy as np
import pytest

from biped_oc import Controller, StateError, simulate
from biped_oc.terrain import Terrain

DEG = np.pi / 180


# --------------------------------------------------------------------------- geometry
def _brute_clearance(T: Terrain, p, n: int = 200001, half: float = 3.0) -> float:
    """Signed distance by dense sampling of the polyline within +-half of p (an independent route)."""
    P = T._P
    pts = []
    for a, b in zip(P[:-1], P[1:]):
        if max(a[0], b[0]) < p[0] - half or min(a[0], b[0]) > p[0] + half:
            continue
        s = np.linspace(0.0, 1.0, 2001)[:, None]
        pts.append(a + s * (b - a))
    pts = np.vstack(pts)
    d = np.min(np.hypot(*(pts - p).T))
    above = p[1] > np.interp(p[0], T.points[:, 0], T.points[:, 1])  # the draws avoid the risers' x
    return d if above else -d


@pytest.mark.parametrize("seed", range(3))
def test_clearance_is_the_signed_distance_to_the_profile(seed):
    T = Terrain.random(seed=seed, height=0.05, slope=10 * DEG, length=6.0)
    rng = np.random.default_rng(seed)
    for _ in range(40):
        p = np.array([rng.uniform(-0.5, 6.5), rng.uniform(-0.3, 0.3)])
        # sampling every 1/2000 of a segment (<= 0.4 mm) bounds the brute force's error
        assert T.clearance(p) == pytest.approx(_brute_clearance(T, p), abs=2e-4)


def test_clearance_on_a_plane_is_the_normal_distance():
    g = 7 * DEG
    T = Terrain.slope(g)
    n = np.array([-np.sin(g), np.cos(g)])
    rng = np.random.default_rng(1)
    for p in rng.uniform(-3, 3, (50, 2)):
        assert T.clearance(p) == pytest.approx(n @ p, abs=1e-12)


def test_clearance_is_continuous_across_a_riser_and_zero_on_its_face():
    T = Terrain.step(x=1.0, height=0.04)
    xs = np.linspace(0.9, 1.1, 2001)
    for z in (0.01, 0.03, 0.05):
        c = np.array([T.clearance((x, z)) for x in xs])
        assert np.max(np.abs(np.diff(c))) <= 1.0001 * (xs[1] - xs[0])  # 1-Lipschitz: a distance
    assert T.clearance((1.0, 0.02)) == 0.0
    assert T.clearance((0.99, 0.02)) == pytest.approx(0.01)  # in front of the riser, in the air
    assert T.clearance((1.01, 0.02)) == pytest.approx(-0.01)  # inside the upper level
    assert T.height(1.0) == 0.04 and T.height(0.999) == 0.0


def test_surface_names_risers_and_prefers_the_walkable_side_of_a_corner():
    T = Terrain.step(x=1.0, height=-0.04)
    assert T.surface((1.0, -0.02)) == (pytest.approx(-np.pi / 2), True, 1.0)
    slope, riser, _ = T.surface((1.0, 0.0))  # the upper corner: the top, not the riser
    assert not riser and slope == 0.0
    R = Terrain([(-1, 0), (1, 0), (2, np.tan(5 * DEG))])
    assert R.slope_under((1.5, R.height(1.5))) == pytest.approx(5 * DEG)
    assert R.slope_under((0.5, 0.0)) == 0.0


def test_random_terrain_is_seeded_and_bounded():
    a, b, c = Terrain.random(seed=4), Terrain.random(seed=4), Terrain.random(seed=5)
    assert a == b and a.digest() == b.digest() and a != c
    P = a.points
    dx, dz = np.diff(P[:, 0]), np.diff(P[:, 1])
    risers = dx == 0
    assert risers.sum() > 50
    assert np.all(np.abs(dz[risers]) <= 0.015)
    assert np.all(np.abs(np.arctan(dz[~risers] / dx[~risers])) <= 3 * DEG + 1e-12)
    assert np.all(P[P[:, 0] < 0.3, 1] == 0.0) and a.height(0.299) == 0.0  # level where the walk starts
    assert P[-1, 0] >= 60.3


def test_records_and_strings_round_trip():
    for T in (Terrain.flat(), Terrain.slope(3 * DEG), Terrain.step(x=2.0, height=-0.04), Terrain.random(seed=2)):
        assert Terrain.from_dict(T.to_dict()) == T
    assert Terrain.of("step:2:-4") == Terrain.step(x=2.0, height=-0.04)
    assert Terrain.of("random:3:1.5:3") == Terrain.random(seed=3, height=0.015, slope=3 * DEG)
    assert Terrain.of("slope:5") == Terrain.slope(5 * DEG)
    segs = Terrain.step(x=2.0, height=0.05).segments(0.0, 3.0)
    assert segs.shape[1:] == (2, 2) and segs[0, 0].tolist() == [0.0, 0.0] and segs[-1, 1].tolist() == [3.0, 0.05]
    assert any(a[0] == b[0] == 2.0 for a, b in segs)  # the riser is drawn


@pytest.mark.parametrize("points, words", [
    ([(0, 0)], "(n >= 2, 2)"),
    ([(0, 0), (1, np.nan)], "non-finite"),
    ([(0, 0), (-1, 0)], "nondecreasing"),
    ([(0, 0), (1, 0), (1, 0), (2, 0)], "same point"),
    ([(0, 0), (0, 1), (1, 1)], "first and last"),
    ([(0, 0), (1, 0), (1, 1), (1, 2), (2, 2)], "consecutive vertical"),
])
def test_bad_profiles_are_refused(points, words):
    with pytest.raises(StateError, match="terrain|Terrain|first|consecutive") as e:
        Terrain(points)
    assert words in str(e.value)


@pytest.mark.parametrize("spec", ["hill", "step:2", "step:a:b", "random:1.5", "slope:60", 3])
def test_bad_terrain_specs_are_refused(spec):
    with pytest.raises(StateError):
        Terrain.of(spec)


# --------------------------------------------------------------------------- walking on it
@pytest.fixture(scope="module")
def io1(robot, gait):
    return Controller.from_design(robot, gait, 1, "paper")  # the IO law: results exact to the tolerances


@pytest.fixture(scope="module", params=["continuous", "sampled"])
def walker(request, robot, gait):
    """(controller, simulate options, tolerances of landing times [s] and impulses [N s]): the
    shipped Case 2 in the physical world, in both loops. The continuous loop's QP switches at
    event-located instants, which limits agreement to ~1e-6 at the last steps of a fall; the
    sampled loop (RK4 between ticks) is deterministic to rounding."""
    tol = (1e-6, 1e-4) if request.param == "continuous" else (1e-9, 1e-8)
    return Controller.from_design(robot, gait, 2), {"world": "physical", "loop": request.param}, tol


def test_a_flat_terrain_walks_as_the_flat_ground(walker, gait):
    ctrl, kw, _ = walker
    q0, v0, _ = gait.evaluate(0.0)
    a = simulate(ctrl, q0, v0, steps=4, **kw)
    b = simulate(ctrl, q0, v0, steps=4, terrain=Terrain.flat(), **kw)
    assert not a.fell and not b.fell
    assert np.max(np.abs(a.post_impact_states() - b.post_impact_states())) < 1e-9
    assert b.settings["terrain"]["spec"]["kind"] == "flat"


def test_the_io_law_on_a_flat_terrain_is_exact(io1, gait):
    from biped_oc.studies import E_Q, E_V

    q0, v0, _ = gait.evaluate(0.0)
    a = simulate(io1, q0 + E_Q, v0 + E_V, steps=5)
    b = simulate(io1, q0 + E_Q, v0 + E_V, steps=5, terrain="flat")
    assert not b.fell and np.max(np.abs(a.post_impact_states() - b.post_impact_states())) < 1e-10


def test_a_plane_terrain_walks_as_the_slope(walker, gait):
    """Terrain.slope(g) is the line through every stance foot that simulate(slope=g) uses: the
    same landings, impulses and falls (the shipped Case 2 falls on 2 deg without its library)."""
    ctrl, kw, (tol_t, tol_i) = walker
    q0, v0, _ = gait.evaluate(0.0)
    g = 2 * DEG
    a = simulate(ctrl, q0, v0, steps=5, slope=g, **kw)
    b = simulate(ctrl, q0, v0, steps=5, terrain=Terrain.slope(g), **kw)
    assert (a.fell, a.fall_reason, len(a.steps)) == (b.fell, b.fall_reason, len(b.steps))
    assert len(a.steps) >= 3
    for s, r in zip(a.steps, b.steps):
        assert r.slope == pytest.approx(g, abs=1e-12)
        assert np.allclose(s.impulse, r.impulse, atol=tol_i) and np.allclose(s.stance_foot, r.stance_foot, atol=1e-6)
        assert r.t_impact == pytest.approx(s.t_impact, abs=tol_t)


def test_a_step_down_is_landed_on_the_lower_level(walker, gait):
    ctrl, kw, _ = walker
    q0, v0, _ = gait.evaluate(0.0)
    T = Terrain.step(x=0.5, height=-0.01)  # the first landing (at 0.35 m) is above, the second below
    r = simulate(ctrl, q0, v0, steps=4, terrain=T, **kw)
    assert not r.fell, r.fall_reason
    last = r.steps[-1]
    feet = np.array([s.stance_foot for s in r.steps] + [last.stance_foot + ctrl.robot.points(last.q_minus)["swing_foot"]])
    assert feet[1, 1] == pytest.approx(0.0, abs=1e-9)
    assert np.allclose(feet[2:, 1], -0.01, atol=1e-9)  # the landing is found on the terrain itself
    assert r.steps[1].duration > r.steps[0].duration  # it falls 1 cm further than the gait expects
    assert np.allclose(r.stance_foot[r.step == 2][:, 1], -0.01, atol=1e-9)


def test_a_foot_that_meets_a_riser_trips(walker, gait):
    ctrl, kw, _ = walker
    q0, v0, _ = gait.evaluate(0.0)
    r = simulate(ctrl, q0, v0, steps=3, terrain=Terrain.step(x=0.3, height=0.06), **kw)
    assert r.fell and "tripped" in r.fall_reason and "x = 0.300" in r.fall_reason and len(r.steps) == 0


def test_a_landing_on_another_slope_splits_its_impulse_in_that_ground(io1, gait, robot):
    q0, v0, _ = gait.evaluate(0.0)
    g = -1 * DEG
    T = Terrain([(-1.0, 0.0), (0.2, 0.0), (1.2, np.tan(g))])
    r = simulate(io1, q0, v0, steps=2, world="ideal", terrain=T)
    s = r.steps[0]
    assert s.slope == 0.0 and r.steps[1].slope == pytest.approx(g)
    expected = robot.with_environment(slope=g).impact(s.q_minus, s.v_minus).impulse
    assert np.allclose(s.impulse, expected, atol=1e-12)
    assert not np.allclose(s.impulse, robot.impact(s.q_minus, s.v_minus).impulse, atol=1e-2)


def test_terrain_inputs_are_checked(io1, gait):
    q0, v0, _ = gait.evaluate(0.0)
    with pytest.raises(StateError, match="either as a slope or as a terrain"):
        simulate(io1, q0, v0, steps=1, slope=0.01, terrain="flat")
    with pytest.raises(StateError, match="not on the terrain"):
        simulate(io1, q0, v0, steps=1, terrain=Terrain.flat(0.1))
    with pytest.raises(StateError, match="under the ground"):
        simulate(io1, q0, v0, steps=1, terrain=Terrain.step(x=-0.2, height=-0.1), stance_foot=(0.0, -0.1))
    with pytest.raises(StateError, match="stands on a riser"):
        simulate(io1, q0, v0, steps=1, terrain=Terrain.step(x=0.0, height=-0.1), stance_foot=(0.0, -0.05))
    with pytest.raises(StateError, match="beyond the terrain's reach"):
        Terrain.flat().clearance((2e3, 0.1))
    from biped_oc.studies import WalkOptions

    with pytest.raises(StateError, match="ground plane"):
        WalkOptions(world="physical", loop="sampled", engine="mujoco", terrain="flat")
    pytest.importorskip("mujoco")
    with pytest.raises(StateError, match="MuJoCo"):
        simulate(io1, q0, v0, steps=1, terrain="flat", engine="mujoco")


def test_the_viewer_draws_the_walks_terrain(io1, gait, tmp_path):
    from biped_oc.simulation import load_result
    from biped_oc.viz import result_playback

    q0, v0, _ = gait.evaluate(0.0)
    r = simulate(io1, q0, v0, steps=3, terrain=Terrain.step(x=0.5, height=-0.01))
    r.save(tmp_path / "w.npz")
    pb = result_playback(load_result(tmp_path / "w.npz"), io1.robot, margin=1.0)
    risers = [seg for seg in pb.ground if seg[0][0] == seg[1][0]]
    assert len(risers) == 1 and risers[0][0][0] == 0.5 and risers[0][1][1] == -0.01
    assert pb.ground[0][0][0] == pytest.approx(-1.0) and pb.ground[-1][1][0] == pytest.approx(pb.landings[-1, 0] + 1.0)


# --------------------------------------------------------------------------- the studies
def test_step_limit_stops_each_position_at_its_first_fall(robot, gait):
    from biped_oc.studies import SerialExecutor, step_limit, step_positions

    c = Controller.from_design(robot, gait, 2)
    xs = step_positions(gait, 2)
    assert np.allclose(xs, [3.25 * 0.35, 3.75 * 0.35])
    lim = step_limit(c, [-0.01, -0.2], SerialExecutor(), positions=xs, steps=6)
    assert lim.direction == "down" and lim.limit == -0.01
    assert [w[0] for w in lim.walks] == [-0.01, -0.2, -0.01, -0.2]  # each position: walked, then fell
    assert [w[2].walked for w in lim.walks] == [True, False, True, False]
    rec = lim.to_dict()
    assert rec["per_position"] == {f"{x:.4f}": -0.01 for x in xs} and rec["walks"][1]["fall_reason"]
    with pytest.raises(StateError, match="all positive"):
        step_limit(c, [0.01, -0.01], SerialExecutor())


def test_rough_ground_counts_the_seeds_that_walk(robot, gait):
    from biped_oc.studies import SerialExecutor, rough_ground

    c = Controller.from_design(robot, gait, 2)
    calm = rough_ground(c, [0, 1], SerialExecutor(), steps=3, height=0.0, slope=0.0)  # flat "rough" ground
    assert calm.share == 1.0 and all(w.walked and w.steps == 3 for w in calm.walks)
    rough = rough_ground(c, [0], SerialExecutor(), steps=30, height=0.03, slope=6 * DEG)
    assert rough.share == 0.0 and rough.walks[0].fall_reason and rough.walks[0].fall_x > 0.3
    assert rough.to_dict()["walks"][0]["terrain"].startswith("random #0")


def test_the_terrain_app_measures_tabulates_and_resumes(tmp_path, capsys):
    import json

    from test_controller import load_app

    app = load_app("terrain")
    out = tmp_path / "t.json"
    argv = ["--design", "default", "--case", "2", "--library", "off", "--up", "0.5", "--down", "-1", "--positions", "1",
            "--step-steps", "5", "--seeds", "2", "--rough-steps", "3", "--ramp-steps", "2", "--json", str(out)]
    fig = tmp_path / "walks.png"
    assert app.main(argv + ["--set", "correction=0.5", "--figure", str(fig)]) == 0
    assert fig.stat().st_size > 20_000
    got = json.loads(out.read_text())
    (key, m), = got["results"].items()
    assert key == "default correction=0.5|2|off" and got["versions"] and len(m["ramps"]) == 2
    assert len(m["rough"]["walks"]) == 2 and m["step_up"]["walks"] and m["step_down"]["walks"]
    text = capsys.readouterr().out
    assert "| `default correction=0.5` | 2 | off |" in text and "targets met" in text
    assert app.main(argv + ["--set", "correction=0.5", "--resume"]) == 0  # nothing measured again
    assert json.loads(out.read_text())["results"] == got["results"]
    sampled = tmp_path / "s.json"
    assert app.main(argv[:-1] + [str(sampled), "--rate", "500"]) == 0
    rec = json.loads(sampled.read_text())
    assert "sampled loop at 500 Hz" in rec["options"] and rec["study"]["rate"] == 500
    with pytest.raises(SystemExit):
        app.main(["--set", "Kp"])


def test_a_foot_that_clips_a_bump_inside_one_integrator_step_is_found(robot, gait, monkeypatch):
    """A 2 cm wide bump whose top is 3 mm above the swing foot's path: the foot is inside it for
    less than one Radau step (both ends of the step above ground). Looking at interior points of
    each step (TERRAIN_EVENT_SAMPLES) finds it; the step ends alone do not."""
    import biped_oc.simulation as sim

    c = Controller.from_design(robot, gait, 2)
    q0, v0, _ = gait.evaluate(0.0)
    rho = np.linspace(0.0, gait.T, 4001)
    foot = np.array([robot.points(q)["swing_foot"] for q in gait.evaluate(rho)[0]])
    i = np.argmin(np.abs(foot[:, 0] - 0.2))
    top = foot[i, 1] + 0.003
    bump = Terrain([(-1.0, 0.0), (0.19, 0.0), (0.2, top), (0.21, 0.0), (2.0, 0.0)])
    kw = dict(steps=1, world="physical", terrain=bump, rtol=1e-7, atol=1e-8)
    assert sim.TERRAIN_EVENT_SAMPLES > 0
    hit = simulate(c, q0, v0, **kw)
    assert hit.fell and "steeper than 45 deg" in hit.fall_reason and hit.fall_time < gait.T
    monkeypatch.setattr(sim, "TERRAIN_EVENT_SAMPLES", 0)
    missed = simulate(c, q0, v0, **kw)
    assert not missed.fell  # the step ends alone would have walked through it


def test_a_riser_behind_the_stance_foot_is_a_trip_not_a_scuff(walker, gait, robot):
    from biped_oc.terrain import SCUFF, scuff_reason

    ctrl, kw, _ = walker
    q0, v0, _ = gait.evaluate(0.0)
    block = Terrain([(-1.0, 0.0), (-0.15, 0.0), (-0.15, 0.2), (-0.05, 0.2), (-0.05, 0.0), (2.0, 0.0)])
    r = simulate(ctrl, q0, v0, steps=2, terrain=block, **kw)
    assert r.fell and r.fall_reason.startswith("tripped") and "x = -0.150 m behind the stance foot" in r.fall_reason
    assert scuff_reason(robot.event_coordinates, q0) == SCUFF  # on a ground line, a scuff stays a scuff
