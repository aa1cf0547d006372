"""MJX-vectorised Franka Panda manipulation tasks with a functional API.

    env = mjx_envs.make("reach_random_cube")
    state = env.reset(key); state = env.step(state, action)

On CPU call `mjx_envs.configure_cpu()` before the first JAX computation (see `mjx_envs.xla`).
"""

from mjx_envs.xla import CPU_XLA_FLAGS, configure_cpu
from mjx_envs.core import BatchedEnv, Env, State, check_action
from mjx_envs.registry import default_config, make, make_for_worlds, register, registered
from mjx_envs import tasks  # noqa: F401  (registers the tasks)

__all__ = [
    "BatchedEnv",
    "CPU_XLA_FLAGS",
    "check_action",
    "Env",
    "State",
    "configure_cpu",
    "default_config",
    "make",
    "make_for_worlds",
    "register",
    "registered",
]
