"""Action features of Boularias §4: collision surfaces as fixed-size elevation grids (numpy).

A grid lives in an action frame on the support surface: origin below the contact point, x along
the fingers' closing axis (grasp) or the pushing direction (push), z up the plane normal. Each cell
holds the highest point above the support plane that falls in it (0 where none: free table or
unseen), so the grid is the surface the hand may touch.

  grasp_features   the open hand's footprint, x in [-6, 6] cm, y in [-3, 3] cm, 12 x 6 cells;
                   cells beyond the fingers' reach at this opening are 0.
  push_features    the front half of the pushed object's surroundings, x in [0, 10] cm ahead,
                   y in [-4, 4] cm, 10 x 8 cells, then the far half (x in [-6, 0] cm, 6 x 6) of the
                   grasp grid of the nearest object behind the pushed one, or PUSH_DEFAULT.
"""

from __future__ import annotations

import numpy as np

GRASP_SHAPE = (12, 6)
GRASP_EXTENT = (0.06, 0.03)
PUSH_FRONT_SHAPE = (10, 8)
PUSH_FRONT_EXTENT = (0.10, 0.04)
BEHIND_SHAPE = (6, 6)
PUSH_DEFAULT = -0.05  # every cell of the second push vector when no object is behind
PAD_DEPTH = 0.012  # [m] finger pad thickness along the closing axis
GRASP_DIM = GRASP_SHAPE[0] * GRASP_SHAPE[1]
PUSH_DIM = PUSH_FRONT_SHAPE[0] * PUSH_FRONT_SHAPE[1] + BEHIND_SHAPE[0] * BEHIND_SHAPE[1]
FEATURE_DIM = max(GRASP_DIM, PUSH_DIM)


def elevation_grid(points, heights, origin, angle, x_range, y_range, shape):
  """[shape] max height of the points falling in each cell of the rectangle x_range x y_range of
  the frame at `origin` (x, y) turned by `angle` [rad]; 0 for empty cells.

  Args:
    points: [P, 2] x-y of the points; heights: [P] above the support plane.
  """
  c, s = np.cos(angle), np.sin(angle)
  d = np.asarray(points, float) - np.asarray(origin, float)[:2]
  lx, ly = d[:, 0] * c + d[:, 1] * s, -d[:, 0] * s + d[:, 1] * c
  nx, ny = shape
  ix = np.floor((lx - x_range[0]) / (x_range[1] - x_range[0]) * nx).astype(int)
  iy = np.floor((ly - y_range[0]) / (y_range[1] - y_range[0]) * ny).astype(int)
  inside = (ix >= 0) & (ix < nx) & (iy >= 0) & (iy < ny)
  grid = np.zeros(shape)
  np.maximum.at(grid, (ix[inside], iy[inside]), np.maximum(heights[inside], 0.0))
  return grid


def grasp_features(points, heights, point, closing_angle, opening):
  """[GRASP_DIM] elevation grid of the open hand's footprint (§4, Fig. 4(e))."""
  ex, ey = GRASP_EXTENT
  grid = elevation_grid(points, heights, point, closing_angle, (-ex, ex), (-ey, ey), GRASP_SHAPE)
  centres = (np.arange(GRASP_SHAPE[0]) + 0.5) / GRASP_SHAPE[0] * 2 * ex - ex
  grid[np.abs(centres) > opening / 2 + PAD_DEPTH] = 0.0
  return grid.ravel()


def nearest_behind(centers, index, angle, max_distance=0.15, max_lateral=0.06):
  """Index of the nearest other object whose centre lies behind object `index` (opposite the push
  `angle`) within `max_distance` and `max_lateral` [m], or -1."""
  u = np.array([np.cos(angle), np.sin(angle)])
  d = np.asarray(centers, float)[:, :2] - np.asarray(centers, float)[index, :2]
  along, lateral = d @ u, np.abs(d @ np.array([-u[1], u[0]]))
  ok = (along < 0) & (-along < max_distance) & (lateral < max_lateral)
  ok[index] = False
  if not ok.any():
    return -1
  return int(np.argmin(np.where(ok, np.hypot(along, lateral), np.inf)))


def push_features(points, heights, centers, index, angle):
  """[PUSH_DIM] the pushed object's front half, then the behind object's far half (§4, Fig. 4(f))."""
  centre = np.asarray(centers)[index]
  fx, fy = PUSH_FRONT_EXTENT
  front = elevation_grid(points, heights, centre, angle, (0.0, fx), (-fy, fy), PUSH_FRONT_SHAPE)
  behind = nearest_behind(centers, index, angle)
  if behind < 0:
    back = np.full(BEHIND_SHAPE, PUSH_DEFAULT)
  else:
    ex, ey = GRASP_EXTENT
    back = elevation_grid(points, heights, np.asarray(centers)[behind], angle, (-ex, 0.0),
                          (-ey, ey), BEHIND_SHAPE)
  return np.concatenate([front.ravel(), back.ravel()])


def pad(features, dim=FEATURE_DIM):
  """Zero-pads a feature vector to the common width F of the Dataset."""
  out = np.zeros(dim, np.float32)
  out[: len(features)] = features
  return out
