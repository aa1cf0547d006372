"""PPO settings, split by how they reach the compiled program.

`PPOConfig` holds what sets array shapes or loop lengths (static Python values, one compiled program
per distinct value); `HParams` holds every value a sweep may vary (traced scalars, so that a grid of
them is one `vmap` axis of one program). Defaults are Stable-Baselines3's PPO defaults except where the
thesis (§3.1) says otherwise; see the README's defaults table.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Literal, get_args

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

Activation = Literal["tanh", "relu"]
ACTIVATIONS = get_args(Activation)
Network = Literal["mlp", "cnn"]
NETWORKS = get_args(Network)


@dataclasses.dataclass(frozen=True)
class PPOConfig:
  """Static (shape-setting) PPO settings."""

  num_envs: int = 256
  """Environments stepped in parallel per run (SB3: n_envs)."""
  n_steps: int | None = None
  """Rollout length per environment and update; None = 5 x the task's episode length (thesis §3.1)."""
  n_epochs: int = 10
  """Passes over each rollout (SB3: n_epochs)."""
  num_minibatches: int = 32
  """Minibatches per epoch; minibatch size = num_envs * n_steps / num_minibatches (SB3: batch_size=64 with
  its default n_steps=2048 on one env is 32 minibatches)."""
  hidden_sizes: tuple[int, ...] = (64, 64)
  """Hidden layer widths of the actor and of the (separate) critic MLP."""
  activation: Activation = "tanh"
  """Hidden activation."""
  network: Network = "mlp"
  """'mlp', or 'cnn' for image observations: a NatureCNN encoder of the image, shared by actor and
  critic, its features joined with the vector part of the observation before the hidden layers
  (see ppo.networks)."""
  cnn_layers: tuple[tuple[int, int, int], ...] = ((32, 8, 4), (64, 4, 2), (64, 3, 1))
  """With network='cnn': (features, kernel, stride) of each convolution (default: NatureCNN)."""
  cnn_features: int = 256
  """With network='cnn': width of the encoder's dense output (SB3's CombinedExtractor: 256)."""
  normalize_observations: bool = True
  """Running mean/variance observation normalisation inside the program (SB3: VecNormalize(norm_obs))."""
  normalize_advantage: bool = True
  """Normalise advantages per minibatch (SB3: normalize_advantage)."""
  normalize_returns: bool = False
  """Divide rewards (after `reward_scale`) by the running standard deviation of each env's discounted
  return (SB3: VecNormalize(norm_reward=True), without its +-10 reward clip; see
  ppo.normalization.scale_rewards). Episode returns are still reported unscaled."""
  normalize_values: bool = False
  """Value-target normalisation: the critic predicts the GAE returns standardised by their running mean
  and variance (merged every update), and its output is unstandardised for GAE (as ValueNorm of
  Yu et al. 2022's MAPPO; PopArt without the output rescaling)."""

  def rollout_length(self, episode_length: int) -> int:
    """`n_steps`, or its default of five episodes."""
    return 5 * int(episode_length) if self.n_steps is None else int(self.n_steps)

  def validate(self, episode_length: int) -> None:
    """`validate_config(self, episode_length)`: raises ValueError naming the field if this config
    cannot be compiled for a task of `episode_length` steps."""
    validate_config(self, episode_length)


@struct.dataclass
class HParams:
  """Traced PPO hyperparameters: each leaf a float32 scalar, or a [C] array across a sweep grid."""

  learning_rate: float = 3e-4
  """Adam step size (constant, as SB3's default)."""
  ent_coef: float = 0.0
  """Entropy bonus weight c2 (thesis eq. 2.10; 0.01 when used, thesis §3.1)."""
  clip_range: float = 0.2
  """Surrogate clip epsilon (thesis eq. 2.6)."""
  clip_range_vf: float = math.inf
  """Value-prediction clip around the old value; inf = no clipping (SB3: clip_range_vf=None)."""
  vf_coef: float = 0.5
  """Value loss weight c1 (thesis eq. 2.10)."""
  max_grad_norm: float = 0.5
  """Global gradient-norm clip."""
  gamma: float = 0.99
  """Discount factor."""
  gae_lambda: float = 0.95
  """GAE(lambda) trace decay."""
  log_std_init: float = 0.0
  """Initial value of the state-independent policy log-std."""
  reward_scale: float = 1.0
  """Factor on rewards before GAE (Brax's reward_scaling; SB3 and the thesis: 1). Episode returns are
  reported unscaled."""


def validate_config(config: PPOConfig, episode_length: int) -> None:
  """Raises ValueError naming the field if `config` cannot be compiled for this task."""
  for name in ("num_envs", "n_epochs", "num_minibatches"):
    if getattr(config, name) < 1:
      raise ValueError(f"{name} must be >= 1, got {getattr(config, name)}")
  n_steps = config.rollout_length(episode_length)
  if n_steps < 1:
    raise ValueError(f"n_steps must be >= 1, got {n_steps}")
  batch = config.num_envs * n_steps
  if batch % config.num_minibatches:
    divisors = [m for m in range(1, min(batch, 4096) + 1) if batch % m == 0]
    raise ValueError(
        f"num_minibatches={config.num_minibatches} does not divide the rollout batch "
        f"num_envs * n_steps = {config.num_envs} * {n_steps} = {batch}; "
        f"valid values include {divisors[-12:]}"
    )
  if not config.hidden_sizes or min(config.hidden_sizes) < 1:
    raise ValueError(f"hidden_sizes must be non-empty positive widths, got {config.hidden_sizes}")
  if config.activation not in ACTIVATIONS:
    raise ValueError(f"activation must be one of {ACTIVATIONS}, got {config.activation!r}")
  if config.network not in NETWORKS:
    raise ValueError(f"network must be one of {NETWORKS}, got {config.network!r}")
  if config.network == "cnn":
    if config.cnn_features < 1 or not config.cnn_layers or any(
        len(layer) != 3 or min(layer) < 1 for layer in config.cnn_layers):
      raise ValueError(f"cnn_layers must be non-empty (features, kernel, stride) triples >= 1 and "
                       f"cnn_features >= 1, got {config.cnn_layers}, {config.cnn_features}")


# field -> (predicate on a numpy array, what it must be)
_HPARAM_RULES = {
    "learning_rate": (lambda x: x > 0, "> 0"),
    "ent_coef": (lambda x: x >= 0, ">= 0"),
    "clip_range": (lambda x: x > 0, "> 0"),
    "clip_range_vf": (lambda x: x > 0, "> 0 (inf for no value clipping)"),
    "vf_coef": (lambda x: x >= 0, ">= 0"),
    "max_grad_norm": (lambda x: x > 0, "> 0"),
    "gamma": (lambda x: (x > 0) & (x <= 1), "in (0, 1]"),
    "gae_lambda": (lambda x: (x >= 0) & (x <= 1), "in [0, 1]"),
    "log_std_init": (np.isfinite, "finite"),
    "reward_scale": (lambda x: x > 0, "> 0"),
}


def validate_hparams(hparams: HParams) -> None:
  """Raises ValueError naming the field if any (concrete) hyperparameter value is out of range."""
  for field in dataclasses.fields(HParams):
    value = np.asarray(getattr(hparams, field.name), dtype=np.float64)
    if value.size == 0:
      raise ValueError(f"{field.name} is empty: a sweep grid needs at least one value")
    ok, requirement = _HPARAM_RULES[field.name]
    bad = value[~(ok(value) & ~np.isnan(value))]
    if bad.size:
      raise ValueError(f"{field.name} must be {requirement}, got {bad.tolist()}")


def stack_hparams(grid: list[HParams]) -> HParams:
  """Stacks C configurations into one HParams of float32 [C] arrays (the sweep's config axis)."""
  if not grid:
    raise ValueError("the sweep grid is empty: give at least one value for every swept field")
  return jax.tree.map(lambda *xs: jnp.asarray(np.array(xs, np.float32)), *grid)


def as_traced(hparams: HParams) -> HParams:
  """Casts every leaf to a float32 array, so that Python floats and swept arrays trace alike."""
  return jax.tree.map(lambda x: jnp.asarray(x, jnp.float32), hparams)
