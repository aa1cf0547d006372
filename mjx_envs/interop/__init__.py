"""Adapters between this project's tasks and the field's other APIs.

Each module imports its optional dependency on import, so import the one you need:

  `mjx_envs.interop.gym_env`    our tasks as Gymnasium `Env` and `VectorEnv` (extra `[gym]`)
  `mjx_envs.interop.sb3`        the vector env as a Stable-Baselines3 `VecEnv` (extra `[sb3]`)
  `mjx_envs.interop.brax_env`   our tasks as Brax envs for `brax.training`, and Brax / MuJoCo
                                Playground envs as our `Env` for `ppo` (brax is a dependency)
"""
