"""UCB of Boularias §6: the formula, and the uniform choice among completely new actions."""

import jax
import numpy as np
import pytest

import kernel_rl as kr


def test_ucb_scores_formula(rng):
  k = 9
  q = rng.random(k).astype(np.float32)
  counts = rng.integers(1, 20, k).astype(np.float32)
  t, alpha = 37, 0.1
  want = q + alpha * np.sqrt(2 * np.log(t) / counts)
  np.testing.assert_allclose(np.asarray(kr.ucb_scores(q, counts, t, alpha)), want, rtol=1e-6)


def test_new_actions_first_uniformly(rng):
  k = 6
  q = rng.random(k).astype(np.float32) + 10.0  # known actions look far better...
  counts = rng.integers(1, 5, k).astype(np.float32)
  new = np.array([1, 4, 5])
  counts[new] = 0.0
  mask = np.ones(k, bool)
  mask[5] = False  # ...and a masked slot is never chosen, new or not
  scores = kr.ucb_scores(q, counts, 12, 0.1, mask)
  choices = np.array([int(kr.ucb_choose(key, scores))
                      for key in jax.random.split(jax.random.key(int(rng.integers(1 << 30))), 400)])
  assert set(choices) == {1, 4}
  frac = np.mean(choices == 1)
  assert 0.4 < frac < 0.6  # uniform: 5 sigma is ~0.125


def test_no_new_action_takes_the_argmax(rng):
  q = np.array([0.3, 0.5, 0.4], np.float32)
  counts = np.array([1.0, 50.0, 50.0], np.float32)
  scores = np.asarray(kr.ucb_scores(q, counts, 100, 0.1))
  # the rarely tried action wins on its confidence bonus
  assert int(kr.ucb_choose(jax.random.key(0), scores)) == 0
  assert int(kr.ucb_choose(jax.random.key(0), kr.ucb_scores(q, counts, 100, 0.0))) == 1


@pytest.mark.parametrize("kwargs, message", [
    (dict(counts=np.ones(4)), "counts"),
    (dict(counts=-np.ones(3)), "non-negative"),
    (dict(alpha=-1.0), "alpha"),
    (dict(t=-1), "t must be"),
    (dict(mask=np.ones(2, bool)), "mask"),
])
def test_ucb_bad_input(kwargs, message):
  args = dict(q=np.zeros(3), counts=np.ones(3), t=5, alpha=0.1)
  args.update(kwargs)
  with pytest.raises(ValueError, match=message):
    kr.ucb_scores(**args)


def test_ucb_choose_needs_a_valid_action():
  with pytest.raises(ValueError, match="no valid candidate"):
    kr.ucb_choose(jax.random.key(0), np.full(3, -np.inf))


def test_tied_maximisers_are_chosen_uniformly(rng):
  k = 7
  q = rng.random(k).astype(np.float32) * 0.1
  counts = np.full(k, 3.0, np.float32)
  tied = rng.choice(k, 3, replace=False)
  q[tied] = 0.5  # the same score up to the bonus, which is equal for equal counts
  scores = kr.ucb_scores(q, counts, 20, 0.1)
  choices = np.array([int(kr.ucb_choose(key, scores))
                      for key in jax.random.split(jax.random.key(int(rng.integers(1 << 30))), 600)])
  assert set(choices) == set(tied.tolist())
  for i in tied:  # uniform: each about 1/3, 5 sigma is ~0.1
    assert abs(np.mean(choices == i) - 1 / 3) < 0.1
