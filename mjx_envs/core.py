"""The functional environment API: `State`, `Env`, and the batched auto-resetting wrapper.

An environment is a pair of pure functions over a `State` pytree:

    state = env.reset(key)            # one episode's first state
    state = env.step(state, action)   # action in [-1, 1]^action_size

Both jit and vmap. `BatchedEnv` runs `num_envs` of them side by side and re-draws a *fresh random*
initial state for every episode that ends (never a cached first state), keeping termination
(`done` and not `truncated`) apart from time-limit truncation (`truncated`).
"""

from __future__ import annotations

import numbers
from typing import Any

import jax
import jax.numpy as jnp
from flax import struct


@struct.dataclass
class State:
  """One environment's state. Under `BatchedEnv` every leaf gains a leading [num_envs] axis.

  Attributes:
    data: physics state of the backend (an `mjx.Data`, or the warp or native backend's state struct).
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

  Auto-reset cost. The envs that ended are reset `reset_slots` at a time: their indices are gathered
  into one chunk of `reset_slots` fresh episodes (a `lax.fori_loop` over as many chunks as needed,
  none when no episode ended), so a step computes `num_envs` transitions plus `reset_slots` resets
  (one image each for vision observations) instead of a reset of every env whenever any env ended;
  the loop has no batch-dependent `lax.cond`, so the saving holds under an outer vmap (the PPO sweep's
  runs) too. The default, ceil(2 * num_envs / episode_length) + 1, covers the envs that end in a step
  once episodes are desynchronised; a step where more end (synchronised time limits) runs more chunks.
  Each env's fresh episode is drawn from its own key stream as before, so the states do not depend on
  `reset_slots`.
  """

  def __init__(self, env: Env, num_envs: int, reset_slots: int | None = None):
    if isinstance(num_envs, bool) or not isinstance(num_envs, numbers.Integral) or num_envs < 1:
      raise ValueError(f"num_envs must be an integer >= 1, got {num_envs!r}")
    self.env = env
    self.num_envs = int(num_envs)
    if reset_slots is None:
      reset_slots = -(-2 * self.num_envs // max(1, env.episode_length)) + 1
    if int(reset_slots) != reset_slots or reset_slots < 1:
      raise ValueError(f"reset_slots must be an integer >= 1, got {reset_slots!r}")
    self.reset_slots = min(int(reset_slots), self.num_envs)
    capacity = getattr(getattr(env, "physics", None), "max_worlds", None)
    if capacity is not None and capacity < self.num_envs:
      raise ValueError(
          f"the env's warp physics is sized for max_worlds={capacity} worlds, fewer than num_envs="
          f"{self.num_envs}: make the env with max_worlds >= {self.num_envs} (x the runs vmapped around "
          "this BatchedEnv), since MuJoCo Warp's contact buffer is shared by every world of a call")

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
    n, k = self.num_envs, self.reset_slots
    done = state.done > 0
    chunks = -(-n // k)
    # The envs to reset first (ascending), then n (no env) up to a whole number of chunks.
    order = jnp.nonzero(done, size=chunks * k, fill_value=n)[0]

    def reset_chunk(c, merged):
      ids = jax.lax.dynamic_slice(order, (c * k,), (k,))
      fresh = jax.vmap(self.env.reset)(reset_key[jnp.minimum(ids, n - 1)])
      fresh = (fresh.data, fresh.obs, fresh.info)
      # slot[i]: env i's place in this chunk, -1 for envs not in it (index n is the spill cell).
      slot = jnp.full((n + 1,), -1, jnp.int32).at[ids].set(jnp.arange(k, dtype=jnp.int32))[:n]
      taken = jax.tree.map(lambda x: x[jnp.maximum(slot, 0)], fresh)  # [n, ...] env i's fresh state
      keep = slot < 0
      return jax.tree.map(lambda old, new: jnp.where(keep.reshape(keep.shape + (1,) * (old.ndim - 1)),
                                                      old, new), merged, taken)

    num_chunks = -(-jnp.sum(done.astype(jnp.int32)) // k)
    data, obs, info = jax.lax.fori_loop(0, num_chunks, reset_chunk, (state.data, state.obs, state.info))
    info = dict(info, rng=carry_rng, final_obs=state.obs)
    return state.replace(data=data, obs=obs, info=info)


def check_action(action: jax.Array, action_size: int) -> None:
  """Raises ValueError unless `action` is one env's [action_size] vector (checked at trace time, so that
  a wrong-sized action fails loudly instead of being read with clamped indices or cut short)."""
  if jnp.shape(action) != (action_size,):
    raise ValueError(f"action must have shape ({action_size},), got {jnp.shape(action)}")
