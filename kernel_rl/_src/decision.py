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
    iterations: [] policy evaluations (0 for "value_regression").
    converged: [] bool, policy iteration reached a stable policy (True for "value_regression").
  """

  action: jax.Array
  scores: jax.Array
  q: jax.Array
  counts: jax.Array
  values: jax.Array
  policy: jax.Array
  iterations: jax.Array
  converged: jax.Array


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
  mask = data.candidate_mask[t]
  scores = ucb_scores_impl(q, counts, t, alpha, mask)
  action = ucb_choose_impl(key, scores)
  return Decision(action, scores, jnp.where(mask, q, 0.0), counts, values, policy, iterations,
                  converged)


@functools.partial(jax.jit, static_argnames=("learner", "max_iterations", "solve_method"))
def _decide(data, eps, key, gamma, alpha, learner, max_iterations, solve_method):
  return decide_impl(data, eps, key, gamma, alpha, learner=learner, max_iterations=max_iterations,
                     solve_method=solve_method)


def decide(data: ds.Dataset, eps, key, *, learner: str = "model", gamma=0.5, alpha=0.1,
           max_iterations: int = 32, solve_method: str = "lu") -> Decision:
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
  return _decide(ds.as_jax(data), jnp.asarray(eps, jnp.float32), key,
                 jnp.asarray(gamma, jnp.float32), jnp.asarray(alpha, jnp.float32), learner,
                 max_iterations, solve_method)
