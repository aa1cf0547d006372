"""Stable-Baselines3's PPO with the settings of one of our PPO runs (the README's defaults table).

    config, hparams = ppo.PPOConfig(num_envs=64, n_steps=60, num_minibatches=4), ppo.HParams()
    venv = make_vec_env("reach_random_cube", config, backend="native")
    PPO("MlpPolicy", venv, **ppo_kwargs(config, hparams, episode_length=60)).learn(153_600)

The envs are ours through `mjx_envs.interop.sb3.SB3VecEnv`. Needs the `[sb3]` extra.
"""

from __future__ import annotations

import math
from typing import Any

import torch
from stable_baselines3.common.vec_env import VecEnv, VecMonitor, VecNormalize

from mjx_envs.interop.sb3 import SB3VecEnv
from ppo.config import HParams, PPOConfig, validate_config


def make_vec_env(task: str, config: PPOConfig, **options) -> VecEnv:
  """`config.num_envs` envs of `task` for SB3, wrapped as our PPO sees them: episode statistics
  (`VecMonitor`) and, if `config.normalize_observations`, SB3's running observation normalisation
  (`VecNormalize`, clip 10, rewards as they are), the counterpart of ours."""
  venv = VecMonitor(SB3VecEnv(task, config.num_envs, **options))
  if config.normalize_observations:
    venv = VecNormalize(venv, norm_obs=True, norm_reward=False, clip_obs=10.0)
  return venv


def ppo_kwargs(config: PPOConfig, hparams: HParams, episode_length: int) -> dict[str, Any]:
  """Arguments of `stable_baselines3.PPO` for the run our PPO makes of `config` and `hparams`:
  the same rollout, minibatch size, epochs, losses, optimiser settings and networks (separate
  actor and critic MLPs of `config.hidden_sizes`, orthogonal init, state-independent log-std).

  Raises:
    ValueError: for what SB3's PPO has no counterpart of (`reward_scale` != 1: scale the task's
      `reward_scales` instead, which both trainers then see).
  """
  validate_config(config, episode_length)
  if float(hparams.reward_scale) != 1.0:
    raise ValueError("SB3's PPO has no reward_scale: scale the task's reward_scales instead")
  n_steps = config.rollout_length(episode_length)
  activation = {"tanh": torch.nn.Tanh, "relu": torch.nn.ReLU}[config.activation]
  clip_vf = float(hparams.clip_range_vf)
  return {
      "learning_rate": float(hparams.learning_rate),
      "n_steps": n_steps,
      "batch_size": config.num_envs * n_steps // config.num_minibatches,
      "n_epochs": config.n_epochs,
      "gamma": float(hparams.gamma),
      "gae_lambda": float(hparams.gae_lambda),
      "clip_range": float(hparams.clip_range),
      "clip_range_vf": None if math.isinf(clip_vf) else clip_vf,
      "normalize_advantage": config.normalize_advantage,
      "ent_coef": float(hparams.ent_coef),
      "vf_coef": float(hparams.vf_coef),
      "max_grad_norm": float(hparams.max_grad_norm),
      "policy_kwargs": {
          "net_arch": {"pi": list(config.hidden_sizes), "vf": list(config.hidden_sizes)},
          "activation_fn": activation,
          "log_std_init": float(hparams.log_std_init),
          "ortho_init": True,
      },
  }
