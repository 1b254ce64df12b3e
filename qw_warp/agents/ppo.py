"""One PPO training iteration (paper Section 2.2), as pure jit-able functions.

Read :func:`make_iteration_parts` top to bottom: ``act`` (one control step of every world), then
``learn``: observation statistics, GAE (Eq. 8), then ``num_epochs x num_minibatches`` gradient steps
on Eq. 11 (nested ``lax.scan`` over shuffled minibatches) with rsl_rl's KL-adaptive learning rate.
The ``T`` steps of a rollout are driven either from a Python loop, one jitted ``act`` per step
(:class:`HostLoopIteration`, the default, twice as fast on the GPU), or by ``lax.scan`` inside one
jitted function (:func:`make_train_iteration`); both compute the same iteration.

Minibatches are stratified by world (:func:`stratified_minibatches`): in every epoch each world
shuffles its own ``T`` steps and hands ``T / num_minibatches`` of them to each minibatch, so every
minibatch holds the same number of samples of every world.

Several runs (a batch, ``qw_warp.training.train``): every field of the learner carries a leading run
axis ``[R, ...]`` and the iteration is ``jax.vmap``-ed over it, each run acting on and learning from its
own worlds only (run ``r`` owns worlds ``r N ... (r + 1) N - 1`` of the env's batch, which steps all
``R N`` worlds at once). A run's world keys are folded with its index within the run, so a run in a
batch computes what it computes alone, up to float rounding. One run is the case ``R = 1``.

Several devices: with ``axis_name`` the iteration runs under ``jax.shard_map``, each device holding
an equal share of the worlds (``qw_warp.training.distributed``). It then computes what one device holding all
worlds computes, up to float rounding: a world's action noise and minibatch order come from keys folded
with its *global* index (``collectives.world_keys``), so a global minibatch is the union of the
per-device ones and, all being equally large, ``pmean`` of the per-device gradients is the gradient of
the global minibatch (clipped by its global norm after the average); advantage normalisation, the
observation statistics, the KL of the adaptive learning rate and every metric are reduced over all
devices. Parameters, optimiser state, normalisers and RNG stay identical on every device.

Gradient flow: Eq. 11 is minimised end to end. The estimator output ``[v_hat, z]`` feeds the actor, so
the surrogate gradient reaches the Estimator Encoder through both ``v_hat`` and ``z``, and the estimator
loss (Eq. 4) additionally supervises ``v_hat``. The critic shares no parameters with the actor side;
the entropy term acts on the state-independent log-std only.

Normalisation: one rollout acts with the statistics the iteration started with, and the update uses
those same statistics, so the first minibatch sees a ratio of exactly 1; the statistics merged from this
rollout take effect from the next iteration.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple, TypeVar

import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax import struct
from jax.sharding import Mesh
from jax.sharding import PartitionSpec as P

from configs.ppo import PPOConfig
from qw_warp.agents.collectives import (
    cross_device_max,
    cross_device_mean,
    cross_device_sum,
    device_count,
    global_mean,
    world_keys,
)
from qw_warp.agents.losses import adaptive_learning_rate, compute_gae, normalize_advantages, ppo_loss
from qw_warp.agents.networks import ActorCritic, ActorCriticParams, make_actor_critic
from qw_warp.agents.normalizer import NormalizerState, init_normalizer, update_normalizer
from qw_warp.errors import ConfigError
from qw_warp.sim.transition import EnvStep

EnvState = TypeVar("EnvState")
Metrics = dict[str, jax.Array]


class TrainState(struct.PyTreeNode):
    """Everything the learner carries from one iteration to the next.

    Of a batch of ``R`` runs (:func:`stack_runs`): every field but ``networks`` and ``last_step`` has a
    leading run axis ``[R, ...]``, and ``last_step`` holds every run's worlds, run-major ``[R N, ...]``
    (as the env steps them)."""

    networks: ActorCritic = struct.field(pytree_node=False)
    """Static network structure (hashable, part of the jit cache key)."""
    params: ActorCriticParams
    """Encoder, actor and critic variables."""
    opt_state: optax.OptState
    """Adam state under ``optax.inject_hyperparams`` (its ``learning_rate`` mirrors the field below)."""
    obs_normalizer: NormalizerState
    """Statistics of the policy observation, ``[n_obs]`` features, applied to every history frame."""
    privileged_normalizer: NormalizerState
    """Statistics of the critic observation, ``[n_priv]`` features."""
    rng: jax.Array
    """Key for action sampling and minibatch shuffling (the same on every device)."""
    learning_rate: jax.Array
    """``[]`` current learning rate (changed by the KL rule when ``lr_schedule == "adaptive"``)."""
    iteration: jax.Array
    """``[]`` int32 number of completed iterations."""
    env_steps: jax.Array
    """``[]`` float32 number of world steps collected (float: int32 would wrap at 2^31, and JAX has no
    int64 by default; exact as long as the per-iteration ``T * B`` is, accurate to ~1e-7 beyond)."""
    last_step: EnvStep
    """The latest env output: its ``history``, ``privileged`` and ``base_velocity`` are the state the
    next action is taken from. The only per-world field (split over the devices, see
    :func:`train_state_specs`)."""


class Transition(NamedTuple):
    """One rollout step for ``B`` worlds; stacked to ``[T, B, ...]`` by the rollout scan."""

    history: jax.Array
    """``[B, H, n_obs]`` raw history the action was taken from."""
    privileged: jax.Array
    """``[B, n_priv]`` raw critic observation of that state."""
    base_velocity: jax.Array
    """``[B, 3]`` true base velocity of that state (estimator target)."""
    actions: jax.Array
    """``[B, A]`` sampled actions (sent to the env unclipped)."""
    action_mean: jax.Array
    """``[B, A]`` policy mean at sampling time."""
    values: jax.Array
    """``[B]`` ``V(s_t)`` at sampling time."""
    reward: jax.Array
    """``[B]`` reward of the step."""
    done: jax.Array
    """``[B]`` episode ended (fall or timeout)."""
    timeout: jax.Array
    """``[B]`` episode ended by the time limit."""
    reward_terms: jax.Array
    """``[B, n_terms]`` per-term rewards."""
    info: jax.Array
    """``[B, n_info]`` per-world statistics."""


class Minibatch(NamedTuple):
    """Samples of a rollout, ``[T, B, ...]`` (or ``[M, T / M * B, ...]`` once split into minibatches)."""

    history: jax.Array
    privileged: jax.Array
    base_velocity: jax.Array
    actions: jax.Array
    action_mean: jax.Array
    values: jax.Array
    advantages: jax.Array
    returns: jax.Array


def validate_config(config: PPOConfig) -> None:
    """Raise ``ConfigError`` unless the minibatches split every world's ``T`` steps evenly and the
    rollout is a known one."""
    if config.rollout not in ("host_loop", "scan"):
        raise ConfigError(f"--ppo.rollout must be host_loop or scan, got {config.rollout!r}")
    if config.num_minibatches < 1 or config.num_steps % config.num_minibatches:
        raise ConfigError(
            f"--ppo.num-minibatches {config.num_minibatches} must divide --ppo.num-steps {config.num_steps} "
            "(every minibatch takes num_steps / num_minibatches steps of every world)"
        )


def stratified_minibatches(
    samples: Minibatch, key: jax.Array, num_minibatches: int, axis_name: str | None = None
) -> Minibatch:
    """Split ``[T, B, ...]`` samples into ``num_minibatches`` minibatches ``[M, T / M * B, ...]``.

    World ``w`` (global index) permutes its ``T`` steps with the key ``fold_in(key, w)``; minibatch
    ``m`` takes steps ``m T / M ... (m + 1) T / M - 1`` of that permutation from every world. So each
    minibatch sees every world equally often (a stratified sample of the rollout, where rsl_rl shuffles
    all ``T * B`` samples together), and the minibatch of one device holding all worlds is the union of
    the minibatches of devices holding a share each.

    Args:
        samples: rollout samples, leading axes ``[T, B]``.
        key: the epoch's key (the same on every device).
        num_minibatches: ``M``, dividing ``T``.
        axis_name: mesh axis the worlds are split over, or ``None`` for one device.
    """
    num_steps, num_worlds = samples.advantages.shape
    order = jax.vmap(lambda k: jax.random.permutation(k, num_steps))(world_keys(key, num_worlds, axis_name))
    steps, worlds = order.T, jnp.arange(num_worlds)  # [T, B]: world b's j-th step is steps[j, b]

    def split(x: jax.Array) -> jax.Array:
        return x[steps, worlds].reshape(num_minibatches, -1, *x.shape[2:])

    return jax.tree.map(split, samples)


def train_state_specs(train_state: TrainState, axis_name: str) -> TrainState:
    """``shard_map`` specs of a ``TrainState``: the learner replicated, ``last_step`` split by world."""
    return jax.tree.map(lambda _: P(), train_state).replace(last_step=P(axis_name))


def make_optimizer(config: PPOConfig) -> optax.GradientTransformation:
    """Adam after global-norm clipping, with the learning rate injectable at run time."""

    def adam_with_clipping(learning_rate: float) -> optax.GradientTransformation:
        return optax.chain(optax.clip_by_global_norm(config.max_grad_norm), optax.adam(learning_rate))

    return optax.inject_hyperparams(adam_with_clipping)(learning_rate=config.learning_rate)


def init_train_state(
    rng: jax.Array,
    config: PPOConfig,
    n_obs: int,
    history_len: int,
    n_priv: int,
    n_actions: int,
    first_step: EnvStep,
) -> TrainState:
    """Fresh networks, optimiser and normalisers, ready to act from ``first_step``.

    ``first_step`` is the env's reset output; every field must have the shape and dtype that
    ``env_step`` returns, since it becomes the initial carry of the rollout scan.

    Raises:
        ValueError: if ``first_step``'s shapes disagree with the sizes given.
        ConfigError: if ``config.num_minibatches`` does not divide ``config.num_steps``.
    """
    validate_config(config)
    n_envs = first_step.obs.shape[0]
    expected = {
        "history": (n_envs, history_len, n_obs),
        "privileged": (n_envs, n_priv),
        "base_velocity": (n_envs, 3),
    }
    for name, shape in expected.items():
        if getattr(first_step, name).shape != shape:
            raise ValueError(
                f"first_step.{name} has shape {getattr(first_step, name).shape}, expected {shape}"
            )
    networks = make_actor_critic(config, n_actions)
    params_rng, rng = jax.random.split(rng)
    params = networks.init(params_rng, history_len, n_obs, n_priv)
    return TrainState(
        networks=networks,
        params=params,
        opt_state=make_optimizer(config).init(params),
        obs_normalizer=init_normalizer(n_obs),
        privileged_normalizer=init_normalizer(n_priv),
        rng=rng,
        learning_rate=jnp.asarray(config.learning_rate, jnp.float32),
        iteration=jnp.zeros((), jnp.int32),
        env_steps=jnp.zeros((), jnp.float32),
        last_step=first_step,
    )


def stack_runs(states: list[TrainState]) -> TrainState:
    """One ``TrainState`` of a batch from the runs' own (:func:`init_train_state` each, with the same
    networks): learner fields stacked along a new run axis, the last steps joined run-major."""
    learners = [s.replace(last_step=None) for s in states]
    stacked = jax.tree.map(lambda *x: jnp.stack(x), *learners)
    last = jax.tree.map(lambda *x: jnp.concatenate(x), *(s.last_step for s in states))
    return stacked.replace(last_step=last)


def num_runs(train_state: TrainState) -> int:
    """``R``, the runs of a batch's ``TrainState``."""
    return int(train_state.iteration.shape[0])


def run_state(train_state: TrainState, run: int) -> TrainState:
    """Run ``run``'s own ``TrainState`` out of a batch's (host or device arrays)."""
    runs = num_runs(train_state)
    last = jax.tree.map(lambda x: _per_run(x, runs)[run], train_state.last_step)
    learner = jax.tree.map(lambda x: x[run], train_state.replace(last_step=None))
    return learner.replace(last_step=last)


def _per_run(x: jax.Array, runs: int) -> jax.Array:
    """``[R N, ...]`` per-world values as ``[R, N, ...]``."""
    return x.reshape(runs, x.shape[0] // runs, *x.shape[1:])


def _joined(x: jax.Array) -> jax.Array:
    """``[R, N, ...]`` as ``[R N, ...]``."""
    return x.reshape(-1, *x.shape[2:])


def _set_learning_rate(
    opt_state: optax.InjectStatefulHyperparamsState, learning_rate: jax.Array
) -> optax.InjectStatefulHyperparamsState:
    """Write ``learning_rate`` into an ``inject_hyperparams`` state."""
    return opt_state._replace(hyperparams={**opt_state.hyperparams, "learning_rate": learning_rate})


class PinnedFeatures(NamedTuple):
    """``[D]`` bool masks of the features that bypass the running normalisers (``None``: none)."""

    policy: np.ndarray | None
    """Over the policy observation (the last axis of the history)."""
    privileged: np.ndarray | None
    """Over the privileged observation."""


def _mean_metrics(stacked: Metrics) -> Metrics:
    return {name: jnp.mean(value) for name, value in stacked.items()}


class IterationParts(NamedTuple):
    """One PPO iteration in three pure pieces, for the two ways a rollout can be driven
    (``PPOConfig.rollout``): :func:`make_train_iteration` composes them with ``lax.scan`` into one
    program; :class:`HostLoopIteration` jits each and calls ``act`` from a Python loop."""

    split_rng: Callable[[jax.Array], tuple[jax.Array, jax.Array, jax.Array]]
    """``train_state.rng [R] -> (next rngs [R], step keys [T, R], update keys [R])``."""
    act: Callable[[TrainState, EnvState, EnvStep, jax.Array], tuple[EnvState, EnvStep, Transition]]
    """``(train_state, env_state, last step, step keys [R]) -> (env_state, step, transition)``: one
    control step of every world."""
    learn: Callable[[TrainState, EnvStep, Transition, jax.Array, jax.Array], tuple[TrainState, Metrics]]
    """``(train_state, last step, transitions [T, B, ...], next rngs [R], update keys [R]) ->
    (train_state, metrics [R, ...])``: statistics, GAE, the gradient steps and the metrics of every run."""


def make_iteration_parts(
    env_step_fn: Callable[[EnvState, jax.Array], tuple[EnvState, EnvStep]],
    config: PPOConfig,
    axis_name: str | None = None,
    pinned_features: PinnedFeatures | None = None,
) -> IterationParts:
    """The three pure pieces of one PPO iteration of a batch of runs (see :class:`IterationParts`):
    each run's part is the function of one run, ``jax.vmap``-ed over the run axis; the env steps every
    run's worlds in one call.

    Each traces under ``jax.default_matmul_precision(config.matmul_precision)`` itself, so the caller
    need not set it; functions used outside them (e.g. evaluation with ``policy_mean``) run at the
    caller's precision.

    Args and errors: as :func:`make_train_iteration`.
    """
    validate_config(config)
    pinned = pinned_features or PinnedFeatures(None, None)

    def split_run_rng(rng: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
        next_rng, rollout_rng, update_rng = jax.random.split(rng, 3)
        return next_rng, jax.random.split(rollout_rng, config.num_steps), update_rng

    def split_rng(rng: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
        """``[R]`` keys -> next ``[R]``, step keys ``[T, R]``, update ``[R]``."""
        next_rng, step_keys, update_rng = jax.vmap(split_run_rng)(rng)
        return next_rng, jnp.swapaxes(step_keys, 0, 1), update_rng

    def sample(
        learner: TrainState, history: jax.Array, privileged: jax.Array, key: jax.Array
    ) -> tuple[jax.Array, jax.Array, jax.Array]:
        """One run's sampled actions, policy mean and values for its worlds' observations."""
        networks, params = learner.networks, learner.params
        policy = networks.policy(params, learner.obs_normalizer, history)
        num_worlds, num_actions = policy.action_mean.shape
        noise = jax.vmap(lambda k: jax.random.normal(k, (num_actions,)))(
            world_keys(key, num_worlds, axis_name)
        )
        actions = policy.action_mean + jnp.exp(policy.action_log_std) * noise
        values = networks.value(params, learner.privileged_normalizer, privileged)
        return actions, policy.action_mean, values

    def act(
        train_state: TrainState, env_state: EnvState, last: EnvStep, keys: jax.Array
    ) -> tuple[EnvState, EnvStep, Transition]:
        """One control step of all worlds of every run with the runs' current stochastic policies."""
        with jax.default_matmul_precision(config.matmul_precision):
            runs = keys.shape[0]
            actions, action_mean, values = jax.vmap(sample)(
                train_state.replace(last_step=None),
                _per_run(last.history, runs),
                _per_run(last.privileged, runs),
                keys,
            )
            actions, action_mean, values = _joined(actions), _joined(action_mean), _joined(values)
            env_state, step = env_step_fn(env_state, actions)
            transition = Transition(
                history=last.history,
                privileged=last.privileged,
                base_velocity=last.base_velocity,
                actions=actions,
                action_mean=action_mean,
                values=values,
                reward=step.reward,
                done=step.done,
                timeout=step.timeout,
                reward_terms=step.reward_terms,
                info=step.info,
            )
            return env_state, step, transition

    def update_normalizers(
        train_state: TrainState, transitions: Transition
    ) -> tuple[NormalizerState, NormalizerState]:
        """Merge the rollout's observations into the statistics (for the next iteration)."""
        if not config.normalize_observations:
            return train_state.obs_normalizer, train_state.privileged_normalizer
        obs = transitions.history[:, :, -1]
        return (
            update_normalizer(
                train_state.obs_normalizer, obs.reshape(-1, obs.shape[-1]), axis_name, pinned.policy
            ),
            update_normalizer(
                train_state.privileged_normalizer,
                transitions.privileged.reshape(-1, transitions.privileged.shape[-1]),
                axis_name,
                pinned.privileged,
            ),
        )

    def minibatch_loss(
        params: ActorCriticParams, train_state: TrainState, old_log_std: jax.Array, batch: Minibatch
    ) -> tuple[jax.Array, Metrics]:
        """Eq. 11 on one minibatch, with the rollout's normalisation statistics."""
        networks = train_state.networks
        policy = networks.policy(params, train_state.obs_normalizer, batch.history)
        values = networks.value(params, train_state.privileged_normalizer, batch.privileged)
        return ppo_loss(
            policy.action_mean,
            policy.action_log_std,
            values,
            policy.velocity_estimate,
            batch.actions,
            batch.action_mean,
            old_log_std,
            batch.values,
            batch.advantages,
            batch.returns,
            batch.base_velocity,
            clip_epsilon=config.clip_epsilon,
            value_coef=config.value_coef,
            entropy_coef=config.entropy_coef,
            estimator_coef=config.estimator_coef,
            clip_value_loss=config.clip_value_loss,
        )

    def update(
        train_state: TrainState, samples: Minibatch, rng: jax.Array
    ) -> tuple[ActorCriticParams, optax.OptState, jax.Array, Metrics]:
        """``num_epochs`` passes of ``num_minibatches`` shuffled gradient steps each."""
        optimizer = make_optimizer(config)
        old_log_std = train_state.networks.action_log_std(train_state.params)

        def gradient_step(
            carry: tuple[ActorCriticParams, optax.OptState, jax.Array], batch: Minibatch
        ) -> tuple[tuple[ActorCriticParams, optax.OptState, jax.Array], Metrics]:
            params, opt_state, learning_rate = carry
            grads, metrics = jax.grad(minibatch_loss, has_aux=True)(params, train_state, old_log_std, batch)
            grads, metrics = cross_device_mean((grads, metrics), axis_name)
            if config.lr_schedule == "adaptive":
                learning_rate = adaptive_learning_rate(learning_rate, metrics["kl"], config.desired_kl)
            opt_state = _set_learning_rate(opt_state, learning_rate)
            updates, opt_state = optimizer.update(grads, opt_state, params)
            return (optax.apply_updates(params, updates), opt_state, learning_rate), metrics

        def epoch(
            carry: tuple[ActorCriticParams, optax.OptState, jax.Array], key: jax.Array
        ) -> tuple[tuple[ActorCriticParams, optax.OptState, jax.Array], Metrics]:
            minibatches = stratified_minibatches(samples, key, config.num_minibatches, axis_name)
            return jax.lax.scan(gradient_step, carry, minibatches)

        carry = (train_state.params, train_state.opt_state, train_state.learning_rate)
        (params, opt_state, learning_rate), metrics = jax.lax.scan(
            epoch, carry, jax.random.split(rng, config.num_epochs)
        )
        return params, opt_state, learning_rate, _mean_metrics(metrics)

    def learn_run(
        train_state: TrainState,
        last_step: EnvStep,
        transitions: Transition,
        rng: jax.Array,
        update_rng: jax.Array,
    ) -> tuple[TrainState, Metrics]:
        """Everything after one run's rollout: statistics, GAE, the update and the metrics."""
        with jax.default_matmul_precision(config.matmul_precision):
            # Running statistics of the observations, applied from the next iteration.
            obs_normalizer, privileged_normalizer = update_normalizers(train_state, transitions)

            # Advantages and value targets (Eq. 8), bootstrapped at timeouts but not at falls.
            bootstrap_value = train_state.networks.value(
                train_state.params, train_state.privileged_normalizer, last_step.privileged
            )
            advantages, returns = compute_gae(
                transitions.reward,
                transitions.values,
                bootstrap_value,
                transitions.done,
                transitions.timeout,
                config.gamma,
                config.gae_lambda,
            )

            # Epochs x minibatches of gradient steps on Eq. 11.
            samples = Minibatch(
                history=transitions.history,
                privileged=transitions.privileged,
                base_velocity=transitions.base_velocity,
                actions=transitions.actions,
                action_mean=transitions.action_mean,
                values=transitions.values,
                advantages=normalize_advantages(advantages, axis_name),
                returns=returns,
            )
            params, opt_state, learning_rate, loss_metrics = update(train_state, samples, update_rng)

            n_samples = transitions.reward.size * device_count(axis_name)
            new_state = train_state.replace(
                params=params,
                opt_state=opt_state,
                obs_normalizer=obs_normalizer,
                privileged_normalizer=privileged_normalizer,
                rng=rng,
                learning_rate=learning_rate,
                iteration=train_state.iteration + 1,
                env_steps=train_state.env_steps + n_samples,
                last_step=last_step,
            )
            episode_ends = {
                "episodes": jnp.sum(transitions.done),
                "falls": jnp.sum(transitions.done * (1.0 - transitions.timeout)),
                "timeouts": jnp.sum(transitions.timeout),
            }
            metrics = {
                **loss_metrics,
                **cross_device_sum(episode_ends, axis_name),
                "reward": global_mean(transitions.reward, axis_name),
                "reward_terms": global_mean(transitions.reward_terms, axis_name, axis=(0, 1)),
                "info": global_mean(transitions.info, axis_name, axis=(0, 1)),
                "info_max": cross_device_max(jnp.max(transitions.info, axis=(0, 1)), axis_name),
                "value": global_mean(transitions.values, axis_name),
                "return": global_mean(returns, axis_name),
                "learning_rate": learning_rate,
                "action_std": jnp.mean(jnp.exp(train_state.networks.action_log_std(params))),
            }
            return new_state, metrics

    def learn(
        train_state: TrainState,
        last_step: EnvStep,
        transitions: Transition,
        rng: jax.Array,
        update_rng: jax.Array,
    ) -> tuple[TrainState, Metrics]:
        """:func:`learn_run` of every run on its own worlds' transitions ``[T, R N, ...]``; the metrics
        come back ``[R, ...]``."""
        runs = rng.shape[0]

        def by_run(x: jax.Array) -> jax.Array:  # [T, R N, ...] -> [R, T, N, ...]
            return jnp.moveaxis(x.reshape(x.shape[0], runs, -1, *x.shape[2:]), 1, 0)

        per_run = jax.tree.map(lambda x: _per_run(x, runs), last_step)
        new_state, metrics = jax.vmap(learn_run)(
            train_state.replace(last_step=per_run),
            per_run,
            jax.tree.map(by_run, transitions),
            rng,
            update_rng,
        )
        return new_state.replace(last_step=jax.tree.map(_joined, new_state.last_step)), metrics

    return IterationParts(split_rng=split_rng, act=act, learn=learn)


def make_train_iteration(
    env_step_fn: Callable[[EnvState, jax.Array], tuple[EnvState, EnvStep]],
    config: PPOConfig,
    axis_name: str | None = None,
    pinned_features: PinnedFeatures | None = None,
) -> Callable[[TrainState, EnvState], tuple[TrainState, EnvState, Metrics]]:
    """Build ``train_iteration(train_state, env_state) -> (train_state, env_state, metrics)``: the
    ``scan`` rollout, one pure function to be ``jax.jit``-ed whole (no host synchronisation inside).

    Metrics (scalars unless noted, over the worlds of every device): ``reward`` (mean per step),
    ``reward_terms`` ``[n_terms]``, ``info`` and ``info_max`` ``[n_info]`` (rollout means and maxima
    per column: a flag such as the Warp env's overflow bits, raised in one world-step, survives only
    the maximum), ``episodes`` / ``falls`` / ``timeouts`` (counts of episode ends), ``value`` and
    ``return`` (means), the loss metrics of :func:`ppo_loss` averaged over all minibatch updates,
    ``learning_rate`` (after the update), ``action_std`` (mean over dims).

    Args:
        env_step_fn: ``(env_state, actions [B, A]) -> (env_state, EnvStep)``, pure (for the Warp env the
            state is a placeholder and the step has side effects on the simulator, in scan order). Every
            leaf of ``env_state`` is per world (leading axis ``B``), so that it can be split over devices.
        config: PPO hyperparameters.
        axis_name: the mesh axis the worlds are split over when the function runs under
            ``jax.shard_map`` (``B`` is then this device's share); ``None`` for one device.
        pinned_features: features of the policy and privileged observations that bypass the running
            normalisers (their statistics stay at mean 0, variance 1); ``None``: every feature is
            normalised.

    Raises:
        ConfigError: if ``config.num_minibatches`` does not divide ``config.num_steps``.
    """
    parts = make_iteration_parts(env_step_fn, config, axis_name, pinned_features)

    def train_iteration(train_state: TrainState, env_state: EnvState) -> tuple[TrainState, EnvState, Metrics]:
        rng, step_keys, update_rng = parts.split_rng(train_state.rng)

        def body(
            carry: tuple[EnvState, EnvStep], key: jax.Array
        ) -> tuple[tuple[EnvState, EnvStep], Transition]:
            world_state, step, transition = parts.act(train_state, *carry, key)
            return (world_state, step), transition

        (env_state, last_step), transitions = jax.lax.scan(
            body, (env_state, train_state.last_step), step_keys
        )
        new_state, metrics = parts.learn(train_state, last_step, transitions, rng, update_rng)
        return new_state, env_state, metrics

    return train_iteration


def make_sharded_train_iteration(
    env_step_fn: Callable[[EnvState, jax.Array], tuple[EnvState, EnvStep]],
    config: PPOConfig,
    mesh: Mesh,
    pinned_features: PinnedFeatures | None = None,
) -> Callable[[TrainState, EnvState], tuple[TrainState, EnvState, Metrics]]:
    """:func:`make_train_iteration` under ``jax.shard_map`` over the 1-D ``mesh``, to be ``jit``-ed.

    Takes and returns global arrays: the learner replicated, ``last_step`` and every leaf of
    ``env_state`` split by world over the mesh's devices (:func:`train_state_specs`); the metrics
    come back replicated. ``env_step_fn`` sees this device's worlds only.
    """
    (axis_name,) = mesh.axis_names
    iteration = make_train_iteration(env_step_fn, config, axis_name, pinned_features)

    def sharded_iteration(
        train_state: TrainState, env_state: EnvState
    ) -> tuple[TrainState, EnvState, Metrics]:
        specs = train_state_specs(train_state, axis_name)
        return jax.shard_map(
            iteration,
            mesh=mesh,
            in_specs=(specs, P(axis_name)),
            out_specs=(specs, P(axis_name), P()),
        )(train_state, env_state)

    return sharded_iteration


class HostLoopIteration:
    """The ``host_loop`` rollout (``PPOConfig.rollout``): the iteration of :func:`make_train_iteration`,
    with each control step one jitted call from a Python loop, then one jitted update.

    Every piece runs under ``jax.shard_map`` over the 1-D ``mesh`` and takes global arrays, as
    :func:`make_sharded_train_iteration` does, and the iteration computes what it computes: the same
    keys, the same steps in the same order, the same update. Call :meth:`compile` once (ahead of time,
    so that compilation is timed apart from training); calling the object runs one iteration.
    """

    def __init__(
        self,
        env_step_fn: Callable[[EnvState, jax.Array], tuple[EnvState, EnvStep]],
        config: PPOConfig,
        mesh: Mesh,
        pinned_features: PinnedFeatures | None = None,
    ):
        (axis_name,) = mesh.axis_names
        parts = make_iteration_parts(env_step_fn, config, axis_name, pinned_features)
        world = P(axis_name)

        def split_rng(rng: jax.Array) -> tuple[jax.Array, tuple[jax.Array, ...], jax.Array]:
            next_rng, step_keys, update_rng = parts.split_rng(rng)
            return next_rng, tuple(step_keys), update_rng  # one array per step: no slicing per call

        def act(
            train_state: TrainState, env_state: EnvState, last: EnvStep, key: jax.Array
        ) -> tuple[EnvState, EnvStep, Transition]:
            specs = train_state_specs(train_state, axis_name)
            return jax.shard_map(
                parts.act, mesh=mesh, in_specs=(specs, world, world, P()), out_specs=(world, world, world)
            )(train_state, env_state, last, key)

        def learn(
            train_state: TrainState,
            last_step: EnvStep,
            transitions: tuple[Transition, ...],
            rng: jax.Array,
            update_rng: jax.Array,
        ) -> tuple[TrainState, Metrics]:
            def stacked(
                state: TrainState,
                last: EnvStep,
                steps: tuple[Transition, ...],
                next_rng: jax.Array,
                key: jax.Array,
            ) -> tuple[TrainState, Metrics]:
                return parts.learn(state, last, jax.tree.map(lambda *x: jnp.stack(x), *steps), next_rng, key)

            specs = train_state_specs(train_state, axis_name)
            return jax.shard_map(
                stacked, mesh=mesh, in_specs=(specs, world, world, P(), P()), out_specs=(specs, P())
            )(train_state, last_step, transitions, rng, update_rng)

        self.num_steps = config.num_steps
        self._split_rng, self._act, self._learn = jax.jit(split_rng), jax.jit(act), jax.jit(learn)

    def compile(self, train_state: TrainState, env_state: EnvState) -> None:
        """Compile the three pieces for these arguments' shapes and shardings (runs nothing)."""
        split_rng, (rng, keys, update_rng) = _compile(self._split_rng, train_state.rng)
        act, (_, last, transition) = _compile(
            self._act, train_state, env_state, train_state.last_step, keys[0]
        )
        transitions = (transition,) * self.num_steps
        learn = self._learn.lower(train_state, last, transitions, rng, update_rng).compile()
        self._split_rng, self._act, self._learn = split_rng, act, learn

    def __call__(self, train_state: TrainState, env_state: EnvState) -> tuple[TrainState, EnvState, Metrics]:
        rng, step_keys, update_rng = self._split_rng(train_state.rng)
        last, transitions = train_state.last_step, []
        for key in step_keys:
            env_state, last, transition = self._act(train_state, env_state, last, key)
            transitions.append(transition)
        new_state, metrics = self._learn(train_state, last, tuple(transitions), rng, update_rng)
        return new_state, env_state, metrics


def _compile(function: Callable[..., Any], *args: object) -> tuple[jax.stages.Compiled, Any]:
    """``function`` (jitted) compiled for ``args``, with its outputs as ``ShapeDtypeStruct``s that
    carry their shardings (to lower the next piece without running this one)."""
    lowered = function.lower(*args)
    compiled = lowered.compile()
    outputs = jax.tree.map(
        lambda info, sharding: jax.ShapeDtypeStruct(info.shape, info.dtype, sharding=sharding),
        lowered.out_info,
        compiled.output_shardings,
    )
    return compiled, outputs


def compile_train_iteration(
    env_step_fn: Callable[[EnvState, jax.Array], tuple[EnvState, EnvStep]],
    config: PPOConfig,
    mesh: Mesh,
    train_state: TrainState,
    env_state: EnvState,
    pinned_features: PinnedFeatures | None = None,
) -> Callable[[TrainState, EnvState], tuple[TrainState, EnvState, Metrics]]:
    """One PPO iteration over ``mesh`` as ``config.rollout`` drives it, compiled ahead of time for
    these arguments (global arrays, see :func:`make_sharded_train_iteration`).

    Raises:
        ConfigError: as :func:`make_train_iteration`, and on an unknown ``config.rollout``.
    """
    if config.rollout == "scan":
        iteration = make_sharded_train_iteration(env_step_fn, config, mesh, pinned_features)
        return jax.jit(iteration).lower(train_state, env_state).compile()
    host_loop = HostLoopIteration(env_step_fn, config, mesh, pinned_features)
    host_loop.compile(train_state, env_state)
    return host_loop
