"""Deterministic evaluation against a direct count, and the saved policy's round trip (its whole PPOConfig,
and a file written before policies held it)."""

import jax
import jax.numpy as jnp
import numpy as np

import mjx_envs
import ppo
from ppo import checkpoint, normalization


def _still_policy(env):
  """A policy whose mean action is 0: the point never moves."""
  config = ppo.PPOConfig()
  networks = ppo.make_networks(config, env.action_size)
  params = networks.init(jax.random.PRNGKey(0), env.observation_size, -1.0)
  params = params.replace(actor=jax.tree.map(jnp.zeros_like, params.actor))
  return ppo.Policy(networks, params, normalization.init_stats(env.observation_size), config, meta={})


def test_evaluate_counts_successes_and_lengths():
  env = mjx_envs.make("point_reach", episode_length=5, success_radius=0.5)
  policy = _still_policy(env)
  key, n = jax.random.PRNGKey(3), 2000
  result = ppo.evaluate(env, policy, key, num_episodes=n)
  # Standing still succeeds on the first step iff the episode started within the radius, else times out.
  starts = jax.vmap(env.reset)(jax.random.split(key, n))
  inside = np.asarray(starts.metrics["distance"] < 0.5, np.float64)
  assert 0.01 < inside.mean() < 0.2
  np.testing.assert_allclose(result["success_rate"], inside.mean(), rtol=1e-6)
  np.testing.assert_allclose(result["mean_length"], np.mean(np.where(inside > 0, 1, 5)), rtol=1e-6)


def test_policy_round_trips_its_whole_ppo_config(tmp_path):
  env = mjx_envs.make("point_reach", episode_length=9)
  config = ppo.PPOConfig(num_envs=3, n_steps=7, n_epochs=2, num_minibatches=7, hidden_sizes=(8, 4), activation="relu",
                         cnn_layers=((5, 3, 1),), cnn_features=17, normalize_observations=False,
                         normalize_advantage=False, normalize_returns=True, normalize_values=True)
  networks = ppo.make_networks(config, env.action_size)
  params = networks.init(jax.random.PRNGKey(1), env.observation_size, 0.3)
  stats = normalization.update_stats(normalization.init_stats(4), jax.random.normal(jax.random.PRNGKey(2), (9, 4)))
  meta = {"task": "point_reach", "task_options": {"episode_length": 9}}
  ppo.save_policy(tmp_path / "p.msgpack", ppo.Policy(networks, params, stats, config, meta), env)
  policy = ppo.load_policy(tmp_path / "p.msgpack")
  assert policy.config == config
  for a, b in zip(jax.tree.leaves((params, stats)), jax.tree.leaves((policy.params, policy.obs_stats)), strict=True):
    np.testing.assert_array_equal(a, b)
  assert policy.make_env().episode_length == 9
  obs = jax.random.normal(jax.random.PRNGKey(4), (3, 4))
  mean, _ = networks.policy(params, obs)  # normalize_observations=False: raw observations
  np.testing.assert_allclose(policy.act(obs), jnp.clip(mean, -1, 1), rtol=1e-6)


def test_policy_saved_before_policies_held_their_config_loads(tmp_path):
  """A file written the old way: six PPOConfig fields in the meta, the rest at their defaults."""
  env = mjx_envs.make("point_reach")
  networks = ppo.make_networks(ppo.PPOConfig(hidden_sizes=(8, 4), activation="relu"), env.action_size)
  params = networks.init(jax.random.PRNGKey(1), env.observation_size, 0.3)
  stats = normalization.update_stats(normalization.init_stats(4), jax.random.normal(jax.random.PRNGKey(2), (9, 4)))
  meta = {"task": "point_reach", "task_options": {"episode_length": 9}, "observation_size": 4, "action_size": 2,
          "hidden_sizes": [8, 4], "activation": "relu", "normalize_observations": True}
  checkpoint.save_policy(tmp_path / "p.msgpack", params, stats, meta)
  policy = ppo.load_policy(tmp_path / "p.msgpack")
  assert policy.config == ppo.PPOConfig(hidden_sizes=(8, 4), activation="relu")
  for a, b in zip(jax.tree.leaves((params, stats)), jax.tree.leaves((policy.params, policy.obs_stats)), strict=True):
    np.testing.assert_array_equal(a, b)
  assert policy.make_env().episode_length == 9
  obs = jax.random.normal(jax.random.PRNGKey(4), (3, 4))
  mean, _ = networks.policy(params, normalization.normalize(stats, obs))
  np.testing.assert_allclose(policy.act(obs), jnp.clip(mean, -1, 1), rtol=1e-6)


def test_evaluate_grid_matches_each_run_evaluated_alone():
  """A [C=2, S=2] grid of random policies: each member's statistics equal `evaluate` of it alone."""
  env = mjx_envs.make("point_reach", episode_length=8, success_radius=0.4)
  networks = ppo.make_networks(ppo.PPOConfig(), env.action_size)
  seed = int(np.random.default_rng().integers(1 << 30))
  keys = jax.random.split(jax.random.PRNGKey(seed), 4).reshape(2, 2, -1)
  params = jax.vmap(jax.vmap(lambda k: networks.init(k, env.observation_size, 0.0)))(keys)
  stats = jax.tree.map(lambda x: jnp.broadcast_to(x, (2, 2) + x.shape), normalization.init_stats(4))
  key = jax.random.PRNGKey(7)
  grid = ppo.evaluate_grid(env, networks, params, stats, ppo.PPOConfig(), key, 300)
  assert grid["success_rate"].shape == (2, 2)
  for c in range(2):
    for s in range(2):
      member = jax.tree.map(lambda x: x[c, s], (params, stats))
      alone = ppo.evaluate(env, ppo.Policy(networks, *member, ppo.PPOConfig(), {}), key, 300)
      np.testing.assert_allclose(grid["success_rate"][c, s], alone["success_rate"], atol=1e-6, err_msg=f"seed {seed}")
      np.testing.assert_allclose(grid["mean_return"][c, s], alone["mean_return"], rtol=1e-5, err_msg=f"seed {seed}")
