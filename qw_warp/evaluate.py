"""Evaluation the way the paper's Section 3.1 does it: flat ground, a fixed forward command, steady walking.

Per policy and setting (commanded ``vx``, quietness ``K``) one batch of worlds walks for
``warmup_s + duration_s``; statistics use the steady part only. Foot quantities come from the env's
per-substep kernels (200 Hz), always from the four sole corners whatever the variant's reward used:

* Table 2: the temporal mean of the per-step largest downward corner velocity ``v_max`` (m/s) and
  the corner velocity at touchdown, mean +- std, per foot;
* Table 3: impact contact forces, the per-step peak normal force above 330 N (the paper's threshold,
  about the G1's weight), mean and peak, per foot;
* Table 4: peak positive and negative ankle-pitch velocity (rad/s) and torque (N m), per foot;
* Table 5: the peak |torque| of each leg joint;
* tracking: mean actual forward velocity (base frame) against the command; falls;
* gait: touchdowns per second and the swing clearance (highest lowest-corner height of each swing),
  per foot, which tell a stepping gait from a shuffle whose touchdown figures would mean little.

The relative sound level (:func:`relative_sound_level_db`) assumes, as the paper (Section 2.1) and
MUTE argue, that the radiated sound pressure of an impact is proportional to the touchdown velocity,
so the acoustic energy of a walk is proportional to the mean of ``v_td^2`` over its touchdowns.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from configs.env import (
    CommandConfig,
    EnvConfig,
    RandomizationConfig,
    TerminationConfig,
)
from qw_warp.env import INFO_FIELDS, QuietWalkEnv
from qw_warp.metrics import FEET, IMPACT_FORCE_N
from qw_warp.policy import ShippedPolicy


@dataclasses.dataclass(frozen=True)
class Setting:
    """One evaluation condition."""

    vx: float = 0.4
    """Commanded forward velocity (m/s)."""
    k: float = 1.0
    """Quietness command K."""


def evaluation_config(base: EnvConfig, setting: Setting, seconds: float) -> EnvConfig:
    """``base`` on flat ground with one fixed command, no pushes, no randomisation, no sensor noise.

    The base height command is the middle of the trained range; the per-step ``v_max`` is always
    measured at the corners (the ablation's reward used the foot centre of mass instead).
    """
    low, high = base.commands.base_height
    height = 0.5 * (low + high)
    return dataclasses.replace(
        base,
        commands=CommandConfig(
            vx=(setting.vx, setting.vx),
            vy=(0.0, 0.0),
            yaw_rate=(0.0, 0.0),
            base_height=(height, height),
            resample_interval_s=1e6,
            standing_probability=0.0,
        ),
        noise_penalty=dataclasses.replace(
            base.noise_penalty, velocity_source="corners", k_mode="fixed", k_fixed=setting.k
        ),
        randomization=RandomizationConfig(friction=False, added_mass=False, push=False, init_joint_noise=0.0),
        observations=dataclasses.replace(base.observations, noise=False),
        termination=TerminationConfig(
            episode_length_s=seconds + 1.0,
            min_base_height=base.termination.min_base_height,
            max_tilt=base.termination.max_tilt,
        ),
    )


@dataclasses.dataclass
class Recording:
    """Per control step ``[T, B, ...]`` host arrays of one evaluation."""

    info: np.ndarray
    base_lin_vel: np.ndarray
    foot_force: np.ndarray
    foot_contact: np.ndarray
    corner_vel: np.ndarray
    done: np.ndarray
    control_dt: float

    def column(self, name: str) -> np.ndarray:
        return self.info[..., INFO_FIELDS.index(name)]


def record(
    policy: ShippedPolicy,
    setting: Setting,
    num_envs: int,
    seconds: float,
    device: str = "cpu",
    seed: int = 0,
) -> Recording:
    """Run ``policy`` (mean actions) for ``seconds`` in ``num_envs`` worlds under ``setting``."""
    config = evaluation_config(policy.env_config, setting, seconds)
    env = QuietWalkEnv(config, num_envs=num_envs, device=device, seed=seed)
    first = env.reset()
    steps = int(round(seconds / env.control_dt))
    part = env.privileged_slices

    @jax.jit
    def rollout(history: jax.Array) -> tuple[jax.Array, ...]:
        def body(history: jax.Array, _: None) -> tuple[jax.Array, tuple[jax.Array, ...]]:
            step = env.step(policy.actions(history))
            p = step.privileged
            outputs = (
                step.info,
                p[:, part["base_lin_vel"]],
                p[:, part["foot_force"]],
                p[:, part["foot_contact"]],
                p[:, part["corner_vel"]].reshape(-1, 2, 4, 3),
                step.done,
            )
            return step.history, outputs

        return jax.lax.scan(body, history, None, length=steps)[1]

    info, lin_vel, force, contact, corners, done = (
        np.asarray(x) for x in rollout(jnp.asarray(first.history))
    )
    env.check_overflow(info)
    return Recording(info, lin_vel, force, contact, corners, done, env.control_dt)


def _stats(values: np.ndarray) -> dict[str, float]:
    values = np.asarray(values, dtype=np.float64)
    if values.size == 0:
        return {"mean": math.nan, "std": math.nan, "max": math.nan, "count": 0}
    return {
        "mean": float(values.mean()),
        "std": float(values.std()),
        "max": float(values.max()),
        "count": int(values.size),
    }


def summarize(
    recording: Recording, setting: Setting, warmup_s: float, leg_joints: tuple[str, ...], h_max: float
) -> dict[str, Any]:
    """The paper's tables for one recording (steady part after ``warmup_s``); ``h_max`` is the noise
    penalty's height (m) for :func:`noise_cost_by_phase`."""
    start = int(round(warmup_s / recording.control_dt))
    r = dataclasses.replace(
        recording,
        **{
            f.name: getattr(recording, f.name)[start:]
            for f in dataclasses.fields(Recording)
            if f.name != "control_dt"
        },
    )
    fell = r.column("fell") > 0
    fallen_worlds = np.any(fell, axis=0)
    alive = ~np.cumsum(r.done, axis=0).astype(bool)  # before the world's first episode end
    alive = np.concatenate([np.ones_like(alive[:1]), alive[:-1]], axis=0)
    out: dict[str, Any] = {
        "setting": dataclasses.asdict(setting),
        "worlds": int(r.done.shape[1]),
        "steady_seconds": float(r.done.shape[0] * r.control_dt),
        "falls": int(fallen_worlds.sum()),
        "tracking": {
            "commanded_vx": setting.vx,
            "actual_vx": float(r.base_lin_vel[..., 0][alive].mean()),
            "actual_vy": float(r.base_lin_vel[..., 1][alive].mean()),
        },
    }
    out["tracking"]["ratio"] = out["tracking"]["actual_vx"] / setting.vx if setting.vx else math.nan
    for side in FEET:
        touchdown = (r.column(f"touchdown_{side}") > 0) & alive
        contact = r.foot_contact[..., FEET.index(side)] > 0.5
        force = r.column(f"peak_force_{side}")[alive]
        out[side] = {
            "v_max_mean": float(r.column(f"v_max_{side}")[alive].mean()),
            "touchdown_velocity": _stats(r.column(f"touchdown_velocity_{side}")[touchdown]),
            "impact_force": _stats(force[force > IMPACT_FORCE_N]),
            "peak_force": float(force.max()) if force.size else math.nan,
            "touchdowns_per_s": float(touchdown.sum() / max(1, alive.sum()) / r.control_dt),
            "swing_clearance": _stats(swing_clearances(contact, r.column(f"foot_height_{side}"), alive)),
            "noise_cost": noise_cost_by_phase(
                r.column(f"v_max_{side}"),
                r.column(f"h_at_v_max_{side}"),
                touchdown,
                contact,
                alive,
                h_max,
                r.control_dt,
            ),
        }
    peaks = {}
    for j, joint in enumerate(leg_joints):
        tau_max = r.column(f"torque_max_{j}")[alive]
        tau_min = r.column(f"torque_min_{j}")[alive]
        vel_max = r.column(f"joint_vel_max_{j}")[alive]
        vel_min = r.column(f"joint_vel_min_{j}")[alive]
        peaks[joint] = {
            "torque_pos": float(tau_max.max()),
            "torque_neg": float(tau_min.min()),
            "torque_abs": float(max(tau_max.max(), -tau_min.min())),
            "velocity_pos": float(vel_max.max()),
            "velocity_neg": float(vel_min.min()),
        }
    out["joints"] = peaks
    return out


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
        out[name] = float(cost[mask].sum()) / total if total > 0 else math.nan
    return out


def swing_clearances(contact: np.ndarray, height: np.ndarray, alive: np.ndarray) -> np.ndarray:
    """The highest lowest-corner height (m) of every complete swing of one foot.

    A swing is a run of control steps out of contact (``contact [T, B]`` false), while ``alive``,
    that ends in contact; ``height [T, B]`` is the foot's lowest sole corner above the ground. The
    corners bound the rounded sole capsules, so a foot that unloads without lifting reads a few
    millimetres below zero; a stepping foot reads centimetres.
    """
    clearances = []
    for world in range(contact.shape[1]):
        highest = None
        for in_contact, h, live in zip(contact[:, world], height[:, world], alive[:, world], strict=True):
            if not live:
                break
            if not in_contact:
                highest = h if highest is None else max(highest, h)
            elif highest is not None:
                clearances.append(highest)
                highest = None
    return np.asarray(clearances, dtype=np.float64)


def touchdown_velocities(recording: Recording, warmup_s: float) -> np.ndarray:
    """Every touchdown corner velocity (m/s) of the steady part, both feet."""
    start = int(round(warmup_s / recording.control_dt))
    values = []
    for side in FEET:
        events = recording.column(f"touchdown_{side}")[start:] > 0
        values.append(recording.column(f"touchdown_velocity_{side}")[start:][events])
    return np.concatenate(values)


def relative_sound_level_db(touchdowns: np.ndarray, reference: np.ndarray) -> float:
    """``10 log10(mean(v^2) / mean(v_ref^2))``: impact sound level relative to a reference walk (dB).

    Assumes radiated pressure proportional to touchdown velocity, hence acoustic energy to ``v^2``, with
    the same touchdown rate; negative means quieter than the reference.
    """
    if touchdowns.size == 0 or reference.size == 0:
        return math.nan
    return float(10.0 * np.log10(np.mean(touchdowns**2) / np.mean(reference**2)))
