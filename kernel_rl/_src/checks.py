"""Input validation at the public boundary.

Shapes are static, so they are always checked. Values (gamma, bandwidths, action types) are checked
only when they are concrete: inside a caller's `jit`/`vmap` they are tracers and cannot be inspected,
and the jitted internals never pay for a host round trip.
"""

from __future__ import annotations

from typing import Sequence

import jax
import numpy as np


def is_concrete(x) -> bool:
  return not isinstance(x, jax.core.Tracer)


def check_shape(name: str, x, expected: Sequence[int | None]) -> None:
  """Raises ValueError unless `x.shape` matches `expected` (None matches any size)."""
  shape = tuple(np.shape(x))
  if len(shape) != len(expected) or any(e is not None and e != s for s, e in zip(shape, expected)):
    pretty = "[" + ", ".join("?" if e is None else str(e) for e in expected) + "]"
    raise ValueError(f"{name} must have shape {pretty}, got {list(shape)}.")


def check_gamma(gamma) -> None:
  if np.ndim(gamma) != 0:
    raise ValueError(f"gamma must be a scalar, got shape {list(np.shape(gamma))}.")
  if is_concrete(gamma):
    g = float(gamma)
    if not 0.0 <= g < 1.0:
      raise ValueError(f"gamma must lie in [0, 1) for (I - gamma T) to be invertible, got {g}.")


def check_eps(name: str, eps) -> None:
  """Bandwidths: shape [2] = (eps_grasp, eps_push), finite and >= 0."""
  check_shape(name, eps, (2,))
  if is_concrete(eps):
    e = np.asarray(eps, dtype=np.float64)
    if not np.all(np.isfinite(e)) or np.any(e < 0):
      raise ValueError(f"{name} = (eps_grasp, eps_push) must be finite and >= 0, got {e.tolist()}.")


def check_types(name: str, types) -> None:
  if is_concrete(types):
    t = np.asarray(types)
    if not np.issubdtype(t.dtype, np.integer):
      raise ValueError(f"{name} must hold integer action types (0 grasp, 1 push), got dtype {t.dtype}.")
    if t.size and (t.min() < 0 or t.max() > 1):
      raise ValueError(f"{name} must hold action types 0 (grasp) or 1 (push), got values {np.unique(t)}.")


def check_finite(name: str, x, row: str | None = None) -> None:
  """Raises ValueError naming the first NaN or inf entry of `x` (and, with `row`, what its first index
  is: "features[2, 0] (candidate 2)"), so that one bad value cannot spread through every estimate."""
  if is_concrete(x):
    values = np.asarray(x)
    bad = ~np.isfinite(values)
    if bad.any():
      index = tuple(int(i) for i in np.argwhere(bad)[0])
      entry = f"{name}[{', '.join(map(str, index))}]" if index else name
      if row is not None and index:
        entry += f" ({row} {index[0]})"
      raise ValueError(f"{entry} is {values[index]}: {name} must be finite ({int(bad.sum())} of "
                       f"{values.size} entries are not).")


def check_positive_int(name: str, value, minimum: int = 1) -> None:
  if not isinstance(value, (int, np.integer)) or isinstance(value, bool) or value < minimum:
    raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}.")


def check_choice(name: str, value, choices: Sequence[str]) -> None:
  if value not in choices:
    raise ValueError(f"{name} must be one of {list(choices)}, got {value!r}.")
