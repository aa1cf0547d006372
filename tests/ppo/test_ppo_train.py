"""The trainer: a sweep member equals the same run alone, chunks equal one scan, PPO learns point_reach."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import mjx_envs
import ppo
from ppo import sharding
from ppo.sweep import run_functions

SMALL = ppo.PPOConfig(num_envs=8, n_steps=32, n_epochs=3, num_minibatches=4)
GRID = [
    ppo.HParams(ent_coef=0.0, clip_range=0.2, learning_rate=1e-3),
    ppo.HParams(ent_coef=0.01, clip_range=0.1, learning_rate=3e-4),
]
SEEDS = [3, 7]


@pytest.fixture(scope="module")
def trainer():
  env = mjx_envs.make("point_reach", episode_length=20)
  return ppo.make_train(env, SMALL, total_steps=4 * 8 * 32, updates_per_chunk=2)


def _assert_trees_close(a, b, atol):
  # rtol 1e-6 besides atol: per-episode sums reach ~20, where one float32 ulp is 1.9e-6.
  for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
    np.testing.assert_allclose(np.asarray(x), np.asarray(y), atol=atol, rtol=1e-6)


@pytest.fixture(scope="module")
def grid_run(trainer):
  """`jit(vmap(vmap(train)))` over GRID x SEEDS: (keys, hparams, final state, metrics)."""
  hparams = ppo.stack_hparams(GRID)
  keys = ppo.run_keys(SEEDS, len(GRID))
  sweep = jax.jit(jax.vmap(jax.vmap(trainer.train, in_axes=(0, None)), in_axes=(0, 0)))
  return (keys, hparams) + sweep(keys, hparams)


def test_sweep_member_equals_single_run(trainer, grid_run):
  _, _, grid_state, grid_metrics = grid_run
  assert grid_metrics["charts/episode_return"].shape == (2, 2, trainer.num_updates)

  single = jax.jit(trainer.train)
  for c, hp in enumerate(GRID):
    for s, seed in enumerate(SEEDS):
      state, metrics = single(jax.random.PRNGKey(seed), hp)
      member = jax.tree.map(lambda x: x[c, s], (grid_state.params, grid_state.obs_stats, grid_metrics))
      _assert_trees_close(member, (state.params, state.obs_stats, metrics), atol=1e-5)
  # The members really differ: configurations and seeds are not broadcast copies.
  assert not np.allclose(grid_state.params.log_std[0, 0], grid_state.params.log_std[1, 0])
  assert not np.allclose(grid_state.params.log_std[0, 0], grid_state.params.log_std[0, 1])


def test_chunks_equal_one_scan(trainer, grid_run):
  """The sweep's chunked program (runs [C * S] flattened, run r = c * S + s) equals one scan per run."""
  keys, hparams, straight_state, straight = grid_run
  init, run_chunk = run_functions(trainer, sharding.run_mesh(1))
  run_keys = keys.reshape(-1, keys.shape[-1])
  run_hparams = jax.tree.map(lambda x: jnp.repeat(x, len(SEEDS)), hparams)
  state, chunks = init(run_keys, run_hparams), []
  for _ in range(trainer.num_chunks):
    state, metrics = run_chunk(state, run_hparams)
    chunks.append(metrics)
  grid_shaped = lambda tree: jax.tree.map(lambda x: x.reshape((len(GRID), len(SEEDS)) + x.shape[1:]), tree)
  state = grid_shaped(state)
  chunked = {k: np.concatenate([grid_shaped(m)[k] for m in chunks], -1) for k in chunks[0]}
  _assert_trees_close((state.params, state.env_state.obs), (straight_state.params, straight_state.env_state.obs), 1e-6)
  _assert_trees_close(chunked, straight, 1e-6)


def test_ppo_learns_point_reach():
  """Threshold: success rate >= 0.9 in training (last update) and >= 0.95 for the deterministic policy,
  after 100k env steps (about 10 s on 2 CPU cores, most of it compiling)."""
  env = mjx_envs.make("point_reach")
  trainer = ppo.make_train(env, ppo.PPOConfig(num_envs=16, num_minibatches=8), total_steps=100_000)
  state, metrics = jax.jit(trainer.train)(jax.random.PRNGKey(0), ppo.HParams(learning_rate=1e-3))
  success = np.asarray(metrics["charts/success_rate"])
  assert success[:3].mean() < 0.5, success  # it did not start out solved
  assert success[-1] >= 0.9, success
  policy = ppo.Policy(trainer.networks, state.params, state.obs_stats, trainer.config, meta={})
  result = ppo.evaluate(env, policy, jax.random.PRNGKey(99), num_episodes=500)
  assert result["success_rate"] >= 0.95, result


def test_episode_metrics_sum_each_term_over_finished_episodes(grid_run):
  """`episode/<term>` is the per-episode sum of the task's metric: point_reach's reward is
  progress_scale x progress + success_bonus x success_bonus, so the scaled sums rebuild the episode
  return, and `success` (1 on the last step only) gives the success rate."""
  _, _, _, metrics = grid_run
  config = mjx_envs.default_config("point_reach")
  rebuilt = (config.progress_scale * metrics["episode/progress"]
             + config.success_bonus * metrics["episode/success_bonus"])
  finished = np.isfinite(np.asarray(metrics["charts/episode_return"]))
  assert finished.any()
  np.testing.assert_allclose(np.asarray(rebuilt)[finished], np.asarray(metrics["charts/episode_return"])[finished],
                             rtol=1e-4, atol=1e-4)
  np.testing.assert_allclose(np.asarray(metrics["episode/success"])[finished],
                             np.asarray(metrics["charts/success_rate"])[finished], atol=1e-6)


def _late_metrics(config):
  """point_reach with rewards x 1000, 60k steps: every metric averaged over the last 10 updates."""
  env = mjx_envs.make("point_reach")
  trainer = ppo.make_train(env, ppo.PPOConfig(num_envs=16, num_minibatches=8, **config), total_steps=60_000)
  _, metrics = jax.jit(trainer.train)(jax.random.PRNGKey(1), ppo.HParams(learning_rate=1e-3, reward_scale=1000.0))
  return {k: float(np.nanmean(np.asarray(v)[-10:])) for k, v in metrics.items()}


@pytest.fixture(scope="module")
def plain_critic():
  return _late_metrics({})


@pytest.mark.parametrize("options", [{"normalize_returns": True}, {"normalize_values": True}])
def test_normalisation_lets_the_critic_follow_rewards_a_thousand_times_larger(options, plain_critic):
  """point_reach with rewards x 1000: the plain critic (output gain 1, Adam at 1e-3) explains little of
  the value targets' variance, while return scaling or value-target normalisation bring its explained
  variance above 0.9 (and with return scaling the targets near unit spread)."""
  normalised = _late_metrics(options)
  assert plain_critic["losses/explained_variance"] < 0.5, plain_critic["losses/explained_variance"]
  assert normalised["losses/explained_variance"] > 0.9, normalised["losses/explained_variance"]
  if options.get("normalize_returns"):
    assert 0.1 < normalised["values/target_std"] < 10.0, normalised["values/target_std"]
