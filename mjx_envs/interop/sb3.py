"""Our tasks as a Stable-Baselines3 `VecEnv`, and SB3's PPO with the settings of one of our PPO runs.

    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecMonitor
    venv = VecMonitor(SB3VecEnv("reach_random_cube", num_envs=64, backend="native"))
    PPO("MlpPolicy", venv, n_steps=300).learn(1_000_000)   # SB3's MlpPolicy: 2 x 64 tanh, as the thesis

    config, hparams = ppo.PPOConfig(num_envs=64, n_steps=60, num_minibatches=4), ppo.HParams()
    venv = make_vec_env("reach_random_cube", config, backend="native")
    PPO("MlpPolicy", venv, **ppo_kwargs(config, hparams, episode_length=60)).learn(153_600)

SB3 has its own vector API (same-step auto-reset, one `info` dict per env), not Gymnasium's
`VectorEnv`; this adapter translates `gym_env.GymVectorEnv` (all envs in one jitted call) into it:
`dones` = terminated | truncated, and for a finished env its `info` holds `terminal_observation`
(what SB3 bootstraps from) and `TimeLimit.truncated` (true for a time-limit end, so SB3 bootstraps
there and only there), beside the task's metrics and `is_success` (SB3 logs `rollout/success_rate`
from it). `make_vec_env` and `ppo_kwargs` read a `ppo.PPOConfig` and `ppo.HParams` by their fields
(the README's defaults table), so that this module imports no trainer and the trainer no torch.
Needs the `[sb3]` extra.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch
from gymnasium.vector import AutoresetMode
from stable_baselines3.common.vec_env import VecEnv, VecMonitor, VecNormalize

import mjx_envs
from mjx_envs.interop.gym_env import GymVectorEnv


class SB3VecEnv(VecEnv):
  """`num_envs` copies of a task as an SB3 `VecEnv` (see the module docstring).

  Args:
    task: a registered task name or an `Env` (or a ready `GymVectorEnv`, with no other argument).
    num_envs: environments stepped side by side.
    **options: task config overrides, e.g. `backend="native"`.
  """

  def __init__(self, task: str | mjx_envs.Env | GymVectorEnv, num_envs: int | None = None,
               **options):
    if isinstance(task, GymVectorEnv):
      if num_envs is not None or options:
        raise ValueError("a GymVectorEnv comes with its num_envs and options")
      if task.autoreset_mode != AutoresetMode.SAME_STEP:
        raise ValueError(f"SB3 resets in the same step: give a GymVectorEnv with autoreset_mode SAME_STEP, "
                         f"not {task.autoreset_mode}")
      self.venv = task
    else:
      if num_envs is None:
        raise ValueError("num_envs is required")
      self.venv = GymVectorEnv(task, num_envs, **options)
    self.render_mode = None
    super().__init__(self.venv.num_envs, self.venv.single_observation_space,
                     self.venv.single_action_space)
    self._actions = None

  def reset(self) -> np.ndarray:
    """Fresh episodes everywhere; the seed of `seed(s)` (that of env 0) applies to this reset."""
    obs, _ = self.venv.reset(seed=self._seeds[0])
    self._reset_seeds()
    return obs

  def step_async(self, actions: np.ndarray) -> None:
    self._actions = actions

  def step_wait(self):
    obs, reward, terminated, truncated, infos = self.venv.step(self._actions)
    done = terminated | truncated
    env_infos: list[dict[str, Any]] = []
    for i in range(self.num_envs):
      # A finished env's info is its last step's (Gymnasium's final_info), as SB3 reads is_success there.
      step_info = infos["final_info"] if done[i] else infos
      info = {k: v[i].item() for k, v in step_info.items()
              if not k.startswith("_") and k not in ("final_obs", "final_info")}
      if done[i]:
        info["terminal_observation"] = infos["final_obs"][i]
        info["TimeLimit.truncated"] = bool(truncated[i])
      env_infos.append(info)
    return obs, reward.astype(np.float32), done, env_infos

  def close(self) -> None:
    pass

  def get_attr(self, attr_name: str, indices=None) -> list[Any]:
    value = getattr(self, attr_name) if attr_name == "render_mode" else getattr(self.venv.task, attr_name)
    return [value for _ in self._indices(indices)]

  def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
    raise AttributeError("the environments share one task object; its attributes are read-only here")

  def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list[Any]:
    method = getattr(self.venv.task, method_name)
    return [method(*method_args, **method_kwargs) for _ in self._indices(indices)]

  def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
    return [False for _ in self._indices(indices)]

  def _indices(self, indices) -> list[int]:
    if indices is None:
      return list(range(self.num_envs))
    return [indices] if isinstance(indices, int) else list(indices)


def make_vec_env(task: str, config, **options) -> VecEnv:
  """`config.num_envs` envs of `task` for SB3 (`config` a `ppo.PPOConfig`), wrapped as our PPO sees
  them: episode statistics (`VecMonitor`) and, if `config.normalize_observations`, SB3's running
  observation normalisation (`VecNormalize`, clip 10, rewards as they are), the counterpart of ours."""
  venv = VecMonitor(SB3VecEnv(task, config.num_envs, **options))
  if config.normalize_observations:
    venv = VecNormalize(venv, norm_obs=True, norm_reward=False, clip_obs=10.0)
  return venv


def ppo_kwargs(config, hparams, episode_length: int) -> dict[str, Any]:
  """Arguments of `stable_baselines3.PPO` for the run our PPO makes of `config` and `hparams` (a
  `ppo.PPOConfig` and `ppo.HParams`): the same rollout, minibatch size, epochs, losses, optimiser
  settings and networks (separate actor and critic MLPs of `config.hidden_sizes`, orthogonal init,
  state-independent log-std).

  Raises:
    ValueError: for a `config` our PPO cannot run on this task (`config.validate`), and for what SB3's
      PPO has no counterpart of (`reward_scale` != 1: scale the task's `reward_scales` instead, which
      both trainers then see).
  """
  config.validate(episode_length)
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
