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
