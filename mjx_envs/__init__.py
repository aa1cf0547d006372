"""MJX-vectorised Franka Panda manipulation tasks with a functional API.

    env = mjx_envs.make("reach_random_cube")
    state = env.reset(key); state = env.step(state, action)

On CPU call `mjx_envs.configure_cpu()` before the first JAX computation (see `mjx_envs.xla`).
"""

import contextlib as _contextlib
import io as _io

# mujoco.mjx prints "Failed to import warp" / "mujoco_warp" when warp-lang is absent. That is news
# only to someone who asks for backend="warp", who gets a clear error from `physics.WarpPhysics`; so
# the first import of mujoco.mjx, here before any module of ours, is silent.
with _contextlib.redirect_stdout(_io.StringIO()), _contextlib.redirect_stderr(_io.StringIO()):
  from mujoco import mjx as _mjx  # noqa: F401

from mjx_envs.xla import CPU_XLA_FLAGS, configure_cpu
from mjx_envs.core import BatchedEnv, Env, State, check_action
from mjx_envs.physics import resolve_backend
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
    "resolve_backend",
]
