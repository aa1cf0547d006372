"""Kernel sums of U_t kept up to date by what each new datum changes (Boularias §5, eq. 1).

For every candidate slot c = (state i, slot k) of U_t under fixed bandwidths eps:

  C[c] = #{executed j < t of c's type with ||phi_c - phi_{a_j}|| <= eps_type}     the kernel count
  S[c] = sum of b_j over those j,   b_j = r_j + gamma (1 - terminal_j) V(s_{j+1})  its backed-up sum
  Q(c) = S[c] / C[c] (0 if C[c] = 0, eq. 1),   V(i) = max over the valid slots of state i

which is the value iteration of `decide_on_lists_impl` (its fixed point is V_pi* of policy
iteration). The reverse ("column") list of executed j holds the slots within eps of a_j, so a
change of b_j reaches exactly the sums that hold it (only non-terminal j: a terminal b_j = r_j
never changes):

  add_state       s_t's K candidates against the t executed actions: their C, S; appended to the
                  columns of their neighbours
  add_transition  a_t against the (t + 1) K slots: its column; C += 1, S += b_t there
  propagate       lazy value iteration: b_j's pending change (b_j(V) - the b_j already summed into
                  its column) is flushed into S[column j] once above theta; V recomputed; until no
                  pending change is above theta
  rebuild         all of it from scratch, when eps (a re-tuning) or the capacity changes

Both range queries read a lower-bound prefilter first: an orthonormal projection P (the principal
directions of the executed actions at the rebuild, `dim` of them) has ||P(x - y)|| <= ||x - y||, so
only the pairs whose projected distance is within eps (plus the float32 rounding of the projection)
get the exact distance, a float32 sum of squared differences as in `neighbours` (duplicates are at
exactly 0 and match at eps = 0).

Dominated slots are not kept up to date. Q(c) is a mean of backups, so it is at most
U_type = max(0, max of b_j over the executed actions j of c's type); a slot whose U_type is below
the best Q of its state by a margin cannot be V's argmax, and stays *passive*: out of the
columns, its C and S stale. When the bound no longer holds (U rose, or the state's best fell) the
slot is activated: its neighbours are found again (as in add_state), C and S recomputed, and it
joins their columns. In the paper's data most pushes are dominated (a push is worth gamma V of
its successor, a grasp up to 1), so the pushes' columns, the only ones whose b_j depends on V,
hold few active slots and a flush is cheap. A flush scatters only the columns' real entries
(compacted into one buffer), not their padding.

Bound of the propagation: when it stops, every b_j summed into S is within theta of b_j(V), so
Q = T(V) up to theta on every active slot, every passive one is below its state's best by the
margin, so ||V - T V|| <= theta and, T being a gamma-contraction in the max norm,
||V - V*|| <= theta / (1 - gamma) and ||Q - Q*|| <= theta / (1 - gamma); theta = tol (1 - gamma)
makes both <= tol (tested against value iteration and policy iteration at gamma 0.5 and 0.9).
S is a float32 pair (total + total_lo, renormalised by an exact two-sum after every flush), so the
many small flushes do not round away.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from kernel_rl._src import checks
from kernel_rl._src import dataset as ds
from kernel_rl._src.kernel import bandwidth_of

# The prefilter's allowance for rounding (see `_prefilter_bound`).
_RELATIVE = 2.0**-12
_UNIT = 2.0**-24
# A slot is passive at its state's add_state or rebuild only if U_type is this far below its
# state's best Q (hysteresis: U moves a little every step), and activated once U_type comes within
# _MARGIN of it (any margin >= 0 is sound; a small positive one absorbs float32 rounding).
_HYSTERESIS = 0.05
_MARGIN = 1e-4


class KernelSums(NamedTuple):
  """Per candidate slot its kernel count and sum under `eps`, and per executed action its column.

  N = capacity, K = candidate slots, D = projection dimensions, W = column width; slots are
  numbered flat, c = i K + k, and N K marks an empty column entry.

  Attributes:
    eps: [2] the (eps_grasp, eps_push) these sums are built for.
    center: [F] mean of the executed actions at the rebuild.
    basis: [D, F] orthonormal rows, their principal directions (the prefilter's projection P).
    proj: [N, K, D] P (phi - center) of every recorded slot.
    norm: [N, K] ||phi - center|| (scales the prefilter's rounding allowance).
    count: [N, K] int32 C.
    total, total_lo: [N, K] float32 S = total + total_lo (an unevaluated sum).
    column: [N, W] int32 the active slots within eps of executed action j (unordered; N K:
      empty); empty for a terminal j, whose b_j = r_j never changes.
    column_len: [N] int32 entries of each column (beyond W they were dropped: see overflow).
    applied: [N] float32 the b_j that S holds for column j.
    values: [N] float32 V of the last propagation.
    active: [N, K] bool slots kept up to date (in the columns); the others are dominated
      (module docstring) and their count and total are stale.
    overflow: [] int32 pairs dropped since the rebuild (a full column or prefilter buffer); a
      decision with overflow > 0 may miss neighbours (not exact).
  """

  eps: jax.Array
  center: jax.Array
  basis: jax.Array
  proj: jax.Array
  norm: jax.Array
  count: jax.Array
  total: jax.Array
  total_lo: jax.Array
  column: jax.Array
  column_len: jax.Array
  applied: jax.Array
  values: jax.Array
  active: jax.Array
  overflow: jax.Array

  @property
  def width(self) -> int:
    return self.column.shape[1]


def empty(capacity: int, num_candidates: int, feature_dim: int, dim: int, width: int,
          eps=None) -> KernelSums:
  n, k = capacity, num_candidates
  eps = jnp.zeros((2,), jnp.float32) if eps is None else jnp.asarray(eps, jnp.float32)
  zeros = lambda shape, dtype=jnp.float32: jnp.zeros(shape, dtype)
  return KernelSums(eps, zeros((feature_dim,)), jnp.eye(dim, feature_dim, dtype=jnp.float32),
                    zeros((n, k, dim)), zeros((n, k)), zeros((n, k), jnp.int32), zeros((n, k)),
                    zeros((n, k)), jnp.full((n, width), n * k, jnp.int32), zeros((n,), jnp.int32),
                    zeros((n,)), zeros((n,)), zeros((n, k), bool), zeros((), jnp.int32))


def principal_basis(data: ds.Dataset, dim: int):
  """center [F] and [D, F] orthonormal rows: the mean and top principal directions of the
  executed actions j < t (any orthonormal rows when there are fewer than D)."""
  exec_features, _ = ds.executed_actions(data)
  weight = ds.transition_mask(data).astype(jnp.float32)[:, None]
  center = jnp.sum(exec_features * weight, axis=0) / jnp.maximum(jnp.sum(weight), 1.0)
  x = (exec_features - center) * weight
  _, vectors = jnp.linalg.eigh(x.T @ x)  # ascending eigenvalues
  q, _ = jnp.linalg.qr(vectors[:, ::-1][:, :dim])  # re-orthonormalised in float32
  return center, q.T


def _project(center, basis, x):
  """P (x - center) [..., D] and ||x - center|| [...] of features x [..., F]."""
  xc = x - center
  return xc @ basis.T, jnp.sqrt(jnp.sum(xc * xc, axis=-1))


def _prefilter_bound(eps, norm_a, norm_b, dim: int, feature_dim: int):
  """The largest computed ||P a - P b||^2 of a pair whose exact float32 ||a - b||^2 is <= eps^2.

  Each computed projection is within sqrt(D) F u ||x - center|| of the exact one (a length-F dot
  product per coordinate, u = 2^-24; a factor 4 for the centring and the norms' own rounding), and
  P's rows are orthonormal to far better than the relative 2^-12 allowed for them and for the
  rounding of the squared sums; the projected squared distance is itself a (Gram) dot product of
  D terms, allowed 4 D u (||P a||^2 + ||P b||^2) <= 4 D u (norm_a^2 + norm_b^2)."""
  rounding = 4.0 * np.sqrt(dim) * feature_dim * _UNIT
  gram = 4.0 * dim * _UNIT * (norm_a**2 + norm_b**2)
  reach = eps * (1.0 + _RELATIVE) + rounding * (norm_a + norm_b)
  return jnp.square(reach) * (1.0 + _RELATIVE) + gram


def _executed_slots(data: ds.Dataset):
  n, k = data.types.shape
  return jnp.arange(n) * k + data.executed


def _state_pairs(sums: KernelSums, data: ds.Dataset, rows, num_states, num_transitions, cap: int,
                 select=None):
  """The kernel between the slots of states `rows` [B] (those < num_states) and the executed actions
  j < num_transitions, as compacted pairs; only the slots `select` [B, K] if given.

  Returns (slot [P] int in 0 .. B K - 1, j [P], hit [P] bool, overflow []): the first P = cap pairs
  that pass the prefilter, which of them are within eps, and how many passing pairs did not fit."""
  n, k, f = data.features.shape
  b = rows.shape[0]
  dim = sums.basis.shape[0]
  exec_slot = _executed_slots(data)
  exec_proj = sums.proj.reshape(n * k, dim)[exec_slot]
  exec_norm = sums.norm.reshape(-1)[exec_slot]
  exec_types = data.types.reshape(-1)[exec_slot]
  rows_c = jnp.minimum(rows, n - 1)
  q_proj = sums.proj[rows_c].reshape(b * k, dim)
  q_norm = sums.norm[rows_c].reshape(-1)
  q_types = data.types[rows_c].reshape(-1)
  q_mask = data.candidate_mask[rows_c] & (rows < num_states)[:, None]
  q_mask = (q_mask if select is None else q_mask & select).reshape(-1)
  q_eps = bandwidth_of(q_types, sums.eps)
  # Gram form of the projected distances: one [B K, D] x [D, N] product
  pd = (jnp.sum(q_proj * q_proj, -1)[:, None] + jnp.sum(exec_proj * exec_proj, -1)[None, :]
        - 2.0 * q_proj @ exec_proj.T)
  ok = (q_mask[:, None] & (q_types[:, None] == exec_types[None, :])
        & (jnp.arange(n) < num_transitions)[None, :])
  bound = _prefilter_bound(q_eps[:, None], q_norm[:, None], exec_norm[None, :], dim, f)
  passed = ok & (pd <= bound)
  flat = jnp.nonzero(passed.reshape(-1), size=cap, fill_value=b * k * n)[0]
  inside = flat < b * k * n
  slot = jnp.minimum(flat // n, b * k - 1)
  j = flat % n
  q_features = data.features[rows_c].reshape(b * k, f)[slot]
  e_features = data.features.reshape(n * k, f)[exec_slot[j]]
  sq = jnp.sum(jnp.square(q_features - e_features), axis=-1)
  hit = inside & (sq <= jnp.square(q_eps[slot]))
  overflow = jnp.maximum(jnp.sum(passed, dtype=jnp.int32) - cap, 0)
  return slot, j, hit, overflow


def _dense(slot, j, hit, b: int, n: int):
  """[b, n] bool kernel from pairs."""
  return jnp.zeros((b, n), bool).at[jnp.where(hit, slot, b), j].set(True, mode="drop")


def _upper(data: ds.Dataset, b):
  """[2] U_type = max(0, max of b_j over the recorded executed actions j of the type): no Q of a
  slot of that type (a mean of its neighbours' b_j, or 0) exceeds it."""
  exec_types = ds.executed_actions(data)[1]
  recorded = ds.transition_mask(data)
  of = lambda kind: jnp.max(jnp.where(recorded & (exec_types == kind), b, 0.0), initial=0.0)
  return jnp.stack([of(0), of(1)])


def _write(sums: KernelSums, data: ds.Dataset, rows, dense, slot, j, hit, overflow, write,
           activate) -> KernelSums:
  """For the slots `write` [B, K] of states `rows` [B]: C and S from their kernel `dense`
  [B K, N] (its pairs: slot, j, hit), active = `activate` (None: unless dominated by the margin
  _HYSTERESIS), and the active ones appended to their neighbours' columns."""
  n, k = sums.count.shape
  b = rows.shape[0]
  width = sums.width
  rows_c = jnp.minimum(rows, n - 1)
  count = jnp.sum(dense, axis=-1, dtype=jnp.int32).reshape(b, k)
  total = (dense.astype(jnp.float32) @ sums.applied).reshape(b, k)
  if activate is None:
    q = jnp.where(count > 0, total / jnp.maximum(count, 1).astype(jnp.float32), 0.0)
    best = jnp.max(jnp.where(write, q, -jnp.inf), axis=-1, keepdims=True)
    bound = _upper(data, sums.applied)[data.types[rows_c]]
    active = write & ~(bound + _HYSTERESIS < best)
  else:
    active = write & activate
  # a terminal transition's b_j = r_j never changes: its column is never flushed, not kept
  dense = dense & active.reshape(-1)[:, None] & ~data.terminal[None, :]
  appended = hit & active.reshape(-1)[slot] & ~data.terminal[j]
  # column position of each pair: after the column's entries, in slot order among the new ones
  rank = jnp.cumsum(dense, axis=0, dtype=jnp.int32) - 1
  position = sums.column_len[j] + rank[slot, j]
  fits = appended & (position < width)
  column = sums.column.at[jnp.where(fits, j, n), position].set(rows[0] * k + slot, mode="drop")
  keep = lambda new, old: jnp.where(write, new, old[rows_c])
  return sums._replace(
      count=sums.count.at[rows].set(keep(count, sums.count), mode="drop"),
      total=sums.total.at[rows].set(keep(total, sums.total), mode="drop"),
      total_lo=sums.total_lo.at[rows].set(keep(0.0, sums.total_lo), mode="drop"),
      active=sums.active.at[rows].set(keep(active, sums.active), mode="drop"),
      column=column,
      column_len=sums.column_len + jnp.sum(dense, axis=0, dtype=jnp.int32),
      overflow=sums.overflow + overflow + jnp.sum(appended & ~fits, dtype=jnp.int32))


def add_state_impl(sums: KernelSums, data: ds.Dataset, i):
  """Projects the candidates of state i (row i, recorded), finds their neighbours among the
  executed actions j < i, writes their C, S, and appends the undominated ones to the columns.
  Also returns the new state's kernel as pairs (slot [P], j [P], hit [P])."""
  n, k = data.types.shape
  proj, norm = _project(sums.center, sums.basis, data.features[i])
  sums = sums._replace(proj=sums.proj.at[i].set(proj), norm=sums.norm.at[i].set(norm))
  rows = jnp.reshape(i, (1,))
  slot, j, hit, overflow = _state_pairs(sums, data, rows, i + 1, i, _state_cap(sums, data))
  dense = _dense(slot, j, hit, k, n)
  write = data.candidate_mask[rows]
  return _write(sums, data, rows, dense, slot, j, hit, overflow, write, None), (slot, j, hit)


def _activate(sums: KernelSums, data: ds.Dataset, i, select) -> KernelSums:
  """Activates the passive slots `select` [K] of state i: their neighbours among j < t found
  again, C and S recomputed from `applied`, appended to the columns."""
  n, k = data.types.shape
  rows = jnp.reshape(i, (1,))
  select = select[None, :]
  slot, j, hit, overflow = _state_pairs(sums, data, rows, data.t + 1, data.t,
                                        _state_cap(sums, data), select)
  dense = _dense(slot, j, hit, k, n)
  return _write(sums, data, rows, dense, slot, j, hit, overflow, select, True)


def _state_cap(sums: KernelSums, data: ds.Dataset) -> int:
  n, k = data.types.shape
  return int(min(n * k, sums.width))


def add_transition_impl(sums: KernelSums, data: ds.Dataset, j) -> KernelSums:
  """The column of executed action j (row j, recorded; states 0 .. j): the slots within eps of
  a_j; C += 1 and S += b_j there, b_j = r_j (V(s_{j+1}) = 0 until state j + 1 is recorded)."""
  n, k, f = data.features.shape
  dim = sums.basis.shape[0]
  width = sums.width
  e = j * k + data.executed[j]
  flat_proj = sums.proj.reshape(n * k, dim)
  flat_norm = sums.norm.reshape(-1)
  flat_types = data.types.reshape(-1)
  kind = flat_types[e]
  eps = bandwidth_of(kind, sums.eps)
  pd = jnp.sum(jnp.square(flat_proj - flat_proj[e]), axis=-1)
  ok = (data.candidate_mask.reshape(-1) & (jnp.arange(n * k) // k <= j) & (flat_types == kind))
  passed = ok & (pd <= _prefilter_bound(eps, flat_norm, flat_norm[e], dim, f))
  survivor = jnp.nonzero(passed, size=width, fill_value=n * k)[0]
  features = data.features.reshape(n * k, f)
  sq = jnp.sum(jnp.square(features[jnp.minimum(survivor, n * k - 1)] - features[e]), axis=-1)
  # passive slots stay out (their C and S are recomputed when they are activated)
  hit = ((survivor < n * k) & (sq <= eps * eps)
         & sums.active.reshape(-1)[jnp.minimum(survivor, n * k - 1)])
  stored = hit & ~data.terminal[j]  # a terminal b_j never changes: no column to flush
  position = jnp.cumsum(stored, dtype=jnp.int32) - 1
  column = jnp.full((width,), n * k, jnp.int32).at[jnp.where(stored, position, width)].set(
      survivor, mode="drop")
  b = data.rewards[j].astype(jnp.float32)
  target = jnp.where(hit, survivor, n * k)
  return sums._replace(
      count=sums.count.reshape(-1).at[target].add(1, mode="drop").reshape(n, k),
      total_lo=sums.total_lo.reshape(-1).at[target].add(b, mode="drop").reshape(n, k),
      column=sums.column.at[j].set(column),
      column_len=sums.column_len.at[j].set(jnp.sum(stored, dtype=jnp.int32)),
      applied=sums.applied.at[j].set(b),
      overflow=sums.overflow + jnp.maximum(jnp.sum(passed, dtype=jnp.int32) - width, 0))


def _block_kernel(data: ds.Dataset, eps, center, exec_centred, rows, num: int, cap: int):
  """[B K, N] bool kernel of the slots of states `rows` [B] (those < num) against the executed
  actions j < num, by one Gram product [B K, F] x [F, N]; the pairs it cannot decide within its
  float32 rounding (near eps, and near 0 for eps = 0) get the exact sum of squared differences.
  Returns the kernel and how many undecided pairs did not fit the `cap` exact ones."""
  n, k, f = data.features.shape
  b = rows.shape[0]
  rows_c = jnp.minimum(rows, n - 1)
  x = data.features[rows_c].reshape(b * k, f) - center
  exec_types = ds.executed_actions(data)[1]
  q_types = data.types[rows_c].reshape(-1)
  q_mask = (data.candidate_mask[rows_c] & (rows < num)[:, None]).reshape(-1)
  xx = jnp.sum(x * x, axis=-1)[:, None]
  yy = jnp.sum(exec_centred * exec_centred, axis=-1)[None, :]
  sq = xx + yy - 2.0 * x @ exec_centred.T
  # Gram rounding (a length-F dot product and two norms, 2 (F + 2) u (xx + yy)) plus the exact
  # sum's own (F u of the same), doubled
  error = 4.0 * (2 * f + 2) * _UNIT * (xx + yy)
  eps2 = jnp.square(bandwidth_of(q_types, eps))[:, None]
  ok = (q_mask[:, None] & (q_types[:, None] == exec_types[None, :])
        & (jnp.arange(n) < num)[None, :])
  sure = ok & (sq + error < eps2)
  unsure = ok & (jnp.abs(sq - eps2) <= error)
  flat = jnp.nonzero(unsure.reshape(-1), size=cap, fill_value=b * k * n)[0]
  inside = flat < b * k * n
  slot = jnp.minimum(flat // n, b * k - 1)
  j = flat % n
  exact = jnp.sum(jnp.square(data.features[rows_c].reshape(b * k, f)[slot]
                             - ds.executed_actions(data)[0][j]), axis=-1)
  hit = inside & (exact <= eps2[slot, 0])
  kernel = sure | _dense(slot, j, hit, b * k, n)
  return kernel, jnp.maximum(jnp.sum(unsure, dtype=jnp.int32) - cap, 0)


def rebuild_impl(data: ds.Dataset, eps, values, gamma, *, dim: int, width: int,
                 block: int = 16) -> KernelSums:
  """The sums of the states 0 .. t-1 against the executed actions j < t from scratch, under eps,
  with b_j from `values` [N] (a warm start; row t is not a state yet, V = 0 there). The
  projection is recomputed from the data; the kernel is computed by Gram products `block` states
  at a time (`_block_kernel`), S exactly (one float32 product per block) (jit-friendly)."""
  n, k, f = data.features.shape
  t = data.t
  sums = empty(n, k, f, dim, width, eps)
  center, basis = principal_basis(data, dim)
  proj, norm = _project(center, basis, data.features)
  states = jnp.arange(n) < t
  v = jnp.where(states, values.astype(jnp.float32), 0.0)
  applied = jnp.where(ds.transition_mask(data), backups(data, v, gamma, states), 0.0)
  sums = sums._replace(center=center, basis=basis, proj=proj, norm=norm, applied=applied)
  exec_centred = ds.executed_actions(data)[0] - center
  cap = int(min(block * k * n, block * width))
  unsure_cap = int(min(block * k * n, 64 * block * k))

  def one_block(index, sums):
    rows = index * block + jnp.arange(block)
    kernel, overflow = _block_kernel(data, sums.eps, center, exec_centred, rows, t, unsure_cap)
    flat = jnp.nonzero(kernel.reshape(-1), size=cap, fill_value=block * k * n)[0]
    hit = flat < block * k * n
    slot, j = jnp.minimum(flat // n, block * k - 1), flat % n
    overflow = overflow + jnp.maximum(jnp.sum(kernel, dtype=jnp.int32) - cap, 0)
    write = data.candidate_mask[jnp.minimum(rows, n - 1)] & (rows < t)[:, None]
    return _write(sums, data, rows, kernel, slot, j, hit, overflow, write, None)

  blocks = (t + block - 1) // block
  sums = jax.lax.fori_loop(0, blocks, one_block, sums)
  return sums._replace(values=v)


def backups(data: ds.Dataset, values, gamma, states):
  """[N] b_j = r_j + gamma (1 - terminal_j) V(s_{j+1}), V = 0 on rows that are not states."""
  nxt = jnp.concatenate([jnp.where(states, values, 0.0)[1:], jnp.zeros((1,), jnp.float32)])
  return data.rewards.astype(jnp.float32) + gamma * jnp.where(data.terminal, 0.0, nxt)


def q_values(sums: KernelSums):
  """[N, K] Q = S / C (eq. 1; 0 where C = 0)."""
  total = sums.total + sums.total_lo
  return jnp.where(sums.count > 0, total / jnp.maximum(sums.count, 1).astype(jnp.float32), 0.0)


def _two_sum(a, b):
  """s, e with s + e = a + b exactly (Knuth's TwoSum)."""
  s = a + b
  bb = s - a
  return s, (a - (s - bb)) + (b - bb)


def _flush(sums: KernelSums, pending, theta, batch: int, buffer: int):
  """Flushes (S[column j] += pending_j, applied_j += pending_j) the first columns whose pending
  change is above theta, as many of the first `batch` as fit `buffer` column entries (at least
  one: buffer >= W). Returns the sums and the number of columns flushed."""
  n, k = sums.count.shape
  width = sums.width
  index = jnp.nonzero(jnp.abs(pending) > theta, size=batch, fill_value=n)[0]
  real = index < n
  index_c = jnp.minimum(index, n - 1)
  length = jnp.where(real, jnp.minimum(sums.column_len[index_c], width), 0)
  fits = real & (jnp.cumsum(length) <= buffer)  # a prefix of the real ones
  length = jnp.where(fits, length, 0)
  end = jnp.cumsum(length)
  # entry g of the buffer: entry g - start of the column that holds it
  g = jnp.arange(buffer)
  owner = jnp.minimum(jnp.searchsorted(end, g, side="right"), batch - 1)
  entry = jnp.minimum(g - (end - length)[owner], width - 1)
  target = jnp.where(g < end[-1], sums.column[index_c[owner], entry], n * k)
  applied = sums.applied[index_c]
  new = applied + jnp.where(fits, pending[index_c], 0.0)
  delta = new - applied  # exactly what `applied` moves by: S follows it without drift
  lo = sums.total_lo.reshape(-1).at[target].add(delta[owner], mode="drop").reshape(n, k)
  total, lo = _two_sum(sums.total, lo)
  return sums._replace(total=total, total_lo=lo, applied=sums.applied.at[
      jnp.where(fits, index, n)].set(new, mode="drop")), jnp.sum(fits, dtype=jnp.int32)


def propagate_impl(sums: KernelSums, data: ds.Dataset, gamma, *, tol: float, batch: int,
                   max_flushes: int):
  """Lazy value iteration over the states 0 .. t to the bound tol (module docstring), activating
  the passive slots whose bound no longer holds, one state per round.

  Returns (sums with V, flushed columns [], converged [] bool)."""
  n, k = sums.count.shape
  width = sums.width
  batch = int(min(batch, n))
  buffer = int(min(n * width, max(2 * width, 16384)))
  theta = tol * (1.0 - gamma)
  states = ds.state_mask(data)
  valid = data.candidate_mask & states[:, None]
  recorded = ds.transition_mask(data)

  def values_of(sums):
    best = jnp.max(jnp.where(valid & sums.active, q_values(sums), -jnp.inf), axis=-1)
    return jnp.where(states & jnp.isfinite(best), best, 0.0), jnp.isfinite(best)

  def status(sums):
    v, has_active = values_of(sums)
    b = backups(data, v, gamma, states)
    bound = _upper(data, b)[data.types]
    violated = valid & ~sums.active & ((bound >= v[:, None] - _MARGIN) | ~has_active[:, None])
    return v, jnp.where(recorded, b - sums.applied, 0.0), violated

  def cond(carry):
    _, _, pending, violated, flushed = carry
    return (jnp.any(jnp.abs(pending) > theta) | jnp.any(violated)) & (flushed < max_flushes)

  def body(carry):
    sums, _, pending, violated, flushed = carry
    state = jnp.argmax(jnp.any(violated, axis=-1))
    sums = jax.lax.cond(jnp.any(violated), lambda s: _activate(s, data, state, violated[state]),
                        lambda s: s, sums)
    sums, count = _flush(sums, pending, theta, batch, buffer)
    v, pending, violated = status(sums)
    return sums, v, pending, violated, flushed + count

  v, pending, violated = status(sums)
  carry = (sums, v, pending, violated, jnp.zeros((), jnp.int32))
  sums, v, pending, violated, flushed = jax.lax.while_loop(cond, body, carry)
  converged = ~jnp.any(jnp.abs(pending) > theta) & ~jnp.any(violated)
  return sums._replace(values=v), flushed, converged


def state_q(sums: KernelSums, data: ds.Dataset, pairs, gamma):
  """[K] Q of the current state's candidates from its kernel pairs (add_state's) and the backups
  of V: exact for passive slots too."""
  slot, j, hit = pairs
  k = data.types.shape[1]
  b = backups(data, sums.values, gamma, ds.state_mask(data))
  total = jnp.zeros((k,), jnp.float32).at[jnp.where(hit, slot, k)].add(b[j], mode="drop")
  count = sums.count[data.t]
  return jnp.where(count > 0, total / jnp.maximum(count, 1).astype(jnp.float32), 0.0)


def exact_totals(sums: KernelSums) -> np.ndarray:
  """[N, K] float64 S recomputed from the columns and `applied` on the host (drift check)."""
  column = np.asarray(sums.column)
  n, k = np.shape(sums.count)
  applied = np.asarray(sums.applied, np.float64)
  out = np.zeros(n * k + 1)
  np.add.at(out, column.reshape(-1), np.repeat(applied, column.shape[1]))
  return out[: n * k].reshape(n, k)


@functools.partial(jax.jit, static_argnames=("dim", "width", "tol", "batch"))
def _kernel_sums(data, eps, values, gamma, dim, width, tol, batch):
  sums = rebuild_impl(data, eps, values, gamma, dim=dim, width=width)
  sums, _ = add_state_impl(sums, data, data.t)
  sums, _, converged = propagate_impl(sums, data, gamma, tol=tol, batch=batch,
                                      max_flushes=1000 * data.capacity)
  return sums, converged


def kernel_sums(data: ds.Dataset, eps, *, gamma=0.5, width: int | None = None,
                projection_dim: int | None = None, values=None, tol: float = 1e-6,
                batch: int = 64) -> KernelSums:
  """The kernel counts and sums of every candidate slot of states 0 .. t against the executed
  actions j < t under eps, their reverse lists, and V by lazy value iteration to `tol` (from the
  warm start `values` [N], default 0): what `KernelRLAgent(engine="sparse")` holds after choose().

  Args:
    data: the Dataset; rows 0 .. t-1 recorded, row t the current state's candidates.
    eps: [2] (eps_grasp, eps_push).
    gamma: discount.
    width: W, slots per reverse list (default N K: never full).
    projection_dim: D of the prefilter's projection (at most F; default min(32, F)).
    values: optional [N] warm start; the fixed point does not depend on it.
    tol: bound on ||V - V*|| (max norm) of the propagation.
    batch: columns flushed per round.
  """
  ds.validate_dataset(data, needs_current_state=True)
  checks.check_eps("eps", eps)
  checks.check_gamma(gamma)
  n, k, f = np.shape(data.features)
  width = n * k if width is None else width
  projection_dim = min(32, f) if projection_dim is None else projection_dim
  checks.check_positive_int("width", width)
  checks.check_positive_int("projection_dim", projection_dim)
  checks.check_positive_int("batch", batch)
  if projection_dim > f:
    raise ValueError(f"projection_dim must be at most F = {f}, got {projection_dim}.")
  if not tol > 0:
    raise ValueError(f"tol must be > 0, got {tol}.")
  values = np.zeros((n,), np.float32) if values is None else values
  checks.check_shape("values", values, (n,))
  sums, _ = _kernel_sums(ds.as_jax(data), jnp.asarray(eps, jnp.float32),
                         jnp.asarray(values, jnp.float32), jnp.asarray(gamma, jnp.float32),
                         int(projection_dim), int(width), float(tol), int(batch))
  return sums
