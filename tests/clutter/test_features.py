"""Action features (Boularias §4): fixed shapes, an independent cell-by-cell reference, and the
push features seeing an obstacle placed behind the pushed object."""

import numpy as np

from clutter import features as ft


def _cloud(rng, n=3000):
  xy = rng.uniform(-0.2, 0.2, (n, 2))
  return xy, rng.uniform(0.0, 0.06, n)


def test_elevation_grid_against_a_loop(rng):
  xy, h = _cloud(rng, 500)
  origin, angle = rng.uniform(-0.05, 0.05, 2), rng.uniform(-np.pi, np.pi)
  grid = ft.elevation_grid(xy, h, origin, angle, (-0.06, 0.06), (-0.03, 0.03), (12, 6))
  reference = np.zeros((12, 6))
  c, s = np.cos(angle), np.sin(angle)
  for (x, y), z in zip(xy - origin, h):
    lx, ly = c * x + s * y, -s * x + c * y
    i, j = int(np.floor((lx + 0.06) / 0.01)), int(np.floor((ly + 0.03) / 0.01))
    if 0 <= i < 12 and 0 <= j < 6:
      reference[i, j] = max(reference[i, j], z)
  np.testing.assert_allclose(grid, reference)


def test_features_have_fixed_shape(rng):
  for n in (0, 10, 4000):
    xy, h = _cloud(rng, n)
    g = ft.grasp_features(xy, h, (0.0, 0.0, 0.05), rng.uniform(0, np.pi), 0.08)
    centers = rng.uniform(-0.1, 0.1, (3, 2))
    p = ft.push_features(xy, h, centers, 0, rng.uniform(0, np.pi))
    assert g.shape == (ft.GRASP_DIM,) and p.shape == (ft.PUSH_DIM,)
    assert ft.pad(g).shape == ft.pad(p).shape == (ft.FEATURE_DIM,)


def _box_points(centre, half, step=0.004):
  xs = np.arange(-half, half + 1e-9, step)
  grid = np.stack(np.meshgrid(xs, xs), -1).reshape(-1, 2)
  return grid + centre


def test_push_features_change_when_an_obstacle_is_added_behind(rng):
  angle = rng.uniform(-np.pi, np.pi)
  u = np.array([np.cos(angle), np.sin(angle)])
  pushed = rng.uniform(-0.05, 0.05, 2)
  xy = _box_points(pushed, 0.025)
  h = np.full(len(xy), 0.05)
  alone = ft.push_features(xy, h, pushed[None], 0, angle)
  behind = pushed - 0.07 * u
  xy2 = np.concatenate([xy, _box_points(behind, 0.025)])
  h2 = np.concatenate([h, np.full(len(xy2) - len(xy), 0.04)])
  centers = np.stack([pushed, behind])
  with_obstacle = ft.push_features(xy2, h2, centers, 0, angle)
  front = ft.PUSH_FRONT_SHAPE[0] * ft.PUSH_FRONT_SHAPE[1]
  np.testing.assert_allclose(alone[front:], ft.PUSH_DEFAULT)       # nothing behind: the default
  assert np.isclose(with_obstacle[front:].max(), 0.04)              # the obstacle's far half
  np.testing.assert_allclose(with_obstacle[:front], alone[:front])  # the front is unchanged
  # an obstacle *ahead* is not "behind"
  ahead = ft.push_features(xy2, h2, np.stack([pushed, pushed + 0.07 * u]), 0, angle)
  np.testing.assert_allclose(ahead[front:], ft.PUSH_DEFAULT)
