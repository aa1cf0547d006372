"""One decision of Boularias' system (§5-6): learn, plan, and pick the next action by UCB.

Two learners behind one interface:
  "model"             the paper's method: policy iteration on the learned MDP over U_t (§5), then
                      Q_pi* of the current candidates.
  "value_regression"  the §8 baseline: eq. 1 regresses the empirical discounted returns of the
                      executed actions; no transition model, no policy improvement.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from kernel_rl._src import bellman, checks
from kernel_rl._src import dataset as ds
from kernel_rl._src import neighbours as nbr
from kernel_rl._src import sparse
from kernel_rl._src.exploration import ucb_choose_impl, ucb_scores_impl
from kernel_rl._src.kernel import candidate_kernel_impl, distance_batch_size, state_kernel
from kernel_rl._src.policy_iteration import policy_iteration_impl
from kernel_rl._src.regression import discounted_returns, safe_ratio

LEARNERS = ("model", "value_regression")


class Decision(NamedTuple):
  """The chosen action and what it was chosen from.

  Attributes:
    action: [] int, index of the candidate of s_t to execute.
    scores: [K] UCB scores (+inf: completely new, -inf: invalid slot).
    q: [K] Q_hat(s_t, a) of the candidates (eq. 1; 0 where no neighbour).
    counts: [K] sum_i K((s_i, a_i), (s_t, a)) over the t recorded transitions.
    values: [N] "model": V_pi*(s_i); "value_regression": the empirical returns it regresses.
    policy: [N] "model": pi*(s_i); "value_regression": the executed actions.
    iterations: [] policy evaluations (value-iteration sweeps on neighbour lists, columns flushed
      on kernel sums; 0 for "value_regression").
    converged: [] bool, policy iteration reached a stable policy, or value iteration its tolerance
      (True for "value_regression").
    saturated: [] int, candidate slots whose neighbour list is full within eps (their kernel sums
      may miss neighbours, the decision is then not exact); on kernel sums, the neighbour pairs
      dropped by a full column or prefilter buffer since the rebuild; 0 for the dense kernel.
  """

  action: jax.Array
  scores: jax.Array
  q: jax.Array
  counts: jax.Array
  values: jax.Array
  policy: jax.Array
  iterations: jax.Array
  converged: jax.Array
  saturated: jax.Array


def _current_state_kernel(data: ds.Dataset, exec_features, exec_types, recorded, eps):
  t = data.t
  return state_kernel(t, data.features[t], data.types[t], data.candidate_mask[t], exec_features,
                      exec_types, data.executed, recorded, eps)


def decide_impl(data: ds.Dataset, eps, key, gamma, alpha, *, learner, max_iterations,
                solve_method):
  """Jit-friendly decision (no validation); see `decide`."""
  exec_features, exec_types = ds.executed_actions(data)
  recorded = ds.transition_mask(data)
  t = data.t
  n, k = data.types.shape
  if learner == "model":
    kernel = candidate_kernel_impl(data.features, data.types, data.candidate_mask, exec_features,
                                   exec_types, data.executed, recorded, eps, t + 1,
                                   batch_size=distance_batch_size(n, k))
    plan = policy_iteration_impl(kernel, data.rewards, data.terminal, gamma, data.candidate_mask,
                                 ds.state_mask(data), max_iterations=max_iterations,
                                 solve_method=solve_method)
    # s_t is a state of U_t, so Q_pi*(s_t, .) comes straight out of the plan: it is eq. 1 over the
    # backed-up values r_j + gamma V_pi*(s_{j+1}) of the executed actions.
    q, counts = plan.q[t], plan.counts[t]
    values, policy, iterations, converged = plan.values, plan.policy, plan.iterations, plan.converged
  else:
    # §8: eq. 1 on the empirical values V_hat_pi_hat(s_i), here the discounted returns of the
    # completed sequences.
    returns, complete = discounted_returns(data.rewards, data.terminal, t, gamma)
    kernel = _current_state_kernel(data, exec_features, exec_types, recorded, eps)
    counts = jnp.sum(kernel, axis=-1, dtype=jnp.float32)
    regress = (kernel & complete[None, :]).astype(jnp.float32)
    q = safe_ratio(regress @ returns, jnp.sum(regress, axis=-1))
    values, policy = returns, jnp.where(recorded, data.executed, 0)
    iterations, converged = jnp.zeros((), jnp.int32), jnp.ones((), bool)
  return _choose(data, key, alpha, q, counts, values, policy, iterations, converged,
                 jnp.zeros((), jnp.int32))


def _choose(data, key, alpha, q, counts, values, policy, iterations, converged, saturated):
  """UCB (§6) on the current state's candidates."""
  t = data.t
  mask = data.candidate_mask[t]
  scores = ucb_scores_impl(q, counts, t, alpha, mask)
  action = ucb_choose_impl(key, scores)
  return Decision(action, scores, jnp.where(mask, q, 0.0), counts, values, policy, iterations,
                  converged, saturated)


def _next(v):
  """v(s_{i+1}) for every row i (0 past the last row)."""
  return jnp.concatenate([v[1:], jnp.zeros_like(v[:1])])


def decide_on_lists_impl(data: ds.Dataset, lists: nbr.Neighbours, eps, key, gamma, alpha, values,
                         *, learner, tol, max_sweeps):
  """Jit-friendly decision on sorted neighbour lists (no validation); see `decide`.

  "model": value iteration V <- max_a [R_hat + gamma T_hat V] over U_t (§5), from `values` [N]
  (the previous decision's, a warm start: one new transition moves them little), to `tol`. Its
  fixed point is V_pi* of policy iteration; each sweep is one gather over the N K M list entries
  instead of an O(N^3) factorisation."""
  n, _ = data.types.shape
  t = data.t
  states = ds.state_mask(data)
  valid = data.candidate_mask & states[:, None]
  edge, saturated = nbr.kernel_mask(lists, data.types, valid, eps)
  counts = jnp.sum(edge, axis=-1, dtype=jnp.float32)  # [N, K]
  index = jnp.minimum(lists.index, n - 1)  # empty entries point past the data; edge is False there
  rewards = data.rewards.astype(jnp.float32)
  if learner == "model":
    def q_of(v):  # [N, K]: eq. 1 over the backed-up values r_j + gamma V(s_{j+1}) of the neighbours
      backup = rewards + gamma * jnp.where(data.terminal, 0.0, _next(v))
      return safe_ratio(jnp.sum(jnp.where(edge, backup[index], 0.0), axis=-1), counts)

    def v_of(q):  # V(s_i) = max over the candidates of s_i (0 for padding)
      return jnp.where(states, jnp.max(jnp.where(valid, q, -jnp.inf), axis=-1), 0.0)

    def cond(carry):
      _, step, it = carry
      return (step * gamma > tol * (1.0 - gamma)) & (it < max_sweeps)

    def body(carry):  # a gamma-contraction in the max norm
      v, _, it = carry
      v_new = v_of(q_of(v))
      return v_new, jnp.max(jnp.abs(v_new - v)), it + 1

    start = jnp.where(states, values.astype(jnp.float32), 0.0)
    inf = jnp.asarray(jnp.inf, jnp.float32)
    values, step, sweeps = jax.lax.while_loop(cond, body, (start, inf, jnp.zeros((), jnp.int32)))
    q_all = q_of(values)
    policy = jnp.where(states, jnp.argmax(jnp.where(valid, q_all, -jnp.inf), axis=-1), 0)
    q, iterations = q_all[t], sweeps
    converged = step * gamma <= tol * (1.0 - gamma)
  else:
    returns, complete = discounted_returns(data.rewards, data.terminal, t, gamma)
    regress = edge[t] & complete[index[t]]
    q = safe_ratio(jnp.sum(jnp.where(regress, returns[index[t]], 0.0), axis=-1),
                   jnp.sum(regress, axis=-1, dtype=jnp.float32))
    policy = jnp.where(ds.transition_mask(data), data.executed, 0)
    values, iterations, converged = returns, jnp.zeros((), jnp.int32), jnp.ones((), bool)
  return _choose(data, key, alpha, q, counts[t], values, policy.astype(jnp.int32), iterations,
                 converged, jnp.sum(saturated, dtype=jnp.int32))


def decide_on_sums_impl(data: ds.Dataset, sums: sparse.KernelSums, key, gamma, alpha, *, learner,
                        tol, batch, max_flushes):
  """Jit-friendly decision on kernel sums whose rows 0 .. t-1 are up to date (engine "sparse"):
  adds state t (row t, recorded) to them, then "model": lazy value iteration to `tol`
  (`sparse.propagate_impl`; iterations = flushed columns); "value_regression": eq. 1 on the
  completed returns over s_t's neighbours. Returns the updated sums and the decision."""
  t = data.t
  sums, (slot, j, hit) = sparse.add_state_impl(sums, data, t)
  k = data.types.shape[1]
  counts = sums.count[t].astype(jnp.float32)
  if learner == "model":
    sums, flushed, converged = sparse.propagate_impl(sums, data, gamma, tol=tol, batch=batch,
                                                     max_flushes=max_flushes)
    states = ds.state_mask(data)
    valid = data.candidate_mask & states[:, None] & sums.active
    policy = jnp.where(states, jnp.argmax(jnp.where(valid, sparse.q_values(sums), -jnp.inf),
                                          axis=-1), 0)
    q, values, iterations = sparse.state_q(sums, data, (slot, j, hit), gamma), sums.values, flushed
  else:
    returns, complete = discounted_returns(data.rewards, data.terminal, t, gamma)
    regress = hit & complete[j]
    slot = jnp.where(regress, slot, k)
    total = jnp.zeros((k,), jnp.float32).at[slot].add(returns[j], mode="drop")
    q = safe_ratio(total, jnp.zeros((k,), jnp.float32).at[slot].add(1.0, mode="drop"))
    policy = jnp.where(ds.transition_mask(data), data.executed, 0)
    values, iterations, converged = returns, jnp.zeros((), jnp.int32), jnp.ones((), bool)
  decision = _choose(data, key, alpha, q, counts, values, policy.astype(jnp.int32), iterations,
                     converged, sums.overflow)
  return sums, decision


@functools.partial(jax.jit, static_argnames=("learner", "max_iterations", "solve_method"))
def _decide(data, eps, key, gamma, alpha, learner, max_iterations, solve_method):
  return decide_impl(data, eps, key, gamma, alpha, learner=learner, max_iterations=max_iterations,
                     solve_method=solve_method)


@functools.partial(jax.jit, static_argnames=("learner", "tol", "max_sweeps"))
def _decide_on_lists(data, lists, eps, key, gamma, alpha, values, learner, tol, max_sweeps):
  return decide_on_lists_impl(data, lists, eps, key, gamma, alpha, values, learner=learner,
                              tol=tol, max_sweeps=max_sweeps)


def decide(data: ds.Dataset, eps, key, *, learner: str = "model", gamma=0.5, alpha=0.1,
           max_iterations: int = 32, solve_method: str = "lu", neighbours=None,
           values=None, tol: float = 1e-6) -> Decision:
  """Chooses the action to execute among the candidates of the current state s_t (row t).

  "model" (Boularias §5-6): box kernel between every sampled candidate and every executed action,
  the Nadaraya-Watson models R_pi, T_pi, policy iteration to pi* with Bellman solves, then UCB on
  Q_pi*(s_t, .). "value_regression" (§8): eq. 1 on empirical returns, then the same UCB.

  Compiles once per (capacity N, K, F) and static options; t, eps, gamma, alpha are traced.

  Args:
    data: the Dataset; rows 0 .. t-1 recorded, row t the current state's candidates.
    eps: [2] (eps_grasp, eps_push).
    key: PRNG key for the uniform choice among completely new actions.
    learner: "model" or "value_regression".
    gamma: discount (0.5 in the paper); alpha: UCB constant (0.1 in the paper).
    max_iterations: bound on policy evaluations.
    solve_method: Bellman solve, "lu" (direct) or "neumann" (iterative), see `bellman_solve`.
    neighbours: optional `Neighbours` of `data` (`neighbour_lists`): the kernel is read off the
      sorted lists instead of being computed, and "model" runs value iteration on it (to `tol`,
      from `values`) instead of policy iteration; the same V_pi* and Q up to `tol`.
    values: optional [N] warm start of that value iteration (e.g. the previous decision's).
  """
  checks.check_choice("learner", learner, LEARNERS)
  checks.check_choice("solve_method", solve_method, bellman.SOLVE_METHODS)
  checks.check_positive_int("max_iterations", max_iterations)
  ds.validate_dataset(data, needs_current_state=True)
  checks.check_eps("eps", eps)
  checks.check_gamma(gamma)
  checks.check_shape("alpha", alpha, ())
  if checks.is_concrete(alpha) and float(alpha) < 0:
    raise ValueError(f"alpha must be >= 0, got {float(alpha)}.")
  if checks.is_concrete(data.t) and checks.is_concrete(data.candidate_mask):
    if not np.any(np.asarray(data.candidate_mask)[int(data.t)]):
      raise ValueError("the current state (row t) has no valid candidate action.")
  if neighbours is not None:
    if not isinstance(neighbours, nbr.Neighbours):
      raise ValueError(f"neighbours must be a kernel_rl.Neighbours, got {type(neighbours).__name__}.")
    n, k = np.shape(data.types)
    checks.check_shape("neighbours.index", neighbours.index, (n, k, None))
    checks.check_shape("neighbours.sq_dist", neighbours.sq_dist, np.shape(neighbours.index))
    values = np.zeros((n,), np.float32) if values is None else values
    checks.check_shape("values", values, (n,))
    return _decide_on_lists(ds.as_jax(data), neighbours, jnp.asarray(eps, jnp.float32), key,
                            jnp.asarray(gamma, jnp.float32), jnp.asarray(alpha, jnp.float32),
                            jnp.asarray(values, jnp.float32), learner, float(tol), 1000)
  return _decide(ds.as_jax(data), jnp.asarray(eps, jnp.float32), key,
                 jnp.asarray(gamma, jnp.float32), jnp.asarray(alpha, jnp.float32), learner,
                 max_iterations, solve_method)
