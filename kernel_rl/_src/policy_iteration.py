"""Policy iteration on the finite MDP that the kernel learns over U_t (Boularias §5).

States are the observed states s_0 .. s_t; the actions of state i are its sampled candidates
a_i^k. Following the paper, for a policy pi

    K_pi(s_i, s_j) = K((s_j, a_j), (s_i, pi(s_i)))          (hypothesised action at i vs executed at j)
    R_pi = diag(K_pi 1)^-1 K_pi R_hat,   T_pi = diag(K_pi T_hat 1)^-1 K_pi T_hat

with R_hat(s_j) = r_j and T_hat the sample transitions (j -> j+1 after a push, j -> s_F after a
grasp). Counting s_F as a column, every row of T_hat sums to 1, so K_pi T_hat 1 = K_pi 1: both
models share one normaliser and T_pi(i, .) is a sub-distribution over recorded states whose
missing mass is the probability of s_F.

The paper writes K((s_i, pi(s_i)), (s_j, pi(s_j))); we compare with the *executed* a_j because r_j
and s_{j+1} are outcomes of a_j. Row i then depends on pi(s_i) alone, which is what makes this a
proper MDP that policy iteration solves exactly.

Where the paper is silent: a hypothesised action with no neighbour (a zero row of K_pi) gets
R = 0 and moves to s_F, so its value is 0 -- eq. 1's "Q = 0 when sum K = 0" read as a model.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from kernel_rl._src import bellman, checks
from kernel_rl._src.regression import kernel_average, kernel_matvec, safe_ratio


class PolicyIterationResult(NamedTuple):
  """Best policy pi* on the learned MDP.

  Attributes:
    policy: [N] int, pi*(s_i) as a candidate index (0 for padded states).
    values: [N] V_pi*(s_i) from the Bellman solve (0 for padded states).
    q: [N, K] Q_pi*(s_i, a_i^k) = R(s_i, a) + gamma T(s_i, a) V_pi* (0 for invalid candidates).
    counts: [N, K] sum_j K((s_j, a_j), (s_i, a_i^k)), the kernel mass behind each estimate.
    iterations: [] int, policy evaluations performed.
    converged: [] bool, whether the policy stopped changing within the iteration bound.
  """

  policy: jax.Array
  values: jax.Array
  q: jax.Array
  counts: jax.Array
  iterations: jax.Array
  converged: jax.Array


def backed_up_values(rewards, terminal, values, gamma):
  """[N] r_j + gamma V(s_{j+1}), with V(s_F) = 0: the sampled Bellman backup of transition j."""
  next_values = jnp.concatenate([values[1:], jnp.zeros((1,), values.dtype)])
  return rewards + gamma * jnp.where(terminal, 0.0, next_values)


def action_values(kernel, counts, rewards, terminal, values, gamma):
  """Q(s_i, a_i^k) = R_hat(s_i, a) + gamma T_hat(s_i, a) V for every candidate -> [N, K].

  Row (i, k) of K T_hat V picks V(s_{j+1}) for every push neighbour j, so the model's one-step
  lookahead is eq. 1 applied to the backed-up values of the executed actions.
  """
  return kernel_average(kernel, backed_up_values(rewards, terminal, values, gamma), counts)


def policy_model_impl(kernel, counts, rewards, terminal, policy):
  """R_pi [N] and T_pi [N, N] of a deterministic policy (Boularias §5)."""
  rows = jnp.arange(kernel.shape[0])
  k_pi = kernel[rows, policy].astype(jnp.float32)  # K_pi(s_i, s_j)
  weights = safe_ratio(k_pi, counts[rows, policy][:, None])  # diag(K_pi 1)^-1 K_pi
  reward = weights @ rewards
  # T_hat moves push j to row j + 1, so column m of K_pi T_hat is column m - 1 of K_pi.
  pushes = jnp.where(terminal[:-1], 0.0, weights[:, :-1])
  transition = jnp.pad(pushes, ((0, 0), (1, 0)))
  return reward, transition


def _improve(q, valid, policy, tol):
  """Greedy policy, keeping the current action unless another beats it by more than `tol`.

  The tolerance stops float32 round-off in the solve from flipping ties back and forth.
  """
  masked = jnp.where(valid, q, -jnp.inf)
  best = jnp.argmax(masked, axis=-1)
  current = jnp.take_along_axis(masked, policy[:, None], axis=-1)[:, 0]
  gain = jnp.max(masked, axis=-1) - current
  return jnp.where(gain > tol * (1.0 + jnp.abs(current)), best, policy).astype(jnp.int32)


def policy_iteration_impl(kernel, rewards, terminal, gamma, candidate_mask, state_mask, *,
                          max_iterations, solve_method, improvement_tol=1e-5):
  """Jit-friendly policy iteration (no validation). Shapes as in `policy_iteration`; `kernel` must
  already be 0 for invalid candidates and padded states."""
  valid = candidate_mask & state_mask[:, None]
  counts = kernel_matvec(kernel, jnp.ones(kernel.shape[-1], jnp.float32))
  rewards = rewards.astype(jnp.float32)

  def evaluate(policy):
    reward, transition = policy_model_impl(kernel, counts, rewards, terminal, policy)
    return bellman.solve(transition, reward, gamma, state_mask, method=solve_method)

  # pi_0 is greedy in the immediate reward: improvement from V = 0.
  q0 = action_values(kernel, counts, rewards, terminal, jnp.zeros_like(rewards), gamma)
  policy0 = jnp.argmax(jnp.where(valid, q0, -jnp.inf), axis=-1).astype(jnp.int32)

  def cond(carry):
    _, _, _, _, it, changed = carry
    return changed & (it < max_iterations)

  def body(carry):
    policy, _, _, _, it, _ = carry
    values = evaluate(policy)
    q = action_values(kernel, counts, rewards, terminal, values, gamma)
    improved = _improve(q, valid, policy, improvement_tol)
    changed = jnp.any((improved != policy) & state_mask)
    return improved, policy, values, q, it + 1, changed

  init = (policy0, policy0, jnp.zeros_like(rewards), q0, jnp.zeros((), jnp.int32),
          jnp.ones((), bool))
  _, evaluated, values, q, iterations, changed = jax.lax.while_loop(cond, body, init)
  evaluated = jnp.where(state_mask, evaluated, 0)
  return PolicyIterationResult(evaluated, values, jnp.where(valid, q, 0.0), counts, iterations,
                               ~changed)


@functools.partial(jax.jit, static_argnames=("max_iterations", "solve_method"))
def _policy_iteration(kernel, rewards, terminal, gamma, candidate_mask, state_mask,
                      max_iterations, solve_method):
  return policy_iteration_impl(kernel, rewards, terminal, gamma, candidate_mask, state_mask,
                               max_iterations=max_iterations, solve_method=solve_method)


def policy_iteration(kernel, rewards, terminal, gamma, candidate_mask=None, state_mask=None, *,
                     max_iterations: int = 32, solve_method: str = "lu") -> PolicyIterationResult:
  """Best policy on the learned finite MDP by policy iteration (Boularias §5).

  Starts from the policy greedy in the immediate reward, alternates the Bellman solve
  V_pi = (I - gamma T_pi)^-1 R_pi with greedy improvement over the sampled candidates, and stops
  when the policy is stable or after `max_iterations` evaluations.

  Args:
    kernel: [N, K, N] bool or 0/1, kernel[i, k, j] = K((s_j, a_j), (s_i, a_i^k)) between the
      candidate k of state i and the action executed at j; columns j that are not recorded
      transitions must be 0.
    rewards: [N] r_j.
    terminal: [N] bool, s_{j+1} = s_F; otherwise transition j leads to state j + 1 (a
      non-terminal transition in the last row, having no successor row, leads to s_F).
    gamma: [] in [0, 1).
    candidate_mask: optional [N, K] bool, valid candidates.
    state_mask: optional [N] bool, observed states (the rest is padding).
    max_iterations: bound on policy evaluations.
    solve_method: "lu" or "neumann", see `bellman_solve`.

  Returns:
    PolicyIterationResult.
  """
  if np.ndim(kernel) != 3 or np.shape(kernel)[0] != np.shape(kernel)[2]:
    raise ValueError(f"kernel must have shape [N, K, N], got {list(np.shape(kernel))}.")
  n, k, _ = np.shape(kernel)
  checks.check_shape("rewards", rewards, (n,))
  checks.check_shape("terminal", terminal, (n,))
  checks.check_gamma(gamma)
  checks.check_positive_int("max_iterations", max_iterations)
  checks.check_choice("solve_method", solve_method, bellman.SOLVE_METHODS)
  candidate_mask = np.ones((n, k), bool) if candidate_mask is None else candidate_mask
  state_mask = np.ones((n,), bool) if state_mask is None else state_mask
  checks.check_shape("candidate_mask", candidate_mask, (n, k))
  checks.check_shape("state_mask", state_mask, (n,))
  if checks.is_concrete(kernel) and np.any(np.asarray(kernel) < 0):
    raise ValueError("kernel weights must be 0 or 1.")
  candidate_mask = jnp.asarray(candidate_mask, bool)
  state_mask = jnp.asarray(state_mask, bool)
  kernel = (jnp.asarray(kernel) > 0) & candidate_mask[:, :, None] & state_mask[:, None, None]
  return _policy_iteration(kernel, jnp.asarray(rewards, jnp.float32), jnp.asarray(terminal, bool),
                           jnp.asarray(gamma, jnp.float32), candidate_mask, state_mask,
                           max_iterations, solve_method)


@jax.jit
def _policy_model(kernel, rewards, terminal, policy):
  counts = kernel_matvec(kernel, jnp.ones(kernel.shape[-1], jnp.float32))
  return policy_model_impl(kernel, counts, rewards, terminal, policy)


def policy_model(kernel, rewards, terminal, policy):
  """The learned model of a policy over U_t (Boularias §5): R_pi = diag(K_pi 1)^-1 K_pi R_hat and
  T_pi = diag(K_pi T_hat 1)^-1 K_pi T_hat.

  Row i of T_pi is a distribution over the recorded states s_{j+1} that follow the pushes j
  neighbouring pi(s_i); the rest of the row's mass is the probability of s_F (the neighbours that
  were grasps, or all of it without a neighbour).

  Args:
    kernel, rewards, terminal: as in `policy_iteration`.
    policy: [N] int, pi(s_i) as a candidate index.

  Returns:
    R_pi [N] and T_pi [N, N].
  """
  if np.ndim(kernel) != 3 or np.shape(kernel)[0] != np.shape(kernel)[2]:
    raise ValueError(f"kernel must have shape [N, K, N], got {list(np.shape(kernel))}.")
  n, k, _ = np.shape(kernel)
  checks.check_shape("rewards", rewards, (n,))
  checks.check_shape("terminal", terminal, (n,))
  checks.check_shape("policy", policy, (n,))
  if checks.is_concrete(policy) and np.any((np.asarray(policy) < 0) | (np.asarray(policy) >= k)):
    raise ValueError(f"policy must hold candidate indices in [0, {k}).")
  return _policy_model(jnp.asarray(kernel) > 0, jnp.asarray(rewards, jnp.float32),
                       jnp.asarray(terminal, bool), jnp.asarray(policy, jnp.int32))
