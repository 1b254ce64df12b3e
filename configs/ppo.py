"""PPO hyperparameters (paper Section 2.2) with rsl_rl-like defaults."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar, Literal


@dataclass(frozen=True)
class PPOConfig:
    """Rollout, optimisation, loss (Eq. 11) and network settings of the learner."""

    num_steps: int = 24
    """``T``: control steps per world collected in one rollout before each update."""

    rollout: Literal["host_loop", "scan"] = "host_loop"
    """How the ``num_steps`` control steps of a rollout are driven. ``host_loop``: one jitted call per
    step (policy and env step) from a Python loop, then one jitted update; ``scan``: the whole
    iteration, rollout and update, in one jitted ``lax.scan`` program. Both compute the same iteration
    (``tests/test_ppo_learns.py``). Why ``host_loop`` is the default: on an H200 (docs/BENCHMARKS.md,
    2026-12-16) the same JAX-driven env step ran at 514 k env steps/s, 89 % of the raw physics, from
    a Python loop and at 248 k (43 %) inside ``lax.scan``; fully unrolling the scan did not help (242 k),
    so the cost is in calling the Warp callable from inside one XLA program, not in XLA's while loop."""

    num_epochs: int = 5
    """Passes over the rollout per iteration."""

    num_minibatches: int = 4
    """Minibatches per epoch; must divide ``num_steps``: each minibatch takes ``num_steps /
    num_minibatches`` steps of every world (stratified by world, see ``qw_warp.agents.ppo``)."""

    clip_epsilon: float = 0.2
    """``epsilon`` of the clipped ratio (Eq. 6), also the value-clipping range when ``clip_value_loss``."""

    gamma: float = 0.99
    """Discount factor ``gamma`` (Eq. 8)."""

    gae_lambda: float = 0.95
    """GAE ``lambda`` (Eq. 8)."""

    learning_rate: float = 1e-3
    """Initial Adam learning rate (the only one when ``lr_schedule == "fixed"``)."""

    lr_schedule: Literal["adaptive", "fixed"] = "adaptive"
    """``"adaptive"``: rsl_rl's KL rule adjusts the rate per minibatch; ``"fixed"``: constant rate."""

    desired_kl: float = 0.01
    """Target KL(old || new) per minibatch for the adaptive schedule."""

    max_grad_norm: float = 1.0
    """Global gradient-norm clip applied before Adam."""

    value_coef: float = 1.0
    """``c_v`` in Eq. 11, weight of the value loss (Eq. 9)."""

    clip_value_loss: bool = True
    """Clip the new value to ``old value +- clip_epsilon`` and take the larger squared error (rsl_rl)."""

    entropy_coef: float = 0.01
    """``c_e`` in Eq. 11. ``L_entropy = -E[entropy]`` (Eq. 10) enters with ``+c_e``, so a positive
    coefficient rewards a wider policy: the loss contains ``-c_e * E[entropy]``."""

    estimator_coef: float = 1.0
    """``c_est`` in Eq. 11, weight of the velocity-estimation MSE (Eq. 4)."""

    init_action_std: float = 0.5
    """Initial standard deviation of the Gaussian policy (state-independent, learned as log-std).

    0.5, not rsl_rl's 1.0. Why: with 1.0 (0.25 rad of PD-target noise at ``action_scale`` 0.25) the
    exploration noise, not the policy, set what the feet did in training. In the 7-minute ``quiet`` run
    of 2026-12-16 (H200, 8192 worlds) the std was still 0.95 at iteration 559, the mean
    fastest-descending corner speed over all training steps was 0.66 m/s, the feet touched down 4.7
    times per second and vx tracking scored 0.68; Eq. 12 then mostly priced the noise. Started at 0.5,
    the next run (same recipe otherwise) had at iteration 559 a std of 0.24, 0.24 m/s, 1.4 touchdowns
    per second and 0.94, and opened the K curriculum fully by iteration 300 instead of reaching 0.75 at
    559 (docs/BENCHMARKS.md). The entropy bonus is unchanged; the std still falls under the reward
    (0.18 at iteration 1496)."""

    max_action_std: float | None = 1.0
    """Cap on each dimension's standard deviation (``None``: uncapped, as in rsl_rl). Why: in a 16-min
    H200 run uncapped, the entropy bonus grew the ankle-roll std to 8 (2 rad of PD-target noise at
    ``action_scale`` 0.25, the joint's range is +-0.26 rad) while every other joint's fell to 0.14-0.43:
    an action the reward barely sees has nothing to oppose ``+c_e * entropy``, and its noise slams the
    ankle against its limits in every training step."""

    LEGACY_DEFAULTS: ClassVar[dict[str, Any]] = {"max_action_std": None, "normalize_commands": True}
    """Files written before these fields existed trained uncapped, with running statistics on the
    commands."""
    RETIRED_FIELDS: ClassVar[frozenset[str]] = frozenset({"rollout_unroll"})
    """Fields of earlier versions that changed only the speed of a run, not what it computes; a saved
    config that has them still loads, and they are ignored."""

    latent_dim: int = 16
    """Size of the estimator's dynamic latent ``z_t``."""

    encoder_hidden: tuple[int, ...] = (256, 256)
    """Hidden widths of the Estimator Encoder MLP (ELU)."""

    actor_hidden: tuple[int, ...] = (512, 256, 256)
    """Hidden widths of the actor MLP (ELU)."""

    critic_hidden: tuple[int, ...] = (512, 256, 256)
    """Hidden widths of the critic MLP (ELU)."""

    normalize_observations: bool = True
    """Normalise policy and privileged observations with running mean/variance (frozen within an
    iteration, updated from each rollout)."""

    normalize_commands: bool = False
    """Normalise the command part of the observations (vx, vy, yaw rate, base height, K, already scaled
    by ``ObservationConfig.command_scale`` to about [-2, 2]) with the running statistics too. Off: the
    commands enter the networks as they are (the trainer pins their statistics to mean 0, variance 1).
    Why: the K curriculum changes K's distribution through the run, and running statistics, dominated
    by the early iterations, move the meaning of every K value with it. In the first H100 run of the
    curriculum (docs/RESULTS.md), K was 0 for 300 of 772 iterations. At the end, its statistics (mean
    0.16, std 0.24) turned K = 1 into a +3.3 sigma input that the policy had seen for fewer than 100
    iterations. Known command ranges need no running statistics (legged_gym scales them by hand)."""

    normalizer_epsilon: float = 1e-2
    """Added to the running standard deviation before dividing (as rsl_rl's EmpiricalNormalization)."""

    observation_clip: float | None = 5.0
    """Clip normalised observations to ``[-clip, clip]``; ``None`` disables clipping."""

    matmul_precision: Literal["default", "high", "highest"] = "default"
    """``jax.default_matmul_precision`` used while tracing the training iteration ("default" allows TF32
    on GPUs)."""
