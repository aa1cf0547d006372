"""The point_reach task: API shapes, termination on success, truncation at the time limit."""

import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import mjx_envs


def test_mjx_envs_registers_it_and_no_trainer_is_imported():
  """The task suite registers its own toy task: importing `mjx_envs` alone gives it, without `ppo`."""
  code = "import sys, mjx_envs; print('point_reach' in mjx_envs.registered(), 'ppo' in sys.modules)"
  out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
  assert out.split() == ["True", "False"]


def test_shapes_and_registry():
  assert "point_reach" in mjx_envs.registered()
  env = mjx_envs.make("point_reach", episode_length=7)
  state = jax.jit(env.reset)(jax.random.PRNGKey(0))
  assert state.obs.shape == (env.observation_size,) == (4,)
  state = jax.jit(env.step)(state, jnp.zeros(env.action_size))
  assert state.reward.shape == state.done.shape == state.truncated.shape == ()
  assert {"success", "distance"} <= set(state.metrics)


def test_success_terminates_and_time_limit_truncates():
  env = mjx_envs.make("point_reach", episode_length=3, max_speed=0.5)
  state = env.reset(jax.random.PRNGKey(1))
  state = state.replace(data=state.data.replace(pos=jnp.array([0.0, 0.0]), target=jnp.array([0.45, 0.0])))
  reached = env.step(state, jnp.array([1.0, 0.0]))  # lands at 0.5, within 0.1 of the target
  assert (reached.done, reached.truncated, reached.metrics["success"]) == (1.0, 0.0, 1.0)
  np.testing.assert_allclose(reached.reward, 10 * 0.4 + 1.0, rtol=1e-5)

  state = state.replace(data=state.data.replace(target=jnp.array([-0.9, 0.9])))
  for _ in range(3):
    assert state.done == 0.0
    state = env.step(state, jnp.array([1.0, 0.0]))  # away from the target
  assert (state.done, state.truncated, state.metrics["success"]) == (1.0, 1.0, 0.0)


def test_batched_auto_reset_keeps_final_obs():
  env = mjx_envs.BatchedEnv(mjx_envs.make("point_reach", episode_length=2), 4)
  first = jax.jit(env.reset)(jax.random.PRNGKey(0))
  step = jax.jit(env.step)
  state = step(step(first, jnp.zeros((4, 2))), jnp.zeros((4, 2)))
  assert np.all(state.done == 1.0) and np.all(state.truncated == 1.0)
  np.testing.assert_allclose(state.info["final_obs"], first.obs)  # the point never moved
  assert not np.allclose(state.obs, state.info["final_obs"])  # fresh episodes after the reset
  assert np.all(state.info["step"] == 0)


def test_action_of_the_wrong_shape_is_a_clear_error():
  env = mjx_envs.make("point_reach")
  state = env.reset(jax.random.PRNGKey(0))
  for shape in ((1,), (3,), (2, 2)):
    with pytest.raises(ValueError, match=r"action must have shape \(2,\)"):
      jax.jit(env.step)(state, jnp.zeros(shape))


def test_batched_env_needs_an_integer_number_of_envs():
  """BatchedEnv(env, 2.5) made 2 envs (issue 17, item 11)."""
  env = mjx_envs.make("point_reach")
  for bad in (2.5, 0, -1, True, "4", 4.0):
    with pytest.raises(ValueError, match="num_envs must be an integer >= 1"):
      mjx_envs.BatchedEnv(env, bad)
  assert mjx_envs.BatchedEnv(env, np.int64(3)).num_envs == 3
