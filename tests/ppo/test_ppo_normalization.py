"""Running observation statistics against NumPy's moments of all the data seen."""

import jax.numpy as jnp
import numpy as np

from ppo.normalization import CLIP_OBS, init_stats, normalize, update_stats


def test_merged_batches_match_moments_of_the_concatenation():
  rng = np.random.default_rng(0)
  batches = [rng.normal(loc=3.0, scale=[0.5, 2.0, 7.0], size=(n, 3)) for n in (1, 17, 64, 5)]
  stats = init_stats(3)
  for batch in batches:
    stats = update_stats(stats, jnp.asarray(batch, jnp.float32))
  data = np.concatenate(batches)
  np.testing.assert_allclose(stats.mean, data.mean(0), rtol=1e-4)
  np.testing.assert_allclose(stats.var, data.var(0), rtol=1e-3)
  np.testing.assert_allclose(stats.count, len(data) + 1e-4, rtol=1e-6)


def test_normalize_standardises_and_clips():
  stats = update_stats(init_stats(2), jnp.array([[0.0, 10.0], [2.0, 30.0]]))  # mean (1, 20), std (1, 10)
  out = normalize(stats, jnp.array([[2.0, 40.0], [1e6, -1e6]]))
  np.testing.assert_allclose(out[0], [1.0, 2.0], rtol=1e-3)
  np.testing.assert_allclose(out[1], [CLIP_OBS, -CLIP_OBS])


def test_image_entries_pass_through_and_do_not_enter_the_moments():
  """Observations [vector (3) | image (2 x 2 x 2)]: statistics of the vector part only."""
  from ppo.normalization import normalized_size

  size = normalized_size(3 + 8, (2, 2, 2))
  assert size == 3 and normalized_size(5, None) == 5
  rng = np.random.default_rng(1)
  batches = [rng.normal(loc=-2.0, scale=4.0, size=(n, 11)) for n in (6, 9)]
  stats = init_stats(size)
  for batch in batches:
    stats = update_stats(stats, jnp.asarray(batch, jnp.float32))
  data = np.concatenate(batches)
  np.testing.assert_allclose(stats.mean, data[:, :3].mean(0), rtol=1e-4)
  np.testing.assert_allclose(stats.var, data[:, :3].var(0), rtol=1e-3)
  obs = jnp.asarray(rng.normal(size=(4, 11)) * 50, jnp.float32)
  out = np.asarray(normalize(stats, obs))
  np.testing.assert_array_equal(out[:, 3:], np.asarray(obs)[:, 3:])  # pixels unchanged, unclipped
  expected = np.clip((np.asarray(obs)[:, :3] - data[:, :3].mean(0)) / data[:, :3].std(0), -CLIP_OBS, CLIP_OBS)
  np.testing.assert_allclose(out[:, :3], expected, rtol=1e-3, atol=1e-3)


def _sb3_reward_scaling(rewards, dones, gamma, epsilon=1e-8):
  """SB3 VecNormalize.step_wait's reward branch as a NumPy loop (RunningMeanStd(epsilon=1e-4), no clip):
  returns = returns * gamma + r; ret_rms.update(returns); r / sqrt(ret_rms.var + eps); returns[done] = 0."""
  mean, var, count = 0.0, 1.0, 1e-4
  returns = np.zeros(rewards.shape[1])
  out = []
  for r, d in zip(rewards, dones):
    returns = returns * gamma + r
    batch_mean, batch_var, n = returns.mean(), returns.var(), len(returns)
    delta, total = batch_mean - mean, count + n
    mean, var = mean + delta * n / total, (var * count + batch_var * n + delta**2 * count * n / total) / total
    count = total
    out.append(r / np.sqrt(var + epsilon))
    returns[d > 0] = 0.0
  return np.stack(out), mean, var


def test_scale_rewards_matches_sb3_vecnormalize():
  from ppo.normalization import scale_rewards

  rng = np.random.default_rng()
  rewards = rng.normal(3.0, 5.0, size=(40, 6)) * (rng.random((40, 6)) < 0.7)
  dones = (rng.random((40, 6)) < 0.1).astype(np.float32)
  gamma = 0.97
  expected, mean, var = _sb3_reward_scaling(rewards, dones, gamma)
  stats, discounted, got = init_stats(1), jnp.zeros(6), []
  for r, d in zip(rewards, dones):
    stats, discounted, scaled = scale_rewards(stats, discounted, jnp.asarray(r, jnp.float32),
                                              jnp.asarray(d), jnp.float32(gamma))
    got.append(np.asarray(scaled))
  np.testing.assert_allclose(np.stack(got), expected, rtol=2e-4, atol=1e-6)
  np.testing.assert_allclose([stats.mean[0], stats.var[0]], [mean, var], rtol=2e-4)


def test_standardize_inverts():
  from ppo.normalization import standardize, unstandardize

  rng = np.random.default_rng()
  data = rng.normal(-40.0, 300.0, size=(500, 1))
  stats = update_stats(init_stats(1), jnp.asarray(data, jnp.float32))
  x = jnp.asarray(rng.normal(size=7) * 1000, jnp.float32)
  z = standardize(stats, x)
  np.testing.assert_allclose(z, (np.asarray(x) - data.mean()) / data.std(), rtol=1e-3)
  np.testing.assert_allclose(unstandardize(stats, z), x, rtol=1e-5, atol=1e-2)
