"""The web viewer in a real browser: Debian's headless Chromium (through its chromedriver and
selenium) loads the page of a viewer this test starts, moves the K slider, and the screenshot shows
the robot and the plots (skipped, with the reason, where Chromium cannot run).

``PLAY_SCREENSHOT=docs/play.png python -m pytest tests/test_play_browser.py`` also writes the
screenshot there: the README's picture is made this way, and no other screenshot is kept.
"""

from __future__ import annotations

import io
import os
import pathlib
import shutil
import socket
import time
from collections.abc import Callable, Iterator

import numpy as np
import pytest
from script_runs import ROOT

from qw_warp.viewer.loop import PlayLoop
from qw_warp.viewer.web import WebViewer

CHROMIUM = pathlib.Path("/usr/bin/chromium")
CHROMEDRIVER = pathlib.Path("/usr/bin/chromedriver")
WINDOW = (1400, 1300)
"""Browser window (CSS pixels): the 3D view, every command slider and the three plots in sight."""


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def wait_for(condition: Callable[[], object], seconds: float, what: str) -> None:
    deadline = time.monotonic() + seconds
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"{what} within {seconds:g} s")
        time.sleep(0.1)


@pytest.fixture
def browser() -> Iterator[object]:
    """Headless Chromium at ``WINDOW``, software WebGL (SwiftShader) where no GPU is."""
    webdriver = pytest.importorskip("selenium.webdriver", reason="selenium is not installed (extra: browser)")
    from selenium.common.exceptions import WebDriverException
    from selenium.webdriver.chrome.service import Service

    for path, package in ((CHROMIUM, "chromium"), (CHROMEDRIVER, "chromium-driver")):
        if not path.exists():
            pytest.skip(f"{path} is missing (apt-get install {package})")
    options = webdriver.ChromeOptions()
    options.binary_location = str(CHROMIUM)
    for argument in (
        "--headless=new",
        "--no-sandbox",  # root in a container
        "--disable-dev-shm-usage",
        "--enable-unsafe-swiftshader",
        f"--window-size={WINDOW[0]},{WINDOW[1]}",
        "--force-device-scale-factor=1",
    ):
        options.add_argument(argument)
    try:
        driver = webdriver.Chrome(service=Service(str(CHROMEDRIVER)), options=options)
    except WebDriverException as err:
        pytest.skip(f"Chromium does not start here: {err.msg}")
    driver.set_script_timeout(60)
    try:
        yield driver
    finally:
        driver.quit()


def screenshot(driver: object) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(driver.get_screenshot_as_png())).convert("RGB")).astype(int)


def region(image: np.ndarray, rect: dict[str, float]) -> np.ndarray:
    x, y, w, h = (int(round(rect[k])) for k in ("x", "y", "width", "height"))
    return image[y : y + h, x : x + w]


def colored(pixels: np.ndarray) -> int:
    """Pixels that are clearly coloured (not white, grey or black): plot lines and points."""
    return int(((pixels.max(axis=-1) - pixels.min(axis=-1)) > 60).sum())


def test_the_page_moves_k_and_draws_the_robot_and_the_plots(browser: object, tmp_path: pathlib.Path) -> None:
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.by import By
    from selenium.webdriver.common.keys import Keys

    driver = browser
    loop = PlayLoop([ROOT / "policies" / "quiet"], command=[0.4, 0.0, 0.0, 0.73, 1.0])
    for _ in range(int(4.0 / loop.control_dt)):  # a few seconds of walking for the plots
        loop.step()
    # Paused, the simulation leaves the cores to the browser's software rendering; a single step
    # then applies what the page asked for.
    loop.paused = True
    viewer = WebViewer(loop, port=free_port())
    viewer.start()
    try:
        driver.get(viewer.url)
        wait_for(lambda: driver.find_elements(By.CSS_SELECTOR, "[role=slider]"), 60, "no slider on the page")
        wait_for(lambda: len(driver.find_elements(By.CSS_SELECTOR, ".uplot canvas")) >= 3, 60, "no plots")
        for close in driver.find_elements(By.CSS_SELECTOR, ".mantine-Notification-closeButton"):
            close.click()  # "software WebGL rendering detected"
        assert loop.snapshot().seen_commands[0][4] == pytest.approx(1.0)

        label = driver.find_element(By.XPATH, "//*[text()='K (quietness)']")
        k_slider = label.find_element(By.XPATH, "./following::*[@role='slider'][1]")
        assert float(k_slider.get_attribute("aria-valuenow")) == 1.0
        k_slider.click()
        k_slider.send_keys(Keys.HOME)  # to the slider's low end, K = 0
        wait_for(lambda: viewer.sliders["K"].value == 0.0, 60, "the slider did not move")
        assert loop.snapshot().seen_commands[0][4] == 1.0  # not before the next control step
        loop.request_single_step()
        wait_for(lambda: loop.snapshot().seen_commands[0][4] == 0.0, 60, "K = 0 did not reach the policy")
        assert loop.snapshot().command[4] == 0.0 and viewer.sliders["K"].value == 0.0

        wait_for(lambda: viewer.frames_sent >= 2 and viewer.plots_sent > 5, 30, "the viewer drew nothing")
        canvas = driver.find_element(By.CSS_SELECTOR, "canvas:not(.uplot canvas)")
        driver.execute_script("document.activeElement.blur()")  # no slider tooltip in the picture
        ActionChains(driver).move_to_element_with_offset(canvas, -canvas.rect["width"] // 2 + 20, 0).perform()
        time.sleep(3.0)  # a few frames in the browser
        shown = screenshot(driver)
        panel = driver.find_element(
            By.XPATH, "//*[text()='K (quietness)']/ancestor::*[contains(@class, 'Paper')][1]"
        )
        view = region(shown, canvas.rect)[:, : int(panel.rect["x"] - canvas.rect["x"])]
        plots = [region(shown, plot.rect) for plot in driver.find_elements(By.CSS_SELECTOR, ".uplot canvas")]
        if os.environ.get("PLAY_SCREENSHOT"):
            (tmp_path / "play.png").write_bytes(driver.get_screenshot_as_png())
            shutil.copyfile(tmp_path / "play.png", os.environ["PLAY_SCREENSHOT"])

        viewer.show_robots(False)
        time.sleep(3.0)
        hidden = region(screenshot(driver), canvas.rect)[:, : view.shape[1]]
        changed = np.abs(view - hidden).max(axis=-1) > 40
        # The G1 is ~0.2 m wide and 1.3 m tall some 3 m away: thousands of pixels of the view.
        assert changed.sum() > 3000, changed.sum()
        assert view.std() > 10  # not a blank canvas
        for plot in plots:
            assert colored(plot) > 100, colored(plot)  # points and lines drawn in the policy's colours
    finally:
        viewer.stop()
