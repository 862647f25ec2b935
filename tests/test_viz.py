"""Meshcat playback (biped_oc.viz): scene construction, server binding, offline HTML in headless Chromium.

The browser tests export self-contained HTML animations, load them in headless
Chromium (SwiftShader WebGL, network disabled) and read the robot's leg colours
(URDF: stance material red, swing material blue) from PNG screenshots taken at two
virtual times. They are skipped when no Chromium is installed.
"""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest

from biped_oc.model import R

CHROMIUM = next((shutil.which(n) for n in ("chromium", "chromium-browser", "google-chrome") if shutil.which(n)), None)
needs_chromium = pytest.mark.skipif(
    CHROMIUM is None, reason="headless Chromium not installed (apt-get install chromium): browser playback not tested"
)


# --------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def gait(robot):
    from biped_oc.gait import Gait

    return Gait.default(robot)


@pytest.fixture(scope="module")
def result(robot, gait):
    """Two steps of the closed loop from zero error."""
    from biped_oc.controller import Controller
    from biped_oc.outputs import Outputs
    from biped_oc.simulation import simulate

    c = Controller(robot, gait, Outputs(np.eye(5)))
    q0, v0 = gait.evaluate(0.0)[:2]
    res = simulate(c, q0, v0, steps=2)
    assert not res.fell, res.fall_reason
    return res


# --------------------------------------------------------------------------- import hygiene
def test_import_biped_oc_does_not_import_meshcat():
    code = "import biped_oc, biped_oc.cli, sys; assert 'meshcat' not in sys.modules, 'meshcat was imported'"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr


# --------------------------------------------------------------------------- playback data (no server)
def test_gait_playback_frames(gait):
    from biped_oc.viz import gait_playback

    pb = gait_playback(gait, 3, speed=0.5, fps=30)
    dt = 0.5 / 30
    assert pb.t[0] == 0.0 and np.isclose(pb.t[-1], 3 * gait.T)
    assert np.allclose(np.diff(pb.t)[:-1], dt)
    assert set(pb.step) == {0, 1, 2}
    p_sw = gait.robot.points(gait.evaluate(gait.T)[0])["swing_foot"]
    assert np.allclose(pb.stance_foot, pb.step[:, None] * p_sw)
    assert np.allclose(pb.landings, np.arange(1, 4)[:, None] * p_sw)
    assert np.allclose(pb.landing_t, gait.T * np.arange(1, 4))
    assert pb.ground.shape == (1, 2, 2)  # level gait: one ground plane
    assert np.allclose(pb.ground[:, :, 1], 0.0)


def test_result_playback_frames(robot, gait, result):
    from biped_oc.viz import result_playback

    pb = result_playback(result, robot, gait=gait, speed=1.0, fps=60)
    assert np.isclose(pb.t[0], result.t[0]) and np.isclose(pb.t[-1], result.t[-1])
    assert set(pb.step) == {0, 1}
    for k in (0, 1):  # each frame uses the stance foot of its own step
        assert np.allclose(pb.stance_foot[pb.step == k], result.stance_foot[result.step == k][0])
    # landing k is the stance foot of step k + 1
    assert np.allclose(pb.landings[0], result.stance_foot[result.step == 1][0], atol=1e-9)
    assert np.allclose(pb.landing_t, [s.t_impact for s in result.steps])
    # from zero error the simulation follows the gait: the ghost is on the robot
    assert np.max(np.abs(pb.q_ghost - pb.q)) < 1e-3
    with pytest.raises(ValueError, match="speed"):
        result_playback(result, robot, speed=0.0)


def test_ground_segments_follow_per_step_slopes():
    from biped_oc.viz import _ground_segments

    feet = np.array([[0.0, 0.0], [0.35, 0.0], [0.70, 0.35 * np.tan(0.1)]])
    segs = _ground_segments(feet, np.array([0.0, 0.1, 0.1]), end=feet[-1] + 0.35 * np.array([1.0, np.tan(0.1)]), margin=1.0)
    assert segs.shape == (2, 2, 2)  # level part, then the two steps of equal slope merged
    assert np.allclose(segs[0, 1], feet[1]) and np.allclose(segs[1, 0], feet[1])  # they meet at the landing
    d = segs[1, 1] - segs[1, 0]
    assert np.isclose(np.arctan2(d[1], d[0]), 0.1)
    assert np.isclose(segs[0, 0, 0], -1.0)


def test_each_physical_leg_keeps_its_drawing_through_a_landing(robot, gait):
    """Pre-impact pose at step k and the relabelled post-impact pose at step k + 1 are drawn identically."""
    from biped_oc.viz import _RobotDrawing

    drawing = _RobotDrawing(robot)
    q_minus = gait.evaluate(gait.T)[0]
    p_sw = robot.points(q_minus)["swing_foot"]
    foot = np.array([0.7, 0.0])
    for k in (0, 1):
        before, hip_b = drawing.placements(q_minus, foot, k)
        after, hip_a = drawing.placements(R @ q_minus, foot + p_sw, k + 1)
        assert before.keys() == after.keys()
        for n in drawing.nodes:  # a sphere may spin about its centre: compare its centre only
            rows = slice(None) if type(n.geometry).__name__ != "Sphere" else (slice(None), 3)
            assert np.allclose(before[n.path][rows], after[n.path][rows], atol=1e-9), n.path
        assert np.allclose(hip_b, hip_a)
    legs = {p.split("/")[0] for p in before}
    assert legs == {"leg_a", "leg_b", "body"}
    colours = {n.path.split("/")[0]: n.rgba for n in drawing.nodes}
    assert colours["leg_a"][0] > 0.8 and colours["leg_b"][2] > 0.8  # a red, b blue (URDF materials)


# --------------------------------------------------------------------------- server
def _listening(port: int) -> list[str]:
    """Local addresses (hex, as in /proc/net/tcp*) listening on ``port``."""
    out = []
    for name in ("tcp", "tcp6"):
        p = Path("/proc/net") / name
        if not p.exists():
            continue
        for line in p.read_text().splitlines()[1:]:
            local, state = line.split()[1], line.split()[3]
            addr, hexport = local.split(":")
            if state == "0A" and int(hexport, 16) == port:
                out.append(addr)
    return out


def test_live_server_listens_on_loopback_only(robot, gait):
    import urllib.request

    from biped_oc.viz import Player

    if not Path("/proc/net/tcp").exists():
        pytest.skip("needs /proc/net/tcp to read the listening addresses")
    with Player(robot) as p:
        m = re.fullmatch(r"http://127\.0\.0\.1:(\d+)/static/", p.url)
        assert m, p.url
        zmq = re.fullmatch(r"tcp://127\.0\.0\.1:(\d+)", p._server.zmq_url)
        assert zmq, p._server.zmq_url
        for port in (int(m.group(1)), int(zmq.group(1))):
            addrs = _listening(port)
            assert addrs and all(a == "0100007F" for a in addrs), (port, addrs)
        with urllib.request.urlopen(p.url, timeout=10) as r:
            assert r.status == 200 and b"meshcat" in r.read().lower()
        pb = p.play_gait(gait, 1, speed=4.0, realtime=True)  # streaming mode: ~0.15 s
        assert pb.step.max() == 0
        proc = p._server.proc
    assert proc.poll() is not None  # the server stopped with the Player


def test_cli_live_mode_prints_url_and_stops(capsys):
    from biped_oc.cli import main

    assert main(["animate", "--steps", "1", "--duration", "0.2"]) == 0
    out = capsys.readouterr().out
    assert "http://127.0.0.1:" in out


def test_cli_reports_missing_file(capsys, tmp_path):
    from biped_oc.cli import main

    assert main(["animate", str(tmp_path / "missing.npz"), "--html", str(tmp_path / "x.html")]) == 2
    assert "missing.npz" in capsys.readouterr().err


# --------------------------------------------------------------------------- offline HTML in a browser
def _assert_self_contained(html: str) -> None:
    assert "<script" in html and "MeshCat" in html
    assert not re.search(r"<script[^>]*\bsrc\s*=", html, re.I), "an external <script src=...>"
    assert not re.search(r"""(?:src|href)\s*=\s*["']?\s*(?:https?:)?//""", html, re.I), "a network URL in src/href"
    assert not re.search(r"""import\s*\(\s*["']https?://""", html), "a dynamic import from the network"


def _screenshot(html: Path, budget_ms: int, out: Path) -> np.ndarray:
    from PIL import Image

    with tempfile.TemporaryDirectory() as profile:
        cmd = [
            CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader", "--disable-quic",
            "--no-first-run", "--disable-background-networking", "--disable-component-update", "--disable-sync",
            f"--user-data-dir={profile}", "--host-resolver-rules=MAP * ~NOTFOUND, EXCLUDE 127.0.0.1",
            "--window-size=1024,768", f"--virtual-time-budget={budget_ms}", f"--screenshot={out}", html.as_uri(),
        ]
        run = subprocess.run(cmd, capture_output=True, text=True, timeout=90)
    assert out.is_file(), f"chromium made no screenshot (exit {run.returncode}): {run.stderr[-1500:]}"
    return np.asarray(Image.open(out).convert("RGB")).astype(int)


def _masks(img: np.ndarray) -> dict[str, np.ndarray]:
    """Pixels of the leg colours (lit URDF materials), the torso and the foot-strike markers."""
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    return {
        "red": (r > 110) & (r - g > 70) & (r - b > 70),
        "blue": (b > 110) & (b - r > 70) & (b - g > 40),
        "green": (g > 110) & (g - r > 60) & (g - b > 40),
    }


def _check_playback(html: Path, tmp_path: Path, n_landings: int) -> None:
    _assert_self_contained(html.read_text(encoding="utf-8"))
    with ThreadPoolExecutor(2) as pool:  # two browsers at once (more can starve SwiftShader on 2 cores)
        shots = [pool.submit(_screenshot, html, ms, tmp_path / f"{html.stem}_{ms}ms.png") for ms in (500, 3000)]
        early, late = (_masks(s.result()) for s in shots)
    for name, m in (("early", early), ("late", late)):
        assert m["red"].sum() > 400, f"{name}: red leg not drawn ({m['red'].sum()} px)"
        assert m["blue"].sum() > 400, f"{name}: blue leg not drawn ({m['blue'].sum()} px)"
    robot_early, robot_late = early["red"] | early["blue"], late["red"] | late["blue"]
    changed = (robot_early ^ robot_late).sum()
    assert changed > 300, f"the robot did not move between the screenshots ({changed} px changed)"
    assert late["green"].sum() > early["green"].sum(), "no new foot-strike marker appeared"
    assert n_landings >= 1


@needs_chromium
def test_gait_html_plays_offline(tmp_path, capsys):
    """The CLI's --html export of the default gait: 3 steps at quarter speed (7 s of animation)."""
    from biped_oc.cli import main

    html = tmp_path / "gait.html"
    assert main(["animate", "--steps", "3", "--speed", "0.25", "--html", str(html)]) == 0
    assert "wrote" in capsys.readouterr().out
    _check_playback(html, tmp_path, 3)


@needs_chromium
def test_simulation_html_plays_offline(tmp_path, robot, gait, result):
    """A saved 2-step simulation, read back from its NPZ file, with the ghost (4.7 s of animation)."""
    from biped_oc.simulation import load_result
    from biped_oc.viz import export_html

    path = tmp_path / "sim.npz"
    result.save(path)
    html = export_html(load_result(path), tmp_path / "sim.html", robot=robot, gait=gait, ghost=True, speed=0.25)
    _check_playback(html, tmp_path, len(result.steps))
