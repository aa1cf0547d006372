"""The box kernel of Boularias §5.

    K((s_i, a_i), (s, a)) = 1  iff  type(a) = type(a_i)  and  ||phi(s_i, a_i) - phi(s, a)||_2 <= eps_type(a)

The paper answers these range queries with a cover tree. Here the data sit in padded buffers and
every query is a dense matrix product, so the whole dataset is scanned with BLAS and the shapes stay
static under `jit`.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from kernel_rl._src import checks
from kernel_rl._src import dataset as ds
from kernel_rl._src.dataset import GRASP

# Elements of the float32 [B K, N] distance block built per step of the candidate-kernel map.
_DISTANCE_BLOCK_ELEMENTS = 1 << 24


# Relative rounding of ||x||^2 + ||y||^2 - 2 x.y in float32 (64 ulps of the norms): a computed
# squared distance below it is indistinguishable from 0.
_ROUNDING = 2.0**-18


def squared_distances(x: jax.Array, y: jax.Array, center=None) -> jax.Array:
  """||x_m - y_n||^2 for x [M, F], y [N, F] -> [M, N].

  Uses ||x||^2 + ||y||^2 - 2 x.y so the cost is one [M, F] x [F, N] product rather than an
  [M, N, F] difference tensor. That identity cancels catastrophically when the norms dwarf the
  distance, so both sides are first shifted by `center` [F] (distances are invariant; pass the
  data mean), and values within float32 rounding of 0 are snapped to exactly 0, so that
  duplicates match at eps = 0 (the bandwidth ladder of §7 starts with eps_push = 0).
  """
  if center is not None:
    x, y = x - center, y - center
  xx = jnp.sum(x * x, axis=-1)[:, None]
  yy = jnp.sum(y * y, axis=-1)[None, :]
  sq_dist = xx + yy - 2.0 * (x @ y.T)
  return jnp.where(sq_dist <= _ROUNDING * (xx + yy), 0.0, sq_dist)


def data_center(features, mask):
  """[F] mean of the masked rows of features [N, F] (0 if none): the shift for distances."""
  weight = mask.astype(features.dtype)[:, None]
  return jnp.sum(features * weight, axis=0) / jnp.maximum(jnp.sum(weight), 1.0)


def bandwidth_of(types: jax.Array, eps: jax.Array) -> jax.Array:
  """eps_type(a) for every action type in `types` (any shape); eps = (eps_grasp, eps_push)."""
  return jnp.where(types == GRASP, eps[0], eps[1])


def box_kernel_from_distances(sq_dist, query_types, data_types, eps, data_mask=None):
  """Boolean box kernel [M, N] from squared distances [M, N] (Boularias §5)."""
  threshold = bandwidth_of(query_types, eps)[:, None] ** 2
  k = (query_types[:, None] == data_types[None, :]) & (sq_dist <= threshold)
  if data_mask is not None:
    k = k & data_mask[None, :]
  return k


@jax.jit
def _box_kernel(query_features, query_types, data_features, data_types, eps, data_mask):
  sq_dist = squared_distances(query_features, data_features,
                              data_center(data_features, data_mask))
  return box_kernel_from_distances(sq_dist, query_types, data_types, eps, data_mask).astype(
      jnp.float32)


def box_kernel(query_features, query_types, data_features, data_types, eps, data_mask=None):
  """Box kernel between query state-actions and data state-actions (Boularias §5).

  Args:
    query_features: [M, F] phi(s, a) of the queried state-actions.
    query_types: [M] int, their types (0 grasp, 1 push); selects the bandwidth eps_type(a).
    data_features: [N, F] phi(s_i, a_i) of the data (typically the executed actions).
    data_types: [N] int.
    eps: [2] (eps_grasp, eps_push), >= 0.
    data_mask: optional [N] bool; masked-out data points get kernel 0 (padding).

  Returns:
    [M, N] float32 of 0/1: K((s_i, a_i), (s, a)) for query m and datum n.

  Distances are computed in float32 around the data mean; two actions closer than the float32
  resolution of their (centred) norms count as identical, so eps = 0 matches exact duplicates.
  """
  if np.ndim(query_features) != 2:
    raise ValueError(f"query_features must have shape [M, F], got {list(np.shape(query_features))}.")
  m, f = np.shape(query_features)
  checks.check_shape("query_types", query_types, (m,))
  checks.check_shape("data_features", data_features, (None, f))
  n = np.shape(data_features)[0]
  checks.check_shape("data_types", data_types, (n,))
  checks.check_eps("eps", eps)
  checks.check_types("query_types", query_types)
  checks.check_types("data_types", data_types)
  if data_mask is None:
    data_mask = jnp.ones((n,), bool)
  checks.check_shape("data_mask", data_mask, (n,))
  return _box_kernel(jnp.asarray(query_features, jnp.float32), jnp.asarray(query_types, jnp.int32),
                     jnp.asarray(data_features, jnp.float32), jnp.asarray(data_types, jnp.int32),
                     jnp.asarray(eps, jnp.float32), jnp.asarray(data_mask, bool))


def state_kernel(i, features, types, candidate_mask, exec_features, exec_types, executed,
                 data_mask, eps, center=None):
  """Kernel [K, N] between the candidates a_i^k of state i and the executed actions a_j.

  The candidate that was executed in state i is the datum j = i itself: its distance is set to
  exactly 0 rather than trusted to the rounding of `squared_distances`, so it matches itself at
  eps = 0 (the bandwidth ladder of §7 starts with eps_push = 0).

  Args:
    i: [] int, the state.
    features: [K, F], types: [K], candidate_mask: [K] of state i.
    exec_features: [N, F], exec_types: [N], executed: [N] of the data.
    data_mask: [N] bool, which data points take part (recorded transitions).
    eps: [2].
    center: [F] shift for the distances (default: the mean of the data).
  """
  n = exec_features.shape[0]
  k = features.shape[0]
  if center is None:
    center = data_center(exec_features, data_mask)
  sq_dist = squared_distances(features, exec_features, center)
  is_self = (jnp.arange(n)[None, :] == i) & (jnp.arange(k)[:, None] == executed[i])
  sq_dist = jnp.where(is_self, 0.0, sq_dist)
  kern = box_kernel_from_distances(sq_dist, types, exec_types, eps, data_mask)
  return kern & candidate_mask[:, None]


def distance_batch_size(capacity: int, num_candidates: int) -> int:
  """States per step of the candidate-kernel map, bounding its float temporaries to ~64 MiB."""
  return int(max(1, min(capacity, _DISTANCE_BLOCK_ELEMENTS // (num_candidates * capacity))))


def candidate_kernel_impl(features, types, candidate_mask, exec_features, exec_types, executed,
                          data_mask, eps, num_states, *, batch_size: int):
  """Kernel [N, K, N] bool between every sampled candidate (state i, slot k) and every datum j.

  This is the whole of U_t (§5) against D_t. The [N K, F] x [F, N] product is done `batch_size`
  states at a time so that only the boolean result is ever held at full size, and blocks made
  only of padded states (i >= num_states) are skipped rather than multiplied.
  """
  n, k, _ = features.shape
  blocks = -(-n // batch_size)
  pad = blocks * batch_size - n

  def blocked(x):
    x = jnp.pad(x, [(0, pad)] + [(0, 0)] * (x.ndim - 1))
    return x.reshape((blocks, batch_size) + x.shape[1:])

  rows = jnp.arange(blocks * batch_size)
  observed = candidate_mask & (jnp.arange(n) < num_states)[:, None]
  xs = (blocked(features), blocked(types), blocked(observed),
        rows.reshape(blocks, batch_size))

  center = data_center(exec_features, data_mask)

  def one_state(i, fi, ti, mi):
    return state_kernel(i, fi, ti, mi, exec_features, exec_types, executed, data_mask, eps, center)

  def one_block(args):
    fb, tb, mb, ib = args
    return jax.lax.cond(ib[0] < num_states,
                        lambda: jax.vmap(one_state)(ib, fb, tb, mb),
                        lambda: jnp.zeros((batch_size, k, n), bool))

  out = jax.lax.map(one_block, xs)
  return out.reshape(blocks * batch_size, k, n)[:n]


def executed_sq_distances(exec_features, exec_types, data_mask):
  """[N, N] squared distances between executed actions; inf across types or outside the mask.

  The diagonal is exactly 0 (see `state_kernel`), so a datum is always its own neighbour.
  """
  n = exec_features.shape[0]
  sq_dist = squared_distances(exec_features, exec_features, data_center(exec_features, data_mask))
  sq_dist = jnp.where(jnp.eye(n, dtype=bool), 0.0, sq_dist)
  comparable = (exec_types[:, None] == exec_types[None, :]) & data_mask[:, None] & data_mask[None, :]
  return jnp.where(comparable, sq_dist, jnp.inf)


@functools.partial(jax.jit, static_argnames=("batch_size",))
def _candidate_kernel(data, eps, batch_size):
  exec_features, exec_types = ds.executed_actions(data)
  return candidate_kernel_impl(data.features, data.types, data.candidate_mask, exec_features,
                               exec_types, data.executed, ds.transition_mask(data), eps, data.t + 1,
                               batch_size=batch_size)


def candidate_kernel(data: ds.Dataset, eps, *, batch_size: int | None = None) -> jax.Array:
  """The kernel of U_t against D_t (Boularias §5): [N, K, N] bool, entry (i, k, j) =
  K((s_j, a_j), (s_i, a_i^k)) between candidate k of state i <= t and the action executed at j < t.

  Args:
    data: the Dataset (rows 0 .. t-1 recorded, row t the current state).
    eps: [2] (eps_grasp, eps_push).
    batch_size: states per block of the distance products (default: ~64 MiB of temporaries).
  """
  ds.validate_dataset(data, needs_current_state=True)
  checks.check_eps("eps", eps)
  n, k = np.shape(data.types)
  batch_size = distance_batch_size(n, k) if batch_size is None else batch_size
  checks.check_positive_int("batch_size", batch_size)
  return _candidate_kernel(ds.as_jax(data), jnp.asarray(eps, jnp.float32), int(batch_size))
