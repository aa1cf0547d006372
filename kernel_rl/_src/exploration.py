"""Exploration by the kernel UCB heuristic of Boularias §6."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from kernel_rl._src import checks


def ucb_scores_impl(q, counts, t, alpha, mask):
  # Boularias §6: Q_pi*(s_t, a) + alpha sqrt(2 ln t / sum_i K((s_i, a_i), (s_t, a))).
  # ln t < 0 is meaningless; at t <= 1 every bonus is 0 (and at t = 0 every action is new anyway).
  log_t = jnp.log(jnp.maximum(jnp.asarray(t, jnp.float32), 1.0))
  known = counts > 0
  bonus = alpha * jnp.sqrt(2.0 * log_t / jnp.where(known, counts, 1.0))
  scores = jnp.where(known, q + bonus, jnp.inf)  # sum K = 0: "completely new"
  return jnp.where(mask, scores, -jnp.inf)


# Scores within this relative distance of the best count as tied (float32 round-off of q).
_TIE_TOL = 1e-6


def ucb_choose_impl(key, scores):
  # §6: "The executed action is randomly selected from the set of the completely new actions,
  # whenever such actions are encountered" -- uniformly; otherwise the UCB maximiser, uniformly
  # among tied maximisers. Ties are the rule, not the exception, early on: before the first reward
  # every Q is 0 and a wide kernel gives every candidate of a type the same count, so a plain
  # argmax would always pick the first-listed object (Boularias' paper is silent on ties).
  new = jnp.isposinf(scores)
  finite_best = jnp.max(jnp.where(jnp.isfinite(scores), scores, -jnp.inf))
  tied = jnp.isfinite(scores) & (scores >= finite_best - _TIE_TOL * (1.0 + jnp.abs(finite_best)))
  pick = jnp.where(jnp.any(new), new, tied)
  return jax.random.categorical(key, jnp.where(pick, 0.0, -jnp.inf)).astype(jnp.int32)


_ucb_scores = jax.jit(ucb_scores_impl)
_ucb_choose = jax.jit(ucb_choose_impl)


def ucb_scores(q, counts, t, alpha=0.1, mask=None):
  """Upper confidence scores of the candidate actions in the current state (Boularias §6).

  Args:
    q: [K] Q_pi*(s_t, a) from eq. 1.
    counts: [K] sum_i K((s_i, a_i), (s_t, a)) over the t recorded transitions.
    t: [] the time-step (number of recorded transitions).
    alpha: [] exploration constant (0.1 in the paper).
    mask: optional [K] bool, valid candidates.

  Returns:
    [K] scores: +inf for a completely new action (counts = 0), -inf for a masked one.
  """
  if np.ndim(q) != 1:
    raise ValueError(f"q must have shape [K], got {list(np.shape(q))}.")
  k = np.shape(q)[0]
  checks.check_shape("counts", counts, (k,))
  mask = np.ones((k,), bool) if mask is None else mask
  checks.check_shape("mask", mask, (k,))
  checks.check_shape("t", t, ())
  checks.check_shape("alpha", alpha, ())
  if checks.is_concrete(counts) and np.any(np.asarray(counts) < 0):
    raise ValueError("counts (kernel sums) must be non-negative.")
  if checks.is_concrete(alpha) and float(alpha) < 0:
    raise ValueError(f"alpha must be >= 0, got {float(alpha)}.")
  if checks.is_concrete(t) and float(t) < 0:
    raise ValueError(f"t must be >= 0, got {float(t)}.")
  return _ucb_scores(jnp.asarray(q, jnp.float32), jnp.asarray(counts, jnp.float32),
                     jnp.asarray(t, jnp.float32), jnp.asarray(alpha, jnp.float32),
                     jnp.asarray(mask, bool))


def ucb_choose(key, scores):
  """Index of the action to execute given `ucb_scores` [K]: uniform among the completely new
  actions (score +inf) if there are any, else uniform among the arg-maxes (ties within 1e-6)."""
  if np.ndim(scores) != 1 or np.shape(scores)[0] == 0:
    raise ValueError(f"scores must have shape [K] with K >= 1, got {list(np.shape(scores))}.")
  if checks.is_concrete(scores) and np.all(np.isneginf(np.asarray(scores))):
    raise ValueError("no valid candidate action to choose from (every score is -inf).")
  return _ucb_choose(key, jnp.asarray(scores, jnp.float32))
