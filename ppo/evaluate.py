"""Saved policies, and their deterministic evaluation over fresh episodes.

A saved policy holds its parameters, observation statistics and the whole `PPOConfig` it was trained
with, and `load` rebuilds its networks from that config through `make_networks`, as the trainer built
them. The deterministic policy acts with clip(mu(s), -1, 1) on observations normalised with the saved
statistics. An episode counts as a success when `metrics['success']` of its last transition is 1, the
same definition as the training curves' success rate.
"""

from __future__ import annotations

import dataclasses
import json
import os
from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np
from flax import serialization

import mjx_envs
from mjx_envs import options
from ppo import acting, checkpoint, normalization
from ppo.config import PPOConfig
from ppo.networks import Networks, PolicyParams, env_action, make_networks

# The PPOConfig fields a policy saved before it held its whole config recorded (acting reads no other).
_LEGACY_CONFIG_FIELDS = ("hidden_sizes", "activation", "network", "cnn_layers", "cnn_features",
                         "normalize_observations")


@dataclasses.dataclass(frozen=True)
class Policy:
  """A trained policy: its modules, parameters, observation statistics, the `PPOConfig` it was trained
  with and its provenance (`meta`: task, task options, sizes, the run's statistics)."""

  networks: Networks
  params: PolicyParams
  obs_stats: normalization.RunningStats
  config: PPOConfig
  meta: dict[str, Any]

  @property
  def normalize_observations(self) -> bool:
    return self.config.normalize_observations

  def act(self, obs: jax.Array) -> jax.Array:
    """The deterministic bounded action [..., A] for raw observations [..., D]."""
    if self.normalize_observations:
      obs = normalization.normalize(self.obs_stats, obs)
    mean, _ = self.networks.policy(self.params, obs)
    return env_action(mean)

  def make_env(self, worlds: int = 1) -> mjx_envs.Env:
    """The task the policy was trained on, with the same options, for `worlds` envs stepped at once."""
    return mjx_envs.make_for_worlds(self.meta["task"], worlds, **self.meta.get("task_options", {}))


def save(path: str | os.PathLike, policy: Policy, env: mjx_envs.Env) -> None:
  """Writes `policy` (trained on `env`) atomically: parameters, observation statistics, and in its meta
  the whole `PPOConfig` (`ppo_config`) and the env's sizes that `load` rebuilds it from."""
  meta = {
      **policy.meta,
      "ppo_config": json.loads(json.dumps(dataclasses.asdict(policy.config))),  # tuples -> lists
      "observation_size": env.observation_size,
      "action_size": env.action_size,
      "image_shape": None if env.image_shape is None else list(env.image_shape),
  }
  checkpoint.save_policy(path, policy.params, policy.obs_stats, meta)


def saved_config(meta: dict[str, Any]) -> PPOConfig:
  """The `PPOConfig` a saved policy was trained with: `meta['ppo_config']`; for a policy saved before it
  held the whole config, its `_LEGACY_CONFIG_FIELDS` (what acting reads) with the rest at their defaults."""
  if "ppo_config" in meta:
    fields = meta["ppo_config"]
  else:
    fields = {k: meta[k] for k in _LEGACY_CONFIG_FIELDS if k in meta}
  return PPOConfig(**options.typed(PPOConfig, fields))  # lists back to tuples


def load(path: str | os.PathLike) -> Policy:
  """Loads a policy written by `save` (the sweep's `best_policy.msgpack`), or by an earlier version."""
  meta, params, obs_stats = checkpoint.load_policy(path)
  config = saved_config(meta)
  image_shape = meta.get("image_shape")  # absent from policies saved before image observations
  networks = make_networks(config, meta["action_size"], image_shape)
  template = networks.init(jax.random.PRNGKey(0), meta["observation_size"], 0.0)
  stats = normalization.init_stats(normalization.normalized_size(meta["observation_size"], image_shape))
  return Policy(
      networks=networks,
      params=serialization.from_state_dict(template, params),
      obs_stats=serialization.from_state_dict(stats, obs_stats),
      config=config,
      meta=meta,
  )


def episode_statistics(env: mjx_envs.Env, act: Callable[[jax.Array], jax.Array], key: jax.Array,
                       num_episodes: int) -> dict[str, jax.Array]:
  """Runs `num_episodes` fresh episodes of `act` (observations [N, D] -> actions [N, A]) side by side to
  their first end (traceable; `ppo.acting.generate_unroll`, the rollout of training).

  Returns:
    [] success_rate, mean_return and mean_length over the episodes, and physics_overflow: the
    transitions whose contacts overflowed the physics' buffers (warp backend; 0 elsewhere).
  """
  state = jax.vmap(env.reset)(jax.random.split(key, num_episodes))
  policy = lambda carry, obs, _: (act(obs), None)

  def record(carry, transition):
    running, episode_return, length, success, overflow = carry
    state = transition.next_state
    episode_return = episode_return + running * state.reward
    length = length + running
    success = jnp.where(running * state.done > 0, state.metrics["success"], success)
    overflow = overflow + running * state.metrics.get("physics_overflow", jnp.zeros(num_episodes))
    running = running * (1.0 - state.done)
    return (running, episode_return, length, success, overflow), None

  zeros = jnp.zeros(num_episodes)
  carry = (jnp.ones(num_episodes), zeros, zeros, zeros, zeros)
  # No auto-reset: an episode's env steps on after its end, its transitions no longer counted.
  _, carry, _ = acting.generate_unroll(jax.vmap(env.step), state, policy, record, carry, key, env.episode_length)
  _, episode_return, length, success, overflow = carry
  return {"success_rate": success.mean(), "mean_return": episode_return.mean(), "mean_length": length.mean(),
          "physics_overflow": overflow.sum()}


def evaluate(env: mjx_envs.Env, policy: Policy, key: jax.Array, num_episodes: int = 1000) -> dict[str, float]:
  """Deterministic-policy statistics over `num_episodes` fresh episodes (see `episode_statistics`)."""
  if num_episodes < 1:
    raise ValueError(f"num_episodes must be >= 1, got {num_episodes}")

  @jax.jit
  def run(key, params, obs_stats):
    acting = dataclasses.replace(policy, params=params, obs_stats=obs_stats)  # arguments, not constants
    return episode_statistics(env, acting.act, key, num_episodes)

  stats = {k: float(v) for k, v in run(key, policy.params, policy.obs_stats).items()}
  if stats["physics_overflow"]:
    raise RuntimeError(f"{stats['physics_overflow']:.0f} evaluation transitions overflowed the physics' contact "
                       "buffers: build the env with mjx_envs.make_for_worlds(task, num_episodes, ...)")
  return stats


def run_statistics(env: mjx_envs.Env, networks: Networks, config: PPOConfig,
                   num_episodes: int) -> Callable[[PolicyParams, normalization.RunningStats, jax.Array], dict]:
  """One run's deterministic statistics as a function of (params, obs_stats, key), to be vmapped over a
  sweep's runs (`evaluate_grid`, or `ppo.sharding.parallel` over devices).

  Raises:
    ValueError: if `num_episodes` < 1.
  """
  if num_episodes < 1:
    raise ValueError(f"num_episodes must be >= 1, got {num_episodes}")

  def one(params, obs_stats, key):
    policy = Policy(networks, params, obs_stats, config, {})
    return episode_statistics(env, policy.act, key, num_episodes)

  return one


def evaluate_grid(env: mjx_envs.Env, networks: Networks, params: PolicyParams,
                  obs_stats: normalization.RunningStats, config: PPOConfig, key: jax.Array,
                  num_episodes: int) -> dict[str, np.ndarray]:
  """Deterministic statistics of every run of a sweep: `params`/`obs_stats` leaves [C, S, ...].

  Every run sees the same `num_episodes` fresh initial states (drawn from `key`), in one program.

  Returns:
    success_rate, mean_return, mean_length, each [C, S].
  """
  one = run_statistics(env, networks, config, num_episodes)
  stats = jax.jit(jax.vmap(jax.vmap(one, in_axes=(0, 0, None)), in_axes=(0, 0, None)))(params, obs_stats, key)
  return {k: np.asarray(v) for k, v in stats.items()}
