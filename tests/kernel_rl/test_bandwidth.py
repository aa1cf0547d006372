"""Leave-one-sequence-out bandwidth learning (Boularias §7)."""

import numpy as np
import pytest

import kernel_rl as kr
import kernel_rl_reference as ref


@pytest.mark.parametrize("learner, target", [("model", "empirical"), ("model", "optimal"),
                                             ("value_regression", "empirical")])
def test_loso_error_matches_reference(rng, learner, target):
  for _ in range(3):
    n = int(rng.integers(12, 28))
    a = ref.random_arrays(rng, n, 3, 3, t=int(rng.integers(n // 2, n + 1)))
    data = kr.make_dataset(**a)
    eps = np.stack([ref.random_eps(rng, 0, 10) for _ in range(4)] + [np.zeros(2, np.float32)])
    num_folds = int(rng.choice([2, 3, 64]))
    got = np.asarray(kr.loso_bellman_error(data, eps, learner=learner, num_folds=num_folds,
                                           target=target))
    if target == "optimal":
      want = [ref.loso_error_optimal(a["features"], a["types"], a["candidate_mask"], a["executed"],
                                     a["rewards"], a["terminal"], a["sequence"], int(a["t"]), e,
                                     0.5, num_folds) for e in eps]
    else:
      want = [ref.loso_error(a["features"], a["types"], a["executed"], a["rewards"],
                             a["terminal"], a["sequence"], int(a["t"]), e, 0.5, learner,
                             num_folds) for e in eps]
    np.testing.assert_allclose(got, want, rtol=1e-4, atol=1e-6)


@pytest.mark.parametrize("learner, target", [("model", "empirical"), ("model", "optimal"),
                                             ("value_regression", "empirical")])
def test_loso_standard_error_matches_reference(rng, learner, target):
  """The spread of the held-out sequences' errors: sample std / sqrt(sequences), from the
  reference's explicit folds."""
  n = int(rng.integers(16, 28))
  a = ref.random_arrays(rng, n, 3, 3, t=n)
  data = kr.make_dataset(**a)
  eps = np.stack([ref.random_eps(rng, 0, 10) for _ in range(3)])
  num_folds = int(rng.choice([3, 64]))
  mean, se = map(np.asarray, kr.loso_bellman_error(data, eps, learner=learner, target=target,
                                                   num_folds=num_folds, standard_error=True))
  for e, got_mean, got_se in zip(eps, mean, se):
    if target == "optimal":
      folds = ref.loso_error_optimal(a["features"], a["types"], a["candidate_mask"], a["executed"],
                                     a["rewards"], a["terminal"], a["sequence"], n, e, 0.5,
                                     num_folds, per_fold=True)
    else:
      folds = ref.loso_error(a["features"], a["types"], a["executed"], a["rewards"], a["terminal"],
                             a["sequence"], n, e, 0.5, learner, num_folds, per_fold=True)
    want_se = np.std(folds, ddof=1) / np.sqrt(len(folds)) if len(folds) > 1 else 0.0
    np.testing.assert_allclose(got_mean, np.mean(folds), rtol=1e-4, atol=1e-6)
    np.testing.assert_allclose(got_se, want_se, rtol=1e-3, atol=1e-6)


@pytest.mark.parametrize("target", ["empirical", "optimal"])
def test_one_se_rule_takes_the_largest_bandwidth_within_one_standard_error(rng, target):
  """rule="one_se": at each of §7's four stages, the largest candidate whose average error is
  within one standard error of the least, re-derived from `loso_bellman_error` on the search's own
  candidates (a candidate within float noise, 1e-4, of the limit may go either way)."""
  a = ref.random_arrays(rng, 30, 3, 3, t=29)
  data = kr.make_dataset(**a)
  s = kr.loso_bandwidth_search(data, target=target, num_halvings=6, grid_size=5, rule="one_se")
  stages = ((s.grasp_ladder, np.zeros(7)), (s.grasp_grid, np.zeros(5)),
            (s.push_ladder, np.full(7, float(s.eps[0]))),
            (s.push_grid, np.full(5, float(s.eps[0]))))
  picked = []
  for column, (values, other) in zip((0, 0, 1, 1), stages):
    values = np.asarray(values, np.float64)
    pairs = np.stack([values, other] if column == 0 else [other, values], -1)
    mean, se = map(np.asarray, kr.loso_bellman_error(data, pairs, target=target,
                                                     standard_error=True))
    best = int(np.argmin(mean))
    limit = mean[best] + se[best]
    noise = 1e-4 * (abs(limit) + 1e-3)
    sure = values[mean <= limit - noise]  # inside for certain
    maybe = values[mean <= limit + noise]
    picked.append((sure.max() if len(sure) else values[best], maybe.max()))
  # the grids refine [eps*, 2 eps*] from the ladders' picks
  np.testing.assert_allclose(s.grasp_grid[0], s.grasp_grid[-1] / 2, rtol=1e-6)
  assert picked[0][0] - 1e-6 <= float(s.grasp_grid[0]) <= picked[0][1] + 1e-6
  assert picked[1][0] - 1e-6 <= float(s.eps[0]) <= picked[1][1] + 1e-6
  assert picked[2][0] - 1e-6 <= float(s.push_grid[0]) <= picked[2][1] + 1e-6
  assert picked[3][0] - 1e-6 <= float(s.eps[1]) <= picked[3][1] + 1e-6
  # and never a smaller bandwidth than the least error's
  default = kr.loso_bandwidth_search(data, target=target, num_halvings=6, grid_size=5)
  assert float(s.grasp_grid[0]) >= float(default.grasp_grid[0]) - 1e-6


def test_default_target_is_the_papers_empirical_policy(rng):
  """§7 as printed scores the Bellman error under the executed policy pi_hat: the default of both
  learners, the search's and the agent's, is the reference's empirical-policy error."""
  a = ref.random_arrays(rng, 20, 3, 3, t=19)
  data = kr.make_dataset(**a)
  eps = np.stack([ref.random_eps(rng, 0, 10) for _ in range(3)])
  for learner in kr.LEARNERS:
    want = [ref.loso_error(a["features"], a["types"], a["executed"], a["rewards"], a["terminal"],
                           a["sequence"], 19, e, 0.5, learner, 16) for e in eps]
    np.testing.assert_allclose(kr.loso_bellman_error(data, eps, learner=learner), want,
                               rtol=1e-4, atol=1e-6)
    agent = kr.KernelRLAgent(3, 3, learner=learner)
    assert agent.config["cv_target"] == "empirical"
  with pytest.raises(ValueError, match="needs the learned model"):
    kr.loso_bellman_error(data, eps, learner="value_regression", target="optimal")


def _clustered_episodes(rng, num_episodes=40, f=4, spread=0.05):
  """Grasps in a good (reward 1) or a bad (reward 0) cluster, optionally preceded by a push from a
  matching push cluster: [grasp+], [grasp-], [push+, grasp+], [push-, grasp-]. Distances within a
  cluster are <= 2 spread sqrt(f) = 0.2, between clusters >= 9.8.

  The clusters are tight on purpose. eps_grasp is searched with eps_push = 0 (§7), where every
  held-out push is predicted as 0 and its error (gamma V(s_{i+1}))^2 shrinks when the next grasp's
  value is *under*-estimated; a bandwidth that half-mixes the grasp clusters can therefore score
  slightly better than a clean one. With tight clusters no ladder or grid point falls in that
  half-mixing band, so the good range is unambiguous."""
  centres = {("g", 1): [0, 0, 0, 0], ("g", 0): [10, 0, 0, 0],
             ("p", 1): [0, 10, 0, 0], ("p", 0): [0, 0, 10, 0]}
  features, types, rewards, terminal = [], [], [], []
  for _ in range(num_episodes):
    good = int(rng.integers(0, 2))
    if rng.random() < 0.5:
      features.append(centres[("p", good)] + rng.uniform(-spread, spread, f))
      types.append(kr.PUSH)
      rewards.append(0.0)
      terminal.append(False)
    features.append(centres[("g", good)] + rng.uniform(-spread, spread, f))
    types.append(kr.GRASP)
    rewards.append(float(good))
    terminal.append(True)
  features.append(np.zeros(f))  # current state
  types.append(kr.GRASP)
  n = len(types)
  return kr.make_dataset(np.asarray(features, np.float32)[:, None, :],
                         np.asarray(types)[:, None], np.zeros(n, int), rewards + [0.0],
                         terminal + [False])


def _range(data, action_type):
  t = int(data.t)
  x = np.asarray(data.features)[:t, 0].astype(np.float64)
  is_type = np.asarray(data.types)[:t, 0] == action_type
  d = np.linalg.norm(x[:, None] - x[None], axis=-1)
  pair = is_type[:, None] & is_type[None]
  same = pair & (np.abs(d) < 5)
  return d[same].max(), d[pair & ~same].min()


@pytest.mark.parametrize("learner", kr.LEARNERS)
def test_search_recovers_the_known_good_range(rng, learner):
  data = _clustered_episodes(rng)
  search = kr.loso_bandwidth_search(data, learner=learner)
  eps = np.asarray(search.eps)
  grasp_within, grasp_between = _range(data, kr.GRASP)
  push_within, push_between = _range(data, kr.PUSH)
  assert grasp_within <= eps[0] < grasp_between, (eps, grasp_within, grasp_between)
  assert push_within <= eps[1] < push_between, (eps, push_within, push_between)
  # inside the good range every held-out transition is predicted exactly
  assert float(np.min(search.push_grid_error)) < 1e-8


def test_search_follows_the_paper_schedule(rng):
  a = ref.random_arrays(rng, 30, 3, 3, t=29)
  data = kr.make_dataset(**a)
  s = kr.loso_bandwidth_search(data, num_halvings=10, grid_size=5)
  t = int(a["t"])
  ef = a["features"][np.arange(t), a["executed"][:t]].astype(np.float64)
  et = a["types"][np.arange(t), a["executed"][:t]]
  for action_type, xi in ((kr.GRASP, s.xi[0]), (kr.PUSH, s.xi[1])):
    x = ef[et == action_type]
    want = np.linalg.norm(x[:, None] - x[None], axis=-1).max() if len(x) else 0.0
    np.testing.assert_allclose(float(xi), want, rtol=1e-5)
  np.testing.assert_allclose(s.grasp_ladder, s.xi[0] / 2.0 ** np.arange(11), rtol=1e-6)
  np.testing.assert_allclose(s.push_ladder, s.xi[1] / 2.0 ** np.arange(11), rtol=1e-6)
  # the grid refines [eps*, 2 eps*] around the ladder's best, and the result is on the grid
  best = s.grasp_ladder[np.argmin(np.asarray(s.grasp_ladder_error))]
  np.testing.assert_allclose(s.grasp_grid, np.linspace(best, 2 * best, 5), rtol=1e-5)
  assert float(s.eps[0]) in np.asarray(s.grasp_grid).tolist()
  assert float(s.eps[1]) in np.asarray(s.push_grid).tolist()
  # stage 1 is run with eps_push = 0: its errors equal loso_bellman_error at (ladder, 0)
  # (up to the value iteration's tolerance: the search warm-starts it from other candidates)
  direct = kr.loso_bellman_error(data, np.stack([s.grasp_ladder, np.zeros(11)], -1))
  np.testing.assert_allclose(direct, s.grasp_ladder_error, rtol=1e-4, atol=1e-6)


def test_bandwidth_bad_input(rng):
  data = kr.make_dataset(**ref.random_arrays(rng, 10, 2, 3, t=9))
  with pytest.raises(ValueError, match="eps_candidates"):
    kr.loso_bellman_error(data, np.ones(2))
  with pytest.raises(ValueError, match="eps_candidates"):
    kr.loso_bellman_error(data, -np.ones((3, 2)))
  with pytest.raises(ValueError, match="gamma"):
    kr.loso_bandwidth_search(data, gamma=1.0)
  with pytest.raises(ValueError, match="num_folds"):
    kr.loso_bandwidth_search(data, num_folds=0)
  with pytest.raises(ValueError, match="grid_size"):
    kr.loso_bandwidth_search(data, grid_size=1)
  with pytest.raises(ValueError, match="rule"):
    kr.loso_bandwidth_search(data, rule="1se")
  with pytest.raises(ValueError, match="learner"):
    kr.loso_bandwidth_search(data, learner="td")
  with pytest.raises(ValueError, match="executed"):
    kr.loso_bandwidth_search(data._replace(executed=np.full(10, 2, np.int32)))
