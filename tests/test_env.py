"""The Warp environment on the CPU device: rewards against numpy, touchdown timing, episodes and health.

References are independent of the kernels: base frames come from ``mujoco.mju_quat2Mat``, free-fall
timing from the integrator's own recurrence, the PD test runs C MuJoCo on the model we build. The gait
clock's swing profile is the kernel's own ``swing_target_height`` (launched on a grid of phases), itself
checked against a numpy formula of the profile.
"""

from __future__ import annotations

import dataclasses
import math

import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
import warp as wp
from conftest import quiet_test_config
from test_noise_penalty import reference_cost

from configs import get_env_config
from configs.env import CommandConfig, GaitConfig, RandomizationConfig, SimConfig, TerminationConfig
from qw_warp.errors import ConfigError, SimulationError
from qw_warp.kernels.episode import K_BINS
from qw_warp.kernels.foot_contact import TOUCHDOWN_COUNT
from qw_warp.kernels.gait import in_descent, swing_target_height
from qw_warp.kernels.rewards import REWARD_TERMS
from qw_warp.sim.env import INFO_FIELDS, QuietWalkEnv
from qw_warp.sim.episodes import advance_episodes, reset_masked
from qw_warp.sim.model import build_spec

NUM_ENVS = 4
GRAVITY = 9.81


def info_column(info: np.ndarray, name: str) -> np.ndarray:
    return np.asarray(info)[..., INFO_FIELDS.index(name)]


def make_env(num_envs: int = NUM_ENVS, seed: int = 0, **overrides) -> QuietWalkEnv:
    return QuietWalkEnv(quiet_test_config(**overrides), num_envs=num_envs, device="cpu", seed=seed)


def zeros(env: QuietWalkEnv) -> jnp.ndarray:
    return jnp.zeros((env.num_envs, env.num_actions))


@pytest.fixture(scope="module")
def env() -> QuietWalkEnv:
    return make_env()


# ---------------------------------------------------------------------------------- rewards vs numpy
def base_frame(qpos: np.ndarray, qvel: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Base-frame linear velocity, angular velocity and projected gravity of one world (C MuJoCo math)."""
    rotation = np.zeros(9)
    mujoco.mju_quat2Mat(rotation, qpos[3:7] / np.linalg.norm(qpos[3:7]))
    rotation = rotation.reshape(3, 3)  # body -> world
    return rotation.T @ qvel[:3], qvel[3:6], rotation.T @ np.array([0.0, 0.0, -1.0])


def reference_rewards(state: dict[str, np.ndarray], env: QuietWalkEnv) -> dict[str, np.ndarray]:
    """Table 1 term by term in numpy from the buffers the reward kernel reads."""
    cfg = env.config
    rewards = cfg.rewards
    sigma = (
        rewards.tracking_sigma,
        rewards.lateral_tracking_sigma,
        rewards.yaw_tracking_sigma,
        rewards.height_tracking_sigma,
    )
    n = env.num_envs
    raw = np.zeros((n, len(REWARD_TERMS)))
    air_time = np.zeros((n, 2))
    for w in range(n):
        lin, ang, gravity = base_frame(state["qpos"][w], state["qvel"][w])
        cmd = state["command"][w]
        moving = math.hypot(cmd[0], cmd[1]) > 0.1
        contact = state["in_contact"][w] == 1
        touchdown = state["event_stats"][w, :, int(TOUCHDOWN_COUNT)] > 0
        t_air = state["air_time"][w] + env.control_dt
        air = np.sum(np.where(touchdown & moving, t_air - rewards.air_time_target, 0.0))
        air_time[w] = np.where(touchdown | contact, 0.0, t_air)
        height = state["qpos"][w, 2]
        fell = (
            height < cfg.termination.min_base_height
            or -gravity[2] < math.cos(cfg.termination.max_tilt)
            or state["floor_contacts"][w] > 0
        )
        raw[w] = [
            math.exp(-((cmd[0] - lin[0]) ** 2) / sigma[0]),
            math.exp(-((cmd[1] - lin[1]) ** 2) / sigma[1]),
            math.exp(-((cmd[2] - ang[2]) ** 2) / sigma[2]),
            math.exp(-((cmd[3] - height) ** 2) / sigma[3]),
            np.sum(state["actuator_force"][w, env.layout.leg_actuator] ** 2),
            lin[2] ** 2,
            gravity[0] ** 2 + gravity[1] ** 2,
            ang[0] ** 2 + ang[1] ** 2,
            state["self_contacts"][w],
            np.sum(np.linalg.norm(state["foot_vel"][w, :, :2], axis=-1) * contact),
            air,
            np.sum((state["action"][w] - state["previous_action"][w]) ** 2),
            sum(
                (state["qpos"][w, adr] - stand) ** 2
                for name, adr, stand in zip(
                    cfg.robot.leg_joints, env.layout.leg_qpos_adr, env.layout.leg_stand, strict=True
                )
                if any(pattern in name for pattern in rewards.deviation_joints)
            ),
            0.0,  # noise penalty: vectorised below
            float(fell),
            *gait_terms(state, w, env),
        ]
    noise, fell = REWARD_TERMS.index("noise_penalty"), REWARD_TERMS.index("termination")
    raw[:, noise] = reference_cost(
        state["v_max"], state["h_at_v_max"], state["command"][:, 4], cfg.noise_penalty.h_max
    )
    scales = np.array([getattr(rewards, name) for name in REWARD_TERMS]) * env.control_dt
    terms = raw * scales
    steps = state["episode_step"] + 1
    timeout = (steps >= env.max_episode_steps) & (raw[:, fell] == 0)
    return {"terms": terms, "reward": terms.sum(1), "timeout": timeout, "air_time": air_time}


@wp.kernel
def swing_targets_kernel(
    phase: wp.array[float],
    stance_fraction: float,
    swing_height: float,
    target: wp.array[float],
    descent: wp.array[int],
):
    """The reward kernel's ``swing_target_height`` and ``in_descent`` on a batch of phases."""
    i = wp.tid()
    target[i] = swing_target_height(phase[i], stance_fraction, swing_height)
    descent[i] = 0
    if in_descent(phase[i], stance_fraction):
        descent[i] = 1


def kernel_swing_target(phase: np.ndarray, gait: GaitConfig) -> tuple[np.ndarray, np.ndarray]:
    """``swing_target_height`` and ``in_descent`` of the gait kernels at ``phase`` (any shape)."""
    flat = np.asarray(phase, np.float32).ravel()
    with wp.ScopedDevice("cpu"):
        target = wp.zeros(flat.size, dtype=float)
        descent = wp.zeros(flat.size, dtype=int)
        wp.launch(
            swing_targets_kernel,
            dim=flat.size,
            inputs=[wp.array(flat, dtype=float), gait.stance_fraction, gait.swing_height],
            outputs=[target, descent],
        )
        shape = np.shape(phase)
        return target.numpy().reshape(shape), descent.numpy().reshape(shape).astype(bool)


def numpy_swing_target(phase: np.ndarray, gait: GaitConfig) -> np.ndarray:
    """The clock's target sole clearance, written independently of the kernel: 0 in stance; in swing,
    with ``s`` the swing's progress in [0, 1], a cubic ``3 u^2 - 2 u^3`` rise to the swing height over the
    first half (``u = 2 s``) and its mirror image back to the ground over the second (``u = 2 - 2 s``)."""
    s = np.clip((phase - gait.stance_fraction) / (1.0 - gait.stance_fraction), 0.0, 1.0)
    u = np.where(s < 0.5, 2 * s, 2 - 2 * s)
    return np.where(phase < gait.stance_fraction, 0.0, gait.swing_height * (3 * u**2 - 2 * u**3))


def test_kernel_swing_target_equals_the_numpy_profile() -> None:
    for gait in (GaitConfig(), GaitConfig(stance_fraction=0.4, swing_height=0.12)):
        phase = np.linspace(0.0, 1.0, 2001, endpoint=False)
        target, descent = kernel_swing_target(phase, gait)
        np.testing.assert_allclose(target, numpy_swing_target(phase, gait), rtol=1e-5, atol=1e-7)
        s = (phase - gait.stance_fraction) / (1.0 - gait.stance_fraction)
        away = np.abs(s - 0.5) > 1e-4  # float32 rounding decides the apex itself
        np.testing.assert_array_equal(descent[away], (s >= 0.5)[away])
        assert not descent[phase < gait.stance_fraction].any()


def test_swing_target_is_smooth_and_peaks_at_mid_swing() -> None:
    gait = GaitConfig()
    phase = np.linspace(0.0, 1.0, 2001, endpoint=False)
    target, _ = kernel_swing_target(phase, gait)
    assert np.all(target[phase < gait.stance_fraction] == 0.0)
    apex = gait.stance_fraction + (1 - gait.stance_fraction) / 2
    assert target.max() == pytest.approx(gait.swing_height, rel=1e-6)
    assert phase[np.argmax(target)] == pytest.approx(apex, abs=1e-3)
    assert np.max(np.abs(np.diff(target))) < 0.002  # continuous, no jump at lift-off or touchdown
    # zero slope at lift-off, apex and touchdown (touchdown: the phase wraps to 0)
    step = 1e-3
    for at in (gait.stance_fraction, apex, 1.0 - step):
        values, _ = kernel_swing_target(np.array([at, at + step]), gait)
        assert abs(values[1] - values[0]) / step < 0.01


def gait_terms(state: dict[str, np.ndarray], w: int, env: QuietWalkEnv) -> tuple[float, float]:
    """``gait_contact`` and ``feet_phase`` of world ``w`` (zero without the gait clock). With
    ``free_descent`` a foot in the second half of its swing adds nothing to the height error."""
    gait = env.config.gait
    if not gait.clock:
        return 0.0, 0.0
    t = (state["episode_step"][w] + 1) * env.control_dt  # the step just simulated
    phases = np.array([(t / gait.period_s) % 1.0, (t / gait.period_s + 0.5) % 1.0])
    stance = phases < gait.stance_fraction
    contact = state["in_contact"][w] == 1
    target, descent = kernel_swing_target(phases, gait)
    counted = ~descent if gait.free_descent else np.ones(2, bool)
    error = np.where(counted, state["foot_height"][w] - target, 0.0)
    relief = 1.0 - gait.k_relief * state["command"][w, 4]
    contact_term, phase_term = np.sum(contact == stance), np.exp(-np.sum(error**2) / gait.height_sigma)
    return float(contact_term * relief), float(phase_term * relief)


REWARD_INPUTS = ("qpos", "qvel", "actuator_force")
ENV_INPUTS = (
    "command",
    "action",
    "previous_action",
    "in_contact",
    "event_stats",
    "v_max",
    "h_at_v_max",
    "foot_vel",
    "foot_height",
    "self_contacts",
    "floor_contacts",
    "air_time",
    "episode_step",
)


def test_every_reward_term_matches_numpy_on_recorded_states() -> None:
    # Moving commands (so the air-time term is live), short episodes (so a timeout occurs) and the
    # gait clock on (so its two terms are live).
    env = make_env(
        num_envs=6,
        commands=CommandConfig(vx=(0.3, 1.0), standing_probability=0.0),
        termination=TerminationConfig(episode_length_s=0.3, min_base_height=0.74),
        gait=GaitConfig(clock=True, period_s=0.29),  # no step lands on a phase boundary
    )
    env.reset()
    rng = np.random.default_rng(0)
    n = env.num_envs
    seen = np.zeros(len(REWARD_TERMS), dtype=bool)
    touchdowns = timeouts = 0
    bins_seen: set[int] = set()
    with wp.ScopedDevice(env.device):
        outputs = {name: wp.zeros(shape, dtype=float) for name, shape in env._output_dims().items()}
        for _ in range(40):
            actions = wp.array(rng.uniform(-2.0, 2.0, (n, env.num_actions)).astype(np.float32), dtype=float)
            env._act(actions)
            env._physics()
            state = {name: getattr(env.d, name).numpy().copy() for name in REWARD_INPUTS}
            state.update({name: env.buffer(name).numpy().copy() for name in ENV_INPUTS})
            expected = reference_rewards(state, env)
            env.reward_manager.compute(
                env, outputs["reward_terms"], outputs["reward"], outputs["done"], outputs["timeout"]
            )
            terms = outputs["reward_terms"].numpy()
            np.testing.assert_allclose(terms, expected["terms"], rtol=2e-4, atol=1e-6)
            np.testing.assert_allclose(outputs["reward"].numpy(), expected["reward"], rtol=2e-4, atol=1e-5)
            np.testing.assert_array_equal(outputs["timeout"].numpy() > 0, expected["timeout"])
            np.testing.assert_allclose(env.air_time.numpy(), expected["air_time"], atol=1e-6)
            seen |= np.any(terms != 0.0, axis=0)
            touchdowns += int((state["event_stats"][..., int(TOUCHDOWN_COUNT)] > 0).sum())
            timeouts += int(expected["timeout"].sum())
            env._pack_info(outputs["info"], outputs["reward_terms"])
            info = outputs["info"].numpy()
            tracking_vx = expected["terms"][:, 0] / (env.config.rewards.track_lin_vel_x * env.control_dt)
            upper_k = state["command"][:, 4] >= 0.5  # the upper half of the full range U[0, 1]
            np.testing.assert_allclose(info_column(info, "tracking_vx"), tracking_vx, rtol=2e-4, atol=1e-6)
            np.testing.assert_array_equal(info_column(info, "upper_k"), upper_k)
            np.testing.assert_allclose(
                info_column(info, "tracking_vx_upper_k"), tracking_vx * upper_k, rtol=2e-4, atol=1e-6
            )
            # Per K bin (width 1/K_BINS, K = 1 in the last): indicator, and tracking, episode end and fall
            # times it.
            k_bin = np.minimum((state["command"][:, 4] * K_BINS).astype(int), K_BINS - 1)
            ended, fell = outputs["done"].numpy() > 0, info_column(info, "fell")
            for b in range(K_BINS):
                inside = k_bin == b
                np.testing.assert_array_equal(info_column(info, f"k_bin_{b}"), inside)
                np.testing.assert_allclose(
                    info_column(info, f"tracking_vx_k_bin_{b}"), tracking_vx * inside, rtol=2e-4, atol=1e-6
                )
                np.testing.assert_array_equal(info_column(info, f"ended_k_bin_{b}"), ended & inside)
                np.testing.assert_array_equal(info_column(info, f"fell_k_bin_{b}"), fell * inside)
            bins_seen |= set(k_bin.tolist())
            reset_masked(env, outputs["done"])
            advance_episodes(env, outputs["done"])
            env.observation_manager.observe(
                env, outputs["obs"], outputs["privileged"], outputs["history"], outputs["base_velocity"]
            )
    # The comparison covered live values of every term and the events they depend on.
    assert touchdowns > 0 and timeouts > 0 and len(bins_seen) > 1
    missing = [
        name for name, s in zip(REWARD_TERMS, seen, strict=True) if not s and name != "self_collisions"
    ]
    assert not missing, f"terms never non-zero in the recording: {missing}"


# ---------------------------------------------------------------------------------- the gait clock
def clock_terms(env: QuietWalkEnv, episode_step: int, feet: list[dict[str, float]], k) -> np.ndarray:
    """Run the env's reward kernel on a constructed state: every world at ``episode_step`` (the kernel
    counts it up by one before taking the phase), world ``w``'s left foot as ``feet[w]`` says
    (``height``, lowest corner; ``speed``, downward; ``contact``), the right foot standing still on the
    ground, K = ``k[w]``. Returns ``[worlds, 3]``: the ``gait_contact``, ``feet_phase`` and
    ``noise_penalty`` columns of ``reward_terms``."""
    n = env.num_envs
    assert len(feet) == n
    height = np.array([[f["height"], 0.0] for f in feet], np.float32)
    speed = np.array([[f["speed"], 0.02] for f in feet], np.float32)
    contact = np.array([[f["contact"], 1] for f in feet], np.int32)
    velocity = np.zeros((n, 2, 3), np.float32)
    velocity[:, :, 2] = -speed
    command = env.command_manager.command.numpy()
    command[:, 4] = k
    with wp.ScopedDevice(env.device):
        env.episode_step.assign(np.full(n, episode_step, np.int32))
        env.in_contact.assign(contact)
        env.foot_height.assign(height)
        env.h_at_v_max.assign(height)
        env.v_max.assign(speed)
        env.foot_vel.assign(velocity)
        env.command_manager.command.assign(command)
        for buffer in (
            env.event_stats,
            env.air_time,
            env.episode_return,
            env.self_contacts,
            env.floor_contacts,
        ):
            buffer.zero_()
        outputs = {name: wp.zeros(shape, dtype=float) for name, shape in env._output_dims().items()}
        env.reward_manager.compute(
            env, outputs["reward_terms"], outputs["reward"], outputs["done"], outputs["timeout"]
        )
        terms = outputs["reward_terms"].numpy()
    columns = [REWARD_TERMS.index(name) for name in ("gait_contact", "feet_phase", "noise_penalty")]
    return terms[:, columns]


LANDINGS = [  # the left foot coming down: high and slow, lower and faster, at the ground and fastest
    {"height": 0.06, "speed": 0.1, "contact": 0},
    {"height": 0.02, "speed": 0.9, "contact": 0},
    {"height": 0.001, "speed": 1.6, "contact": 0},
]
PERIOD_STEPS = 40  # GaitConfig().period_s / control_dt
DESCENT_STEP = 33  # the kernel's step 34: left phase 0.85, second half of the swing (0.775 to 1)
LIFT_STEP = 25  # step 26: left phase 0.65, first half of the swing (0.55 to 0.775)


@pytest.fixture(scope="module")
def clock_env() -> QuietWalkEnv:
    env = make_env(num_envs=3)
    env.reset()
    return env


def test_clock_reward_does_not_depend_on_how_fast_a_foot_lands(clock_env: QuietWalkEnv) -> None:
    env, gait = clock_env, clock_env.config.gait
    assert gait.clock and gait.free_descent and gait.k_relief == 0.0  # the defaults under test
    assert round(gait.period_s / env.control_dt) == PERIOD_STEPS
    _, descent = kernel_swing_target(np.array([34 / 40, 26 / 40]), gait)
    assert descent.tolist() == [True, False]
    for contact in (0, 1):  # in the air, and landed early: same contact state in every world
        feet = [dict(f, contact=contact) for f in LANDINGS]
        terms = clock_terms(env, DESCENT_STEP, feet, k=1.0)
        np.testing.assert_array_equal(terms[:, :2], np.repeat(terms[:1, :2], 3, axis=0))
        assert terms[0, 1] > 0.0  # the right foot's stance still earns the term
        # Eq. 12 does see the difference (K = 1): the landing is priced there and only there
        assert len(set(terms[:, 2].tolist())) == 3
    # Not vacuous: the same feet in the lift half of the swing change feet_phase.
    lift = clock_terms(env, LIFT_STEP, LANDINGS, k=1.0)
    np.testing.assert_array_equal(lift[:, 0], lift[0, 0])
    assert len(set(lift[:, 1].tolist())) == 3


def test_without_free_descent_the_clock_prices_the_descent() -> None:
    """The older reward (``free_descent`` off) asked the descending foot to follow the profile down, so
    the same landings earn different clock rewards: the flag is what makes the clock blind to them."""
    env = make_env(num_envs=3, gait=GaitConfig(free_descent=False))
    env.reset()
    terms = clock_terms(env, DESCENT_STEP, LANDINGS, k=1.0)
    assert len(set(terms[:, 1].tolist())) == 3


def test_clock_reward_does_not_depend_on_k_without_relief(clock_env: QuietWalkEnv) -> None:
    k = np.array([0.0, 0.5, 1.0], np.float32)
    same = [LANDINGS[1]] * 3
    for step in (DESCENT_STEP, LIFT_STEP):
        terms = clock_terms(clock_env, step, same, k=k)
        np.testing.assert_array_equal(terms[:, :2], np.repeat(terms[:1, :2], 3, axis=0))
        assert terms[0, 0] > 0.0 and terms[0, 1] > 0.0
        np.testing.assert_allclose(terms[:, 2], terms[2, 2] * k, rtol=1e-6)  # Eq. 12 scales with K
    # Not vacuous: with k_relief the clock's terms shrink as 1 - k_relief K.
    relief = make_env(num_envs=3, gait=GaitConfig(k_relief=0.5))
    relief.reset()
    terms = clock_terms(relief, LIFT_STEP, same, k=k)
    np.testing.assert_allclose(terms[:, :2], terms[:1, :2] * (1.0 - 0.5 * k)[:, None], rtol=1e-6)


# ---------------------------------------------------------------------------------- touchdown
def lowest_corner_height(env: QuietWalkEnv, qpos: np.ndarray) -> float:
    """Lowest sole corner above the floor, from C MuJoCo forward kinematics."""
    data = mujoco.MjData(env.mj_model)
    data.qpos[:] = qpos
    mujoco.mj_kinematics(env.mj_model, data)
    heights = [
        (data.xpos[body] + data.xmat[body].reshape(3, 3) @ corner)[2]
        for body, corners in zip(env.layout.foot_body, env.layout.corner_local, strict=True)
        for corner in corners
    ]
    return float(min(heights))


def test_dropped_robot_touches_down_in_the_right_control_step_at_free_fall_speed() -> None:
    env = make_env(num_envs=2, termination=TerminationConfig(min_base_height=0.0, max_tilt=3.0))
    env.reset()
    qpos = env.d.qpos.numpy()
    gap = lowest_corner_height(env, qpos[0])
    # Implicit-fast Euler free fall: after n substeps the body has dropped g dt^2 n (n + 1) / 2. Pick
    # the drop so that the first penetrating state is n* = 42, the middle of control step 10.
    dt, substeps = env.config.sim.timestep, env.config.sim.substeps
    first_contact_state = 42
    drop = GRAVITY * dt**2 * (first_contact_state - 0.5) * (first_contact_state + 0.5) / 2
    qpos[:, 2] += drop - gap
    env.d.qpos.assign(qpos)
    env.d.qvel.zero_()
    # The kernels read the kinematics of the state at the start of each substep, so the contact first
    # carries force in the substep that starts from state n*, which lies in control step n* // substeps.
    expected_step = first_contact_state // substeps
    touchdown_step, touchdown_velocity = None, None
    for step in range(expected_step + 3):
        info = np.asarray(env.step(zeros(env)).info)
        if touchdown_step is None and info_column(info, "touchdown_count_left").any():
            touchdown_step = step
            touchdown_velocity = info[:, [INFO_FIELDS.index("touchdown_velocity_left")]].ravel()
            for side in ("left", "right"):
                # one touchdown per foot, so the velocity sum is its impact velocity; no re-contact
                assert np.all(info_column(info, f"touchdown_count_{side}") == 1.0)
                assert np.all(info_column(info, f"recontact_count_{side}") == 0.0)
                np.testing.assert_allclose(
                    info_column(info, f"touchdown_velocity_{side}"), math.sqrt(2 * GRAVITY * drop), rtol=0.1
                )
                assert np.all(info_column(info, f"peak_force_{side}") > 100.0)
    assert touchdown_step == expected_step
    assert touchdown_velocity is not None


# ---------------------------------------------------------------------------------- episodes
def test_timeout_resets_the_world_and_bootstrappable_flag_is_set() -> None:
    env = make_env(termination=TerminationConfig(episode_length_s=0.1))
    first = env.reset()
    for step in range(1, 11):
        out = env.step(zeros(env))
        done, timeout = np.asarray(out.done), np.asarray(out.timeout)
        if step % 5 == 0:
            assert np.all(done == 1.0) and np.all(timeout == 1.0)
            np.testing.assert_allclose(info_column(out.info, "episode_length"), 5.0)
            assert np.all(info_column(out.info, "fell") == 0.0)
            # The reset state's history is filled with its first observation, whose robot part equals
            # the first reset's (the 5 command entries at the end are sampled afresh).
            history = np.asarray(out.history)
            np.testing.assert_allclose(history, np.repeat(history[:, -1:], history.shape[1], axis=1))
            np.testing.assert_allclose(np.asarray(out.obs)[:, :-5], np.asarray(first.obs)[:, :-5], atol=1e-5)
        else:
            assert np.all(done == 0.0) and np.all(timeout == 0.0)


def test_fall_terminates_without_timeout_and_pays_the_termination_term() -> None:
    env = make_env(termination=TerminationConfig(min_base_height=0.9))
    env.reset()
    out = env.step(zeros(env))
    assert np.all(np.asarray(out.done) == 1.0)
    assert np.all(np.asarray(out.timeout) == 0.0)
    assert np.all(info_column(out.info, "fell") == 1.0)
    termination = np.asarray(out.reward_terms)[:, REWARD_TERMS.index("termination")]
    np.testing.assert_allclose(termination, env.config.rewards.termination * env.control_dt, rtol=1e-6)


def test_nan_world_is_reset_alone_and_recorded() -> None:
    env = make_env()
    env.reset()
    env.step(zeros(env))
    qvel = env.d.qvel.numpy()
    qvel[1, 7] = np.nan
    env.d.qvel.assign(qvel)
    out = env.step(zeros(env))
    done = np.asarray(out.done)
    assert done.tolist() == [0.0, 1.0, 0.0, 0.0]
    assert info_column(out.info, "nan_reset").tolist() == [0.0, 1.0, 0.0, 0.0]
    assert np.all(np.asarray(out.reward_terms)[1] == 0.0)
    assert np.all(np.isfinite(np.asarray(out.obs))) and np.all(np.isfinite(env.d.qpos.numpy()))
    assert env.episode_step.numpy().tolist() == [2, 0, 2, 2]


def test_commands_stay_in_range_and_k_changes_only_at_reset() -> None:
    commands = CommandConfig(resample_interval_s=0.04, standing_probability=0.0)
    env = make_env(num_envs=64, commands=commands, termination=TerminationConfig(episode_length_s=0.2))
    env.reset()
    ranges = [commands.vx, commands.vy, commands.yaw_rate, commands.base_height, (0.0, 1.0)]
    previous = env.command_manager.command.numpy().copy()
    vx_changed = k_changed_at_reset = 0
    for _ in range(15):
        out = env.step(zeros(env))
        command, done = env.command_manager.command.numpy(), np.asarray(out.done) > 0
        for column, (low, high) in enumerate(ranges):
            assert np.all((command[:, column] >= low) & (command[:, column] <= high)), column
        # Within an episode K is fixed, while the velocity command is resampled.
        np.testing.assert_array_equal(command[~done, 4], previous[~done, 4])
        vx_changed += int(np.sum(command[~done, 0] != previous[~done, 0]))
        k_changed_at_reset += int(np.sum(command[done, 4] != previous[done, 4]))
        previous = command.copy()
    assert vx_changed > 0 and k_changed_at_reset > 0
    k = env.command_manager.command.numpy()[:, 4]
    assert k.min() < 0.2 and k.max() > 0.8  # spread over U[0, 1]


def test_command_masks_mark_the_scaled_command_in_both_observations() -> None:
    env = make_env()
    first = env.reset()
    policy, privileged = env.command_masks()
    assert policy.sum() == privileged.sum() == 5 and policy.shape == (env.num_obs,)
    scaled = env.command_manager.command.numpy() * np.asarray(env.config.observations.command_scale)
    np.testing.assert_allclose(np.asarray(first.history)[:, -1][:, policy], scaled, rtol=1e-6)
    np.testing.assert_allclose(np.asarray(first.privileged)[:, privileged], scaled, rtol=1e-6)


def test_k_level_scales_the_sampled_range_at_the_next_resets() -> None:
    env = make_env(num_envs=64)
    env.set_k_level(0.5)
    env.reset()
    k = env.command_manager.command.numpy()[:, 4]
    assert k.min() >= 0.0 and 0.4 < k.max() <= 0.5  # U[0, 0.5]
    out = env.step(zeros(env))
    np.testing.assert_array_equal(info_column(out.info, "upper_k"), k >= 0.25)
    env.set_k_level(0.0)
    assert np.all(env.command_manager.command.numpy()[:, 4] == k)  # running episodes keep their K
    env.reset()
    assert np.all(env.command_manager.command.numpy()[:, 4] == 0.0)
    with pytest.raises(ConfigError, match="K level"):
        env.set_k_level(1.5)
    with pytest.raises(ConfigError, match="gait.k_relief must lie in"):
        make_env(gait=GaitConfig(k_relief=1.5))

    fixed = dataclasses.replace(get_env_config("ablation"), randomization=quiet_test_config().randomization)
    ablation = QuietWalkEnv(fixed, num_envs=NUM_ENVS, device="cpu")
    ablation.set_k_level(0.25)
    ablation.reset()
    # K = level x k_fixed (1)
    np.testing.assert_array_equal(ablation.command_manager.command.numpy()[:, 4], 0.25)


@pytest.mark.parametrize(("variant", "k"), [("ablation", 1.0), ("baseline", 0.0)])
def test_fixed_k_variants(variant: str, k: float) -> None:
    config = dataclasses.replace(get_env_config(variant), randomization=quiet_test_config().randomization)
    env = QuietWalkEnv(config, num_envs=NUM_ENVS, device="cpu")
    first = env.reset()
    np.testing.assert_array_equal(env.command_manager.command.numpy()[:, 4], k)
    np.testing.assert_array_equal(np.asarray(first.obs)[:, -1], k)  # K is the last observed command


def test_same_seed_same_trajectory_and_other_seed_differs() -> None:
    config = dataclasses.replace(quiet_test_config(), randomization=RandomizationConfig())  # DR on
    actions = 0.5 * np.random.default_rng(3).normal(size=(8, NUM_ENVS, 12)).astype(np.float32)

    def trajectory(seed: int) -> np.ndarray:
        env = QuietWalkEnv(config, num_envs=NUM_ENVS, device="cpu", seed=seed)
        env.reset()
        return np.stack([np.asarray(env.step(jnp.asarray(a)).privileged) for a in actions])

    first, again, other = trajectory(7), trajectory(7), trajectory(8)
    np.testing.assert_array_equal(first, again)
    assert not np.allclose(first, other)


def test_domain_randomisation_switches() -> None:
    # Pushes as velocity kicks only (push_force 0), so that one control step shows them.
    on = RandomizationConfig(
        push=True, push_interval_s=0.02, push_force=0.0, push_velocity=0.5, init_joint_noise=0.0
    )
    env = make_env(num_envs=16, randomization=on)
    env.reset()
    friction = env.m.geom_friction.numpy()[:, env.layout.geom_foot >= 0, 0]
    low, high = on.friction_range
    assert np.all((friction >= low) & (friction <= high)) and np.ptp(friction[:, 0]) > 0.1
    added = env.m.body_mass.numpy()[:, env.layout.base_body] - env.event_manager.base_mass0
    assert (
        np.all((added >= on.added_mass_range[0]) & (added <= on.added_mass_range[1])) and np.ptp(added) > 0.5
    )
    pushed = np.asarray(env.step(zeros(env)).base_velocity)[:, :2]

    off = make_env(num_envs=16)
    off.reset()
    feet = off.layout.geom_foot >= 0
    default_friction = np.repeat(off.mj_model.geom_friction[None, feet, 0], 16, axis=0)
    np.testing.assert_allclose(off.m.geom_friction.numpy()[:, feet, 0], default_friction, rtol=1e-6)
    base_mass = off.m.body_mass.numpy()[:, off.layout.base_body]
    np.testing.assert_allclose(base_mass, off.event_manager.base_mass0, rtol=1e-6)
    still = np.asarray(off.step(zeros(off)).base_velocity)[:, :2]
    assert np.linalg.norm(pushed, axis=1).mean() > 0.2
    assert np.linalg.norm(still, axis=1).max() < 0.05
    assert np.all(off.d.xfrc_applied.numpy() == 0.0)


def test_force_pushes_are_horizontal_pelvis_forces_within_the_configured_magnitude() -> None:
    """The default pushes (``push_force`` 150 N, no velocity kick): a horizontal force at the pelvis,
    of magnitude at most ``push_force``, held for ``push_duration_s``; nothing on other bodies."""
    on = RandomizationConfig(push=True, push_interval_s=0.02, init_joint_noise=0.0)
    assert on.push_velocity == 0.0 and on.push_force == 150.0
    env = make_env(num_envs=16, randomization=on)
    env.reset()
    env.step(zeros(env))
    applied = env.d.xfrc_applied.numpy()
    base = env.layout.base_body
    force = applied[:, base, :3]
    magnitude = np.linalg.norm(force, axis=1)
    assert np.all(magnitude <= on.push_force * (1 + 1e-6)) and magnitude.mean() > 20.0
    assert np.all(force[:, 2] == 0.0) and np.all(applied[:, base, 3:] == 0.0)
    assert np.all(np.delete(applied, base, axis=1) == 0.0)
    # held: the same force in the next step (the shortest push lasts 0.1 s = 5 steps)
    env.step(zeros(env))
    np.testing.assert_array_equal(env.d.xfrc_applied.numpy()[:, base, :3], force)


def test_buffer_overflow_is_an_error_the_user_sees() -> None:
    env = make_env(sim=SimConfig(nconmax=1))
    env.reset()
    info = env.step(zeros(env)).info
    with pytest.raises(SimulationError, match="nconmax"):
        env.check_overflow(info)


# ---------------------------------------------------------------------------------- PD sanity
def test_pd_holds_the_standing_pose_with_the_pelvis_fixed_in_the_air() -> None:
    config = quiet_test_config()
    spec = build_spec(config)
    pelvis = spec.body(config.robot.base_body)
    spec.delete(next(j for j in spec.joints if j.type == mujoco.mjtJoint.mjJNT_FREE))
    pelvis.pos = [0.0, 0.0, 1.5]  # welded to the world, feet well above the floor
    model = spec.compile()
    data = mujoco.MjData(model)
    targets = {}
    for a in range(model.nu):
        joint = model.joint(int(model.actuator_trnid[a, 0]))
        targets[joint.name] = (
            model.jnt_qposadr[joint.id],
            dict(config.robot.standing_pose).get(joint.name, 0.0),
        )
        data.ctrl[a] = targets[joint.name][1]
    assert len(targets) == model.nu == 29
    mujoco.mj_step(model, data, nstep=int(round(1.0 / model.opt.timestep)))
    for name, (adr, target) in targets.items():
        tolerance = 0.05 if name in config.robot.leg_joints else 0.1
        assert abs(data.qpos[adr] - target) < tolerance, name


def test_released_on_the_floor_the_robot_is_upright_after_half_a_second(env: QuietWalkEnv) -> None:
    env.reset()
    for _ in range(int(round(0.5 / env.control_dt))):
        out = env.step(zeros(env))
        assert np.all(np.asarray(out.done) == 0.0)
    qpos = env.d.qpos.numpy()
    for w in range(env.num_envs):
        _, _, gravity = base_frame(qpos[w], np.zeros(6))
        assert qpos[w, 2] > 0.65 and -gravity[2] > math.cos(math.radians(15.0))


def test_noise_penalty_fraction_scales_eq12_alone() -> None:
    # The same step from the same simulator state twice: once at the full scale, once at a quarter of it.
    env = make_env(commands=CommandConfig(vx=(0.3, 1.0), standing_probability=0.0))
    env.reset()
    rng = np.random.default_rng(1)
    for _ in range(10):  # feet in the air and descending, so that Eq. 12 is live
        env.step(jnp.asarray(rng.uniform(-1.0, 1.0, (env.num_envs, env.num_actions)), dtype=jnp.float32))
    saved = env.simulator_state()
    actions = jnp.asarray(rng.uniform(-1.0, 1.0, (env.num_envs, env.num_actions)), dtype=jnp.float32)
    full = np.asarray(env.step(actions).reward_terms)
    env.load_simulator_state(saved)
    env.set_noise_penalty_fraction(0.25)
    quarter = np.asarray(env.step(actions).reward_terms)
    noise = REWARD_TERMS.index("noise_penalty")
    assert np.any(full[:, noise] < 0.0)
    np.testing.assert_allclose(quarter[:, noise], 0.25 * full[:, noise], rtol=1e-6, atol=1e-9)
    np.testing.assert_array_equal(np.delete(quarter, noise, axis=1), np.delete(full, noise, axis=1))
    with pytest.raises(ConfigError, match="share of Eq. 12"):
        env.set_noise_penalty_fraction(1.5)
