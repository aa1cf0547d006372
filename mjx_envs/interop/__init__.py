"""Adapters between this project's tasks and the field's other APIs.

Each module imports its optional dependency on import, so import the one you need:

  `mjx_envs.interop.gym_env`    our tasks as Gymnasium `Env` and `VectorEnv` (extra `[gym]`)
  `mjx_envs.interop.sb3`        the vector env as a Stable-Baselines3 `VecEnv`, and SB3's PPO with
                                the settings of one of our `ppo` runs (extra `[sb3]`)
  `mjx_envs.interop.brax_env`   our tasks as Brax envs for `brax.training`, and Brax / MuJoCo
                                Playground envs as our `Env` for `ppo` (brax is a dependency)
"""

from __future__ import annotations

from typing import Any

from mjx_envs.core import Env
from mjx_envs.registry import make


def resolve_task(task: str | Env, options: dict[str, Any]) -> Env:
  """`make(task, **options)` for a task name; an `Env` as it is (options are then an error)."""
  if isinstance(task, str):
    return make(task, **options)
  if options:
    raise ValueError("task options are given to mjx_envs.make: pass a task name, not an Env, with them")
  return task
