"""policy_iteration (Boularias §5) against brute-force enumeration of every deterministic policy."""

import numpy as np
import pytest

import kernel_rl as kr
import kernel_rl_reference as ref


def _random_kernel_mdp(rng, n=4, k=3, t=None):
  """States 0 .. t (t = n - 1: the last is the current state, no transition of its own)."""
  t = n - 1 if t is None else t
  kernel = rng.random((n, k, n)) < 0.45
  kernel[:, :, t:] = False  # only recorded transitions are data
  candidate_mask = rng.random((n, k)) < 0.8
  candidate_mask[:, 0] = True
  state_mask = np.arange(n) <= t
  rewards = rng.random(n).astype(np.float32) * (rng.random(n) < 0.6)
  terminal = rng.random(n) < 0.4
  return kernel, rewards, terminal, candidate_mask, state_mask


@pytest.mark.parametrize("method", kr.SOLVE_METHODS)
def test_policy_iteration_matches_brute_force(rng, method):
  for _ in range(6):
    n = rng.integers(3, 6)
    kernel, rewards, terminal, cmask, smask = _random_kernel_mdp(rng, n=n, k=3,
                                                                 t=rng.integers(1, n))
    gamma = rng.uniform(0.0, 0.9)
    result = kr.policy_iteration(kernel, rewards, terminal, gamma, cmask, smask,
                                 solve_method=method)
    best, _, all_values = ref.brute_force_best(kernel, rewards, terminal, gamma, cmask, smask)
    # optimality of a finite MDP: one policy is best at every state at once
    assert np.all(all_values <= best[None] + 1e-9)
    np.testing.assert_allclose(np.asarray(result.values), best, atol=2e-5)
    assert bool(result.converged)
    # the returned policy is admissible and its own value is the optimum
    policy = np.asarray(result.policy)
    assert np.all(cmask[np.arange(n)[smask], policy[smask]])
    own = ref.policy_value(kernel, rewards, terminal, policy, gamma, smask)
    np.testing.assert_allclose(own, best, atol=2e-5)
    # Q(s, pi*(s)) = V*(s)
    q = np.asarray(result.q)
    np.testing.assert_allclose(q[np.arange(n), policy][smask], best[smask], atol=2e-5)


def test_policy_model_rows_are_distributions_over_successors_and_s_F(rng):
  """T_pi's rows (§5): non-negative, mass on the successors of the push neighbours, the rest is
  s_F; against the entry-by-entry reference."""
  for _ in range(6):
    n = int(rng.integers(3, 9))
    kernel, rewards, terminal, _, _ = _random_kernel_mdp(rng, n=n, k=3)
    policy = rng.integers(0, 3, n)
    r_pi, t_pi = (np.asarray(x) for x in kr.policy_model(kernel, rewards, terminal, policy))
    want_r, want_t = ref.policy_model(kernel, rewards, terminal, policy, np.ones(n, bool))
    np.testing.assert_allclose(r_pi, want_r, atol=1e-6)
    np.testing.assert_allclose(t_pi, want_t, atol=1e-6)
    row = kernel[np.arange(n), policy].astype(float)
    to_successor = row * (~terminal & (np.arange(n) + 1 < n))
    share = np.where(row.sum(1) > 0, to_successor.sum(1) / np.maximum(row.sum(1), 1), 0.0)
    assert np.all(t_pi >= 0)
    np.testing.assert_allclose(t_pi.sum(1), share, atol=1e-6)  # 1 - P(s_F)


def test_unknown_action_has_value_zero():
  # the only candidate of state 0 has no neighbour: reward 0, then s_F
  kernel = np.zeros((2, 1, 2), bool)
  result = kr.policy_iteration(kernel, np.ones(2), np.zeros(2, bool), 0.5)
  assert np.asarray(result.values).tolist() == [0.0, 0.0]


def test_push_then_grasp_chain():
  # s0 -push-> s1 -grasp (r = 1)-> s_F; s2 is the current state, with a candidate like each.
  kernel = np.zeros((3, 2, 3), bool)
  kernel[0, 0, 0] = kernel[1, 0, 1] = True     # executed actions match themselves
  kernel[2, 0, 0] = kernel[2, 1, 1] = True     # s2: candidate 0 ~ the push, 1 ~ the grasp
  rewards = np.array([0.0, 1.0, 0.0], np.float32)
  terminal = np.array([False, True, False])
  result = kr.policy_iteration(kernel, rewards, terminal, 0.5,
                               np.array([[1, 0], [1, 0], [1, 1]], bool))
  np.testing.assert_allclose(np.asarray(result.values), [0.5, 1.0, 1.0], atol=1e-6)
  np.testing.assert_allclose(np.asarray(result.q)[2], [0.5, 1.0], atol=1e-6)
  assert int(result.policy[2]) == 1


@pytest.mark.parametrize("kwargs, message", [
    (dict(kernel=np.zeros((3, 2, 4), bool)), r"\[N, K, N\]"),
    (dict(rewards=np.zeros(4)), "rewards"),
    (dict(terminal=np.zeros(2, bool)), "terminal"),
    (dict(gamma=1.5), "gamma"),
    (dict(candidate_mask=np.ones((3, 3), bool)), "candidate_mask"),
    (dict(state_mask=np.ones(4, bool)), "state_mask"),
    (dict(max_iterations=0), "max_iterations"),
])
def test_policy_iteration_bad_input(kwargs, message):
  args = dict(kernel=np.zeros((3, 2, 3), bool), rewards=np.zeros(3), terminal=np.zeros(3, bool),
              gamma=0.5)
  args.update(kwargs)
  with pytest.raises(ValueError, match=message):
    kr.policy_iteration(**args)
