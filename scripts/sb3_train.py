"""Stable-Baselines3 PPO on one of our tasks through the Gymnasium/SB3 adapter: the thesis's
original setup (SB3 PPO, MlpPolicy = separate 2 x 64 tanh actor and critic), on this project's
env code. Needs the `[sb3]` extra.

    python scripts/sb3_train.py --task reach_random_cube --total-steps 153600 --num-envs 64 \\
        --n-steps 60 --num-minibatches 4 --task-options '{"backend": "native"}' --out runs/sb3_reach

`--num-envs`, `--n-steps`, `--n-epochs`, `--num-minibatches`, `--ent-coef`, ... mean what they mean
for scripts/sweep.py (`mjx_envs.interop.sb3.ppo_kwargs` maps them onto SB3's arguments; the thesis
used one env and n_steps = 5 episodes). Writes `<out>/model.zip` (and `vecnormalize.pkl` with the
observation statistics) and prints one JSON line: env steps, wall-clock, env steps/s, and the
deterministic policy's success rate on `--eval-envs` fresh episodes.
"""

from __future__ import annotations

import dataclasses
import json
import pathlib
import time
from typing import Annotated

import tyro

import mjx_envs
import ppo
from ppo.config import HParams


@dataclasses.dataclass(frozen=True)
class SB3Config:
  """Train SB3's PPO on a registered task."""

  task: str = "reach_random_cube"
  """Registered task."""
  task_options: ppo.TaskOptions = dataclasses.field(default_factory=lambda: {"backend": "native"})
  """Task config overrides (a JSON object on the command line)."""
  total_steps: int = 153_600
  """Env steps (SB3 rounds up to whole rollouts, as our PPO)."""
  # The thesis: one env, n_steps = 5 episodes, SB3's batch_size 64 (here 5 minibatches of 60 for a
  # 300-step rollout: our configs need minibatches that divide the rollout).
  ppo: Annotated[ppo.PPOConfig, tyro.conf.OmitArgPrefixes] = ppo.PPOConfig(num_envs=1, num_minibatches=5)
  hparams: Annotated[HParams, tyro.conf.OmitArgPrefixes] = HParams()
  """Loss and optimiser settings (ent_coef: thesis 0 or 0.01); SB3 has no reward_scale, leave it at 1."""
  seed: int = 0
  """Seed of SB3 and of the envs."""
  eval_envs: int = 200
  """Fresh episodes for the deterministic evaluation after training (0 = skip)."""
  out: pathlib.Path = pathlib.Path("runs/sb3")
  """Output directory."""


def main(cfg: SB3Config) -> None:
  mjx_envs.configure_cpu()  # before the first JAX computation
  import numpy as np  # pylint: disable=import-outside-toplevel
  from stable_baselines3 import PPO  # pylint: disable=import-outside-toplevel

  from mjx_envs.interop import gym_env  # pylint: disable=import-outside-toplevel
  from mjx_envs.interop import sb3  # pylint: disable=import-outside-toplevel

  options = cfg.task_options
  episode_length = mjx_envs.make(cfg.task, **options).episode_length
  hparams = cfg.hparams
  venv = sb3.make_vec_env(cfg.task, cfg.ppo, **options)
  venv.seed(cfg.seed)
  model = PPO("MlpPolicy", venv, seed=cfg.seed, device="cpu",
              **sb3.ppo_kwargs(cfg.ppo, hparams, episode_length))
  tic = time.perf_counter()
  model.learn(cfg.total_steps)
  seconds = time.perf_counter() - tic
  cfg.out.mkdir(parents=True, exist_ok=True)
  model.save(cfg.out / "model.zip")
  normalize = getattr(venv, "normalize_obs", lambda obs: obs)
  if cfg.ppo.normalize_observations:
    venv.save(str(cfg.out / "vecnormalize.pkl"))
  result = {"task": cfg.task, "env_steps": int(model.num_timesteps), "train_s": seconds,
            "env_steps_per_s": model.num_timesteps / seconds}
  if model.ep_success_buffer:
    result["train_success_last_100"] = float(np.mean(model.ep_success_buffer))
  if cfg.eval_envs > 0:
    evaluation = gym_env.GymVectorEnv(cfg.task, cfg.eval_envs, **options)
    act = lambda obs: model.predict(normalize(obs), deterministic=True)[0]
    result.update({f"eval_{k}": v for k, v in gym_env.first_episode_success(evaluation, act).items()})
  print(json.dumps(result))


if __name__ == "__main__":
  main(tyro.cli(SB3Config))
