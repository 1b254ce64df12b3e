"""The Warp environment on the CPU device: rewards against numpy, touchdown timing, episodes and health.

References are independent of the kernels: base frames come from ``mujoco.mju_quat2Mat``, free-fall
timing from the integrator's own recurrence, the PD test runs C MuJoCo on the model we build.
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
from qw_warp.env import INFO_FIELDS, QuietWalkEnv
from qw_warp.errors import ConfigError, SimulationError
from qw_warp.kernels.rewards import REWARD_TERMS
from qw_warp.model import build_spec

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
    rewards, sigma = cfg.rewards, cfg.rewards.tracking_sigma
    n = env.num_envs
    raw = np.zeros((n, len(REWARD_TERMS)))
    air_time = np.zeros((n, 2))
    for w in range(n):
        lin, ang, gravity = base_frame(state["qpos"][w], state["qvel"][w])
        cmd = state["command"][w]
        moving = math.hypot(cmd[0], cmd[1]) > 0.1
        contact = state["in_contact"][w] == 1
        touchdown = state["touchdown"][w] > 0
        t_air = state["air_time"][w] + env.control_dt
        air = np.sum(np.where(touchdown & moving, t_air - rewards.air_time_target, 0.0))
        air_time[w] = np.where(touchdown | contact, 0.0, t_air)
        height = state["qpos"][w, 2]
        fell = height < cfg.termination.min_base_height or -gravity[2] < math.cos(cfg.termination.max_tilt)
        raw[w] = [
            math.exp(-((cmd[0] - lin[0]) ** 2) / sigma),
            math.exp(-((cmd[1] - lin[1]) ** 2) / sigma),
            math.exp(-((cmd[2] - ang[2]) ** 2) / sigma),
            math.exp(-((cmd[3] - height) ** 2) / sigma),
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


def swing_target(phase: np.ndarray, gait: GaitConfig) -> np.ndarray:
    """The clock's target sole clearance: 0 in stance, a cubic rise to the apex and back in swing."""
    s = np.clip((phase - gait.stance_fraction) / (1.0 - gait.stance_fraction), 0.0, 1.0)
    up, down = np.clip(2 * s, 0, 1), np.clip(2 * s - 1, 0, 1)
    rise = gait.swing_height * (3 * up**2 - 2 * up**3)
    fall = gait.swing_height * (1 - (3 * down**2 - 2 * down**3))
    return np.where(phase < gait.stance_fraction, 0.0, np.where(s < 0.5, rise, fall))


def test_swing_target_is_smooth_and_peaks_at_mid_swing() -> None:
    gait = GaitConfig()
    phase = np.linspace(0.0, 1.0, 2001, endpoint=False)
    target = swing_target(phase, gait)
    assert np.all(target[phase < gait.stance_fraction] == 0.0)
    apex = gait.stance_fraction + (1 - gait.stance_fraction) / 2
    assert target.max() == pytest.approx(gait.swing_height)
    assert phase[np.argmax(target)] == pytest.approx(apex, abs=1e-3)
    assert np.max(np.abs(np.diff(target))) < 0.002  # continuous, no jump at lift-off or touchdown


def gait_terms(state: dict[str, np.ndarray], w: int, env: QuietWalkEnv) -> tuple[float, float]:
    """``gait_contact`` and ``feet_phase`` of world ``w`` (zero without the gait clock)."""
    gait = env.config.gait
    if not gait.clock:
        return 0.0, 0.0
    t = (state["episode_step"][w] + 1) * env.control_dt  # the step just simulated
    phases = np.array([(t / gait.period_s) % 1.0, (t / gait.period_s + 0.5) % 1.0])
    stance = phases < gait.stance_fraction
    contact = state["in_contact"][w] == 1
    error = state["foot_height"][w] - swing_target(phases, gait)
    relief = 1.0 - gait.k_relief * state["command"][w, 4]
    contact_term, phase_term = np.sum(contact == stance), np.exp(-np.sum(error**2) / gait.height_sigma)
    return float(contact_term * relief), float(phase_term * relief)


REWARD_INPUTS = ("qpos", "qvel", "actuator_force")
ENV_INPUTS = (
    "command",
    "action",
    "previous_action",
    "in_contact",
    "touchdown",
    "v_max",
    "h_at_v_max",
    "foot_vel",
    "foot_height",
    "self_contacts",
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
    with wp.ScopedDevice(env.device):
        outputs = {name: wp.zeros(shape, dtype=float) for name, shape in env._output_dims().items()}
        for _ in range(40):
            actions = wp.array(rng.uniform(-2.0, 2.0, (n, env.num_actions)).astype(np.float32), dtype=float)
            env._act(actions)
            env._physics()
            state = {name: getattr(env.d, name).numpy().copy() for name in REWARD_INPUTS}
            state.update({name: getattr(env, name).numpy().copy() for name in ENV_INPUTS})
            expected = reference_rewards(state, env)
            env._rewards(outputs["reward_terms"], outputs["reward"], outputs["done"], outputs["timeout"])
            terms = outputs["reward_terms"].numpy()
            np.testing.assert_allclose(terms, expected["terms"], rtol=2e-4, atol=1e-6)
            np.testing.assert_allclose(outputs["reward"].numpy(), expected["reward"], rtol=2e-4, atol=1e-5)
            np.testing.assert_array_equal(outputs["timeout"].numpy() > 0, expected["timeout"])
            np.testing.assert_allclose(env.air_time.numpy(), expected["air_time"], atol=1e-6)
            seen |= np.any(terms != 0.0, axis=0)
            touchdowns += int(state["touchdown"].sum())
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
            env._reset_masked(outputs["done"])
            env._advance(outputs["done"])
            env._observe(outputs["obs"], outputs["privileged"], outputs["history"], outputs["base_velocity"])
    # The comparison covered live values of every term and the events they depend on.
    assert touchdowns > 0 and timeouts > 0
    missing = [
        name for name, s in zip(REWARD_TERMS, seen, strict=True) if not s and name != "self_collisions"
    ]
    assert not missing, f"terms never non-zero in the recording: {missing}"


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
        if touchdown_step is None and info_column(info, "touchdown_left").any():
            touchdown_step = step
            touchdown_velocity = info[:, [INFO_FIELDS.index("touchdown_velocity_left")]].ravel()
            for side in ("left", "right"):
                assert np.all(info_column(info, f"touchdown_{side}") == 1.0)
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
    previous = env.command.numpy().copy()
    vx_changed = k_changed_at_reset = 0
    for _ in range(15):
        out = env.step(zeros(env))
        command, done = env.command.numpy(), np.asarray(out.done) > 0
        for column, (low, high) in enumerate(ranges):
            assert np.all((command[:, column] >= low) & (command[:, column] <= high)), column
        # Within an episode K is fixed, while the velocity command is resampled.
        np.testing.assert_array_equal(command[~done, 4], previous[~done, 4])
        vx_changed += int(np.sum(command[~done, 0] != previous[~done, 0]))
        k_changed_at_reset += int(np.sum(command[done, 4] != previous[done, 4]))
        previous = command.copy()
    assert vx_changed > 0 and k_changed_at_reset > 0
    k = env.command.numpy()[:, 4]
    assert k.min() < 0.2 and k.max() > 0.8  # spread over U[0, 1]


def test_command_masks_mark_the_scaled_command_in_both_observations() -> None:
    env = make_env()
    first = env.reset()
    policy, privileged = env.command_masks()
    assert policy.sum() == privileged.sum() == 5 and policy.shape == (env.num_obs,)
    scaled = env.command.numpy() * np.asarray(env.config.observations.command_scale)
    np.testing.assert_allclose(np.asarray(first.history)[:, -1][:, policy], scaled, rtol=1e-6)
    np.testing.assert_allclose(np.asarray(first.privileged)[:, privileged], scaled, rtol=1e-6)


def test_k_level_scales_the_sampled_range_at_the_next_resets() -> None:
    env = make_env(num_envs=64)
    env.set_k_level(0.5)
    env.reset()
    k = env.command.numpy()[:, 4]
    assert k.min() >= 0.0 and 0.4 < k.max() <= 0.5  # U[0, 0.5]
    out = env.step(zeros(env))
    np.testing.assert_array_equal(info_column(out.info, "upper_k"), k >= 0.25)
    env.set_k_level(0.0)
    assert np.all(env.command.numpy()[:, 4] == k)  # running episodes keep their K
    env.reset()
    assert np.all(env.command.numpy()[:, 4] == 0.0)
    with pytest.raises(ConfigError, match="K level"):
        env.set_k_level(1.5)
    with pytest.raises(ConfigError, match="gait.k_relief must lie in"):
        make_env(gait=GaitConfig(k_relief=1.5))

    fixed = dataclasses.replace(get_env_config("ablation"), randomization=quiet_test_config().randomization)
    ablation = QuietWalkEnv(fixed, num_envs=NUM_ENVS, device="cpu")
    ablation.set_k_level(0.25)
    ablation.reset()
    np.testing.assert_array_equal(ablation.command.numpy()[:, 4], 0.25)  # K = level x k_fixed (1)


@pytest.mark.parametrize(("variant", "k"), [("ablation", 1.0), ("baseline", 0.0)])
def test_fixed_k_variants(variant: str, k: float) -> None:
    config = dataclasses.replace(get_env_config(variant), randomization=quiet_test_config().randomization)
    env = QuietWalkEnv(config, num_envs=NUM_ENVS, device="cpu")
    first = env.reset()
    np.testing.assert_array_equal(env.command.numpy()[:, 4], k)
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
    on = RandomizationConfig(push=True, push_interval_s=0.02, push_velocity=0.5, init_joint_noise=0.0)
    env = make_env(num_envs=16, randomization=on)
    env.reset()
    friction = env.m.geom_friction.numpy()[:, env.layout.geom_foot >= 0, 0]
    low, high = on.friction_range
    assert np.all((friction >= low) & (friction <= high)) and np.ptp(friction[:, 0]) > 0.1
    added = env.m.body_mass.numpy()[:, env.layout.base_body] - env.base_mass0
    assert (
        np.all((added >= on.added_mass_range[0]) & (added <= on.added_mass_range[1])) and np.ptp(added) > 0.5
    )
    pushed = np.asarray(env.step(zeros(env)).base_velocity)[:, :2]

    off = make_env(num_envs=16)
    off.reset()
    feet = off.layout.geom_foot >= 0
    default_friction = np.repeat(off.mj_model.geom_friction[None, feet, 0], 16, axis=0)
    np.testing.assert_allclose(off.m.geom_friction.numpy()[:, feet, 0], default_friction, rtol=1e-6)
    np.testing.assert_allclose(off.m.body_mass.numpy()[:, off.layout.base_body], off.base_mass0, rtol=1e-6)
    still = np.asarray(off.step(zeros(off)).base_velocity)[:, :2]
    assert np.linalg.norm(pushed, axis=1).mean() > 0.2
    assert np.linalg.norm(still, axis=1).max() < 0.05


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
