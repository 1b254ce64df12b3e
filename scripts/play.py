"""Play with a policy: an interactive viewer of the G1 walking in C MuJoCo, with the command and K at
hand and every landing's impact plotted as it happens.

    python scripts/play.py policies/quiet                      # a page at http://127.0.0.1:8080
    python scripts/play.py policies/quiet --compare policies/baseline
    python scripts/play.py policies/quiet --viewer native      # MuJoCo's desktop viewer, keys

``--viewer web`` serves a page (Viser) with sliders for vx, vy, yaw rate, base height and K (within
policy.json's command ranges, applied at the next control step), a push and a reset button, pause,
single step and speed, and live plots of each foot's impact velocity, the running mean impact
velocity and the impulse sound proxy against the policy at K = 0. ``--viewer native`` opens MuJoCo's
passive viewer with keys for the same (no plots); ``auto`` (the default) picks native where a display
exists, web otherwise. ``--compare`` walks a second policy a metre to the left under the same commands:
qw-warp's, or one of Unitree's unitree_rl_lab (exported/policy.onnx + params/deploy.yaml, such as
policies/reference/unitree-g1-velocity-v0), which gets the velocity command within its own ranges and
no base height or K. The simulation is the sim-to-sim runner's (scripts/play_mujoco.py), in real time or
slower.
"""

from __future__ import annotations

import dataclasses
import pathlib
import webbrowser
from typing import Literal

import tyro

from qw_warp.checks import check_finite
from qw_warp.cli import run
from qw_warp.errors import ConfigError
from qw_warp.policy.folder import check_policy_or_unitree_folder
from qw_warp.policy.unitree import DeployConfig
from qw_warp.viewer.options import SPEEDS, check_port_free, display_available


@dataclasses.dataclass(frozen=True)
class PlayArgs:
    policy: tyro.conf.Positional[pathlib.Path]
    """Policy folder (policy.onnx + policy.json)."""
    viewer: Literal["web", "native", "auto"] = "auto"
    """web: a page served by Viser; native: MuJoCo's passive viewer; auto: native where a display exists."""
    port: int = 8080
    """Port of the web viewer."""
    host: str = "127.0.0.1"
    """Address the web viewer listens on (0.0.0.0: every interface of this machine)."""
    compare: pathlib.Path | None = None
    """A second policy folder (qw-warp's or unitree_rl_lab's), walked a metre to the left under the same
    commands."""
    vx: float | None = None
    """Initial forward velocity command (m/s); default: 0.4, the evaluation's main setting."""
    vy: float | None = None
    """Initial lateral velocity command (m/s)."""
    yaw_rate: float | None = None
    """Initial yaw rate command (rad/s)."""
    height: float | None = None
    """Initial base height command (m); default: the policy's nominal height."""
    k: float | None = None
    """Initial K; default: the top of the policy's K range."""
    speed: float = 1.0
    """Simulated seconds per second: 1, 0.5, 0.25, 0.1 or 0.05."""
    seed: int = 0
    """Seed of the start state's joint noise and the observation noise (as play_mujoco.py's)."""
    stiff: bool = False
    """The stiff-contact reference physics (1 ms step, 3 ms contacts); slower than real time on a laptop."""
    duration_s: float | None = None
    """Stop after this much simulated time (default: run until the window closes or Ctrl-C)."""
    open_browser: bool = True
    """Open the page in a browser where a display exists (web viewer)."""


def validate(args: PlayArgs) -> tuple[list[float | None], str]:
    """Every argument checked before anything loads; returns the initial command (None: the policy's
    default) and the viewer to open."""
    import numpy as np

    from qw_warp.sim.metadata import check_against_model

    meta = check_policy_or_unitree_folder(args.policy, "POLICY", check_against_model)
    if isinstance(meta, DeployConfig):
        raise ConfigError(
            f"POLICY {args.policy} is a unitree_rl_lab policy: the viewer's sliders follow POLICY's "
            "commands, and it has no base-height or K command; give it as --compare beside a qw-warp policy"
        )
    folders = [("POLICY", args.policy, meta)]
    if args.compare is not None:
        compared = check_policy_or_unitree_folder(args.compare, "--compare", check_against_model)
        folders.append(("--compare", args.compare, compared))
    rates = []
    for flag, folder, metadata in folders:
        if isinstance(metadata, DeployConfig):
            rates.append(1.0 / metadata.step_dt)
            continue
        if not isinstance(metadata.get("command_ranges"), dict):
            raise ConfigError(
                f"{flag} {folder}/policy.json has no command_ranges; "
                "refresh it with scripts/upgrade_policy.py"
            )
        rates.append(metadata["control_rate_hz"])
    if len(rates) > 1 and abs(rates[1] - rates[0]) > 1e-9:
        raise ConfigError(
            f"--compare {args.compare} runs at {rates[1]:g} Hz and POLICY at {rates[0]:g} Hz: the viewer "
            "steps both in lockstep"
        )
    ranges = meta["command_ranges"]
    command = [args.vx, args.vy, args.yaw_rate, args.height, args.k]
    for (flag, key), value in zip(
        (
            ("--vx", "vx"),
            ("--vy", "vy"),
            ("--yaw-rate", "yaw_rate"),
            ("--height", "base_height"),
            ("--k", "K"),
        ),
        command,
        strict=True,
    ):
        if value is not None:
            low, high = np.asarray(ranges[key], float)
            try:
                check_finite(value, flag, low, high)
            except ConfigError as err:
                raise ConfigError(f"{err} (POLICY's command range in policy.json)") from None
    check_finite(args.port, "--port", 1, 65535, integer=True)
    if args.speed not in SPEEDS:
        raise ConfigError(f"--speed must be one of {', '.join(f'{s:g}' for s in SPEEDS)}, got {args.speed:g}")
    check_finite(args.seed, "--seed", 0, 2**31 - 1, integer=True)
    if args.duration_s is not None:
        check_finite(args.duration_s, "--duration-s", 0.0, 1e6, low_open=True)
    viewer = args.viewer
    if viewer == "auto":
        viewer = "native" if display_available() else "web"
    elif viewer == "native" and not display_available():
        raise ConfigError("--viewer native needs a display (DISPLAY or WAYLAND_DISPLAY); use --viewer web")
    if viewer == "web":
        check_port_free(args.host, args.port)
    return command, viewer


def main(args: PlayArgs) -> None:
    command, viewer = validate(args)
    # Imported once the input is checked: bad input is refused without the seconds they take to load.
    from qw_warp.viewer.loop import PlayLoop, default_command

    policies = [args.policy] + ([args.compare] if args.compare is not None else [])
    loop = PlayLoop(policies, seed=args.seed, stiff=args.stiff)
    defaults = default_command(loop.robots[0].meta)
    loop.command[:] = [defaults[i] if value is None else value for i, value in enumerate(command)]
    loop.speed = args.speed
    if viewer == "native":
        from qw_warp.viewer.native import run_native

        run_native(loop, args.duration_s)
    else:
        from qw_warp.viewer.web import WebViewer

        web = WebViewer(loop, args.host, args.port)
        print(f"play: open {web.url} in a browser (Ctrl-C stops)", flush=True)
        if args.open_browser and display_available():
            webbrowser.open(web.url)
        web.start(args.duration_s)
        try:
            web.wait()
        finally:
            web.stop()
    loop.raise_failure()  # a loop that ended on an error ends the process with it


if __name__ == "__main__":
    run(main, PlayArgs, description=__doc__)
