"""Sorted neighbour lists and the decision made on them, against the dense kernel and `decide`."""

import jax
import numpy as np
import pytest

import kernel_rl as kr
import kernel_rl_reference as ref
import toy_clutter


def _dataset(rng, n=16, k=4, f=3, t=None):
  t = int(rng.integers(4, n)) if t is None else t
  arrays = ref.random_arrays(rng, n, k, f, t)
  return kr.make_dataset(**arrays), arrays


def test_full_lists_hold_the_kernel_at_every_eps(rng):
  for _ in range(3):
    data, a = _dataset(rng)
    t, n = int(a["t"]), len(a["rewards"])
    lists = kr.neighbour_lists(data, n)
    sq = np.asarray(lists.sq_dist)
    assert np.all(sq[..., 1:] >= sq[..., :-1]), "lists are sorted nearest first"
    for _ in range(4):
      eps = ref.random_eps(rng, 0, 10)
      want = ref.candidate_kernel(a["features"], a["types"], a["candidate_mask"], a["executed"], t,
                                  eps)
      got = ref.kernel_from_lists(lists, n, a["types"], a["candidate_mask"] & (np.arange(n) <= t)[:, None],
                              eps)
      np.testing.assert_array_equal(got, want)


@pytest.mark.parametrize("learner", kr.LEARNERS)
def test_decision_on_lists_matches_dense_decision(rng, learner):
  for _ in range(3):
    data, a = _dataset(rng, n=int(rng.integers(8, 24)))
    n = len(a["rewards"])
    eps = ref.random_eps(rng)
    key = jax.random.key(int(rng.integers(1 << 30)))
    dense = kr.decide(data, eps, key, learner=learner)
    warm = rng.uniform(0, 2, n).astype(np.float32)  # any warm start: the fixed point is unique
    sparse = kr.decide(data, eps, key, learner=learner, neighbours=kr.neighbour_lists(data, n),
                       values=warm)
    np.testing.assert_array_equal(np.asarray(sparse.counts), np.asarray(dense.counts))
    np.testing.assert_allclose(np.asarray(sparse.q), np.asarray(dense.q), atol=2e-5)
    np.testing.assert_allclose(np.asarray(sparse.values), np.asarray(dense.values), atol=2e-5)
    assert int(sparse.saturated) == 0 and bool(sparse.converged)
    # same key, same completely new actions or a clear best: the same choice
    scores = np.sort(np.asarray(dense.scores)[np.isfinite(dense.scores)])
    if np.any(np.isposinf(dense.scores)) or len(scores) < 2 or scores[-1] - scores[-2] > 1e-4:
      assert int(sparse.action) == int(dense.action)


def test_short_lists_report_saturation(rng):
  data, a = _dataset(rng, n=16, t=15)
  short = kr.neighbour_lists(data, 2)
  big = np.array([1e3, 1e3], np.float32)  # every same-type pair is a neighbour
  decision = kr.decide(data, big, jax.random.key(0), neighbours=short)
  assert int(decision.saturated) > 0
  assert int(kr.decide(data, big, jax.random.key(0),
                       neighbours=kr.neighbour_lists(data, 16)).saturated) == 0


def test_neighbour_lists_bad_input(rng):
  data, _ = _dataset(rng, n=8, t=5)
  with pytest.raises(ValueError, match="width"):
    kr.neighbour_lists(data, 9)
  with pytest.raises(ValueError, match="neighbours"):
    kr.decide(data, [1.0, 1.0], jax.random.key(0), neighbours=(1, 2))
  with pytest.raises(ValueError, match="values"):
    kr.decide(data, [1.0, 1.0], jax.random.key(0), neighbours=kr.neighbour_lists(data, 8),
              values=np.zeros(3))


def test_short_lists_merged_one_transition_at_a_time_equal_the_lists_built_from_scratch(rng):
  """Lists of 3 fill within a few steps; from then a transition enters only the lists whose last
  entry is farther, and the farthest entry drops out. The agent's lists, step by step, against the
  lists built from scratch (top_k over every executed action)."""
  k, f, width = 6, 4, 3
  env = toy_clutter.ToyClutter(int(rng.integers(1 << 30)), k, f)
  agent = kr.KernelRLAgent(f, k, initial_capacity=40, max_neighbours=width, retune_every=0,
                           eps=(1.0, 1.0), seed=int(rng.integers(99)))
  entered = []
  for _ in range(39):
    features, types = env.candidates()
    action = agent.choose(features, types)
    before = jax.tree.map(np.array, agent.neighbours)
    agent.observe(*env.step(action))
    data = jax.tree.map(np.array, agent.dataset)
    j = agent.t - 1
    g = data.features[j, data.executed[j]]
    same = data.candidate_mask & (data.types == data.types[j, data.executed[j]])
    d = np.where(same & (np.arange(len(same)) <= j)[:, None],
                 np.sum(np.square(data.features - g), -1), np.inf)
    entered.append(np.mean(d[: j + 1] < before.sq_dist[: j + 1, :, -1]))
    want = kr.neighbour_lists(data, width)
    rows = agent.t  # states 0 .. t - 1 hold lists; row t has no state yet
    np.testing.assert_array_equal(np.asarray(agent.neighbours.sq_dist)[:rows], want.sq_dist[:rows])
    np.testing.assert_array_equal(np.asarray(agent.neighbours.index)[:rows], want.index[:rows])
  assert min(entered[-10:]) < 0.5  # full lists: most transitions enter a minority of them
