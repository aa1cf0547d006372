"""The functional environment API: `State`, `Env`, and the batched auto-resetting wrapper.

An environment is a pair of pure functions over a `State` pytree:

    state = env.reset(key)            # one episode's first state
    state = env.step(state, action)   # action in [-1, 1]^action_size

Both jit and vmap. `BatchedEnv` runs `num_envs` of them side by side and re-draws a *fresh random*
initial state for every episode that ends (never a cached first state), keeping termination
(`done` and not `truncated`) apart from time-limit truncation (`truncated`).
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
from flax import struct


@struct.dataclass
class State:
  """One environment's state. Under `BatchedEnv` every leaf gains a leading [num_envs] axis.

  Attributes:
    data: physics state of the backend (an `mjx.Data` or the native backend's `PhysicsState`).
    obs: [observation_size] float32 observation (ending with a flattened image when the env's
      `image_shape` is not None).
    reward: [] float32 reward of the last transition.
    done: [] float32, 1 when the episode ended with the last transition (termination or time limit).
    truncated: [] float32, 1 when it ended by the time limit alone (bootstrap the value there).
    metrics: dict of [] float32: every reward term, `success`, and the task's other flags.
    info: dict: `step` ([] int32 steps taken in the episode), `rng` (PRNG key), task-specific state,
      and, under `BatchedEnv`, `final_obs` (the observation before an auto-reset).
  """

  data: Any
  obs: jax.Array
  reward: jax.Array
  done: jax.Array
  truncated: jax.Array
  metrics: dict[str, jax.Array]
  info: dict[str, Any]


class Env:
  """Base class of every task: subclasses implement `reset` and `step` as pure functions."""

  def reset(self, key: jax.Array) -> State:
    raise NotImplementedError

  def step(self, state: State, action: jax.Array) -> State:
    raise NotImplementedError

  @property
  def observation_size(self) -> int:
    raise NotImplementedError

  @property
  def image_shape(self) -> tuple[int, int, int] | None:
    """(H, W, C) of the image that ends each observation (its last H * W * C entries, in [H, W, C]
    order; the entries before it are a plain vector), or None when the observation has no image."""
    return None

  @property
  def action_size(self) -> int:
    raise NotImplementedError

  @property
  def episode_length(self) -> int:
    raise NotImplementedError


class BatchedEnv:
  """`num_envs` copies of `env` stepped with vmap, auto-reset to fresh random initial states.

  `step` returns, for envs whose episode just ended, the *new* episode's first observation in
  `obs` and the last observation of the finished one in `info['final_obs']`; `reward`, `done`,
  `truncated` and `metrics` are those of the finished episode's last transition.
  """

  def __init__(self, env: Env, num_envs: int):
    if num_envs < 1:
      raise ValueError(f"num_envs must be >= 1, got {num_envs}")
    self.env = env
    self.num_envs = int(num_envs)

  observation_size = property(lambda self: self.env.observation_size)
  image_shape = property(lambda self: self.env.image_shape)
  action_size = property(lambda self: self.env.action_size)
  episode_length = property(lambda self: self.env.episode_length)

  def reset(self, key: jax.Array) -> State:
    return self.reset_each(jax.random.split(key, self.num_envs))

  def reset_each(self, keys: jax.Array) -> State:
    """First states of `num_envs` episodes, env i from `keys[i]` ([num_envs] keys)."""
    if keys.shape[0] != self.num_envs:
      raise ValueError(f"reset_each needs {self.num_envs} keys, got {keys.shape[0]}")
    state = jax.vmap(self.env.reset)(keys)
    info = dict(state.info, final_obs=state.obs)
    return state.replace(info=info)

  def step(self, state: State, action: jax.Array) -> State:
    if action.shape != (self.num_envs, self.action_size):
      raise ValueError(
          f"action must have shape {(self.num_envs, self.action_size)}, got {action.shape}"
      )
    info = {k: v for k, v in state.info.items() if k != "final_obs"}
    stepped = jax.vmap(self.env.step)(state.replace(info=info), action)
    return self._auto_reset(stepped)

  def _auto_reset(self, state: State) -> State:
    """Replaces finished episodes by fresh random ones drawn from each env's own key stream."""
    keys = jax.vmap(jax.random.split)(state.info["rng"])  # [B, 2, key]
    carry_rng, reset_key = keys[:, 0], keys[:, 1]

    def with_resets(state):
      fresh = jax.vmap(self.env.reset)(reset_key)
      done = state.done.astype(bool)

      def pick(new, old):
        mask = done.reshape(done.shape + (1,) * (old.ndim - 1))
        return jnp.where(mask, new, old)

      data = jax.tree.map(pick, fresh.data, state.data)
      info = jax.tree.map(pick, fresh.info, state.info)
      obs = pick(fresh.obs, state.obs)
      return data, obs, info

    def without_resets(state):
      return state.data, state.obs, state.info

    data, obs, info = jax.lax.cond(jnp.any(state.done > 0), with_resets, without_resets, state)
    info = dict(info, rng=carry_rng, final_obs=state.obs)
    return state.replace(data=data, obs=obs, info=info)
