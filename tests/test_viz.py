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

    def __init__(self, scenario: str, method: str, port: int):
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
@pytest.mark.parametrize(("scenario", "method"), [("static2", "icf-prm"), ("dynamic2", "cfp")])
def test_viewer_in_headless_chromium(scenario, method, tmp_path):
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support import expected_conditions as ec
    from selenium.webdriver.support.ui import WebDriverWait

    port = _free_port()
    viz = _Viz(scenario, method, port)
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
        img = _screenshot(driver, f"viz_{scenario}_{method}", tmp_path)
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


def test_agent_paths_are_updated_over_the_websocket():
    import viser
    from websockets.sync.client import connect

    from icf_jax.viz.app import Viewer

    viewer = Viewer("dynamic2", "cfp", port=_free_port(), agents=6, playing=False)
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
