"""The saved ``meshcat.html`` really draws the scene in a browser (headless Chromium, WebGL).

Chromium with ``--disable-gpu`` renders WebGL through SwiftShader. The test screenshots the page
as saved and copies of it in which one model is hidden (a script appended to the page calls
Meshcat's ``viewer.set_property(path, "visible", false)``): the pixels that change when the robot or
the shelf is hidden are the pixels that model drew.
"""

import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

CHROMIUM_CANDIDATES = ("/usr/bin/chromium", "chromium", "chromium-browser", "google-chrome")
WINDOW_SIZE = (1024, 768)
# Pixels whose color changes by more than this (max over channels, 0..255) count as changed.
CHANGED_THRESHOLD = 24
SCREENSHOT_TRIES = 5
SCREENSHOT_TIMEOUT_S = 60


def _find_chromium() -> str | None:
    for candidate in CHROMIUM_CANDIDATES:
        path = shutil.which(candidate)
        if path:
            return path
    return None


def _screenshot(chromium: str, html: Path, png: Path, user_data_dir: Path) -> np.ndarray:
    def command(profile: Path) -> list[str]:
        return [
            chromium,
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-quic",
            "--no-first-run",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            f"--user-data-dir={profile}",
            f"--window-size={WINDOW_SIZE[0]},{WINDOW_SIZE[1]}",
            # Screenshot once the page has loaded (at most 15 s). --virtual-time-budget hung
            # Chromium 156 after the budget in most runs here.
            "--timeout=15000",
            f"--screenshot={png}",
            html.resolve().as_uri(),
        ]
    # A hung run (headless Chromium now and then never exits) is killed, and retried with a fresh
    # profile when it wrote nothing.
    stderr = ""
    for attempt in range(SCREENSHOT_TRIES):
        profile = user_data_dir.with_name(f"{user_data_dir.name}_{attempt}")
        try:
            completed = subprocess.run(
                command(profile), capture_output=True, text=True, timeout=SCREENSHOT_TIMEOUT_S
            )
            stderr = completed.stderr
        except subprocess.TimeoutExpired as error:
            stderr = f"attempt {attempt + 1} timed out after {error.timeout} s"
        if png.is_file():
            break
    assert png.is_file(), f"chromium wrote no screenshot:\n{stderr[-2000:]}"
    return np.asarray(Image.open(png).convert("RGB")).astype(np.int16)


def _with_hidden_path(html: str, meshcat_path: str) -> str:
    segments = [segment for segment in meshcat_path.split("/") if segment]
    script = (
        # The saved page replays its scene in inline scripts as it loads; one more after them
        # runs once the scene is there, before the screenshot at load.
        f"<script>viewer.set_property({segments!r}, 'visible', false);</script>"
    ).replace("'", '"')
    index = html.rfind("</body>")
    assert index > 0, "meshcat.html has no </body>"
    return html[:index] + script + html[index:]


def _changed_fraction(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.mean(np.abs(a - b).max(axis=2) > CHANGED_THRESHOLD))


@pytest.fixture(scope="module")
def chromium() -> str:
    path = _find_chromium()
    if path is None:
        pytest.skip("chromium not found (CI installs it: apt-get install -y chromium)")
    return path


@pytest.mark.slow
def test_meshcat_html_draws_robot_and_shelf(chromium, small_run, tmp_path):
    assert small_run["completed"].returncode == 0, small_run["completed"].stderr[-3000:]
    saved_html = small_run["out"] / "meshcat.html"
    html = saved_html.read_text()

    shot = _screenshot(chromium, saved_html, tmp_path / "scene.png", tmp_path / "profile0")
    assert shot.shape == (WINDOW_SIZE[1], WINDOW_SIZE[0], 3)
    # Not a blank or uniform page: many distinct colors and a wide spread of brightness.
    distinct_colors = len(np.unique(shot.reshape(-1, 3), axis=0))
    assert distinct_colors > 500, distinct_colors
    assert np.percentile(shot.mean(axis=2), 99) - np.percentile(shot.mean(axis=2), 1) > 100

    hidden_shots = {}
    for name in ("humanoid", "shelf"):
        hidden_html = tmp_path / f"without_{name}.html"
        hidden_html.write_text(_with_hidden_path(html, f"/drake/station/{name}"))
        hidden_shots[name] = _screenshot(
            chromium, hidden_html, tmp_path / f"without_{name}.png", tmp_path / f"profile_{name}"
        )
    fractions = {name: _changed_fraction(shot, hidden) for name, hidden in hidden_shots.items()}
    # The robot and the shelf each cover a good part of the default view.
    assert fractions["humanoid"] > 0.01, fractions
    assert fractions["shelf"] > 0.03, fractions
    # Most shelf pixels have the shelf's light neutral gray (RGB ~ 0.84, 0.84, 0.81 lit).
    shelf_mask = np.abs(shot - hidden_shots["shelf"]).max(axis=2) > CHANGED_THRESHOLD
    shelf_pixels = shot[shelf_mask]
    neutral_and_bright = (np.ptp(shelf_pixels, axis=1) < 30) & (shelf_pixels.mean(axis=1) > 120)
    assert np.mean(neutral_and_bright) > 0.5, np.mean(neutral_and_bright)
    # The robot's pixels show its own colors: silver shells and saturated (blue) trim.
    robot_mask = np.abs(shot - hidden_shots["humanoid"]).max(axis=2) > CHANGED_THRESHOLD
    robot_pixels = shot[robot_mask]
    saturation = np.ptp(robot_pixels, axis=1)
    assert np.mean(saturation > 60) > 0.05, np.mean(saturation > 60)
    assert np.mean((saturation < 30) & (robot_pixels.mean(axis=1) > 150)) > 0.2
