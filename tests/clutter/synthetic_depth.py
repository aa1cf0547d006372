"""Analytic depth images for the perception tests: a pinhole camera ray-cast in NumPy against a
table plane, axis-aligned boxes and cylinders lying along x or y (closed-form intersections)."""

import numpy as np


def look_at(eye, target, up=(0.0, 0.0, 1.0)):
  """[3, 3] camera-to-world rotation, columns (right, down, forward)."""
  forward = np.asarray(target, float) - eye
  forward /= np.linalg.norm(forward)
  right = np.cross(forward, up)
  right /= np.linalg.norm(right)
  down = np.cross(forward, right)
  return np.stack([right, down, forward], axis=1)


def rays(eye, target, shape=(64, 64), fovy=50.0):
  h, w = shape
  f = 0.5 * h / np.tan(np.radians(fovy) / 2)
  v, u = np.mgrid[0:h, 0:w] + 0.5
  cam = np.stack([(u - w / 2) / f, (v - h / 2) / f, np.ones_like(u)], -1)
  d = cam @ look_at(np.asarray(eye, float), target).T
  return d / np.linalg.norm(d, axis=-1, keepdims=True)


def _box(o, d, lo, hi):
  with np.errstate(divide="ignore", invalid="ignore"):
    t1, t2 = (lo - o) / d, (hi - o) / d
  tmin = np.nanmax(np.minimum(t1, t2), -1)
  tmax = np.nanmin(np.maximum(t1, t2), -1)
  return np.where((tmax >= tmin) & (tmax > 0), np.maximum(tmin, 0), np.inf)


def _cylinder(o, d, center, radius, half_length, axis):
  """Cylinder lying along world axis `axis` (0: x, 1: y), capped."""
  a = np.eye(3)[axis]
  oc = o - center
  dp = d - (d @ a)[..., None] * a
  op = oc - (oc @ a) * a
  qa, qb, qc = np.sum(dp * dp, -1), 2 * np.sum(dp * op, -1), np.sum(op * op) - radius**2
  disc = qb**2 - 4 * qa * qc
  with np.errstate(invalid="ignore", divide="ignore"):
    t = (-qb - np.sqrt(disc)) / (2 * qa)
  along = oc @ a + t * (d @ a)
  hit = (disc >= 0) & (t > 0) & (np.abs(along) <= half_length)
  t_side = np.where(hit, t, np.inf)
  # caps
  t_caps = np.full(d.shape[:-1], np.inf)
  for sgn in (-1, 1):
    with np.errstate(divide="ignore", invalid="ignore"):
      tc = (sgn * half_length - oc @ a) / (d @ a)
    p = oc + tc[..., None] * d
    r = p - (p @ a)[..., None] * a
    ok = (tc > 0) & (np.sum(r * r, -1) <= radius**2)
    t_caps = np.where(ok, np.minimum(t_caps, tc), t_caps)
  return np.minimum(t_side, t_caps)


def render(eye, target, objects, shape=(64, 64), fovy=50.0, noise=0.0, rng=None):
  """Ray-casts `objects`: ("box", center, half_sizes) or ("cylinder", center, radius, half_length,
  axis), on the table z = 0 (clipped to |x|, |y| < 2).

  Returns:
    grid [H, W, 3] world points, valid [H, W], ids [H, W] (0 table, i + 1 object i).
  """
  eye = np.asarray(eye, float)
  d = rays(eye, target, shape, fovy)
  with np.errstate(divide="ignore"):
    t_best = np.where(d[..., 2] < 0, -eye[2] / d[..., 2], np.inf)
  ids = np.where(np.isfinite(t_best), 0, -1)
  for i, obj in enumerate(objects):
    if obj[0] == "box":
      c, hs = np.asarray(obj[1], float), np.asarray(obj[2], float)
      t = _box(eye, d, c - hs, c + hs)
    else:
      t = _cylinder(eye, d, np.asarray(obj[1], float), obj[2], obj[3], obj[4])
    closer = t < t_best
    t_best = np.where(closer, t, t_best)
    ids = np.where(closer, i + 1, ids)
  if noise:
    t_best = t_best + noise * rng.normal(size=t_best.shape)
  grid = eye + np.where(np.isfinite(t_best), t_best, 0.0)[..., None] * d
  valid = np.isfinite(t_best) & (np.abs(grid[..., 0]) < 2) & (np.abs(grid[..., 1]) < 2)
  return grid.astype(np.float32), valid, np.where(valid, ids, -1)
