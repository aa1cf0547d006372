"""PPO as pure functions of a key and traced hyperparameters (PureJaxRL style).

    trainer = make_train(env, PPOConfig(num_envs=64), total_steps=1_000_000, updates_per_chunk=10)
    state, metrics = jax.jit(trainer.train)(jax.random.PRNGKey(0), HParams())

One update (thesis Algorithm 1) is: collect `n_steps` transitions from each of `num_envs` environments
-> GAE -> `n_epochs` passes of `num_minibatches` clipped-surrogate Adam steps. `train` is `init` followed by
a `lax.scan` over every update; `run_chunk` scans `updates_per_chunk` of them, so that a driver can show
progress and checkpoint between chunks (`ppo.sweep`). Since every traced value is an argument, a grid of
configurations x seeds is `jit(vmap(vmap(...)))` of the same functions.
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from typing import Any, Callable

import jax
import jax.numpy as jnp
import optax
from flax import struct

import mjx_envs
from ppo import acting, normalization
from ppo.config import HParams, PPOConfig, as_traced, validate_config
from ppo.losses import gae, ppo_loss
from ppo.networks import (
    Networks,
    PolicyParams,
    env_action,
    gaussian_entropy,
    gaussian_log_prob,
    make_networks,
    sample_action,
)

Metrics = dict[str, jax.Array]


@struct.dataclass
class TrainState:
  """Everything a run carries from one update to the next (all of it is checkpointed).

  Attributes:
    params: actor, critic and log-std.
    opt_state: Adam state.
    obs_stats: running observation moments.
    env_state: the batched environments' state, leaves [num_envs, ...].
    episode_return: [num_envs] return so far of each env's current episode.
    episode_length: [num_envs] steps so far of each env's current episode.
    episode_metrics: {name: [num_envs]} sum so far over each env's current episode of every entry of
      the task's `State.metrics` (unscaled reward terms and flags), logged as `episode/<name>`.
    return_stats: running moments of the discounted returns (`normalize_returns`; size 1).
    discounted_return: [num_envs] each env's discounted reward sum so far (`normalize_returns`).
    value_stats: running moments of the value targets (`normalize_values`; size 1).
    rng: PRNG key of the run.
    update: [] int32, updates done.
  """

  params: PolicyParams
  opt_state: Any
  obs_stats: normalization.RunningStats
  env_state: mjx_envs.State
  episode_return: jax.Array
  episode_length: jax.Array
  episode_metrics: dict[str, jax.Array]
  return_stats: normalization.RunningStats
  discounted_return: jax.Array
  value_stats: normalization.RunningStats
  rng: jax.Array
  update: jax.Array


@struct.dataclass
class Rollout:
  """`n_steps` transitions of every env, leaves [T, B, ...]; observations already normalised.

  Attributes:
    obs: [T, B, D] s_t.
    action: [T, B, A] raw Gaussian sample u_t (the env received clip(u_t, -1, 1)).
    log_prob: [T, B] log pi_old(u_t | s_t).
    reward: [T, B] the reward learnt from: the env's reward x `reward_scale`, divided by the running
      return spread when `normalize_returns`.
    done: [T, B] episode ended with this transition.
    truncated: [T, B] it ended by the time limit alone.
    value: [T, B] V_old(s_t).
    next_value: [T, B] V_old(s'_t) of the state reached (the finished episode's last obs where done).

  The critic's values are taken while collecting, with the parameters the update starts from, so
  that s'_t need not be stored (it would double the memory of image observations).
  """

  obs: jax.Array
  action: jax.Array
  log_prob: jax.Array
  reward: jax.Array
  done: jax.Array
  truncated: jax.Array
  value: jax.Array
  next_value: jax.Array


@dataclasses.dataclass(frozen=True)
class Trainer:
  """The pure functions of one static configuration, and the schedule they were built for.

  Attributes:
    init: (key, hparams) -> TrainState.
    run_chunk: (TrainState, hparams) -> (TrainState, metrics with leaves [updates_per_chunk]).
    train: (key, hparams) -> (TrainState, metrics with leaves [num_updates]); init + every update.
    networks: the actor-critic modules.
    config: the static settings it was built from.
    n_steps: rollout length per env and update.
    steps_per_update: env steps per update and run (num_envs * n_steps).
    updates_per_chunk, num_chunks: the chunking; num_updates = num_chunks * updates_per_chunk.
  """

  init: Callable[[jax.Array, HParams], TrainState]
  run_chunk: Callable[[TrainState, HParams], tuple[TrainState, Metrics]]
  train: Callable[[jax.Array, HParams], tuple[TrainState, Metrics]]
  networks: Networks
  config: PPOConfig
  n_steps: int
  steps_per_update: int
  updates_per_chunk: int
  num_chunks: int

  @property
  def num_updates(self) -> int:
    return self.updates_per_chunk * self.num_chunks

  @property
  def total_steps(self) -> int:
    """Env steps per run actually trained (`total_steps` rounded up to whole chunks)."""
    return self.num_updates * self.steps_per_update


def make_optimizer(hparams: HParams) -> optax.GradientTransformation:
  """Adam (eps 1e-5, SB3) after a global gradient-norm clip; the learning rate is traced."""
  return optax.chain(
      optax.clip_by_global_norm(hparams.max_grad_norm),
      optax.adam(hparams.learning_rate, eps=1e-5),
  )


def schedule(total_steps: int, steps_per_update: int, updates_per_chunk: int | None) -> tuple[int, int]:
  """(updates_per_chunk, num_chunks) covering `total_steps` with equal chunks, overshooting the fewest
  updates (fewer than `num_chunks`); `updates_per_chunk=None` means a single chunk."""
  if total_steps < 1:
    raise ValueError(f"total_steps must be >= 1, got {total_steps}")
  if updates_per_chunk is not None and updates_per_chunk < 1:
    raise ValueError(f"updates_per_chunk must be >= 1, got {updates_per_chunk}")
  needed = math.ceil(total_steps / steps_per_update)  # SB3 also rounds up to whole rollouts
  num_chunks = 1 if updates_per_chunk is None else math.ceil(needed / updates_per_chunk)
  return math.ceil(needed / num_chunks), num_chunks


def make_train(
    env: mjx_envs.Env,
    config: PPOConfig = PPOConfig(),
    total_steps: int = 2_000_000,
    updates_per_chunk: int | None = None,
) -> Trainer:
  """Builds the pure PPO functions for `env` and the static `config` (validated here, before tracing)."""
  validate_config(config, env.episode_length)
  first = jax.eval_shape(env.reset, jax.random.PRNGKey(0))
  if "success" not in first.metrics:
    raise ValueError(f"the task's State.metrics has no 'success' entry (it has {sorted(first.metrics)})")

  n_steps = config.rollout_length(env.episode_length)
  num_envs = config.num_envs
  batch_size = num_envs * n_steps
  minibatch_size = batch_size // config.num_minibatches
  per_chunk, num_chunks = schedule(total_steps, batch_size, updates_per_chunk)
  if per_chunk * num_chunks * batch_size != total_steps:
    warnings.warn(
        f"total_steps={total_steps} is rounded up to {per_chunk * num_chunks * batch_size} env steps per run: "
        f"{num_chunks} chunk(s) of {per_chunk} update(s) of num_envs * n_steps = {batch_size} steps",
        stacklevel=2)
  batched_env = mjx_envs.BatchedEnv(env, num_envs)
  networks = make_networks(config, env.action_size, env.image_shape)
  stats_size = normalization.normalized_size(env.observation_size, env.image_shape)

  if config.normalize_observations:
    update_obs_stats, normalize_obs = normalization.update_stats, normalization.normalize
  else:
    update_obs_stats, normalize_obs = (lambda stats, obs: stats), (lambda stats, obs: obs)

  def value_of(params: PolicyParams, value_stats: normalization.RunningStats, obs: jax.Array) -> jax.Array:
    """V(s) in the units of the (scaled) rewards: the critic's output, unstandardised under
    `normalize_values`."""
    value = networks.value(params, obs)
    return normalization.unstandardize(value_stats, value) if config.normalize_values else value

  def init(key: jax.Array, hparams: HParams) -> TrainState:
    hparams = as_traced(hparams)
    params_key, env_key, rng = jax.random.split(key, 3)
    params = networks.init(params_key, env.observation_size, hparams.log_std_init)
    env_state = batched_env.reset(env_key)
    obs_stats = update_obs_stats(normalization.init_stats(stats_size), env_state.obs)
    zeros = jnp.zeros(num_envs)
    return TrainState(
        params=params,
        opt_state=make_optimizer(hparams).init(params),
        obs_stats=obs_stats,
        env_state=env_state,
        episode_return=zeros,
        episode_length=zeros,
        episode_metrics={k: zeros for k in env_state.metrics},
        return_stats=normalization.init_stats(1),
        discounted_return=zeros,
        value_stats=normalization.init_stats(1),
        rng=rng,
        update=jnp.zeros((), jnp.int32),
    )

  def collect(state: TrainState, hparams: HParams, key: jax.Array):
    """`n_steps` steps of every env under the current policy -> (state, Rollout, episode sums)."""

    def policy(carry, raw_obs, step_key):
      obs = normalize_obs(carry["obs_stats"], raw_obs)
      mean, log_std = networks.policy(state.params, obs)
      action, log_prob = sample_action(step_key, mean, log_std)
      return env_action(action), {"obs": obs, "action": action, "log_prob": log_prob}

    def record(carry, transition):
      obs, next_state = transition.extras["obs"], transition.next_state
      # As VecNormalize: merge each newly received (post-reset) observation batch, then normalise it and
      # the finished episodes' final observations with the same statistics.
      obs_stats = update_obs_stats(carry["obs_stats"], next_state.obs)
      next_obs = normalize_obs(obs_stats, next_state.info["final_obs"])

      episode_return = carry["episode_return"] + next_state.reward
      episode_length = carry["episode_length"] + 1.0
      episode_metrics = {k: v + next_state.metrics[k] for k, v in carry["episode_metrics"].items()}
      done, sums = next_state.done, carry["sums"]
      sums = {
          "episodes": sums["episodes"] + done.sum(),
          "return": sums["return"] + (done * episode_return).sum(),
          "length": sums["length"] + (done * episode_length).sum(),
          "success": sums["success"] + (done * next_state.metrics["success"]).sum(),
          # Transitions whose contacts overflowed the physics' buffers (warp backend): reported, and the
          # sweep stops on them (ppo.sweep.check_physics).
          "overflow": sums["overflow"] + next_state.metrics.get("physics_overflow", jnp.zeros(done.shape)).sum(),
          "terms": {k: sums["terms"][k] + (done * v).sum() for k, v in episode_metrics.items()},
      }
      episode_metrics = {k: v * (1 - done) for k, v in episode_metrics.items()}
      reward = next_state.reward * hparams.reward_scale
      return_stats, discounted = carry["return_stats"], carry["discounted"]
      if config.normalize_returns:
        return_stats, discounted, reward = normalization.scale_rewards(
            return_stats, discounted, reward, done, hparams.gamma)
      carry = {"obs_stats": obs_stats, "return_stats": return_stats, "discounted": discounted,
               "episode_return": episode_return * (1 - done), "episode_length": episode_length * (1 - done),
               "episode_metrics": episode_metrics, "sums": sums}
      rollout = Rollout(
          obs, transition.extras["action"], transition.extras["log_prob"], reward, done, next_state.truncated,
          value_of(state.params, state.value_stats, obs), value_of(state.params, state.value_stats, next_obs),
      )
      return carry, rollout

    sums = {k: jnp.zeros(()) for k in ("episodes", "return", "length", "success", "overflow")}
    sums["terms"] = {k: jnp.zeros(()) for k in state.episode_metrics}
    carry = {"obs_stats": state.obs_stats, "return_stats": state.return_stats,
             "discounted": state.discounted_return, "episode_return": state.episode_return,
             "episode_length": state.episode_length, "episode_metrics": state.episode_metrics, "sums": sums}
    env_state, carry, rollout = acting.generate_unroll(batched_env.step, state.env_state, policy, record, carry,
                                                       key, n_steps)
    state = state.replace(
        env_state=env_state,
        obs_stats=carry["obs_stats"],
        return_stats=carry["return_stats"],
        discounted_return=carry["discounted"],
        episode_return=carry["episode_return"],
        episode_length=carry["episode_length"],
        episode_metrics=carry["episode_metrics"],
    )
    return state, rollout, carry["sums"]

  def loss_fn(params: PolicyParams, minibatch: dict[str, jax.Array], hparams: HParams):
    """The PPO loss of a minibatch; under `normalize_values` its values and targets are standardised."""
    mean, log_std = networks.policy(params, minibatch["obs"])
    return ppo_loss(
        log_prob=gaussian_log_prob(mean, log_std, minibatch["action"]),
        entropy=gaussian_entropy(log_std, minibatch["advantage"].shape),
        value=networks.value(params, minibatch["obs"]),
        old_log_prob=minibatch["log_prob"],
        old_value=minibatch["value"],
        advantage=minibatch["advantage"],
        returns=minibatch["returns"],
        hparams=hparams,
        normalize_advantage=config.normalize_advantage,
    )

  def learn(state: TrainState, rollout: Rollout, hparams: HParams, key: jax.Array):
    """GAE, then n_epochs x num_minibatches Adam steps on the rollout -> (state, loss metrics)."""
    values, next_values = rollout.value, rollout.next_value
    terminations = rollout.done * (1.0 - rollout.truncated)
    advantages, returns = gae(
        rollout.reward, values, next_values, terminations, rollout.done, hparams.gamma, hparams.gae_lambda
    )
    value_stats = state.value_stats
    if config.normalize_values:  # the critic learns the targets standardised with this batch merged in
      value_stats = normalization.update_stats(value_stats, returns.reshape(-1, 1))
      critic_space = lambda x: normalization.standardize(value_stats, x)
    else:
      critic_space = lambda x: x
    batch = {
        "obs": rollout.obs,
        "action": rollout.action,
        "log_prob": rollout.log_prob,
        "value": critic_space(values),
        "advantage": advantages,
        "returns": critic_space(returns),
    }
    batch = jax.tree.map(lambda x: x.reshape((batch_size,) + x.shape[2:]), batch)
    optimizer = make_optimizer(hparams)
    grad_fn = jax.grad(loss_fn, has_aux=True)

    def sgd_step(carry, minibatch):
      params, opt_state = carry
      grads, metrics = grad_fn(params, minibatch, hparams)
      updates, opt_state = optimizer.update(grads, opt_state, params)
      return (optax.apply_updates(params, updates), opt_state), metrics

    def epoch(carry, epoch_key):
      order = jax.random.permutation(epoch_key, batch_size)
      minibatches = jax.tree.map(
          lambda x: x[order].reshape((config.num_minibatches, minibatch_size) + x.shape[1:]), batch
      )
      return jax.lax.scan(sgd_step, carry, minibatches)

    (params, opt_state), metrics = jax.lax.scan(
        epoch, (state.params, state.opt_state), jax.random.split(key, config.n_epochs)
    )
    metrics = {k: v.mean() for k, v in metrics.items()}  # over every epoch and minibatch
    residual_var = jnp.var(returns - values)
    metrics["losses/explained_variance"] = 1.0 - residual_var / jnp.var(returns)
    # The scale of the value targets, in the units of the rewards learnt from (x reward_scale, / the
    # return spread under normalize_returns; before normalize_values' standardisation).
    metrics["values/target_mean"] = returns.mean()
    metrics["values/target_std"] = returns.std()
    metrics["values/target_max"] = returns.max()
    metrics["values/prediction_mean"] = values.mean()
    return state.replace(params=params, opt_state=opt_state, value_stats=value_stats), metrics

  def update(state: TrainState, hparams: HParams) -> tuple[TrainState, Metrics]:
    rng, collect_key, shuffle_key = jax.random.split(state.rng, 3)
    state, rollout, sums = collect(state, hparams, collect_key)
    state, metrics = learn(state, rollout, hparams, shuffle_key)
    state = state.replace(rng=rng, update=state.update + 1)
    episodes = sums["episodes"]
    # Mean over the episodes that finished during this update; NaN when none did.
    per_episode = lambda total: jnp.where(episodes > 0, total / jnp.maximum(episodes, 1.0), jnp.nan)
    metrics.update({
        "charts/env_steps": state.update * batch_size,  # int32: exact up to 2^31 steps per run
        "charts/episodes": episodes,
        "charts/episode_return": per_episode(sums["return"]),
        "charts/episode_length": per_episode(sums["length"]),
        "charts/success_rate": per_episode(sums["success"]),
        "charts/action_std": jnp.exp(state.params.log_std).mean(),  # SB3: train/std
        "charts/physics_overflow": sums["overflow"],
    })
    # Per finished episode: the sum of every task metric (unscaled reward terms; steps a flag held).
    metrics.update({f"episode/{k}": per_episode(v) for k, v in sums["terms"].items()})
    return state, metrics

  def run_updates(state: TrainState, hparams: HParams, length: int):
    hparams = as_traced(hparams)
    return jax.lax.scan(lambda s, _: update(s, hparams), state, None, length=length)

  def run_chunk(state: TrainState, hparams: HParams) -> tuple[TrainState, Metrics]:
    return run_updates(state, hparams, per_chunk)

  def train(key: jax.Array, hparams: HParams) -> tuple[TrainState, Metrics]:
    return run_updates(init(key, hparams), hparams, per_chunk * num_chunks)

  return Trainer(
      init=init,
      run_chunk=run_chunk,
      train=train,
      networks=networks,
      config=config,
      n_steps=n_steps,
      steps_per_update=batch_size,
      updates_per_chunk=per_chunk,
      num_chunks=num_chunks,
  )
