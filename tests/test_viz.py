"""The viser viewer: a real server, a real headless Chromium, and the websocket protocol.

Screenshots go to a temporary folder; with ICF_SAVE_SCREENSHOTS=1 they are written to docs/img
(that is how the pictures in docs/viz.md are made).
"""

from __future__ import annotations

import os
import queue
import shutil
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import needs_shared

DOCS_IMG = Path(__file__).resolve().parents[1] / "docs" / "img"
CLOUD_COLOR = np.array([30, 144, 255])

needs_chromium = pytest.mark.skipif(
    shutil.which("chromium") is None or shutil.which("chromedriver") is None,
    reason="Debian's chromium and chromium-driver are needed (installed by .ci/run)",
)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class _Viz:
    """`icf viz` in a subprocess; its stdout lines arrive in a queue."""

    def __init__(self, scenario: str, method: str, port: int, *extra: str):
        self.proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "icf_jax.cli",
                "viz",
                scenario,
                "--method",
                method,
                "--port",
                str(port),
                *extra,
            ],
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        self.lines: queue.Queue[str] = queue.Queue()
        self.seen: list[str] = []
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.put(line.rstrip())

    def wait_for(self, text: str, timeout: float = 300) -> str:
        """The first line (printed so far or later) containing ``text``."""
        for line in self.seen:
            if text in line:
                return line
        end = time.time() + timeout
        while time.time() < end:
            try:
                line = self.lines.get(timeout=1)
            except queue.Empty:
                if self.proc.poll() is not None:
                    break
                continue
            self.seen.append(line)
            if text in line:
                return line
        raise AssertionError(f"{text!r} not printed; output so far: {self.seen[-20:]}")

    def stop(self) -> None:
        self.proc.terminate()
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()


def _browser():
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    opts = webdriver.ChromeOptions()
    for arg in (
        "--headless=new",
        "--no-sandbox",
        "--disable-dev-shm-usage",
        "--use-gl=swiftshader",
        "--enable-unsafe-swiftshader",
        "--window-size=1280,800",
    ):
        opts.add_argument(arg)
    opts.binary_location = shutil.which("chromium") or "chromium"
    return webdriver.Chrome(service=Service(shutil.which("chromedriver")), options=opts)


def _screenshot(driver, name: str, tmp_path: Path) -> np.ndarray:
    import matplotlib.image as mpimg

    path = tmp_path / f"{name}.png"
    driver.save_screenshot(str(path))
    if os.environ.get("ICF_SAVE_SCREENSHOTS") == "1":
        shutil.copy(path, DOCS_IMG / f"{name}.png")
    return (mpimg.imread(path)[..., :3] * 255).astype(np.int32)


@needs_chromium
@pytest.mark.parametrize(
    # static2 with plain CF (the page, the URDF meshes and the GUI; an ICF planner's first
    # cycle cost this test 2.5 of its 2.6 minutes), dynamic2 with CFP's agents
    ("scenario", "method", "urdf"),
    [("static2-compact", "cf", True), ("dynamic2-compact", "cfp", False)],
)
@pytest.mark.slow
def test_viewer_in_headless_chromium(scenario, method, urdf, tmp_path):
    from conftest import SHARED
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support import expected_conditions as ec
    from selenium.webdriver.support.ui import WebDriverWait

    port = _free_port()
    meshes = SHARED / "data" / "panda_mbm" / "panda.urdf"
    if urdf and not meshes.exists():
        pytest.skip(f"the URDF's visual meshes need the project's shared data ({meshes})")
    extra = ("--urdf", str(meshes)) if urdf else ()
    viz = _Viz(scenario, method, port, *extra)
    driver = None
    try:
        viz.wait_for(f"icf viz: http://127.0.0.1:{port}")
        viz.wait_for("viz: frame with robot, cloud and")  # the scene is complete server-side
        driver = _browser()
        driver.get(f"http://127.0.0.1:{port}")
        WebDriverWait(driver, 60).until(ec.presence_of_element_located((By.TAG_NAME, "canvas")))
        WebDriverWait(driver, 60).until(
            ec.presence_of_element_located((By.XPATH, "//button[.//text()='Pause']"))
        )
        time.sleep(4)  # let three.js draw a few frames
        img = _screenshot(driver, f"viz_{scenario}_{method}{'_urdf' if urdf else ''}", tmp_path)
        assert img.std() > 10, "the page is blank"
        near_cloud = np.all(np.abs(img - CLOUD_COLOR) < 40, axis=-1)
        assert near_cloud.sum() > 200, "the point cloud's colour is not on screen"
        # a GUI control driven through the browser reaches the server
        driver.find_element(By.XPATH, "//button[.//text()='Pause']").click()
        viz.wait_for("gui: pause", timeout=30)
        driver.find_element(By.XPATH, "//button[.//text()='Play']").click()
        viz.wait_for("gui: play", timeout=30)
    finally:
        if driver is not None:
            driver.quit()
        viz.stop()


def _decode(raw: bytes) -> tuple[list[dict], list[int]]:
    """One viser websocket frame: zstd msgpack messages, then the binary buffers' lengths."""
    import msgspec
    import zstandard

    n_inner = int.from_bytes(raw[:8], "little")
    n_comp = int.from_bytes(raw[8:16], "little")
    inner = zstandard.ZstdDecompressor().decompress(raw[16 : 16 + n_comp], n_inner)
    payload = msgspec.msgpack.decode(inner)
    return payload["messages"], list(payload["binaryBufferLengths"])


@pytest.mark.slow
def test_agent_paths_are_updated_over_the_websocket():
    import viser
    from websockets.sync.client import connect

    from icf_jax.viz.app import Viewer

    viewer = Viewer("dynamic2-compact", "cfp", port=_free_port(), agents=6, playing=False)
    counts = []
    try:
        horizon = viewer.run.planner.config.horizon  # type: ignore[attr-defined]
        url = f"ws://127.0.0.1:{viewer.port}"
        with connect(url, subprotocols=[f"viser-v{viser.__version__}"], max_size=None) as ws:
            viewer.playing = True
            end = time.time() + 20
            while time.time() < end and len(counts) < 8:
                try:
                    raw = ws.recv(timeout=2)
                except TimeoutError:
                    continue
                assert isinstance(raw, bytes)
                messages, lengths = _decode(raw)
                for m in messages:
                    points = m.get("updates", {}).get("points")  # in-place updates only
                    if m.get("name") == "/agents/paths" and isinstance(points, dict):
                        counts.append(lengths[points["__binary_index"]] // (2 * 3 * 4))
        viewer.playing = False
        drawn = set(viewer.agent_counts)
    finally:
        viewer.stop()
    assert len(counts) >= 3, "agent paths were not updated while the planner ran"
    for segments in counts:  # one node for all agents: horizon segments per active agent
        assert segments % horizon == 0 and segments // horizon in drawn | {0}
        assert segments // horizon <= 6


def test_scene_helpers_draw_exact_segments():
    from icf_jax.viz.scene import arrow_segments, polyline_segments

    paths = np.arange(2 * 4 * 3, dtype=float).reshape(2, 4, 3)
    seg = polyline_segments(paths)
    assert seg.shape == (6, 2, 3)
    np.testing.assert_array_equal(seg[4], paths[1, 1:3])
    o = np.array([[0.1, 0.2, 0.3], [0.0, 0.0, 0.5]])
    v = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])
    arrows = arrow_segments(o, v, 0.1)  # shafts, then two head strokes per arrow
    assert arrows.shape == (6, 2, 3)
    np.testing.assert_allclose(arrows[:2, 0], o, atol=1e-7)
    np.testing.assert_allclose(arrows[:2, 1], o + 0.1 * v, atol=1e-7)
    for k in (2, 3, 4, 5):  # head strokes start at the tip and point back along -v
        i = k % 2
        np.testing.assert_allclose(arrows[k, 0], o[i] + 0.1 * v[i], atol=1e-7)
        assert np.dot(arrows[k, 1] - arrows[k, 0], v[i]) < 0


@needs_shared
def test_urdf_meshes_follow_the_model_frames():
    import mujoco
    import viser
    from conftest import SHARED

    from icf_jax.robot.source import panda_mjmodel
    from icf_jax.viz.scene import SceneLayers, load_urdf_meshes
    from icf_jax.world.scenarios import load_scenario
    from icf_jax.world.scene import build_world

    urdf = load_urdf_meshes(SHARED / "data" / "panda_mbm" / "panda.urdf")
    assert len(urdf.scene.geometry) >= 8  # visual meshes loaded (package:// resolved)
    sc = load_scenario("static1-compact")
    server = viser.ViserServer(port=_free_port(), verbose=False)
    try:
        layers = SceneLayers(server, sc, build_world(sc), urdf)
        mj = panda_mjmodel()
        data = mujoco.MjData(mj)
        rng = np.random.default_rng(0)
        for _ in range(3):
            q = rng.uniform(mj.jnt_range[:7, 0], mj.jnt_range[:7, 1])
            layers.show_robot(q)
            data.qpos[:7] = q
            mujoco.mj_kinematics(mj, data)
            for i in range(1, 8):
                pose = urdf.get_transform(f"panda_link{i}")
                body = data.body(f"link{i}")
                np.testing.assert_allclose(pose[:3, 3], body.xpos, atol=1e-6)
                np.testing.assert_allclose(pose[:3, :3], body.xmat.reshape(3, 3), atol=1e-6)
    finally:
        server.stop()
    with pytest.raises(FileNotFoundError, match="nope.urdf"):
        load_urdf_meshes("nope.urdf")


@pytest.mark.slow
def test_replay_shows_the_recorded_state(tmp_path):
    from icf_jax.global_planning.validity import SphereValidity
    from icf_jax.planners.registry import make_planner
    from icf_jax.sim.simulate import simulate
    from icf_jax.viz.replay import RunReplay, load_run
    from icf_jax.world.scenarios import load_scenario
    from icf_jax.world.scene import build_world

    sc = load_scenario("dynamic1-compact")
    world = build_world(sc)
    result = simulate(sc, planner=make_planner("apf", world, sc), world=world)
    result.save(tmp_path / "run")
    run = load_run(tmp_path / "run")
    np.testing.assert_array_equal(run["q"], result.q)
    replay = RunReplay(run, port=_free_port())
    try:
        checker = SphereValidity(sc.robot, sc.obstacles)
        for t in (0.0, 1.234, float(result.t[-1])):
            replay.show(t)
            i = replay.shown
            assert result.t[i] <= t + 1e-9 and (i + 1 == len(result.t) or result.t[i + 1] > t)
            drawn = np.asarray(replay.layers.robot.batched_positions)
            centres = checker.sphere_centres(result.q[i])
            # every drawn sphere sits on a MuJoCo sphere centre
            d = np.linalg.norm(drawn[:, None] - centres[None], axis=-1).min(axis=1)
            assert d.max() < 1e-5
            moving = [k for k, ob in enumerate(sc.obstacles) if ob.motion.kind != "static"]
            k = moving[0]
            np.testing.assert_allclose(
                replay.layers.obstacles[k].position,
                sc.obstacles[k].position_at(result.t[i]),
                atol=1e-5,
            )
        replay.show(0.0)
        replay.playing = True  # what the Play button does: time advances, the scene follows
        time.sleep(1.5)
        assert replay.shown > 0 and float(replay.g_time.value) > 0.5
        path = replay.record(tmp_path / "replay.viser", rate=5.0)
        assert path.stat().st_size > 10_000
    finally:
        replay.stop()
    with pytest.raises(FileNotFoundError, match="not an `icf run --out` folder"):
        load_run(tmp_path)


def test_show_agents_draws_the_batch_and_its_field_vectors():
    from icf_jax.viz.replay import show_agents

    rng = np.random.default_rng(0)
    paths = np.cumsum(rng.normal(scale=0.01, size=(5, 11, 3)), axis=1) + [0.4, 0.0, 0.4]
    cost = np.array([3.0, 1.0, np.inf, 2.0, 5.0])
    field = np.zeros((8, 2, 3))  # end effector + 7 control points, 2 obstacles
    field[0, 0] = (0.0, 0.0, 1.0)
    field[3, 1] = (0.0, 1.0, 0.0)
    server = show_agents("static1-compact", paths, cost, field=field, port=_free_port())
    try:
        get = server.scene.get_handle_by_name
        agents = np.asarray(get("/agents/paths").points)
        best = np.asarray(get("/agents/best").points)
        assert agents.shape == (5 * 10, 2, 3)
        np.testing.assert_allclose(best[:, 0], paths[1, :-1], atol=1e-6)  # the cheapest: 1
        arrows = np.asarray(get("/fields").points)
        assert arrows.shape == (2 * 3, 2, 3)  # two non-zero vectors, shaft + two head strokes
        np.testing.assert_allclose(arrows[0, 1] - arrows[0, 0], [0, 0, 0.08], atol=1e-6)
    finally:
        server.stop()
    with pytest.raises(ValueError, match=r"ee_paths must be \(agents, T >= 2, 3\)"):
        show_agents("static1-compact", paths[:, :1])


@needs_chromium
@pytest.mark.slow
def test_motionbenchmaker_scene_file_in_view(tmp_path):
    """`icf viz` on a MotionBenchMaker scene file: the default camera shows the robot — hiding
    the robot layer through the browser changes thousands of pixels — and the scene's cloud."""
    from conftest import DATA
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support import expected_conditions as ec
    from selenium.webdriver.support.ui import WebDriverWait

    scene = DATA / "mbm" / "problems" / "bookshelf_small_panda" / "scene0001.yaml"
    port = _free_port()
    viz = _Viz(str(scene), "cf", port)
    driver = None
    try:
        viz.wait_for(f"icf viz: http://127.0.0.1:{port}")
        viz.wait_for("viz: frame with robot, cloud and")
        driver = _browser()
        driver.get(f"http://127.0.0.1:{port}")
        WebDriverWait(driver, 60).until(ec.presence_of_element_located((By.TAG_NAME, "canvas")))
        box = WebDriverWait(driver, 60).until(
            ec.presence_of_element_located((By.XPATH, "//label[normalize-space()='robot']"))
        )
        driver.find_element(By.XPATH, "//button[.//text()='Pause']").click()  # a still scene
        viz.wait_for("gui: pause", timeout=30)
        time.sleep(4)
        with_robot = _screenshot(driver, "viz_mbm_bookshelf", tmp_path)
        assert with_robot.std() > 10, "the page is blank"
        near_cloud = np.all(np.abs(with_robot - CLOUD_COLOR) < 40, axis=-1)
        assert near_cloud.sum() > 200, "the shelf's point cloud is not on screen"
        box.click()
        viz.wait_for("layer robot False", timeout=30)
        time.sleep(3)
        without = _screenshot(driver, "viz_mbm_bookshelf_no_robot", tmp_path)
        changed = np.any(np.abs(with_robot - without) > 30, axis=-1).sum()
        assert changed > 3000, f"hiding the robot changed only {changed} pixels: not in view"
    finally:
        if driver is not None:
            driver.quit()
        viz.stop()


@pytest.mark.slow
def test_viewer_draws_what_the_cameras_see():
    """`icf viz --sensor camera`: one frustum per camera at its pose, and the cloud drawn is
    the camera frame's (points on the visible part of static1's ball), not the scene's surface."""
    from icf_jax.viz.app import Viewer

    v = Viewer("static1-compact", "cf", port=0, playing=True, cameras=("front", "left"))
    try:
        deadline = time.monotonic() + 60
        while v.frames < 5 and time.monotonic() < deadline:
            time.sleep(0.2)
        assert v.frames >= 5
        assert [tuple(f.position) for f in v.layers.frusta] == [(1.7, 0.0, 0.9), (0.6, 1.4, 1.0)]
        from icf_jax.world.scenarios import load_scenario

        ball = load_scenario("static1-compact").obstacles[0]
        pts = np.asarray(v.layers.cloud.points)
        d = np.linalg.norm(pts - np.asarray(ball.pos), axis=1) - ball.size[0]
        assert np.max(np.abs(d)) < 0.01  # all on the ball (2 mm range noise)
        valid = np.asarray(v.run.world.cloud.valid)
        assert 0 < valid.sum() < 0.5 * len(valid)  # a partial view
    finally:
        v.stop()


@pytest.mark.slow
def test_stalled_clients_do_not_starve_a_fresh_one():
    """30 clients that complete the websocket handshake and never read: a fresh client still
    receives at least a quarter of what it receives with none (the issue reported an 18x drop;
    each client has its own sending task in viser, so a stalled one blocks only itself)."""
    import importlib.util

    import viser

    from icf_jax.viz.app import Viewer

    path = Path(__file__).resolve().parents[1] / "scripts" / "viewer_slow_clients.py"
    spec = importlib.util.spec_from_file_location("viewer_slow_clients", path)
    assert spec is not None and spec.loader is not None
    tool = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tool)
    viewer = Viewer("dynamic2-compact", "cf", port=_free_port(), repeat=True)
    protocol = f"viser-v{viser.__version__}"
    url = f"ws://127.0.0.1:{viewer.port}"
    stalled = []
    try:
        time.sleep(3.0)  # the first frames
        alone = tool._fresh_bytes(url, protocol, 4.0)
        stalled = [tool._stalled_client(viewer.port, protocol) for _ in range(30)]
        time.sleep(3.0)
        beside = tool._fresh_bytes(url, protocol, 4.0)
    finally:
        for s in stalled:
            s.close()
        viewer.stop()
    assert alone > 100_000, alone
    assert beside > alone / 4, (alone, beside)
