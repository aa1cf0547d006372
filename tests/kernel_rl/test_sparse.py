"""The "sparse" engine (kernel sums, reverse lists, lazy value iteration) against brute force, the
neighbour lists and the dense decision."""

import jax
import numpy as np
import pytest

import kernel_rl as kr
import kernel_rl_reference as ref
import toy_clutter
from compile_counter import CompileCounter
from test_agent import _boundary_pairs, _reference_q

K, F = 6, 4


def _brute_kernel(features, types, mask, executed, num_states, num_transitions, eps):
  """[N, K, N] bool: slot (i, k), i < num_states, against executed j < num_transitions, by a
  float32 sum of squared differences accumulated in feature order (numpy, every pair)."""
  n, k, f = features.shape
  g = features[np.arange(n), executed]  # [N, F] executed actions
  diff = features[:, :, None, :] - g[None, None, :, :]
  sq = np.zeros((n, k, n), np.float32)
  for d in range(f):
    sq = sq + np.square(diff[..., d])
  same = types[:, :, None] == types[np.arange(n), executed][None, None, :]
  inside = sq <= np.square(np.where(types == kr.GRASP, eps[0], eps[1]).astype(np.float32))[..., None]
  return (same & inside & mask[..., None] & (np.arange(n) < num_states)[:, None, None]
          & (np.arange(n) < num_transitions)[None, None, :])


def _column_kernel(sums, n, num_transitions):
  """[N, K, N] bool: (slot, j) iff the slot is in column j."""
  column, length = np.asarray(sums.column), np.asarray(sums.column_len)
  k = np.shape(sums.count)[1]
  out = np.zeros((n * k, n), bool)
  for j in range(num_transitions):
    entries = column[j, : length[j]]
    assert len(set(entries.tolist())) == len(entries), f"column {j} holds a slot twice"
    out[entries, j] = True
  return out.reshape(n, k, n)


def _check_columns(sums, kernel, terminal, num_states, num_transitions):
  """Every active slot is in exactly the columns of its kernel neighbours (non-terminal ones: a
  terminal b_j never changes); the active slots' counts are the kernel's."""
  n = kernel.shape[0]
  active = np.asarray(sums.active)
  want = kernel & active[..., None] & ((np.arange(n) < num_transitions) & ~terminal)
  np.testing.assert_array_equal(_column_kernel(sums, n, num_transitions), want)
  rows = active & (np.arange(n) < num_states)[:, None]
  np.testing.assert_array_equal(np.where(rows, np.asarray(sums.count), 0),
                                np.where(rows, kernel.sum(-1), 0))


def _lattice_world(rng, n, k, f):
  """Candidates at a type's base point plus two unit steps among the first 6 coordinates: integer
  features whose squared distances are small integers (0: duplicates, 4: exactly at eps = 2)."""
  base = rng.integers(-3, 4, (2, f)).astype(np.float32)
  types = (rng.random((n, k)) < 0.6).astype(np.int32)
  steps = np.eye(f, dtype=np.float32)[rng.integers(0, 6, (n, k, 2))].sum(-2)
  mask = rng.random((n, k)) < 0.85
  mask[np.arange(n), rng.integers(0, k, n)] = True
  return base[types] + steps, types, mask


@pytest.mark.parametrize("dim", [3, 24])
def test_prefilter_never_drops_a_neighbour(rng, dim):
  """The projection to D of F = 24 dimensions prefilters every query of add_state and
  add_transition (choose and observe): the agent's counts at every step and its columns against
  brute-force float32 distances, with duplicates (eps = 0) and pairs exactly at eps = 2. With
  D = F the projected distance of a pair at eps is eps up to rounding: only the prefilter's
  rounding allowance keeps it."""
  n, k, f = 20, 5, 24
  features, types, mask = _lattice_world(rng, n, k, f)
  for eps in (np.zeros(2, np.float32), np.full(2, 2.0, np.float32),
              np.array([2.0, np.sqrt(6.5)], np.float32)):
    agent = kr.KernelRLAgent(f, k, engine="sparse", projection_dim=dim, retune_every=0, eps=eps,
                             initial_capacity=n, seed=int(rng.integers(99)))
    executed = np.zeros(n, np.int32)
    rewards = (rng.random(n) < 0.5).astype(np.float32)
    for t in range(n - 1):
      executed[t] = agent.choose(features[t], types[t], mask[t])
      want = _brute_kernel(features, types, mask, executed, t + 1, t, eps)
      np.testing.assert_array_equal(np.asarray(agent.last_decision.counts), want[t].sum(-1))
      agent.observe(float(rewards[t]), bool(types[t, executed[t]] == kr.GRASP))
    want = _brute_kernel(features, types, mask, executed, n - 1, n - 1, eps)
    terminal = types[np.arange(n), executed] == kr.GRASP
    _check_columns(agent.kernel_sums, want, terminal, n - 1, n - 1)
    sq = np.sum(np.square(features[:, :, None] - features[np.arange(n), executed][None, None]), -1)
    on_edge = want & (sq == np.float32(eps[types])[..., None] ** 2)
    assert np.any(on_edge & (sq > 0)) or eps[0] == 0, "no pair at exactly eps"
    assert np.sum(want[:, :, :] & (sq == 0)) > n - 1 or eps[0] > 0, "no duplicate but self-pairs"


@pytest.mark.parametrize("learner", kr.LEARNERS)
def test_sparse_agent_decides_as_the_dense_kernel(rng, tmp_path, learner):
  """Every step of the sparse agent against the dense decision on the same data and eps, on fresh
  toy worlds, re-tuning (and so rebuilding) at every step, saved and loaded half-way, its
  capacity doubled at t = 12: the same
  counts, Q to 2e-5, the same action where it is clear, and the columns holding exactly the
  kernel's pairs.

  A pair within float32 rounding of the eps boundary (see test_agent; the search puts eps on data
  distances, the top of its ladder is the farthest pair) may fall either side in the dense kernel
  (norms minus twice the dot product) and in sums of squared differences, which XLA may also round
  differently in different programs (the lists engine's do, at about one step in three here).
  The reference kernel is numpy's float32 sum of squared differences; where it differs from the
  dense kernel, the reference Q is policy iteration on it (as in test_agent). Should the sparse
  engine's own kernel (its columns and s_t's counts) differ from it at such a pair, only the
  counts are checked there, to lie between the kernel without and with those pairs."""
  seed = int(rng.integers(1 << 30))
  env = toy_clutter.ToyClutter(seed, K, F)
  path = tmp_path / "sparse.npz"
  agent = kr.KernelRLAgent(F, K, learner=learner, engine="sparse", initial_capacity=12,
                           seed=int(rng.integers(99)), path=path)  # doubles to 24 at t = 12
  rebuilds, last_eps, edge_steps = 0, None, 0
  for step in range(20):
    if step == 10:
      agent = kr.KernelRLAgent.load(path)
    features, types = env.candidates()
    key = jax.random.fold_in(jax.random.key(agent.config["seed"]), agent.t)
    eps = agent.eps.copy()
    rebuilds += last_eps is not None and not np.array_equal(eps, last_eps)
    last_eps = eps
    action = agent.choose(features, types)
    data = jax.tree.map(np.array, agent.dataset)
    dense = kr.decide(data, eps, key, learner=learner)
    got = agent.last_decision
    n, t = len(data.rewards), int(data.t)
    states = data.candidate_mask & (np.arange(n) <= t)[:, None]
    want = _brute_kernel(data.features, data.types, data.candidate_mask, data.executed,
                                 t + 1, t, eps)
    on_edge = _boundary_pairs(data, eps) & states[..., None]
    differ = want != np.asarray(kr.candidate_kernel(data, eps))
    assert not np.any(differ & ~on_edge), np.argwhere(differ)
    if differ.any():
      q, counts = _reference_q(want, data, learner)
    else:
      q, counts = np.asarray(dense.q), np.asarray(dense.counts)
    active = (np.asarray(agent.kernel_sums.active)[..., None]
              & ((np.arange(n) < t) & ~data.terminal))
    mismatch = (_column_kernel(agent.kernel_sums, n, t) != (want & active)) & active
    assert not np.any(mismatch & ~on_edge), np.argwhere(mismatch & ~on_edge)
    if learner == "model" and mismatch.any() or not np.array_equal(got.counts, counts):
      low = np.sum(want[t] & ~on_edge[t], -1)
      assert np.all(low <= got.counts) and np.all(got.counts <= low + on_edge[t].sum(-1))
      edge_steps += 1
    else:
      np.testing.assert_array_equal(np.asarray(got.counts), counts)
      np.testing.assert_allclose(np.asarray(got.q), q, atol=2e-5)
      scores = np.sort(np.asarray(dense.scores)[np.isfinite(dense.scores)])
      clear = (np.any(np.isposinf(dense.scores)) or len(scores) < 2
               or scores[-1] - scores[-2] > 1e-4)
      if not differ.any() and clear:
        assert action == int(dense.action)
    assert int(got.saturated) == 0 and bool(got.converged)
    agent.observe(*env.step(action))
  assert rebuilds >= 2, "eps never changed: the test did not cross a re-tuning"
  assert agent.capacity == 24
  # A boundary pair decides a step in about one in seven here (4 of 20 steps with TEST_SEED=55, at
  # most 3 in five other seeds): ask for at least half of the 20 steps checked
  # exactly, which a rate of 1/7 misses with probability 2e-5 (binomial), where the earlier bound of
  # 3 failed about one seed in three.
  assert edge_steps <= 10, f"the engines disagreed at {edge_steps} of 20 steps: too few checked exactly"


def test_sums_do_not_drift(rng):
  """After a run of flushes, S = total + total_lo equals the float64 sum of the b_j its columns
  hold, to float32 rounding of one sum, on every active slot whose neighbours all have columns
  (non-terminal: here the pushes)."""
  env = toy_clutter.ToyClutter(int(rng.integers(1 << 30)), K, F)
  agent = kr.KernelRLAgent(F, K, engine="sparse", initial_capacity=48, retune_every=0,
                           eps=(2.0, 2.0), seed=1)
  flushed = 0
  for _ in range(40):
    action = agent.choose(*env.candidates())
    flushed += int(agent.last_decision.iterations)
    agent.observe(*env.step(action))
  agent.choose(*env.candidates())
  sums = agent.kernel_sums
  column = np.asarray(sums.column).reshape(-1)
  n, k = np.shape(sums.count)
  width = sums.column.shape[1]
  exact = np.bincount(column, np.repeat(np.asarray(sums.applied, np.float64), width),
                      minlength=n * k + 1)[: n * k]
  held = np.bincount(column, minlength=n * k + 1)[: n * k]
  total = (np.asarray(sums.total, np.float64) + np.asarray(sums.total_lo)).reshape(-1)
  check = np.asarray(sums.active).reshape(-1) & (held == np.asarray(sums.count).reshape(-1))
  check &= held > 0
  assert flushed > 0 and check.sum() > 10
  np.testing.assert_allclose(total[check], exact[check], rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize("gamma", [0.5, 0.9])
def test_propagation_is_within_its_bound_of_value_iteration(rng, gamma):
  """||V - V*|| <= tol for the lazy value iteration from any warm start, V* by float64 value
  iteration to convergence and, on a tiny world, the best of all deterministic policies."""
  for trial in range(4):
    n = 6 if trial == 0 else int(rng.integers(10, 24))
    k = 3 if trial == 0 else 4
    a = ref.random_arrays(rng, n, k, 3, n - 1)
    data = kr.make_dataset(**a)
    eps = ref.random_eps(rng)
    tol = 1e-2
    warm = rng.uniform(-2, 3, n).astype(np.float32)
    sums = kr.kernel_sums(data, eps, gamma=gamma, tol=tol, values=warm)
    kernel = ref.candidate_kernel(a["features"], a["types"], a["candidate_mask"], a["executed"],
                                  n - 1, eps)
    v_star, _, _ = ref.value_iteration(kernel, a["rewards"], a["terminal"], gamma,
                                       a["candidate_mask"], iterations=2000)
    got = np.asarray(sums.values)
    assert np.max(np.abs(got - v_star)) <= tol + 1e-6
    if trial == 0:
      best, _, _ = ref.brute_force_best(kernel, a["rewards"], a["terminal"], gamma,
                                        a["candidate_mask"], np.ones(n, bool))
      assert np.max(np.abs(got - best)) <= tol + 1e-6
    exact = kr.kernel_sums(data, eps, gamma=gamma, tol=1e-7, values=warm)
    np.testing.assert_allclose(np.asarray(exact.values), v_star, atol=2e-6)


def test_nothing_compiles_after_the_first_decision_of_a_sparse_agent():
  env = toy_clutter.ToyClutter(5, K, F)
  agent = kr.KernelRLAgent(F, K, engine="sparse", initial_capacity=16, seed=1)
  features, types = env.candidates()
  agent.observe(*env.step(agent.choose(features, types)))  # compiles everything
  with CompileCounter() as counter:
    toy_clutter.run(agent, env, 14)  # re-tunes (and rebuilds) at every step
  assert counter.count == 0


def test_sparse_bad_input(rng):
  with pytest.raises(ValueError, match="engine"):
    kr.KernelRLAgent(F, K, engine="kd_tree")
  with pytest.raises(ValueError, match="max_column"):
    kr.KernelRLAgent(F, K, engine="sparse", max_column=0)
  with pytest.raises(ValueError, match="projection_dim"):
    kr.KernelRLAgent(F, K, engine="sparse", projection_dim=0)
  data = kr.make_dataset(**ref.random_arrays(rng, 8, K, F, 5))
  with pytest.raises(ValueError, match="projection_dim"):
    kr.kernel_sums(data, [1.0, 1.0], projection_dim=F + 1)
  with pytest.raises(ValueError, match="values"):
    kr.kernel_sums(data, [1.0, 1.0], values=np.zeros(3))
  with pytest.raises(ValueError, match="tol"):
    kr.kernel_sums(data, [1.0, 1.0], tol=0.0)


def test_full_columns_report_overflow():
  """Columns of W = 3 slots fill within a few steps at an eps that links every pair of a type: the
  dropped pairs are counted in `saturated`; with W = N K none is."""
  counts = {}
  for width in (3, 16 * K):
    env = toy_clutter.ToyClutter(2, K, F)
    agent = kr.KernelRLAgent(F, K, engine="sparse", initial_capacity=16, retune_every=0,
                             eps=(1e3, 1e3), max_column=width, seed=0)
    toy_clutter.run(agent, env, 10)
    agent.choose(*env.candidates())
    counts[width] = int(agent.last_decision.saturated)
  assert counts[3] > 0 and counts[16 * K] == 0
