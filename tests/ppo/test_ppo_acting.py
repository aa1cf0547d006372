"""The one rollout of training and evaluation (`ppo.acting`): an unroll equals a Python loop of env
steps, and `make_train`'s collect and `evaluate`'s episodes are both that unroll."""

import jax
import jax.numpy as jnp
import numpy as np

import mjx_envs
import ppo
from ppo import acting
from ppo.evaluate import episode_statistics


def test_unroll_equals_a_loop_of_env_steps():
  env = mjx_envs.make("point_reach", episode_length=5)
  num_envs, length = 3, 8
  seed = int(np.random.default_rng().integers(2**31))
  key, reset_key = jax.random.split(jax.random.PRNGKey(seed))
  first = jax.vmap(env.reset)(jax.random.split(reset_key, num_envs))
  weights = jax.random.normal(jax.random.PRNGKey(seed + 1), (env.observation_size, env.action_size))
  policy = lambda carry, obs, step_key: (jnp.tanh(obs @ weights) + 0.1 * jax.random.normal(step_key, (num_envs, 2)),
                                         carry)
  record = lambda total, t: (total + t.next_state.reward, t.action)
  step = jax.vmap(env.step)
  state, total, actions = jax.jit(
      lambda s, k: acting.generate_unroll(step, s, policy, record, jnp.zeros(num_envs), k, length))(first, key)

  want_state, want_total = first, np.zeros(num_envs)
  for t, step_key in enumerate(jax.random.split(key, length)):
    action, _ = policy(None, want_state.obs, step_key)
    np.testing.assert_allclose(actions[t], action, rtol=1e-6, atol=1e-6)
    want_state = step(want_state, action)
    want_total = want_total + np.asarray(want_state.reward)
  assert actions.shape == (length, num_envs, env.action_size)
  np.testing.assert_allclose(total, want_total, rtol=1e-5, atol=1e-5)
  np.testing.assert_allclose(state.obs, want_state.obs, rtol=1e-5, atol=1e-5)


def test_training_and_evaluation_roll_out_with_the_same_function(monkeypatch):
  calls = []
  unroll = acting.generate_unroll

  def spy(step, env_state, policy, record, carry, key, length):
    calls.append(length)
    return unroll(step, env_state, policy, record, carry, key, length)

  monkeypatch.setattr(acting, "generate_unroll", spy)
  env = mjx_envs.make("point_reach", episode_length=7)
  trainer = ppo.make_train(env, ppo.PPOConfig(num_envs=4, n_steps=6, num_minibatches=2), total_steps=24)
  state, _ = jax.eval_shape(trainer.train, jax.random.PRNGKey(0), ppo.HParams())  # traced, not compiled
  assert calls == [6]
  act = lambda obs: jnp.zeros(obs.shape[:-1] + (env.action_size,))
  jax.eval_shape(lambda key: episode_statistics(env, act, key, 5), jax.random.PRNGKey(0))
  assert calls == [6, 7]
