"""Independent float64 NumPy references for kernel_rl, written as plain loops from the paper's
formulas (Boularias §5-8), sharing no code with the package."""

from __future__ import annotations

import itertools

import numpy as np


def box_kernel(qf, qt, df, dt, eps, mask=None):
  """K((s_i, a_i), (s, a)) by a double loop (§5)."""
  m, n = len(qf), len(df)
  out = np.zeros((m, n))
  for a in range(m):
    for b in range(n):
      if mask is not None and not mask[b]:
        continue
      if qt[a] == dt[b] and np.linalg.norm(np.float64(qf[a]) - np.float64(df[b])) <= eps[qt[a]]:
        out[a, b] = 1.0
  return out


def nadaraya_watson(kernel, values):
  """Eq. 1 by a loop."""
  out = np.zeros(len(kernel))
  for a in range(len(kernel)):
    num = den = 0.0
    for b in range(len(values)):
      num += kernel[a, b] * values[b]
      den += kernel[a, b]
    out[a] = num / den if den > 0 else 0.0
  return out


def policy_model(kernel, rewards, terminal, policy, state_mask):
  """R_pi, T_pi of §5 built entry by entry (T_hat: push j -> j + 1, grasp -> s_F)."""
  n = kernel.shape[0]
  r_pi = np.zeros(n)
  t_pi = np.zeros((n, n))
  for i in range(n):
    if not state_mask[i]:
      continue
    row = np.asarray(kernel[i, policy[i]], np.float64)
    total = row.sum()
    if total == 0:
      continue  # unknown action: reward 0, then s_F
    for j in range(n):
      if row[j] == 0:
        continue
      r_pi[i] += row[j] * rewards[j] / total
      if not terminal[j] and j + 1 < n and state_mask[j + 1]:
        t_pi[i, j + 1] += row[j] / total
  return r_pi, t_pi


def policy_value(kernel, rewards, terminal, policy, gamma, state_mask):
  r_pi, t_pi = policy_model(kernel, rewards, terminal, policy, state_mask)
  return np.linalg.solve(np.eye(len(r_pi)) - gamma * t_pi, r_pi)


def brute_force_best(kernel, rewards, terminal, gamma, candidate_mask, state_mask):
  """Enumerates every deterministic policy; returns the best value vector, which must dominate
  every other policy's value at every state (optimality of a finite MDP)."""
  n, k, _ = kernel.shape
  choices = [np.flatnonzero(candidate_mask[i]) if state_mask[i] else [0] for i in range(n)]
  best, best_policy, all_values = None, None, []
  for policy in itertools.product(*choices):
    v = policy_value(kernel, rewards, terminal, np.asarray(policy), gamma, state_mask)
    all_values.append(v)
    if best is None or v.sum() > best.sum():
      best, best_policy = v, np.asarray(policy)
  return best, best_policy, np.asarray(all_values)


def discounted_returns(rewards, terminal, t, gamma):
  """G_i within each sequence, and whether the sequence has ended by time t."""
  g = np.zeros(len(rewards))
  complete = np.zeros(len(rewards), bool)
  for i in range(t):
    total, discount, j = 0.0, 1.0, i
    while j < t:
      total += discount * rewards[j]
      if terminal[j]:
        complete[i] = True
        break
      discount *= gamma
      j += 1
    g[i] = total
  return g, complete


def loso_error(features, types, executed, rewards, terminal, sequence, t, eps, gamma, learner,
               num_folds, per_fold=False):
  """§7's average Bellman error by explicit folds and a float64 direct solve per fold."""
  n = len(rewards)
  ef = np.asarray([features[i, executed[i]] for i in range(n)], np.float64)
  et = np.asarray([types[i, executed[i]] for i in range(n)])
  g, complete = discounted_returns(rewards, terminal, t, gamma)
  seqs = sorted({int(sequence[i]) for i in range(t) if complete[i]})
  s = len(seqs)
  held = seqs if s <= num_folds else [(f + 1) * s // num_folds - 1 for f in range(num_folds)]
  errors = []
  for h in held:
    test = [i for i in range(t) if complete[i] and sequence[i] == h]
    train = [j for j in range(t) if complete[j] and sequence[j] != h]
    rows = [i for i in range(t) if complete[i]]
    w = np.zeros((n, n))
    for i in rows:
      for j in train:
        if et[i] == et[j] and (i == j or np.linalg.norm(ef[i] - ef[j]) <= eps[et[i]]):
          w[i, j] = 1.0
      if w[i].sum() > 0:
        w[i] /= w[i].sum()
    if learner == "model":
      t_hat = np.zeros((n, n))
      for i in rows:
        for j in train:
          if not terminal[j]:
            t_hat[i, j + 1] += w[i, j]
      v = np.linalg.solve(np.eye(n) - gamma * t_hat, w @ rewards)
    else:
      v = w @ g
    err = [(rewards[i] + (0.0 if terminal[i] else gamma * v[i + 1]) - v[i]) ** 2 for i in test]
    errors.append(np.mean(err))
  if per_fold:
    return errors
  return float(np.mean(errors)) if errors else 0.0


def loso_error_optimal(features, types, candidate_mask, executed, rewards, terminal, sequence, t,
                       eps, gamma, num_folds, sweeps=200, per_fold=False):
  """§7's average Bellman error with the Bellman optimality target: per fold, Q* of the kernel MDP
  over the candidates of the complete sequences' states, learned from the training transitions by
  float64 value iteration, residual r_i + gamma max_a Q*(s_{i+1}, a) - Q*(s_i, a_i)."""
  n, k, _ = features.shape
  ef = np.asarray([features[i, executed[i]] for i in range(n)], np.float64)
  et = np.asarray([types[i, executed[i]] for i in range(n)])
  _, complete = discounted_returns(rewards, terminal, t, gamma)
  rows = [i for i in range(t) if complete[i]]
  seqs = sorted({int(sequence[i]) for i in rows})
  s = len(seqs)
  held = seqs if s <= num_folds else [(f + 1) * s // num_folds - 1 for f in range(num_folds)]
  errors = []
  for h in held:
    test = [i for i in rows if sequence[i] == h]
    train = [j for j in rows if sequence[j] != h]
    w = np.zeros((n, k, n))
    for i in rows:
      for a in range(k):
        if not candidate_mask[i, a]:
          continue
        for j in train:
          d = 0.0 if (i == j and a == executed[i]) else np.linalg.norm(
              np.float64(features[i, a]) - ef[j])
          if types[i, a] == et[j] and d <= eps[types[i, a]]:
            w[i, a, j] = 1.0
    counts = w.sum(-1)
    v = np.zeros(n)
    for _ in range(sweeps):
      nxt = np.append(v[1:], 0.0)
      backup = rewards + gamma * np.where(terminal, 0.0, nxt)
      q = np.where(counts > 0, (w * backup).sum(-1) / np.maximum(counts, 1), 0.0)
      v = np.array([max((q[i, a] for a in range(k) if candidate_mask[i, a]), default=0.0)
                    if i in rows else 0.0 for i in range(n)])
    nxt = np.append(v[1:], 0.0)
    err = [(rewards[i] + (0.0 if terminal[i] else gamma * nxt[i]) - q[i, executed[i]]) ** 2
           for i in test]
    errors.append(np.mean(err))
  if per_fold:
    return errors
  return float(np.mean(errors)) if errors else 0.0


def candidate_kernel(features, types, candidate_mask, executed, t, eps):
  """kernel[i, k, j] for states i <= t, candidates k, recorded transitions j < t (§5)."""
  n, k, _ = features.shape
  out = np.zeros((n, k, n), bool)
  for i in range(t + 1):
    for a in range(k):
      if not candidate_mask[i, a]:
        continue
      for j in range(t):
        b = executed[j]
        same = types[i, a] == types[j, b]
        d = np.linalg.norm(np.float64(features[i, a]) - np.float64(features[j, b]))
        out[i, a, j] = same and d <= eps[types[i, a]]
  return out


def value_iteration(kernel, rewards, terminal, gamma, candidate_mask, iterations=200):
  """V* and Q* of the kernel MDP by value iteration (a method independent of policy iteration)."""
  n, k, _ = kernel.shape
  counts = kernel.sum(-1).astype(np.float64)
  v = np.zeros(n)
  q = np.zeros((n, k))
  for _ in range(iterations):
    nxt = np.append(v[1:], 0.0)
    backup = rewards + gamma * np.where(terminal, 0.0, nxt)
    q = np.where(counts > 0, (kernel * backup).sum(-1) / np.maximum(counts, 1), 0.0)
    v = np.where(candidate_mask.any(-1), np.where(candidate_mask, q, -np.inf).max(-1), 0.0)
  return v, q, counts


def random_arrays(rng, n, k, f, t, push_prob=0.6, levels=2):
  """A random padded dataset with small-integer features, so that squared distances are exact
  integers in float32 and the box kernel has no rounding ties (use eps^2 = integer + 0.5)."""
  features = rng.integers(-levels, levels + 1, size=(n, k, f)).astype(np.float32)
  types = (rng.random((n, k)) < push_prob).astype(np.int32)
  mask = rng.random((n, k)) < 0.85
  mask[np.arange(n), rng.integers(0, k, n)] = True
  executed = np.array([rng.choice(np.flatnonzero(mask[i])) for i in range(n)], np.int32)
  exec_types = types[np.arange(n), executed]
  terminal = exec_types == 0
  rewards = (terminal & (rng.random(n) < 0.6)).astype(np.float32)
  sequence = np.concatenate([[0], np.cumsum(terminal[:-1])]).astype(np.int32)
  return dict(features=features, types=types, candidate_mask=mask, executed=executed,
              rewards=rewards, terminal=terminal, sequence=sequence, t=np.int32(t))


def random_eps(rng, low=1, high=12):
  """(eps_grasp, eps_push) with eps^2 half-way between integers."""
  return np.sqrt(rng.integers(low, high, size=2) + 0.5).astype(np.float32)


def kernel_from_lists(lists, n, types, mask, eps):
  """[N, K, N] bool kernel read off neighbour lists by plain loops: entry (i, a, j) iff mask[i, a]
  and j is in the list of (i, a) with stored d^2 <= eps_type^2 (independent of the list code's own
  mask)."""
  index, sq = np.asarray(lists.index), np.asarray(lists.sq_dist)
  out = np.zeros(index.shape[:2] + (n,), bool)
  for i in range(index.shape[0]):
    for a in range(index.shape[1]):
      for m in range(index.shape[2]):
        if mask[i, a] and sq[i, a, m] <= eps[types[i, a]] ** 2:
          out[i, a, index[i, a, m]] = True
  return out
