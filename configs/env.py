"""Typed configuration of the G1 quiet-walking environment.

Every simulation parameter the project depends on lives here and is written into the compiled model
by ``qw_warp.sim.model``, whatever the menagerie file says. The three paper variants (``baseline``,
``ablation``, ``quiet``) are short overrides in ``configs/variants.py``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar, Literal

LEG_JOINTS: tuple[str, ...] = (
    "left_hip_pitch_joint",
    "left_hip_roll_joint",
    "left_hip_yaw_joint",
    "left_knee_joint",
    "left_ankle_pitch_joint",
    "left_ankle_roll_joint",
    "right_hip_pitch_joint",
    "right_hip_roll_joint",
    "right_hip_yaw_joint",
    "right_knee_joint",
    "right_ankle_pitch_joint",
    "right_ankle_roll_joint",
)
"""The 12 joints driven by the policy, in action order (paper Section 2.2: a_t in R^12)."""

G1_MOTORS = (
    "left_hip_pitch_joint",
    "left_hip_roll_joint",
    "left_hip_yaw_joint",
    "left_knee_joint",
    "left_ankle_pitch_joint",
    "left_ankle_roll_joint",
    "right_hip_pitch_joint",
    "right_hip_roll_joint",
    "right_hip_yaw_joint",
    "right_knee_joint",
    "right_ankle_pitch_joint",
    "right_ankle_roll_joint",
    "waist_yaw_joint",
    "waist_roll_joint",
    "waist_pitch_joint",
    "left_shoulder_pitch_joint",
    "left_shoulder_roll_joint",
    "left_shoulder_yaw_joint",
    "left_elbow_joint",
    "left_wrist_roll_joint",
    "left_wrist_pitch_joint",
    "left_wrist_yaw_joint",
    "right_shoulder_pitch_joint",
    "right_shoulder_roll_joint",
    "right_shoulder_yaw_joint",
    "right_elbow_joint",
    "right_wrist_roll_joint",
    "right_wrist_pitch_joint",
    "right_wrist_yaw_joint",
)
"""The G1's 29 motors in ``LowCmd_`` / ``LowState_`` index order (Unitree's ``G1JointIndex``, and the
``joint_sdk_names`` of unitree_rl_lab's G1 29-DoF config), named as the joints of the G1 model."""


@dataclass(frozen=True)
class SimConfig:
    """Physics settings (paper Section 3.1: policy at 50 Hz, low-level PD at 200 Hz).

    Attributes:
        timestep: physics step (s); 0.005 s is the 200 Hz PD rate.
        substeps: physics steps per policy step; 4 x 0.005 s = 0.02 s, the 50 Hz policy rate.
        integrator: MuJoCo integrator; implicitfast treats the PD damping implicitly.
        solver: constraint solver.
        cone: friction cone.
        iterations: most solver iterations per physics step (mjlab / MuJoCo Warp G1 benchmark value).
        ls_iterations: most line-search iterations per solver iteration.
        tolerance: the solver stops iterating in a world once its improvement, gradient or Newton
            decrement (inertia-scaled) falls below this (MuJoCo's default 1e-8); MuJoCo Warp stops the
            batched solve when every world has stopped, so a larger tolerance can save iterations.
        ls_tolerance: line-search tolerance relative to the solver's (MuJoCo's default 0.01).
        collisions: which geom pairs can collide (``qw_warp.sim.model``). ``full``: the menagerie file's
            own contype/conaffinity, every pair of robot bodies that are not parent and child or
            excluded (469 robot-robot geom pairs), and the floor with every robot geom. ``walking``:
            the floor with every robot geom (soles, and whatever touches the floor in a fall), left leg
            with right leg (feet included) and forearms or hands with hips and thighs
            (``WALKING_COLLISION_GROUPS`` / ``WALKING_COLLISION_PAIRS``, 145 robot-robot pairs), the
            self-contacts that the ``self_collisions`` reward term needs for walking; pairs that walking
            never brings into contact are not tested at all. Files written before the field existed
            simulated ``full``.
        nconmax: contacts allocated per world (MuJoCo Warp pools ``nconmax x nworld`` slots).
        njmax: constraint rows allocated per world. The defaults are ``configs.physics``'s ``new``
            budgets, sized from the largest needs measured with the walking collision set: 28
            contacts and 112 rows in one world of MuJoCo Warp (walking and flailing), 160 rows in C
            MuJoCo's wildest flailing; 40 contacts are 1.4 x 28, 256 rows 1.6 x 160. The quiet walk
            under them is bit-identical to the one under 64 / 400 (``scripts/physics_guard.py``,
            docs/BENCHMARKS.md). Neither overflow is ever silent: in training an overflowing world
            is reset and counted (``episode/overflow_resets``), evaluation refuses it. Every
            iteration logs the batch's largest needs (``sim/max_contacts``,
            ``sim/max_constraint_rows``), and ``scripts/bench_physics.py`` recommends budgets from
            measured needs. With the ``full`` collision set, 192 rows overflowed at 8192 worlds
            (flailing robots touching the floor with knees, hands and both feet).
        graph_mode: how ``wp.jax_callable`` captures the control step as a CUDA graph (ignored on the
            CPU). ``warp`` replays a graph only for the exact JAX buffer addresses it was captured
            with, and XLA hands the callable new addresses in every training iteration, so under
            ``warp`` every iteration paid a graph capture (about 0.5 s). ``warp_staged`` /
            ``warp_staged_ex`` capture once against staging buffers and copy inputs and outputs on
            each call. Measured with ``scripts/bench_train.py --graph-modes warp warp_staged
            warp_staged_ex`` at 8192 worlds on an H200 (docs/BENCHMARKS.md): 160 k, 277 k and 276 k
            training env steps/s; ``warp_staged`` is the default.
    """

    timestep: float = 0.005
    substeps: int = 4
    integrator: Literal["implicitfast", "euler"] = "implicitfast"
    solver: Literal["newton", "cg"] = "newton"
    cone: Literal["pyramidal", "elliptic"] = "pyramidal"
    iterations: int = 10
    ls_iterations: int = 20
    tolerance: float = 1e-8
    ls_tolerance: float = 0.01
    nconmax: int = 40
    njmax: int = 256
    graph_mode: Literal["warp", "warp_staged", "warp_staged_ex"] = "warp_staged"
    collisions: Literal["walking", "full"] = "walking"

    LEGACY_DEFAULTS: ClassVar[dict[str, Any]] = {"collisions": "full"}

    @property
    def control_dt(self) -> float:
        """Policy period (s)."""
        return self.timestep * self.substeps


@dataclass(frozen=True)
class JointGroupGains:
    """PD gains and effort limit shared by the joints whose names contain ``pattern``."""

    pattern: str
    kp: float
    kd: float
    effort_limit: float


# Sources of the gains.
# * Legs (the 12 policy joints): unitree_rl_gym's G1 config (`legged_gym/envs/g1/g1_config.py`), the
#   legged_gym lineage that HOMIE, the paper's baseline, builds on, with the same action scale (0.25)
#   and decimation (4 x 200 Hz): hips kp = 100, kd = 2; knees 150, 4; ankles 40, 2 (N m/rad, N m s/rad).
#   mjlab's softer armature-derived leg gains (hip pitch kp = 40) let a hanging leg sag 0.08 rad under
#   its own weight, more than a position-tracking PD should.
# * Waist and arms (held at the standing pose, not driven by the policy): stiff enough to act as a
#   rigid upper body, from the 29-dof G1 legged_gym configs of the same lineage: waist kp = 300, kd = 5;
#   shoulders and elbows 40, 1; wrists 20, 0.5. mjlab's armature-derived values (waist pitch kp = 28.5)
#   let the torso pitch 0.25 rad under its own weight.
# * Effort limits: the motors' rated peak torques (7520-14: 88 N m, 7520-22: 139 N m, 5020: 25 N m,
#   dual 5020 ankle/waist linkage: 50 N m, 4010: 5 N m), as in g1_mjlab.xml.
# We set all of them in code so that the model file cannot change them behind our back. Patterns are
# matched in order, first match wins.
G1_GAINS: tuple[JointGroupGains, ...] = (
    JointGroupGains("hip_pitch", 100.0, 2.0, 88.0),
    JointGroupGains("hip_yaw", 100.0, 2.0, 88.0),
    JointGroupGains("hip_roll", 100.0, 2.0, 139.0),
    JointGroupGains("knee", 150.0, 4.0, 139.0),
    JointGroupGains("ankle", 40.0, 2.0, 50.0),
    JointGroupGains("waist_yaw", 300.0, 5.0, 88.0),
    JointGroupGains("waist_roll", 300.0, 5.0, 50.0),
    JointGroupGains("waist_pitch", 300.0, 5.0, 50.0),
    JointGroupGains("shoulder", 40.0, 1.0, 25.0),
    JointGroupGains("elbow", 40.0, 1.0, 25.0),
    JointGroupGains("wrist_roll", 20.0, 0.5, 25.0),
    JointGroupGains("wrist_pitch", 20.0, 0.5, 5.0),
    JointGroupGains("wrist_yaw", 20.0, 0.5, 5.0),
)

# mjlab's "knees bent" standing keyframe for the G1 (joints not listed stand at 0 rad).
G1_STANDING_POSE: tuple[tuple[str, float], ...] = (
    ("left_hip_pitch_joint", -0.312),
    ("right_hip_pitch_joint", -0.312),
    ("left_knee_joint", 0.669),
    ("right_knee_joint", 0.669),
    ("left_ankle_pitch_joint", -0.363),
    ("right_ankle_pitch_joint", -0.363),
    ("left_elbow_joint", 0.6),
    ("right_elbow_joint", 0.6),
    ("left_shoulder_roll_joint", 0.2),
    ("right_shoulder_roll_joint", -0.2),
    ("left_shoulder_pitch_joint", 0.2),
    ("right_shoulder_pitch_joint", 0.2),
)


@dataclass(frozen=True)
class RobotConfig:
    """Which robot, which parts of it, and how the policy drives it.

    Attributes:
        robot: mujoco-menagerie robot name.
        entry: mujoco-menagerie entry point (model file) of that robot.
        base_body: floating-base body (the IMU lives on it).
        foot_bodies: (left, right) bodies whose sole carries the four virtual corners.
        foot_geom_prefix: (left, right) name prefixes of the sole collision capsules.
        leg_joints: joints driven by the policy, in action order.
        standing_pose: q_stand (rad) by joint name; unlisted joints stand at 0.
        standing_height: pelvis height (m) at which episodes start.
        action_scale: a_scale of Eq. 5, q_des = q_stand + a * a_scale (rad per unit action).
        action_clip: actions are clipped to +-action_clip before Eq. 5.
        gains: PD gains and effort limits per joint group (see ``G1_GAINS`` for their source).
    """

    robot: str = "unitree_g1"
    entry: str = "g1_mjlab"
    base_body: str = "pelvis"
    foot_bodies: tuple[str, str] = ("left_ankle_roll_link", "right_ankle_roll_link")
    foot_geom_prefix: tuple[str, str] = ("left_foot", "right_foot")
    leg_joints: tuple[str, ...] = LEG_JOINTS
    standing_pose: tuple[tuple[str, float], ...] = G1_STANDING_POSE
    standing_height: float = 0.76
    action_scale: float = 0.25
    action_clip: float = 10.0
    gains: tuple[JointGroupGains, ...] = G1_GAINS


@dataclass(frozen=True)
class RewardScales:
    """Table 1 of the paper: one scale per reward term.

    As in legged_gym (and HOMIE, the paper's baseline code), every scale is multiplied by the control
    period dt = 0.02 s when the reward is computed, so a step's reward is ``sum_i scale_i * term_i *
    dt`` and an episode's return is insensitive to the control rate. The tracking terms use
    ``exp(-(cmd - x)^2 / sigma)``; ``tracking_sigma = 0.25`` (vx) is the paper's ``e^{-4(...)^2}``.
    ``termination`` is not in Table 1: it is paid once when an episode ends by a fall (not by timeout).

    Deviation from the letter of Table 1, for its intent (the commands must be tracked): the lateral,
    yaw-rate and base-height terms have kernels of their own, sharp enough to matter over their
    command ranges. Table 1's ``e^{-4 (h_cmd - h)^2}`` is flat over the height range: a 3 cm error costs
    0.4 % of the term, and the first policies shipped with it held the pelvis at 0.754-0.766 m whether
    0.70 or 0.73 m was commanded. The same kernel on vy gave 63-69 % of a 0.3 m/s command (a 0.1 m/s
    error cost 4 % of the term). With the sigmas below, a 3 cm height error costs 16 % of the term and
    a 14 cm one 98 %; a 0.1 m/s lateral error 18 %; a 0.1 rad/s yaw-rate error 10 %.

    Changes from Table 1 (the paper calls it "the main reward settings", so HOMIE's code, which it
    builds on, has more terms), each for learning speed on a 10-minute budget:

    * ``feet_air_time`` 1.0 instead of 0.05: paid once per touchdown and multiplied by dt, 0.05 is
      about 1e-4 per step, three orders of magnitude below the tracking terms; 1.0 is legged_gym's
      default for the same term, enough to favour stepping over shuffling.
    * ``action_rate`` (``|a_t - a_(t-1)|^2``, -0.01) and ``hip_deviation`` (``sum (q - q_stand)^2``
      over ``deviation_joints``, -1.0) from unitree_rl_gym's G1 config (its ``action_rate`` and
      ``hip_pos``), the legged_gym lineage of HOMIE: smooth targets and legs that neither splay nor
      twist while the gait forms.
    * ``gait_contact`` (0.18) and ``feet_phase`` (2.0): only with ``GaitConfig.clock`` (on by
      default), see there.
    * ``air_time_target`` 0.3 s instead of legged_gym's 0.5 s: the clock's swing lasts 0.36 s
      (``(1 - stance_fraction) * period_s``), which a 0.5 s target would penalise at every touchdown;
      the shuffle of the first H200 run (swings under 0.1 s) still pays.
    """

    track_lin_vel_x: float = 1.5
    track_lin_vel_y: float = 1.0
    track_ang_vel_z: float = 2.5
    base_height: float = 2.5
    torques: float = -2.5e-6
    lin_vel_z: float = -0.5
    orientation: float = -1.5
    ang_vel_xy: float = -0.025
    self_collisions: float = -1.0
    foot_slip: float = -0.25
    feet_air_time: float = 1.0
    action_rate: float = -0.01
    hip_deviation: float = -1.0
    noise_penalty: float = -4.0
    gait_contact: float = 0.18
    feet_phase: float = 2.0
    termination: float = -100.0
    tracking_sigma: float = 0.25
    lateral_tracking_sigma: float = 0.05
    yaw_tracking_sigma: float = 0.1
    height_tracking_sigma: float = 0.005
    air_time_target: float = 0.3
    deviation_joints: tuple[str, ...] = ("hip_roll", "hip_yaw")
    """Leg joints (name substrings) whose offset from the standing pose ``hip_deviation`` penalises."""

    LEGACY_DEFAULTS: ClassVar[dict[str, Any]] = {
        "lateral_tracking_sigma": 0.25,
        "yaw_tracking_sigma": 0.25,
        "height_tracking_sigma": 0.25,
    }
    """Files written before the per-term kernels existed used Table 1's sigma for every tracking term."""


@dataclass(frozen=True)
class GaitConfig:
    """An optional gait clock, as unitree_rl_gym and mujoco_playground train the G1; not in the paper.

    With ``clock`` on, each leg has a phase ``phi = (t / period + offset) mod 1`` (t: time since the
    episode started; offset 0 for the left leg, 0.5 for the right), the policy observes
    ``sin(2 pi phi_left), cos(2 pi phi_left)`` (between the last action and the command), and two reward
    terms join Table 1:

    * ``gait_contact`` (unitree_rl_gym's ``contact``): per foot 1 when its contact state matches its
      phase (stance while ``phi < stance_fraction``).
    * ``feet_phase`` (mujoco_playground's G1 ``feet_phase``): ``exp(-sum_feet (h_foot - h_target(phi))^2
      / height_sigma)`` with ``h_foot`` the lowest sole corner and ``h_target`` 0 in stance and a smooth
      rise to ``swing_height`` in the first half of swing (``qw_warp.kernels.gait.swing_target_height``).

    The clock shapes timing and lift, never the landing. With ``free_descent`` (the default) a foot in
    the second half of its swing (from the apex to touchdown) adds nothing to ``feet_phase``'s error,
    whatever its height, so how fast a foot comes down is priced by Eq. 12 alone, and only in the
    variants that have it: ``tests/test_env.py`` checks that the clock's reward is the same for landings
    at any speed. Without it (files written before 2026-12-16) the target also descended smoothly to the
    ground with zero vertical velocity at touchdown, which rewarded every variant, the baseline
    included, for landing softly.

    Why a clock at all: without it the first 16-minute H200 run shuffled (about 11 touchdowns per second
    per foot, the soles never clear the ground), which makes touchdown figures meaningless. The dense
    ``feet_phase`` term pays for lift in every swing, so a shuffling foot that never leaves the ground
    pays for it. ``height_sigma`` keeps mujoco_playground's ratio to the squared swing height (0.01 /
    0.15^2 = 0.44): a foot left on the ground at the apex earns exp(-0.07^2 / 0.002) = 0.09 of the term.
    The clock runs under every command, so a zero velocity command asks for stepping in place (as in
    unitree_rl_gym). It is identical in all three variants; ``--env.gait.no-clock`` gives the paper's
    observation and rewards.

    ``k_relief`` scales both gait terms by ``1 - k_relief * K``. It is 0 (off): K must reach the reward
    only through Eq. 12, so that the variants differ in Eq. 12 and nothing else. The policies shipped
    before 2026-12-16 trained with 0.5.
    """

    clock: bool = True
    period_s: float = 0.8
    stance_fraction: float = 0.55
    swing_height: float = 0.07
    height_sigma: float = 0.002
    free_descent: bool = True
    k_relief: float = 0.0

    LEGACY_DEFAULTS: ClassVar[dict[str, Any]] = {"k_relief": 0.0, "free_descent": False}


@dataclass(frozen=True)
class NoisePenaltyConfig:
    """The paper's noise penalty (Eq. 12) and its virtual compliance command K (Section 2.4).

    Attributes:
        velocity_source: ``corners`` uses the fastest-descending of the four sole corners (Eq. 2) and the
            lowest corner's height (the proposed method); ``com`` uses the foot body's centre-of-mass
            velocity and the centre of mass's height above the ground (the ablation: the corner model
            removed from Eq. 12 altogether).
        h_max: foot clearance (m) above which the penalty weight is zero; w = (1 - h/h_max)^2 below.
        k_mode: ``uniform`` resamples K ~ U[k_min, k_max] at every reset; ``fixed`` uses k_fixed.
        k_min: lower end of the K range.
        k_max: upper end of the K range.
        k_fixed: K when ``k_mode == "fixed"``.
        contact_force_threshold: normal force (N) above which a foot counts as in contact.
        touchdown_min_air_s: every contact onset (the force crossing the threshold from below) is an
            impact event. One that follows at least this long (s, rounded to physics substeps, at least
            one) below the threshold is a *touchdown* after a swing, which also pays the air-time
            reward; a shorter gap makes it a *re-contact* within stance (a sole that pivots at push-off
            and slaps back, the paper's "toe first touching the ground followed by rapid heel
            tapping"). The evaluation reports both kinds and their pool (``qw_warp.evaluation.evaluate``).
        impact_window_s: the peak force and the impulse (integral of the normal force, N s) of an impact
            event are taken over this long after its onset (s, rounded to physics substeps), or until the
            foot's next onset if that comes sooner. 20 ms covers the force rise of a landing at the
            training step (5 ms) and at the stiff-contact reference's 1 ms step.
        k_curriculum: open the K range as the policy earns it instead of from the first iteration
            (off by default: the controlled comparison of the variants samples K as the paper does,
            K ~ U[0, 1] from the first iteration for ``quiet`` and K = 1 for ``ablation``).
            A level L in [0, 1] scales the range: K ~ U[k_min, k_min + L (k_max - k_min)] (uniform) or
            K = L k_fixed (fixed). Training starts at L = 0 and raises L by ``k_curriculum_step``
            after every iteration in which the worlds in the upper half of the current K range track
            the vx command at ``k_curriculum_tracking`` or better (mean of exp(-(vx_cmd - vx)^2 /
            sigma), 1 = perfect, about 0.54 for a robot that stands still under the command ranges)
            and at most ``k_curriculum_fall_rate`` of the episodes that ended were falls. Not in the
            paper. Why: with K ~ U[0, 1] from the start, a run on an H200 (docs/BENCHMARKS.md) learned
            to walk at K < 0.5 and to stand still at K >= 0.5, where standing is free of the penalty,
            before it could walk at all; the curriculum lets the gait exist before quietness is asked
            of it. The level is saved with every checkpoint; evaluation always uses the full range.
        k_curriculum_step: level increase per iteration that passes the gate. 0.05: with 0.02 the
            first shipped ``quiet`` run (docs/RESULTS.md) passed the gate in about one iteration of
            eight and reached the full range only at iteration 700 of 772, so high K was barely
            trained; 0.05 needs 20 passes instead of 50.
        k_curriculum_tracking: vx-tracking score the upper-K worlds need for the level to rise. 0.65 is
            exp(-0.33^2 / 0.25), a robot within about 0.33 m/s of its commands, well above one that
            stands (about 0.54). The first H200 run's tracking over all worlds reached only 0.69 after
            16 minutes, so 0.7 risked a level that never rises within a 10-minute run; the gate still
            stops the level wherever the upper-K worlds fall back towards standing.
        k_curriculum_fall_rate: largest fraction of ended episodes that may be falls.
        scale_ramp_iterations: Eq. 12's scale rises linearly over the first this many PPO iterations
            (iteration i, counted from 1, pays ``min(1, i / scale_ramp_iterations)`` of it); 0: the full
            scale from the first iteration, as in the paper. Not in the paper. It is a field of the
            penalty, so ``quiet`` and ``ablation`` share one schedule and still differ in Eq. 12's input
            alone (the baseline's scale is 0, so the schedule does nothing there). Why it exists: if the
            high-K worlds learn to stand still, where standing is free of the penalty, before a gait
            exists, a ramp lets the gait form first under a schedule that is the same in every variant,
            unlike the K curriculum, whose gate follows each run's own tracking.
    """

    velocity_source: Literal["corners", "com"] = "corners"
    h_max: float = 0.1
    k_mode: Literal["uniform", "fixed"] = "uniform"
    k_min: float = 0.0
    k_max: float = 1.0
    k_fixed: float = 1.0
    contact_force_threshold: float = 1.0
    touchdown_min_air_s: float = 0.01
    impact_window_s: float = 0.02
    k_curriculum: bool = False
    k_curriculum_step: float = 0.05
    k_curriculum_tracking: float = 0.65
    k_curriculum_fall_rate: float = 0.1
    scale_ramp_iterations: int = 0

    LEGACY_DEFAULTS: ClassVar[dict[str, Any]] = {"k_curriculum": False, "touchdown_min_air_s": 0.0}
    """Files written before these fields existed sampled the full K range from the start and counted
    every contact onset as a touchdown (for the air-time reward)."""


@dataclass(frozen=True)
class CommandConfig:
    """Ranges of c_cmd = [vx, vy, yaw rate, base height, K] (Eq. 3, Section 2.4).

    Velocities are in the base frame (m/s, rad/s), the height is the pelvis height above the ground
    (m). Velocity and height commands are resampled every ``resample_interval_s`` within an episode;
    K only at reset (Section 2.4). With probability ``standing_probability`` the velocity command is 0.

    The lateral and yaw ranges reach past the rates a user is promised (0.3 m/s, 0.5 rad/s), so that
    those lie inside the trained range rather than at its edge; the height range spans 0.14 m, from a
    deep crouch (0.62 m) to the standing pose (0.76 m). ``nominal_base_height`` is the height command
    a deployment or evaluation uses when it has no other (written to ``policy.json``).
    """

    vx: tuple[float, float] = (-0.5, 1.0)
    vy: tuple[float, float] = (-0.4, 0.4)
    yaw_rate: tuple[float, float] = (-0.8, 0.8)
    base_height: tuple[float, float] = (0.62, 0.76)
    nominal_base_height: float = 0.72
    resample_interval_s: float = 10.0
    standing_probability: float = 0.1

    LEGACY_DEFAULTS: ClassVar[dict[str, Any]] = {"nominal_base_height": 0.73}
    """Files written before the field existed were evaluated at the middle of their height range
    (0.73 m of 0.70-0.76 m)."""


@dataclass(frozen=True)
class RandomizationConfig:
    """Domain randomisation, each part switchable.

    Attributes:
        friction: randomise the sole friction per episode.
        friction_range: sliding friction coefficient range of the foot capsules.
        added_mass: add a random mass (kg) to the pelvis per episode.
        added_mass_range: added mass range (kg).
        push: push the robot at random intervals.
        push_interval_s: mean interval between pushes (s); each interval is drawn from
            U[0.5, 1.5] times it.
        push_force: largest horizontal force (N) of a push, applied at the pelvis in the world frame
            for ``push_duration_s``; magnitude ~ U[0, push_force], direction uniform. A 100 N push for
            0.5 s (50 N s, about 1.5 m/s on the 33 kg robot) is the disturbance the evaluation tests
            robustness with (``scripts/evaluate.py``); 150 N for up to 0.6 s covers it with margin.
        push_duration_s: range of a push's duration (s), rounded to control steps.
        push_velocity: largest horizontal velocity change (m/s per axis) applied at once at the start
            of a push, on top of the force (0: none). Policies shipped before 2026-12-16 trained with
            kicks of 0.5 m/s and no force, which left the quiet policy falling 7 times in 10 under
            a 100 N, 0.5 s push from its right.
        init_joint_noise: uniform noise (rad) on the leg joints at reset.
    """

    friction: bool = True
    friction_range: tuple[float, float] = (0.4, 1.2)
    added_mass: bool = True
    added_mass_range: tuple[float, float] = (-1.0, 3.0)
    push: bool = True
    push_interval_s: float = 8.0
    push_force: float = 150.0
    push_duration_s: tuple[float, float] = (0.1, 0.6)
    push_velocity: float = 0.0
    init_joint_noise: float = 0.05

    LEGACY_DEFAULTS: ClassVar[dict[str, Any]] = {"push_force": 0.0, "push_duration_s": (0.0, 0.0)}
    """Files written before force pushes existed only kicked the base (``push_velocity``)."""


@dataclass(frozen=True)
class ObservationConfig:
    """Observation scales, noise and history (Eq. 3).

    ``o_t = [w * s_w, g, (q - q_stand) * s_q, qdot * s_qd, a_(t-1), c_cmd * s_cmd]`` with the base
    angular velocity ``w`` and gravity direction ``g`` in the base frame, ``q``/``qdot`` of the 12 leg
    joints. Noise is uniform in ``[-n, n]`` per element (in unscaled units) when enabled.
    """

    history_length: int = 6
    ang_vel_scale: float = 0.25
    joint_pos_scale: float = 1.0
    joint_vel_scale: float = 0.05
    command_scale: tuple[float, float, float, float, float] = (2.0, 2.0, 0.25, 2.0, 1.0)
    noise: bool = True
    ang_vel_noise: float = 0.2
    gravity_noise: float = 0.05
    joint_pos_noise: float = 0.01
    joint_vel_noise: float = 1.5


@dataclass(frozen=True)
class TerminationConfig:
    """Episode end: timeout, or a fall (pelvis too low, or tilted more than ``max_tilt`` rad)."""

    episode_length_s: float = 20.0
    min_base_height: float = 0.45
    max_tilt: float = 1.0


@dataclass(frozen=True)
class EnvConfig:
    """The whole environment."""

    sim: SimConfig = field(default_factory=SimConfig)
    robot: RobotConfig = field(default_factory=RobotConfig)
    rewards: RewardScales = field(default_factory=RewardScales)
    noise_penalty: NoisePenaltyConfig = field(default_factory=NoisePenaltyConfig)
    gait: GaitConfig = field(default_factory=GaitConfig)
    commands: CommandConfig = field(default_factory=CommandConfig)
    randomization: RandomizationConfig = field(default_factory=RandomizationConfig)
    observations: ObservationConfig = field(default_factory=ObservationConfig)
    termination: TerminationConfig = field(default_factory=TerminationConfig)

    LEGACY_DEFAULTS: ClassVar[dict[str, Any]] = {"gait": GaitConfig(clock=False)}
    """Files written before the gait clock existed (``configs.serialize.from_dict``) had none."""
