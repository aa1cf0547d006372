"""Sorted neighbour lists of the box kernel (Boularias §5), kept up to date one row at a time.

For every candidate slot (state i, slot k) of U_t the list holds its M nearest executed actions a_j
of the same type (j < t), sorted by squared distance. The box kernel at any eps is then a prefix of
each list, K((s_j, a_j), (s_i, a_i^k)) = 1 iff j is in the list and d^2 <= eps_type^2, so re-tuning
eps never recomputes a distance. The paper kept D_t in a cover tree for its range queries; here each
new datum is compared once with what is already there:

  add_state       the K candidates of the new state s_t against the t executed actions: O(t K F)
  add_transition  the executed action a_t against the (t + 1) K candidates: O(t K F), merged into
                  the sorted lists in O(t K M)

so a run of T steps computes each distance once, O(T^2 K F) in all, where recomputing the kernel at
every decision costs O(T^3 K F). A list is *saturated* at eps when its M-th entry is still within
eps: there may be neighbours beyond it, and a decision made from it is not exact (`saturated`
counts them; M = N is always exact).

Distances are plain float32 sums of squared differences (no cancellation), so identical features
are at exactly 0 and match at eps = 0, as the executed action always matches itself.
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


class Neighbours(NamedTuple):
  """Per candidate slot, its M nearest executed actions of the same type, nearest first.

  Attributes:
    index: [N, K, M] int32 j of each entry (N in empty entries).
    sq_dist: [N, K, M] float32 squared distance (+inf in empty entries).
  """

  index: jax.Array
  sq_dist: jax.Array

  @property
  def width(self) -> int:
    return self.index.shape[-1]


def empty(capacity: int, num_candidates: int, width: int) -> Neighbours:
  shape = (capacity, num_candidates, width)
  return Neighbours(jnp.full(shape, capacity, jnp.int32), jnp.full(shape, jnp.inf, jnp.float32))


def _sq_distances(x, y):
  """||x_m - y_n||^2 for x [M, F], y [N, F] -> [M, N], by differences (exact 0 for duplicates)."""
  return jnp.sum(jnp.square(x[:, None, :] - y[None, :, :]), axis=-1)


# Elements of the float32 [B, K, F] difference block of one step of the row map.
_DIFF_BLOCK_ELEMENTS = 1 << 22


def _to_executed(data: ds.Dataset, query_features, query_types, query_mask):
  """[Q, N] squared distance of Q queries to every recorded executed action (inf across types,
  for invalid queries and for j >= t). Computed in blocks of executed actions, bounding the
  [Q, B, F] difference temporaries."""
  exec_features, exec_types = ds.executed_actions(data)
  n = exec_features.shape[0]
  q, f = query_features.shape
  block = int(max(1, min(n, _DIFF_BLOCK_ELEMENTS // (q * f))))
  blocks = -(-n // block)
  padded = jnp.pad(exec_features, ((0, blocks * block - n), (0, 0)))
  sq = jax.lax.map(lambda y: _sq_distances(query_features, y),
                   padded.reshape(blocks, block, f))  # [blocks, Q, block]
  sq = jnp.moveaxis(sq, 0, 1).reshape(q, blocks * block)[:, :n]
  ok = ((query_types[:, None] == exec_types[None, :]) & query_mask[:, None]
        & ds.transition_mask(data)[None, :])
  return jnp.where(ok, sq, jnp.inf)


def add_state_impl(nb: Neighbours, data: ds.Dataset, i) -> Neighbours:
  """The lists of state i's candidates against the executed actions j < data.t (jit-friendly)."""
  sq = _to_executed(data, data.features[i], data.types[i], data.candidate_mask[i])  # [K, N]
  n = sq.shape[1]
  # top_k of -d^2: the `width` nearest, nearest first; ties in index order.
  neg, index = jax.lax.top_k(-sq, nb.width)
  row_sq = -neg
  row_index = jnp.where(jnp.isfinite(row_sq), index, n).astype(jnp.int32)
  return Neighbours(nb.index.at[i].set(row_index), nb.sq_dist.at[i].set(row_sq))


def add_transition_impl(nb: Neighbours, data: ds.Dataset, j) -> Neighbours:
  """Merges the executed action of row j into the lists of the candidates of states 0 .. j
  (jit-friendly). Row j must already be recorded (data.t > j)."""
  n, k, width = nb.index.shape
  feature = data.features[j, data.executed[j]]
  kind = data.types[j, data.executed[j]]
  rows = jnp.arange(n)
  observed = data.candidate_mask & (rows <= j)[:, None] & (data.types == kind)
  d = jnp.sum(jnp.square(data.features - feature), axis=-1)  # [N, K]
  d = jnp.where(observed, d, jnp.inf)
  # Insert after the entries at the same distance: j is the newest datum (index order on ties).
  position = jnp.sum(nb.sq_dist <= d[..., None], axis=-1)  # [N, K]; width: not inserted
  slot = jnp.arange(width)
  before = slot < position[..., None]
  at = slot == position[..., None]
  shift = lambda x: jnp.concatenate([x[..., :1], x[..., :-1]], axis=-1)
  sq = jnp.where(before, nb.sq_dist, jnp.where(at, d[..., None], shift(nb.sq_dist)))
  index = jnp.where(before, nb.index, jnp.where(at, j, shift(nb.index))).astype(jnp.int32)
  return Neighbours(index, sq)


def build_impl(data: ds.Dataset, width: int) -> Neighbours:
  """The lists of every observed state 0 .. t from scratch (jit-friendly)."""
  n, k = data.types.shape
  nb = empty(n, k, width)
  return jax.lax.fori_loop(0, data.t + 1, lambda i, nb: add_state_impl(nb, data, i), nb)


def kernel_mask(nb: Neighbours, types, valid, eps):
  """[N, K, M] bool: which list entries are kernel neighbours at eps, and [N, K] bool: which valid
  slots are saturated (their M-th entry is within eps)."""
  threshold = bandwidth_of(types, eps)[..., None] ** 2
  edge = (nb.sq_dist <= threshold) & valid[..., None]
  saturated = valid & edge[..., -1]
  return edge, saturated


@functools.partial(jax.jit, static_argnames=("width",))
def _build(data, width):
  return build_impl(data, width)


def neighbour_lists(data: ds.Dataset, width: int) -> Neighbours:
  """The sorted neighbour lists of every candidate of the observed states 0 .. t of `data` against
  the recorded executed actions j < t, each `width` long (at most the capacity N).

  `KernelRLAgent` builds the same lists one state and one transition at a time.
  """
  ds.validate_dataset(data, needs_current_state=False)
  n = np.shape(data.types)[0]
  checks.check_positive_int("width", width)
  if width > n:
    raise ValueError(f"width must be at most the capacity N = {n}, got {width}.")
  return _build(ds.as_jax(data), int(width))
