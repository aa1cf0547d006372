"""Running normalisation of observations (SB3's VecNormalize(norm_obs=True)), of rewards by the running
spread of the discounted return (VecNormalize(norm_reward=True)) and of value targets.

Statistics are merged batch by batch with the parallel algorithm of Chan, Golub & LeVeque (1979), the
batched form of Welford's update, so that they live inside the jitted training program and are saved with
the policy parameters (evaluation normalises with the same statistics).
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
from flax import struct

# SB3 VecNormalize defaults.
CLIP_OBS = 10.0
EPSILON = 1e-8
INITIAL_COUNT = 1e-4  # RunningMeanStd(epsilon=1e-4): a vanishing prior of mean 0, variance 1


@struct.dataclass
class RunningStats:
  """Running moments of the observations: `mean` [D], `var` [D] (population), `count` []."""

  mean: jax.Array
  var: jax.Array
  count: jax.Array


def normalized_size(observation_size: int, image_shape=None) -> int:
  """How many leading observation entries are normalised: all but the image's pixels, which are
  already in a fixed range and pass through unchanged."""
  return int(observation_size) - (math.prod(image_shape) if image_shape is not None else 0)


def init_stats(size: int) -> RunningStats:
  return RunningStats(jnp.zeros(size), jnp.ones(size), jnp.asarray(INITIAL_COUNT, jnp.float32))


def update_stats(stats: RunningStats, batch: jax.Array) -> RunningStats:
  """Merges a batch [..., D] into the running moments of its first `stats.mean.shape[-1]` entries."""
  size = stats.mean.shape[-1]
  batch = batch[..., :size].reshape(-1, size)
  n = jnp.asarray(batch.shape[0], jnp.float32)
  batch_mean = batch.mean(axis=0)
  batch_var = batch.var(axis=0)
  total = stats.count + n
  delta = batch_mean - stats.mean
  mean = stats.mean + delta * n / total
  m2 = stats.var * stats.count + batch_var * n + delta**2 * stats.count * n / total
  return RunningStats(mean=mean, var=m2 / total, count=total)


def normalize(stats: RunningStats, obs: jax.Array) -> jax.Array:
  """(obs - mean) / sqrt(var + eps), clipped to +-10, of the first `stats.mean.shape[-1]` entries
  of obs [..., D]; any further entries (an image) are returned unchanged."""
  size = stats.mean.shape[-1]
  normalized = jnp.clip((obs[..., :size] - stats.mean) / jnp.sqrt(stats.var + EPSILON), -CLIP_OBS, CLIP_OBS)
  if obs.shape[-1] == size:
    return normalized
  return jnp.concatenate([normalized, obs[..., size:]], axis=-1)


# ---- rewards and value targets -------------------------------------------------------------------
def scale_rewards(stats: RunningStats, discounted: jax.Array, reward: jax.Array, done: jax.Array,
                  gamma: jax.Array) -> tuple[RunningStats, jax.Array, jax.Array]:
  """Running return scaling, SB3's VecNormalize(norm_reward=True) step without its reward clip.

  Each env keeps a discounted sum of its rewards; the moments of those sums are merged every step, and
  the reward is divided by their standard deviation (not centred, so its sign is kept). SB3 then clips
  the result to +-10 (`clip_reward`); that is left out here, because it would cut a success bonus many
  times the return's spread down to the size of the shaping terms.

  Args:
    stats: running moments of the discounted returns (size 1).
    discounted: [B] each env's discounted reward sum before this step.
    reward: [B] this step's rewards; done: [B] the step ended the episode; gamma: [] discount.

  Returns:
    (updated stats, [B] discounted sums for the next step (0 where an episode ended), [B] scaled rewards).
  """
  discounted = discounted * gamma + reward
  stats = update_stats(stats, discounted[:, None])
  scaled = reward / jnp.sqrt(stats.var[0] + EPSILON)
  return stats, discounted * (1.0 - done), scaled


def standardize(stats: RunningStats, x: jax.Array) -> jax.Array:
  """(x - mean) / sqrt(var + eps) of a scalar quantity with size-1 running moments (no clip)."""
  return (x - stats.mean[0]) / jnp.sqrt(stats.var[0] + EPSILON)


def unstandardize(stats: RunningStats, x: jax.Array) -> jax.Array:
  """The inverse of `standardize`."""
  return x * jnp.sqrt(stats.var[0] + EPSILON) + stats.mean[0]
