"""decide (Boularias §5-6 and the §8 baseline) against a NumPy pipeline built from loops."""

import jax
import numpy as np
import pytest

import kernel_rl as kr
import kernel_rl_reference as ref
from compile_counter import CompileCounter


def _dataset(rng, n=16, k=4, f=3, t=None):
  t = int(rng.integers(4, n)) if t is None else t
  arrays = ref.random_arrays(rng, n, k, f, t)
  return kr.make_dataset(**arrays), arrays


def test_model_decision_matches_reference(rng):
  for _ in range(3):
    data, a = _dataset(rng)
    t = int(a["t"])
    eps = ref.random_eps(rng)
    decision = kr.decide(data, eps, jax.random.key(0))
    kernel = ref.candidate_kernel(a["features"], a["types"], a["candidate_mask"], a["executed"], t,
                                  eps)
    mask = a["candidate_mask"] & (np.arange(len(a["rewards"])) <= t)[:, None]
    v, q, counts = ref.value_iteration(kernel, a["rewards"], a["terminal"], 0.5, mask)
    np.testing.assert_allclose(np.asarray(decision.values)[: t + 1], v[: t + 1], atol=2e-5)
    np.testing.assert_array_equal(np.asarray(decision.counts), counts[t] * mask[t])
    np.testing.assert_allclose(np.asarray(decision.q), np.where(mask[t], q[t], 0), atol=2e-5)
    assert bool(decision.converged)
    _check_ucb_choice(decision, mask[t], t)


def test_value_regression_decision_matches_reference(rng):
  for _ in range(3):
    data, a = _dataset(rng)
    t = int(a["t"])
    eps = ref.random_eps(rng)
    decision = kr.decide(data, eps, jax.random.key(1), learner="value_regression")
    ef = a["features"][np.arange(t), a["executed"][:t]]
    et = a["types"][np.arange(t), a["executed"][:t]]
    g, complete = ref.discounted_returns(a["rewards"], a["terminal"], t, 0.5)
    kernel = ref.box_kernel(a["features"][t], a["types"][t], ef, et, eps)
    q = ref.nadaraya_watson(kernel * complete[:t], g[:t])
    mask = a["candidate_mask"][t]
    np.testing.assert_allclose(np.asarray(decision.q), np.where(mask, q, 0), atol=1e-6)
    np.testing.assert_array_equal(np.asarray(decision.counts), kernel.sum(1) * mask)
    _check_ucb_choice(decision, mask, t)


def _check_ucb_choice(decision, mask, t):
  counts, q = np.asarray(decision.counts), np.asarray(decision.q)
  new = mask & (counts == 0)
  action = int(decision.action)
  assert mask[action]
  if new.any():
    assert new[action]
  else:
    scores = np.where(mask, q + 0.1 * np.sqrt(2 * np.log(max(t, 1)) / np.maximum(counts, 1)),
                      -np.inf)
    assert scores[action] >= scores.max() - 1e-6


def test_learners_share_one_interface(rng):
  data, _ = _dataset(rng)
  a = kr.decide(data, [2.0, 2.0], jax.random.key(0), learner="model")
  b = kr.decide(data, [2.0, 2.0], jax.random.key(0), learner="value_regression")
  assert type(a) is type(b)
  assert jax.tree.map(np.shape, a) == jax.tree.map(np.shape, b)


def test_recompiles_only_when_capacity_changes(rng):
  data, _ = _dataset(rng, n=16, k=4, f=3, t=3)
  kr.decide(data, ref.random_eps(rng), jax.random.key(3), alpha=0.3, gamma=0.15)  # compiles
  with CompileCounter() as same_capacity:
    for t in (7, 11):
      data, _ = _dataset(rng, n=16, k=4, f=3, t=t)
      kr.decide(data, ref.random_eps(rng), jax.random.key(t), alpha=0.1 * t, gamma=0.1 * t / 2)
  assert same_capacity.count == 0
  with CompileCounter() as new_capacity:
    data, _ = _dataset(rng, n=32, k=4, f=3, t=20)
    kr.decide(data, [1.0, 1.0], jax.random.key(0))
  assert new_capacity.count >= 1


def test_decide_bad_input(rng):
  data, _ = _dataset(rng, t=5)
  key = jax.random.key(0)
  with pytest.raises(ValueError, match="learner"):
    kr.decide(data, [1.0, 1.0], key, learner="cover_tree")
  with pytest.raises(ValueError, match="eps"):
    kr.decide(data, [-1.0, 1.0], key)
  with pytest.raises(ValueError, match="gamma"):
    kr.decide(data, [1.0, 1.0], key, gamma=1.0)
  with pytest.raises(ValueError, match="do not fit capacity"):
    kr.decide(data._replace(t=np.int32(16)), [1.0, 1.0], key)
  with pytest.raises(ValueError, match="types"):
    kr.decide(data._replace(types=data.types[:, :2]), [1.0, 1.0], key)
  with pytest.raises(ValueError, match="rewards"):
    kr.decide(data._replace(rewards=data.rewards[:3]), [1.0, 1.0], key)
  mask = np.array(data.candidate_mask)
  mask[5] = False
  with pytest.raises(ValueError, match="no valid candidate"):
    kr.decide(data._replace(candidate_mask=mask), [1.0, 1.0], key)
  with pytest.raises(ValueError, match="sequence ids"):
    kr.decide(data._replace(sequence=data.sequence + 1), [1.0, 1.0], key)
