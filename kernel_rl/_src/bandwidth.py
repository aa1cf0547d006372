"""Bandwidth learning by leave-one-sequence-out cross-validation (Boularias §7).

For a held-out sequence [t1, t2[ and bandwidths eps, the Bellman error is

    BE(eps) = 1 / (t2 - t1) sum_{i = t1}^{t2 - 1} (r_i + gamma V(s_{i+1}) - Q(s_i, a_i))^2

with V, Q learned from the other sequences only; the score of eps is the average of BE over the
held-out sequences. The search then follows §7: eps_grasp over xi_grasp / 2^n, n = 0 .. 10 with
eps_push = 0, refined on a grid over [eps*, 2 eps*]; then eps_push likewise with eps_grasp fixed.

Which V and Q (`target`):
  "empirical"  (every learner's default) the paper's §7 as printed: V_pi_hat, Q_pi_hat of the
               empirical policy pi_hat (the executed actions), from the learned model ("model") or
               from eq. 1 on the empirical returns ("value_regression", the §8 baseline).
  "optimal"    (the project's variant, "model" only) the Bellman optimality error of the learned Q*:
               Q = Q*_train(s_i, a_i) and V(s_{i+1}) = max_a Q*_train(s_{i+1}, a) over the
               candidates sampled in s_{i+1}, by value iteration on the MDP over U_t that the
               training sequences define (§5). Why (docs/kernel_rl.md, "Diagnosis"): under pi_hat a
               push that is followed by another push has the target gamma V_pi_hat(s_{i+1}), and at
               eps_push -> 0 every push has no neighbour, so V = 0 on every push and each such
               residual is exactly 0; with the long runs of pushes of exploration that degenerate
               fit wins, eps_push collapses, every push is then "completely new" to §6's rule and
               the robot keeps pushing. Under Q* the target of a push into a graspable state is
               gamma max_a Q*(s_{i+1}, a) > 0 whatever was executed next, which is the credit of
               §8-9 ("an object could have been immediately grasped in the state that followed the
               useful push").

Choices where the paper is silent (documented, deliberate):
  * A sequence is an episode: the run of pushes ended by a grasp (`Dataset.sequence`). Holding out
    whole episodes cuts no sample transition of the training part, since a push leads to the next
    state of its own episode.
  * Only completed sequences take part (their every s_{i+1} is s_F or has an executed action, so
    V_pi_hat(s_{i+1}) is defined); the episode still running at time t waits.
  * At most `num_folds` sequences are held out, one per fold: all of them while there are at most
    `num_folds`, then `num_folds` evenly spaced ones ending with the latest. This bounds the cost
    as D_t grows; each fold still leaves exactly one sequence out.
  * Held-out and training states share one system: every state's value comes from the training
    transitions alone (V(s_i) = R_hat(s_i, a_i) + gamma T_hat(s_i, a_i) V), so
    Q_pi_hat(s_i, a_i) = V_pi_hat(s_i) and V_pi_hat(s_{i+1}) are read off the same solve; an
    action with no training neighbour gets 0 (eq. 1).
  * The Bellman equation is solved by the Neumann iteration (`bellman.neumann_fixed_point`), all
    folds of one candidate in one [N, N] x [N, F] product per sweep: a factorisation per
    (candidate, fold) pair would be O(N^3) each. "optimal" runs value iteration instead, all folds
    of one candidate in one [N K, N] x [N, F] product per sweep, warm-started from the previous
    candidate's values (the candidates are evaluated in order, and neighbouring bandwidths have
    close values).
  * Ties go to the first candidate in the order of §7: on the ladder (xi, xi/2, ...) the larger,
    smoother bandwidth; on the grid (eps* upwards) eps* itself unless beaten.
  * `rule` "one_se" (not the paper's; the default is "min") takes instead the largest bandwidth
    whose error is within one standard error (over the held-out sequences) of the least, the
    one-standard-error rule of cross-validation (Breiman et al. 1984; Hastie, Tibshirani &
    Friedman, ESL 2nd ed., §7.10): on a handful of sequences a tiny bandwidth can win by less than
    the folds' spread (docs/kernel_rl.md, "eps_push collapse").
  * xi_type is the largest distance between executed actions of that type in D_t.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from kernel_rl._src import checks
from kernel_rl._src import dataset as ds
from kernel_rl._src.bellman import neumann_fixed_point
from kernel_rl._src.dataset import GRASP, PUSH
from kernel_rl._src.decision import LEARNERS
from kernel_rl._src.kernel import (bandwidth_of, data_center, executed_sq_distances,
                                   squared_distances)
from kernel_rl._src.regression import discounted_returns, safe_ratio

TARGETS = ("optimal", "empirical")
RULES = ("min", "one_se")

# Elements of the float32 [N, N] kernels held at once by the vmapped candidates.
_KERNEL_BATCH_ELEMENTS = 1 << 26


class BandwidthSearch(NamedTuple):
  """Result of `loso_bandwidth_search`.

  Attributes:
    eps: [2] the chosen (eps_grasp, eps_push).
    xi: [2] (xi_grasp, xi_push), the largest distances between executed actions of each type.
    grasp_ladder, grasp_ladder_error: [L] eps_grasp = xi_grasp / 2^n and their average BE.
    grasp_grid, grasp_grid_error: [G] the refinement over [eps*, 2 eps*].
    push_ladder, push_ladder_error, push_grid, push_grid_error: the same for eps_push.
  """

  eps: jax.Array
  xi: jax.Array
  grasp_ladder: jax.Array
  grasp_ladder_error: jax.Array
  grasp_grid: jax.Array
  grasp_grid_error: jax.Array
  push_ladder: jax.Array
  push_ladder_error: jax.Array
  push_grid: jax.Array
  push_grid_error: jax.Array


class _Folds(NamedTuple):
  """What every candidate eps shares: distances, folds and targets. Shapes: N data, F folds."""

  sq_dist: jax.Array  # [N, N] executed vs executed, inf across types / outside the usable data
  exec_types: jax.Array  # [N]
  rewards: jax.Array  # [N, 1]
  continues: jax.Array  # [N, 1] float, 1 iff s_{i+1} is the next recorded state
  returns: jax.Array  # [N, 1] empirical discounted returns (value-regression learner)
  train: jax.Array  # [N, F] float, training transitions of each fold
  test: jax.Array  # [N, F] float, held-out transitions of each fold
  xi: jax.Array  # [2]
  # "optimal" only (else None): every sampled candidate against every usable executed action.
  candidate_sq_dist: jax.Array | None  # [N, K, N], inf across types / unusable / invalid
  candidate_types: jax.Array | None  # [N, K]
  candidate_valid: jax.Array | None  # [N, K] valid candidates of usable states
  executed: jax.Array | None  # [N]


def _held_out_sequences(sequence, usable, num_folds):
  """[F] held-out sequence ids and [F] validity: all sequences while there are at most F, else F
  evenly spaced ones ending with the latest."""
  num_sequences = jnp.max(jnp.where(usable, sequence + 1, 0))
  f = jnp.arange(num_folds)
  spread = (f + 1) * num_sequences // num_folds - 1
  held = jnp.where(num_sequences <= num_folds, f, spread)
  return held, f < num_sequences


def _max_distance(sq_dist, exec_types, action_type):
  same = (exec_types[:, None] == action_type) & (exec_types[None, :] == action_type)
  return jnp.sqrt(jnp.max(jnp.where(same & jnp.isfinite(sq_dist), sq_dist, 0.0)))


def _candidate_sq_distances(data: ds.Dataset, usable, exec_features, exec_types):
  """[N, K, N] squared distance between candidate k of usable state i and usable executed action
  j (0 for the executed candidate against itself), inf where the kernel is 0 at any eps."""
  n, k = data.types.shape
  center = data_center(exec_features, usable)
  valid = data.candidate_mask & usable[:, None]

  def one_state(i):
    sq = squared_distances(data.features[i], exec_features, center)
    is_self = (jnp.arange(n)[None, :] == i) & (jnp.arange(k)[:, None] == data.executed[i])
    sq = jnp.where(is_self, 0.0, sq)
    comparable = ((data.types[i][:, None] == exec_types[None, :]) & usable[None, :]
                  & valid[i][:, None])
    return jnp.where(comparable, sq, jnp.inf)

  batch = int(max(1, min(n, (1 << 24) // (k * n))))
  return jax.lax.map(one_state, jnp.arange(n), batch_size=batch), valid


def prepare_folds(data: ds.Dataset, gamma, num_folds: int, with_candidates: bool = False) -> _Folds:
  exec_features, exec_types = ds.executed_actions(data)
  recorded = ds.transition_mask(data)
  returns, complete = discounted_returns(data.rewards, data.terminal, data.t, gamma)
  sq_all = executed_sq_distances(exec_features, exec_types, recorded)
  xi = jnp.stack([_max_distance(sq_all, exec_types, GRASP), _max_distance(sq_all, exec_types, PUSH)])
  usable = complete
  sq_dist = jnp.where(usable[:, None] & usable[None, :], sq_all, jnp.inf)
  held, fold_valid = _held_out_sequences(data.sequence, usable, num_folds)
  # Folds are columns: the sweeps below are [N, N] x [N, F] products, about twice as fast on CPU
  # as the [F, N] x [N, N] orientation at N = 8192.
  test = (data.sequence[:, None] == held[None, :]) & usable[:, None] & fold_valid[None, :]
  train = usable[:, None] & ~test
  continues = (~data.terminal).astype(jnp.float32)[:, None]
  candidates = (None, None, None, None)
  if with_candidates:
    cand_sq, valid = _candidate_sq_distances(data, usable, exec_features, exec_types)
    candidates = (cand_sq, data.types, valid, data.executed)
  return _Folds(sq_dist, exec_types, data.rewards.astype(jnp.float32)[:, None], continues,
                returns[:, None], train.astype(jnp.float32), test.astype(jnp.float32), xi,
                *candidates)


def _next(v):
  """v(s_{i+1}) for every row i of [N, F] (0 past the last row)."""
  return jnp.concatenate([v[1:], jnp.zeros_like(v[:1])], axis=0)


def _fold_average(folds: _Folds, residual):
  """Average over held-out sequences of the mean squared residual [N, F] of each, and its standard
  error (0 with fewer than two sequences) -> [2]."""
  per_fold_count = jnp.sum(folds.test, axis=0)
  per_fold = safe_ratio(jnp.sum(folds.test * residual**2, axis=0), per_fold_count)
  has_test = per_fold_count > 0
  m = jnp.sum(has_test)
  mean = safe_ratio(jnp.sum(jnp.where(has_test, per_fold, 0.0)), m)
  var = safe_ratio(jnp.sum(jnp.where(has_test, (per_fold - mean) ** 2, 0.0)), m - 1.0)
  return jnp.stack([mean, jnp.sqrt(var / jnp.maximum(m, 1.0))])


def _empirical_bellman_error(folds: _Folds, eps, gamma, learner, tol, max_iterations):
  """BE(eps) of the empirical policy pi_hat (§7 as printed), averaged over folds, and its standard
  error -> [2]."""
  threshold = bandwidth_of(folds.exec_types, eps)[:, None] ** 2
  kernel = (folds.sq_dist <= threshold).astype(jnp.float32)  # [N, N], K((s_j,a_j),(s_i,a_i))
  counts = kernel @ folds.train  # [N, F]

  def regress(y):  # eq. 1 from the training transitions of every fold: [N, F] -> [N, F]
    return safe_ratio(kernel @ (folds.train * y), counts)

  if learner == "model":
    # V = R_hat + gamma T_hat V for pi_hat; T_hat V picks V(s_{j+1}) after a push j.
    reward = regress(jnp.broadcast_to(folds.rewards, counts.shape))
    values = neumann_fixed_point(lambda v: regress(folds.continues * _next(v)), reward, gamma,
                                 tol=tol, max_iterations=max_iterations)
  else:
    values = regress(jnp.broadcast_to(folds.returns, counts.shape))
  # Q_pi_hat(s_i, a_i) = V_pi_hat(s_i) for the empirical policy.
  residual = folds.rewards + gamma * folds.continues * _next(values) - values
  return _fold_average(folds, residual)


def _optimal_bellman_error(folds: _Folds, eps, gamma, values, tol, max_iterations):
  """BE(eps) of the learned Q*, averaged over folds, and its standard error [2], and the values
  V*_train [N, F] (the next candidate's warm start); `values` [N, F] is this one's."""
  n, k, _ = folds.candidate_sq_dist.shape
  threshold = bandwidth_of(folds.candidate_types, eps)[..., None] ** 2
  kernel = (folds.candidate_sq_dist <= threshold).astype(jnp.float32).reshape(n * k, n)
  counts = (kernel @ folds.train).reshape(n, k, -1)  # [N, K, F]
  valid = folds.candidate_valid[..., None]

  def q_of(v):  # Q(s_i, a_i^k) = R_hat + gamma T_hat V from the training transitions (§5)
    backup = folds.rewards + gamma * folds.continues * _next(v)
    return safe_ratio((kernel @ (folds.train * backup)).reshape(n, k, -1), counts)

  def v_of(q):  # V*(s_i) = max over the candidates sampled in s_i; 0 without one
    best = jnp.max(jnp.where(valid, q, -jnp.inf), axis=1)
    return jnp.where(jnp.any(valid, axis=1), best, 0.0)

  def cond(carry):
    _, step, it = carry
    return (step * gamma > tol * (1.0 - gamma)) & (it < max_iterations)

  def body(carry):  # a gamma-contraction in the max norm, as the Neumann iteration
    v, _, it = carry
    v_new = v_of(q_of(v))
    return v_new, jnp.max(jnp.abs(v_new - v)), it + 1

  inf = jnp.asarray(jnp.inf, jnp.float32)
  values, _, _ = jax.lax.while_loop(cond, body, (values, inf, jnp.zeros((), jnp.int32)))
  q = q_of(values)
  q_executed = jnp.take_along_axis(q, folds.executed[:, None, None], axis=1)[:, 0]  # [N, F]
  residual = folds.rewards + gamma * folds.continues * _next(values) - q_executed
  return _fold_average(folds, residual), values


def _same_kernel(folds: _Folds, eps_a, eps_b):
  """[] bool: the candidate kernels at eps_a and eps_b are equal (no candidate distance lies
  between the two bandwidths of its type)."""
  a = bandwidth_of(folds.candidate_types, eps_a)[..., None] ** 2
  b = bandwidth_of(folds.candidate_types, eps_b)[..., None] ** 2
  d = folds.candidate_sq_dist
  return ~jnp.any((d > jnp.minimum(a, b)) & (d <= jnp.maximum(a, b)))


def _errors(folds, eps_candidates, gamma, learner, target, tol, max_iterations, starts=None):
  """Average Bellman error and its standard error of every candidate [E, 2] -> ([E, 2], values).

  "empirical": vmapped in memory-bounded batches; values None. "optimal": in order, each value
  iteration started from `starts` [E, N, F] (the previous re-tuning's values of the same
  candidates) or else from the previous candidate's values; a candidate whose kernel equals the
  previous one's (on the ladder's low end only duplicates match) reuses its result. Values
  [E, N, F] are the V*_train of every candidate."""
  n = folds.sq_dist.shape[0]
  if target == "optimal":
    def step(carry, x):
      prev_eps, prev_error, prev_values, first = carry
      eps, start = x
      start = prev_values if start is None else start

      def solve():
        return _optimal_bellman_error(folds, eps, gamma, start, tol, max_iterations)

      same = ~first & _same_kernel(folds, prev_eps, eps)
      error, values = jax.lax.cond(same, lambda: (prev_error, prev_values), solve)
      return (eps, error, values, jnp.zeros((), bool)), (error, values)

    init = (eps_candidates[0], jnp.zeros((2,), jnp.float32), jnp.zeros_like(folds.train),
            jnp.ones((), bool))
    _, (errors, values) = jax.lax.scan(step, init, (eps_candidates, starts))
    return errors, values
  batch = max(1, _KERNEL_BATCH_ELEMENTS // (n * n))
  one = lambda eps: _empirical_bellman_error(folds, eps, gamma, learner, tol, max_iterations)
  return jax.lax.map(one, eps_candidates, batch_size=batch), None


def _within(errors, limit):
  """errors <= limit up to float32 noise."""
  return errors <= limit + 1e-6 * jnp.abs(limit) + 1e-12


def _first_best(errors):
  """Index of the first candidate, in the order of §7, whose error is the least (up to float32
  noise).

  The ladder runs xi, xi/2, ..., so a tie there keeps the larger, smoother bandwidth; the grid
  runs from eps* up, so the refinement moves away from eps* only for a strictly lower error.
  """
  return jnp.argmax(_within(errors, jnp.min(errors)))


def _pick(values, errors, rule):
  """The candidate `rule` picks from values [E] with errors [E, 2] (mean, standard error): "min"
  the first best (`_first_best`); "one_se" the largest value whose mean is within one standard
  error of the least (that of the first best)."""
  mean, se = errors[:, 0], errors[:, 1]
  best = _first_best(mean)
  if rule == "min":
    return values[best]
  return jnp.max(jnp.where(_within(mean, mean[best] + se[best]), values, -jnp.inf))


def search_impl(data, gamma, *, learner, target, num_folds, num_halvings, grid_size, rule="min",
                tol=1e-6, max_iterations=1000, starts=None):
  """The §7 search (jit-friendly, no validation) -> (BandwidthSearch, values).

  "optimal": `starts` is None or the `values` of a previous search on data of the same capacity,
  [2 (L + G), N, F] (grasp ladder, grasp grid, push ladder, push grid), its warm start; else
  values is None."""
  folds = prepare_folds(data, gamma, num_folds, with_candidates=target == "optimal")
  errors = functools.partial(_errors, folds, gamma=gamma, learner=learner, target=target, tol=tol,
                             max_iterations=max_iterations)
  halvings = 2.0 ** -jnp.arange(num_halvings + 1, dtype=jnp.float32)
  sizes = (num_halvings + 1, grid_size, num_halvings + 1, grid_size)
  bounds = np.cumsum((0,) + sizes)
  part = lambda i: None if starts is None else starts[bounds[i]:bounds[i + 1]]

  def refine(ladder, other, column, stage):
    """§7: best of the ladder, then of the grid over [eps*, 2 eps*]."""
    def pairs(values):
      fixed = jnp.full_like(values, other)
      return jnp.stack([values, fixed] if column == 0 else [fixed, values], axis=-1)

    ladder_error, ladder_values = errors(pairs(ladder), starts=part(2 * stage))
    coarse = _pick(ladder, ladder_error, rule)
    grid = jnp.linspace(coarse, 2.0 * coarse, grid_size)
    grid_error, grid_values = errors(pairs(grid), starts=part(2 * stage + 1))
    return (_pick(grid, grid_error, rule), ladder_error[:, 0], grid, grid_error[:, 0],
            (ladder_values, grid_values))

  grasp_ladder = folds.xi[0] * halvings
  eps_grasp, grasp_ladder_error, grasp_grid, grasp_grid_error, grasp_values = refine(
      grasp_ladder, 0.0, 0, 0)
  push_ladder = folds.xi[1] * halvings
  eps_push, push_ladder_error, push_grid, push_grid_error, push_values = refine(
      push_ladder, eps_grasp, 1, 1)
  search = BandwidthSearch(jnp.stack([eps_grasp, eps_push]), folds.xi, grasp_ladder,
                           grasp_ladder_error, grasp_grid, grasp_grid_error, push_ladder,
                           push_ladder_error, push_grid, push_grid_error)
  values = None if target != "optimal" else jnp.concatenate(grasp_values + push_values)
  return search, values


@functools.partial(jax.jit, static_argnames=("learner", "target", "num_folds", "num_halvings",
                                             "grid_size", "rule"))
def _search(data, gamma, learner, target, num_folds, num_halvings, grid_size, rule):
  return search_impl(data, gamma, learner=learner, target=target, num_folds=num_folds,
                     num_halvings=num_halvings, grid_size=grid_size, rule=rule)[0]


@functools.partial(jax.jit, static_argnames=("learner", "target", "num_folds"))
def _loso_error(data, eps_candidates, gamma, learner, target, num_folds):
  folds = prepare_folds(data, gamma, num_folds, with_candidates=target == "optimal")
  return _errors(folds, eps_candidates, gamma, learner, target, 1e-6, 1000)[0]


def default_target(learner: str) -> str:
  """The Bellman target of `learner`'s cross-validation: "empirical" for every learner, §7 as
  printed ("BE ... where V_pi_hat, Q_pi_hat and pi_hat are respectively the state and state-action
  value functions and the empirical policy (executed actions)"). "optimal" is the project's
  variant, an option of the model learner only."""
  checks.check_choice("learner", learner, LEARNERS)
  return "empirical"


def _validate(data, gamma, learner, target, num_folds) -> str:
  checks.check_choice("learner", learner, LEARNERS)
  target = default_target(learner) if target is None else target
  checks.check_choice("target", target, TARGETS)
  if target == "optimal" and learner != "model":
    raise ValueError(f"target 'optimal' needs the learned model (learner 'model'), got learner "
                     f"{learner!r}; the value-regression baseline cross-validates 'empirical'.")
  checks.check_positive_int("num_folds", num_folds)
  ds.validate_dataset(data, needs_current_state=False)
  checks.check_gamma(gamma)
  return target


def loso_bellman_error(data: ds.Dataset, eps_candidates, *, learner: str = "model", gamma=0.5,
                       num_folds: int = 16, target: str | None = None,
                       standard_error: bool = False):
  """Leave-one-sequence-out average Bellman error of candidate bandwidths (Boularias §7).

  Args:
    data: the Dataset (rows 0 .. t-1 are used).
    eps_candidates: [E, 2] candidate (eps_grasp, eps_push), evaluated with `vmap`.
    learner: "model" (values from the learned model) or "value_regression" (eq. 1 on the
      empirical returns, §8).
    gamma: discount in [0, 1).
    num_folds: at most this many sequences are held out, one per fold.
    target: "empirical" (the empirical policy, §7 as printed; the default) or "optimal" (Q* by
      value iteration, the project's variant; "model" only). See the module docstring.
    standard_error: also return the standard error of each average over the held-out sequences
      (sample standard deviation / sqrt(sequences); 0 with fewer than two).

  Returns:
    [E] the average Bellman errors, or ([E], [E]) with their standard errors.
  """
  target = _validate(data, gamma, learner, target, num_folds)
  if np.ndim(eps_candidates) != 2 or np.shape(eps_candidates)[1] != 2:
    raise ValueError(f"eps_candidates must have shape [E, 2], got {list(np.shape(eps_candidates))}.")
  if checks.is_concrete(eps_candidates):
    e = np.asarray(eps_candidates, np.float64)
    if not np.all(np.isfinite(e)) or np.any(e < 0):
      raise ValueError("eps_candidates must be finite and >= 0.")
  errors = _loso_error(ds.as_jax(data), jnp.asarray(eps_candidates, jnp.float32),
                       jnp.asarray(gamma, jnp.float32), learner, target, num_folds)
  return (errors[:, 0], errors[:, 1]) if standard_error else errors[:, 0]


def loso_bandwidth_search(data: ds.Dataset, *, learner: str = "model", gamma=0.5,
                          num_folds: int = 16, num_halvings: int = 10, grid_size: int = 8,
                          target: str | None = None, rule: str = "min") -> BandwidthSearch:
  """Learns (eps_grasp, eps_push) by leave-one-sequence-out cross-validation (Boularias §7).

  eps_grasp* minimises the average Bellman error over xi_grasp / 2^n, n = 0 .. num_halvings,
  with eps_push = 0, and is refined over `grid_size` points of [eps*, 2 eps*]; eps_push* follows
  with eps_grasp fixed. Each stage's candidates are evaluated together with `vmap`.

  Args:
    data: the Dataset (rows 0 .. t-1 are used).
    learner: "model" or "value_regression", as in `loso_bellman_error`.
    gamma: discount in [0, 1).
    num_folds: at most this many sequences are held out, one per fold.
    num_halvings: the ladder is xi / 2^n for n = 0 .. num_halvings (10 in the paper).
    grid_size: points of the refinement grid, endpoints included.
    target: the Bellman target, as in `loso_bellman_error`.
    rule: "min" (the paper: the least error, ties to the first in §7's order) or "one_se" (the
      largest bandwidth within one standard error of the least; see the module docstring).
  """
  target = _validate(data, gamma, learner, target, num_folds)
  checks.check_positive_int("num_halvings", num_halvings, minimum=0)
  checks.check_positive_int("grid_size", grid_size, minimum=2)
  checks.check_choice("rule", rule, RULES)
  return _search(ds.as_jax(data), jnp.asarray(gamma, jnp.float32), learner, target, num_folds,
                 num_halvings, grid_size, rule)
