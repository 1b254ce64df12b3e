"""Benchmark: how fast the interactive viewer (scripts/play.py) simulates and draws on this machine.

For the policy alone and, with ``--compare``, beside a second one, it measures:
  * unpaced: the viewer's simulation loop stepping as fast as it can (C MuJoCo physics, the foot
    meter, ONNX inference of every walk, the K = 0 reference twin, the plots' running figures): the
    time of one control step and the real-time factor it allows;
  * the web viewer at real time: the loop paced at 1x while the Viser server draws it (robot poses at
    up to 30 frames per second, plots and status 10 times a second) to a page that headless Chromium
    renders (``--browser``): the real-time factor reached, the frames and plot updates the server
    sent per second, and the frames per second the page drew (requestAnimationFrame).

    python scripts/bench_play.py --compare policies/baseline --out docs/benchmarks/bench_play_cpu.json
"""

from __future__ import annotations

import dataclasses
import os
import pathlib
import socket
import time
from typing import Any

from bench_env import Column, table_header, table_row, write_results

from qw_warp.checks import check_finite, check_output_file
from qw_warp.cli import run
from qw_warp.errors import ConfigError
from qw_warp.policy.folder import check_policy_folder
from qw_warp.provenance import ROOT


@dataclasses.dataclass(frozen=True)
class BenchArgs:
    policy: str = str(ROOT / "policies" / "quiet")
    """Policy folder to play (default: this checkout's shipped quiet policy)."""
    compare: str | None = None
    """Also measure it beside this policy (as ``play.py --compare``)."""
    seconds: float = 10.0
    """Simulated seconds per measurement."""
    warmup_s: float = 1.0
    """Simulated seconds stepped before each measurement."""
    browser: bool = True
    """Connect headless Chromium (/usr/bin/chromium and /usr/bin/chromedriver) to the web viewer."""
    window: tuple[int, int] = (1280, 900)
    """The browser window's width and height (pixels)."""
    stiff: bool = False
    """The stiff-contact reference physics (1 ms step)."""
    seed: int = 0
    """Seed of the start state and observation noise."""
    out: str | None = None
    """Write the results as JSON to this file."""
    commit: str | None = None
    """Commit of the measured tree, for the JSON; default: ``git rev-parse HEAD`` here."""


COLUMNS: tuple[Column, ...] = (
    ("policies", "policies", 1, "s"),
    ("step ms", "step_ms", 1, ".2f"),
    ("max RTF", "max_real_time_factor", 1, ".2f"),
    ("web RTF", "web_real_time_factor", 1, ".2f"),
    ("frames/s sent", "frames_per_s", 1, ".1f"),
    ("plots/s sent", "plots_per_s", 1, ".1f"),
    ("browser fps", "browser_fps", 1, ".1f"),
    ("load", "load_average_1min", 1, ".1f"),
)


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def chromium(window: tuple[int, int]) -> Any:
    """Headless Chromium with software WebGL, through Debian's chromedriver."""
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    options = webdriver.ChromeOptions()
    options.binary_location = "/usr/bin/chromium"
    for argument in (
        "--headless=new",
        "--no-sandbox",
        "--disable-dev-shm-usage",
        "--enable-unsafe-swiftshader",
        f"--window-size={window[0]},{window[1]}",
    ):
        options.add_argument(argument)
    return webdriver.Chrome(service=Service("/usr/bin/chromedriver"), options=options)


ANIMATION_FRAMES = """
const [seconds, done] = arguments;
let frames = 0;
const start = performance.now();
function count() {
  frames++;
  if (performance.now() - start < 1000 * seconds) requestAnimationFrame(count);
  else done(frames / ((performance.now() - start) / 1000));
}
requestAnimationFrame(count);
"""
"""Frames the page draws per second over ``seconds`` (an asynchronous selenium script)."""


def measure(args: BenchArgs, policies: list[pathlib.Path]) -> dict[str, Any]:
    from qw_warp.viewer.loop import PlayLoop
    from qw_warp.viewer.web import WebViewer

    command = [0.4, 0.0, 0.0, 0.73, 1.0]
    loop = PlayLoop(policies, command=command, seed=args.seed, stiff=args.stiff)
    steps = max(1, int(round(args.seconds / loop.control_dt)))
    for _ in range(int(round(args.warmup_s / loop.control_dt))):
        loop.step()
    started = time.perf_counter()
    for _ in range(steps):
        loop.step()
    step_s = (time.perf_counter() - started) / steps
    row: dict[str, Any] = {
        "policies": " + ".join(p.name for p in policies),
        "load_average_1min": os.getloadavg()[0],  # other work on the machine's cores, as it started
        "command": command,
        "step_ms": 1e3 * step_s,
        "max_real_time_factor": loop.control_dt / step_s,
    }
    viewer = WebViewer(loop, port=free_port())
    driver = None
    try:
        if args.browser:
            driver = chromium(args.window)
            driver.set_script_timeout(args.seconds + 120)
            driver.get(viewer.url)
        loop.reset()
        start_steps = loop.session_steps
        viewer.start(duration_s=loop.session_steps * loop.control_dt + args.seconds)
        started = time.perf_counter()
        browser_fps = (
            driver.execute_async_script(ANIMATION_FRAMES, 0.8 * args.seconds) if driver else float("nan")
        )
        viewer.wait()
        wall = time.perf_counter() - started
    finally:
        if driver is not None:
            driver.quit()
        viewer.stop()
    row.update(
        web_real_time_factor=(loop.session_steps - start_steps) * loop.control_dt / wall,
        frames_per_s=viewer.frames_sent / wall,
        plots_per_s=viewer.plots_sent / wall,
        browser_fps=browser_fps,
        browser_window=list(args.window) if args.browser else None,
    )
    return row


def main(args: BenchArgs) -> list[dict[str, Any]]:
    from qw_warp.sim.metadata import check_against_model

    check_policy_folder(pathlib.Path(args.policy), "--policy", check_against_model)
    if args.compare is not None:
        check_policy_folder(pathlib.Path(args.compare), "--compare", check_against_model)
    check_finite(args.seconds, "--seconds", 0.0, 3600.0, low_open=True)
    check_finite(args.warmup_s, "--warmup-s", 0.0, 3600.0)
    check_finite(args.seed, "--seed", 0, 2**31 - 1, integer=True)
    if min(args.window) < 320 or max(args.window) > 4096:
        raise ConfigError(f"--window {args.window[0]} {args.window[1]}: each side must be 320-4096 pixels")
    if args.browser:
        for path in ("/usr/bin/chromium", "/usr/bin/chromedriver"):
            if not pathlib.Path(path).exists():
                raise ConfigError(f"--browser needs {path} (apt-get install chromium chromium-driver)")
    if args.out:
        check_output_file(pathlib.Path(args.out), "--out")
    policy = pathlib.Path(args.policy)
    configurations = [[policy]] + ([[policy, pathlib.Path(args.compare)]] if args.compare is not None else [])
    physics = "stiff-contact" if args.stiff else "training"
    browser = f"{args.window[0]} x {args.window[1]}" if args.browser else "none"
    print(f"{args.seconds:g} simulated s per measurement, {physics} physics, browser {browser}")
    print(table_header(COLUMNS), flush=True)
    rows = []
    for policies in configurations:
        rows.append(measure(args, policies))
        print(table_row(COLUMNS, rows[-1]), flush=True)
        if args.out:
            write_results(args.out, args, rows)
    print(
        "RTF: simulated seconds per wall-clock second (max: the loop unpaced; web: paced at 1x while the "
        "viewer draws to the browser). frames/s sent: robot poses the server sent (at most 30); browser "
        "fps: frames the page rendered (software WebGL where no GPU is); load: the machine's 1-minute load "
        "average as the row started"
    )
    return rows


if __name__ == "__main__":
    run(main, BenchArgs, description=__doc__)
