"""A small, fast pure-JAX task for developing and testing trainers and adapters: `point_reach`.

A point mass in the square [-arena, arena]^2 is driven by a velocity action towards a target drawn
uniformly at random; the episode terminates on success (distance below `success_radius`) and is
truncated at `episode_length` steps. It implements `mjx_envs.Env`, so a trainer treats it exactly
as it treats the MJX Panda tasks; it has no physics backend.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
from flax import struct

from mjx_envs.core import Env, State, check_action
from mjx_envs.options import require
from mjx_envs.registry import register


@dataclasses.dataclass(frozen=True)
class PointReachConfig:
  """Options of the `point_reach` task."""

  episode_length: int = 50
  """Time limit in steps; an episode that reaches it without success is truncated."""
  arena: float = 1.0
  """Half-width of the square the point and the target live in."""
  max_speed: float = 0.1
  """Distance moved per step at full action."""
  success_radius: float = 0.1
  """The episode succeeds (and terminates) once the point is this close to the target."""
  progress_scale: float = 10.0
  """Weight of the per-step decrease in distance (a dense shaping term)."""
  success_bonus: float = 1.0
  """Reward added on the successful transition."""

  def validate(self) -> None:
    """Raises ValueError naming the first option out of range."""
    require(self, "episode_length", lambda x: x >= 1, ">= 1")
    for name in ("arena", "max_speed", "success_radius"):
      require(self, name, lambda x: x > 0, "> 0")


@struct.dataclass
class PointMass:
  """Physics state: `pos` [2] and `target` [2]."""

  pos: jax.Array
  target: jax.Array


@register("point_reach", PointReachConfig)
class PointReach(Env):
  """Reach a random target with a 2-D point mass; obs = [pos, target - pos] (4)."""

  def __init__(self, config: PointReachConfig):
    config.validate()
    self.config = config

  observation_size = property(lambda self: 4)
  action_size = property(lambda self: 2)
  episode_length = property(lambda self: self.config.episode_length)

  def reset(self, key: jax.Array) -> State:
    key, pos_key, target_key = jax.random.split(key, 3)
    arena = self.config.arena
    data = PointMass(
        pos=jax.random.uniform(pos_key, (2,), minval=-arena, maxval=arena),
        target=jax.random.uniform(target_key, (2,), minval=-arena, maxval=arena),
    )
    zero = jnp.zeros(())
    metrics = {"progress": zero, "success_bonus": zero, "success": zero, "distance": self._distance(data)}
    info = {"step": jnp.zeros((), jnp.int32), "rng": key}
    return State(data, self._observation(data), zero, zero, zero, metrics, info)

  def step(self, state: State, action: jax.Array) -> State:
    check_action(action, self.action_size)
    cfg = self.config
    action = jnp.clip(action, -1.0, 1.0)
    pos = jnp.clip(state.data.pos + cfg.max_speed * action, -cfg.arena, cfg.arena)
    data = state.data.replace(pos=pos)
    distance_before, distance = self._distance(state.data), self._distance(data)
    success = (distance < cfg.success_radius).astype(jnp.float32)

    terms = {"progress": distance_before - distance, "success_bonus": success}
    reward = cfg.progress_scale * terms["progress"] + cfg.success_bonus * terms["success_bonus"]

    step = state.info["step"] + 1
    time_up = (step >= cfg.episode_length).astype(jnp.float32)
    done = jnp.maximum(success, time_up)
    truncated = time_up * (1.0 - success)
    metrics = dict(terms, success=success, distance=distance)
    info = dict(state.info, step=step)
    return state.replace(
        data=data, obs=self._observation(data), reward=reward, done=done, truncated=truncated,
        metrics=metrics, info=info,
    )

  @staticmethod
  def _observation(data: PointMass) -> jax.Array:
    return jnp.concatenate([data.pos, data.target - data.pos])

  @staticmethod
  def _distance(data: PointMass) -> jax.Array:
    return jnp.linalg.norm(data.target - data.pos)
