"""Evaluation as the paper's Section 3 does it, with independent episodes and every impact counted.

A *setting* is one command (vx, vy, yaw rate, base height, K) on flat ground, optionally with a
lateral push. ``record`` walks a policy in many settings at once, ``episodes`` independent worlds per
setting: every world starts from the standing pose with its own joint noise, sees observation noise
as in training, and draws its own random numbers (domain randomisation off unless asked for). The
policy acts with its mean action. Statistics use the steady part after ``warmup_s`` of each world's
first episode; a world that falls is counted as a fall and measured up to it.

Foot quantities come from the env's per-substep kernels (200 Hz), the one definition of each
(``qw_warp.kernels.foot_contact``), always measured at the four sole corners whatever the variant's
reward used:

* impact events: every contact onset of a foot, split into touchdowns after a swing and re-contacts
  within stance, with their rate (per second), impact velocity (the fastest-descending corner's
  downward speed as contact begins, m/s), peak force (N) and impulse (N s) over a 20 ms window. The
  headline is the pool of both kinds, the events a microphone would hear;
* Table 2: the temporal mean of the per-step largest downward corner velocity ``v_max`` (m/s);
* Table 3: impact contact forces, the per-step peak normal force above 330 N (the paper's threshold);
* Tables 4 and 5: peak ankle-pitch velocity and torque, peak |torque| per leg joint;
* tracking: actual vx, vy and yaw rate against the command; base-height error; falls;
* the cost of quietness: mechanical work of the leg motors per metre walked.

Every figure is given as the mean over episodes with a 95 % confidence interval across episodes
(``qw_warp.evaluation.stats.mean_ci``); event figures are first averaged within an episode.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import jax
import numpy as np

from configs.env import EnvConfig, RandomizationConfig, TerminationConfig
from qw_warp.evaluation.stats import mean_ci
from qw_warp.kernels.foot_contact import EVENT_KINDS
from qw_warp.policy.jax_policy import ShippedPolicy
from qw_warp.sim.env import INFO_FIELDS, QuietWalkEnv
from qw_warp.sim.metrics import FEET, IMPACT_FORCE_N

PUSH_FORCE_N = 100.0
"""The evaluation's push: 100 N at the pelvis for 0.5 s (50 N s, about 1.5 m/s on the 33 kg robot)."""
PUSH_DURATION_S = 0.5


@dataclasses.dataclass(frozen=True)
class Setting:
    """One evaluation condition: a constant command and an optional lateral push."""

    vx: float = 0.4
    """Commanded forward velocity (m/s, base frame)."""
    vy: float = 0.0
    """Commanded lateral velocity (m/s, base frame, positive to the robot's left)."""
    yaw_rate: float = 0.0
    """Commanded yaw rate (rad/s)."""
    height: float | None = None
    """Commanded base height (m); ``None``: the policy's nominal height."""
    k: float | None = 1.0
    """Quietness command K; ``None`` for a policy that takes none (``unitree_rl_lab``'s)."""
    push_y: float = 0.0
    """Lateral push (N, world frame, positive towards the robot's left as it starts), 0: none; held for
    ``PUSH_DURATION_S`` from ``push_start_s``."""
    push_start_s: float = 4.0
    """When the push starts (s after the episode's start)."""

    def command(self, nominal_height: float) -> list[float]:
        height = nominal_height if self.height is None else self.height
        return [self.vx, self.vy, self.yaw_rate, height, math.nan if self.k is None else self.k]


def evaluation_config(
    base: EnvConfig, seconds: float, randomize: bool = False, noise: bool = True
) -> EnvConfig:
    """``base`` for evaluation: flat ground, commands held for the whole run (``QuietWalkEnv.reset``
    sets them per world), the env's own pushes off (settings push on their own), the training's initial
    joint noise and observation noise on (off without ``noise``: every world then walks one trajectory,
    the paired reference of the sim-to-sim check), friction and added mass randomised only with
    ``randomize``, and ``v_max`` measured at the corners (the ablation's reward used the foot centre of
    mass)."""
    return dataclasses.replace(
        base,
        observations=dataclasses.replace(base.observations, noise=noise and base.observations.noise),
        commands=dataclasses.replace(base.commands, resample_interval_s=1e6, standing_probability=0.0),
        noise_penalty=dataclasses.replace(base.noise_penalty, velocity_source="corners"),
        randomization=RandomizationConfig(
            friction=randomize and base.randomization.friction,
            friction_range=base.randomization.friction_range,
            added_mass=randomize and base.randomization.added_mass,
            added_mass_range=base.randomization.added_mass_range,
            push=False,
            init_joint_noise=base.randomization.init_joint_noise if noise else 0.0,
        ),
        termination=TerminationConfig(
            episode_length_s=seconds + 1.0,
            min_base_height=base.termination.min_base_height,
            max_tilt=base.termination.max_tilt,
        ),
    )


@dataclasses.dataclass
class Recording:
    """Per control step ``[T, B, ...]`` host arrays of one evaluation batch.

    World ``w`` walked ``settings[w // episodes]``. ``info`` has the env's ``INFO_FIELDS`` columns;
    the rest is read from the privileged observation (base frame, SI units).
    """

    info: np.ndarray
    base_lin_vel: np.ndarray
    yaw_rate: np.ndarray
    base_height: np.ndarray
    foot_force: np.ndarray
    foot_contact: np.ndarray
    corner_vel: np.ndarray
    done: np.ndarray
    commands: np.ndarray
    """``[B, 5]`` the command each world walked with."""
    control_dt: float
    settings: tuple[Setting, ...]
    episodes: int

    def column(self, name: str) -> np.ndarray:
        return self.info[..., INFO_FIELDS.index(name)]

    def worlds(self, setting_index: int) -> np.ndarray:
        return np.arange(setting_index * self.episodes, (setting_index + 1) * self.episodes)


def nominal_height(config: EnvConfig) -> float:
    return config.commands.nominal_base_height


def record(
    policy: ShippedPolicy,
    settings: list[Setting],
    episodes: int,
    seconds: float,
    device: str = "cpu",
    seed: int = 0,
    randomize: bool = False,
    noise: bool = True,
) -> Recording:
    """Walk ``policy`` (mean actions) for ``seconds`` in ``episodes`` worlds per setting, one batch
    (``noise``: see ``evaluation_config``).

    The rollout is a Python loop over jitted control steps (as training's), so that pushes can be
    applied between steps. Raises ``SimulationError`` if any world overflowed MuJoCo Warp's buffers or
    diverged.
    """
    base = policy.env_config
    config = evaluation_config(base, seconds, randomize, noise)
    height = nominal_height(base)
    commands = np.repeat(np.array([s.command(height) for s in settings], np.float32), episodes, axis=0)
    env = QuietWalkEnv(config, num_envs=len(commands), device=device, seed=seed)
    first = env.reset(commands=commands)
    steps = int(round(seconds / env.control_dt))
    part = env.privileged_slices
    ang_scale = config.observations.ang_vel_scale

    @jax.jit
    def step(history: jax.Array) -> tuple[jax.Array, tuple[jax.Array, ...]]:
        out = env.step(policy.actions(history))
        p = out.privileged
        return out.history, (
            out.info,
            p[:, part["base_lin_vel"]],
            p[:, part["policy_obs_clean"]][:, 2] / ang_scale,
            p[:, part["base_height"]][:, 0],
            p[:, part["foot_force"]],
            p[:, part["foot_contact"]],
            p[:, part["corner_vel"]].reshape(-1, 2, 4, 3),
            out.done,
        )

    push_y = np.repeat([s.push_y for s in settings], episodes)
    push_start = np.repeat([int(round(s.push_start_s / env.control_dt)) for s in settings], episodes)
    push_steps = int(round(PUSH_DURATION_S / env.control_dt))
    pushing = np.zeros(len(commands), bool)
    history, rows = first.history, []
    for t in range(steps):
        now = (push_y != 0.0) & (t >= push_start) & (t < push_start + push_steps)
        if np.any(now != pushing):
            force = np.zeros((len(commands), 3), np.float32)
            force[now, 1] = push_y[now]
            env.set_base_force(force)
            pushing = now
        history, outputs = step(history)
        rows.append([np.asarray(x) for x in outputs])
    info, lin_vel, yaw, base_height, force, contact, corners, done = (
        np.stack(x) for x in zip(*rows, strict=True)
    )
    env.check_diverged(info)  # first: a diverged world overflows its buffers too
    env.check_overflow(info)
    return Recording(
        info,
        lin_vel,
        yaw,
        base_height,
        force,
        contact,
        corners,
        done,
        commands,
        env.control_dt,
        tuple(settings),
        episodes,
    )


def first_episode(done: np.ndarray) -> np.ndarray:
    """``[T, B]`` mask of each world's first episode, its last step (the one that ended it) included."""
    ended_before = np.cumsum(done, axis=0) - done
    return ended_before == 0


def event_sums(recording: Recording, steady: np.ndarray) -> dict[str, np.ndarray]:
    """Per world ``[B]``: every impact-event column (``<kind>_<stat>_<foot>``) summed over ``steady``."""
    return {
        name: np.where(steady, recording.column(name), 0.0).sum(axis=0)
        for name in INFO_FIELDS
        if name.split("_")[0] in EVENT_KINDS
    }


def _kind_figures(
    sums: dict[str, np.ndarray], kinds: tuple[str, ...], feet: tuple[str, ...], seconds: np.ndarray
) -> dict[str, Any]:
    """Per-episode figures of the events of ``kinds`` on ``feet``, with their CIs across episodes."""

    def total(stat: str) -> np.ndarray:
        return sum(sums[f"{kind}_{stat}_{foot}"] for kind in kinds for foot in feet)

    count, closed = total("count"), total("closed")
    with np.errstate(invalid="ignore", divide="ignore"):
        return {
            "events": int(count.sum()),
            "rate_per_s": mean_ci(count / seconds / len(feet)),
            "velocity": mean_ci(total("velocity") / count),
            "velocity_pooled": float(total("velocity").sum() / count.sum()) if count.sum() else math.nan,
            "peak_force": mean_ci(total("peak_force") / closed),
            "impulse": mean_ci(total("impulse") / closed),
            "velocity_sq_per_s": total("velocity_sq") / seconds,
            "impulse_sq_per_s": total("impulse_sq") / seconds,
        }


def impact_figures(sums: dict[str, np.ndarray], seconds: np.ndarray) -> dict[str, Any]:
    """Touchdowns, re-contacts and their pool, per foot and for both feet (``"both"``).

    ``velocity_sq_per_s`` and ``impulse_sq_per_s`` (per episode, not reduced) are the sound proxies'
    energy rates: ``sum v^2`` and ``sum J^2`` over the events per second."""
    out: dict[str, Any] = {}
    for where, feet in (*((side, (side,)) for side in FEET), ("both", FEET)):
        out[where] = {
            "impacts": _kind_figures(sums, EVENT_KINDS, feet, seconds),
            **{kind: _kind_figures(sums, (kind,), feet, seconds) for kind in EVENT_KINDS},
        }
    return out


def summarize(
    recording: Recording, setting_index: int, warmup_s: float, leg_joints: tuple[str, ...], h_max: float
) -> dict[str, Any]:
    """Every figure of one setting (its ``episodes`` worlds), over the steady part after ``warmup_s``."""
    r = recording
    worlds = r.worlds(setting_index)
    setting = r.settings[setting_index]
    start = int(round(warmup_s / r.control_dt))
    episode = first_episode(r.done[:, worlds])
    steady = episode.copy()
    steady[:start] = False
    sub = dataclasses.replace(
        r,
        info=r.info[:, worlds],
        base_lin_vel=r.base_lin_vel[:, worlds],
        yaw_rate=r.yaw_rate[:, worlds],
        base_height=r.base_height[:, worlds],
        foot_force=r.foot_force[:, worlds],
        foot_contact=r.foot_contact[:, worlds],
        corner_vel=r.corner_vel[:, worlds],
        done=r.done[:, worlds],
        commands=r.commands[worlds],
    )
    ended = np.where(np.any(sub.done > 0, axis=0), np.argmax(sub.done > 0, axis=0), -1)
    fell = np.array([ended[w] >= 0 and sub.column("fell")[ended[w], w] > 0 for w in range(len(worlds))])
    seconds = np.maximum(steady.sum(axis=0), 1) * r.control_dt
    command = sub.commands[0]

    def steady_mean(x: np.ndarray) -> np.ndarray:
        return np.where(steady, x, 0.0).sum(axis=0) / np.maximum(steady.sum(axis=0), 1)

    vx, vy, yaw = (steady_mean(x) for x in (sub.base_lin_vel[..., 0], sub.base_lin_vel[..., 1], sub.yaw_rate))
    height_rmse = np.sqrt(steady_mean((sub.base_height - command[3]) ** 2))
    work = np.where(steady, sub.column("leg_work"), 0.0).sum(axis=0)
    distance = np.where(steady, sub.base_lin_vel[..., 0], 0.0).sum(axis=0) * r.control_dt
    with np.errstate(invalid="ignore", divide="ignore"):
        work_per_m = np.where(distance > 0.5, work / distance, np.nan)
    out: dict[str, Any] = {
        "setting": dataclasses.asdict(setting),
        "command": [float(c) for c in command],
        "episodes": len(worlds),
        "falls": int(fell.sum()),
        "steady_s": mean_ci(seconds),
        "tracking": {
            "vx": mean_ci(vx),
            "vy": mean_ci(vy),
            "yaw_rate": mean_ci(yaw),
            "height_rmse": mean_ci(height_rmse),
            "height": mean_ci(steady_mean(sub.base_height)),
        },
        "work_per_m": mean_ci(work_per_m),
    }
    for name, commanded, actual in (
        ("vx", command[0], vx),
        ("vy", command[1], vy),
        ("yaw_rate", command[2], yaw),
    ):
        if commanded:
            out["tracking"][f"{name}_ratio"] = mean_ci(actual / commanded)
    sums = event_sums(sub, steady)
    out["impacts"] = impact_figures(sums, seconds)
    for side in FEET:
        foot = FEET.index(side)
        contact = sub.foot_contact[..., foot] > 0.5
        force = sub.column(f"peak_force_{side}")[steady]
        touchdown = np.where(steady, sub.column(f"touchdown_count_{side}"), 0.0) > 0
        out[side] = {
            "v_max_mean": mean_ci(steady_mean(sub.column(f"v_max_{side}"))),
            "impact_force": _plain_stats(force[force > IMPACT_FORCE_N]),
            "peak_force": float(force.max()) if force.size else math.nan,
            "swing_clearance": _plain_stats(
                swing_clearances(contact, sub.column(f"foot_height_{side}"), steady)
            ),
            "noise_cost": noise_cost_by_phase(
                sub.column(f"v_max_{side}"),
                sub.column(f"h_at_v_max_{side}"),
                touchdown,
                contact,
                steady,
                h_max,
                r.control_dt,
            ),
        }
    peaks = {}
    for j, joint in enumerate(leg_joints):
        columns = {
            key: sub.column(f"{key}_{j}")[steady]
            for key in ("torque_max", "torque_min", "joint_vel_max", "joint_vel_min")
        }
        if not columns["torque_max"].size:
            continue
        peaks[joint] = {
            "torque_pos": float(columns["torque_max"].max()),
            "torque_neg": float(columns["torque_min"].min()),
            "torque_abs": float(max(columns["torque_max"].max(), -columns["torque_min"].min())),
            "velocity_pos": float(columns["joint_vel_max"].max()),
            "velocity_neg": float(columns["joint_vel_min"].min()),
        }
    out["joints"] = peaks
    return out


def _plain_stats(values: np.ndarray) -> dict[str, float]:
    """Mean, standard deviation, maximum and count of pooled samples (per-step forces, swings)."""
    values = np.asarray(values, dtype=np.float64)
    if values.size == 0:
        return {"mean": math.nan, "std": math.nan, "max": math.nan, "count": 0}
    return {
        "mean": float(values.mean()),
        "std": float(values.std()),
        "max": float(values.max()),
        "count": int(values.size),
    }


def noise_cost_by_phase(
    v_max: np.ndarray,
    h_at_v_max: np.ndarray,
    touchdown: np.ndarray,
    contact: np.ndarray,
    alive: np.ndarray,
    h_max: float,
    control_dt: float,
) -> dict[str, float]:
    """Where one foot pays Eq. 12's cost ``|v_max|^2 (1 - h/h_max)^2`` (0 at ``h >= h_max``, 1 below the
    ground, as ``qw_warp.kernels.noise_penalty.height_weight``; K and the reward scale left out), over
    the control steps ``[T, B]`` that are ``alive``.

    Returns ``per_s``, the cost per second of walking, and the shares of it paid in control steps with
    a ``touchdown``, in ``stance`` (in ``contact`` otherwise) and in ``swing`` (out of contact). Not in
    the paper. Why: a policy can lower the penalty by softer landings or by stiller feet in stance and
    swing, and only the first is quieter walking; this says which one a policy is paying for.
    """
    height = np.maximum(h_at_v_max, 0.0)  # below the ground counts as on it, as in the kernel (weight <= 1)
    weight = np.where(height < h_max, (1.0 - height / h_max) ** 2, 0.0)
    cost = np.where(alive, v_max**2 * weight, 0.0)
    total = float(cost.sum())
    phases = {"touchdown": touchdown, "stance": contact & ~touchdown, "swing": ~contact & ~touchdown}
    out = {"per_s": total / max(1, int(alive.sum())) / control_dt}
    for name, mask in phases.items():
        out[name] = float(cost[mask & alive].sum()) / total if total > 0 else math.nan
    return out


def swing_clearances(contact: np.ndarray, height: np.ndarray, alive: np.ndarray) -> np.ndarray:
    """The highest lowest-corner height (m) of every complete swing of one foot.

    A swing is a run of control steps out of contact (``contact [T, B]`` false), all ``alive``, that
    ends in contact; ``height [T, B]`` is the foot's lowest sole corner above the ground. The
    corners bound the rounded sole capsules, so a foot that unloads without lifting reads a few
    millimetres below zero; a stepping foot reads centimetres.
    """
    clearances = []
    for world in range(contact.shape[1]):
        highest = None
        for in_contact, h, live in zip(contact[:, world], height[:, world], alive[:, world], strict=True):
            if not live:  # before the steady part or after the episode: no swing counts across it
                highest = None
                continue
            if not in_contact:
                highest = h if highest is None else max(highest, h)
            elif highest is not None:
                clearances.append(highest)
                highest = None
    return np.asarray(clearances, dtype=np.float64)
