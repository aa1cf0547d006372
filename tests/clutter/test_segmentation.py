"""Segmentation (Boularias §3) on analytic depth images: RANSAC, the two-box split, the ARI."""

import jax
import numpy as np

from clutter import segmentation as sg
import synthetic_depth as sd

EYE = np.array([0.56, 0.0, 0.9], np.float32)


def test_ransac_finds_a_known_plane(rng):
  normal = rng.normal(size=3)
  normal[2] = abs(normal[2]) + 2.0
  normal /= np.linalg.norm(normal)
  d = rng.uniform(-0.2, 0.2)
  basis = np.linalg.svd(normal[None])[2][1:]
  inliers = rng.uniform(-0.5, 0.5, (700, 2)) @ basis - d * normal + 0.001 * rng.normal(size=(700, 3))
  outliers = rng.uniform(-0.5, 0.5, (300, 3)) + normal * rng.uniform(0.02, 0.3, (300, 1))
  points = np.concatenate([inliers, outliers]).astype(np.float32)
  plane = np.asarray(sg.support_plane(jax.random.key(int(rng.integers(1 << 30))), points,
                                      np.ones(len(points), bool), np.array([0, 0, 5.0], np.float32)))
  np.testing.assert_allclose(plane[:3], normal, atol=5e-3)
  np.testing.assert_allclose(plane[3], d, atol=2e-3)


def test_two_well_separated_boxes_are_two_objects(rng):
  boxes = []
  for sign in (-1, 1):
    half = rng.uniform(0.02, 0.035, 3)
    centre = (0.56 + rng.uniform(-0.03, 0.03), sign * rng.uniform(0.08, 0.11), half[2])
    boxes.append(("box", centre, half))
  grid, valid, ids = sd.render(EYE, (0.56, 0.0001, 0.0), boxes, shape=(96, 96), fovy=30.0,
                               noise=0.0005, rng=rng)
  seg = sg.segment(jax.random.key(0), grid, valid, EYE)
  labels, truth = np.asarray(seg.labels), ids.ravel()
  assert int(np.sum(np.asarray(seg.object_valid))) == 2
  on = truth > 0
  assert np.all(labels[truth == 0] < 0)  # the table is support surface, not an object
  assert sg.adjusted_rand_index(truth[on & (labels >= 0)], labels[on & (labels >= 0)]) == 1.0
  assert np.mean(labels[on] >= 0) > 0.8
  for m in np.where(np.asarray(seg.object_valid))[0]:
    box = boxes[np.bincount(truth[labels == m]).argmax() - 1]
    np.testing.assert_allclose(np.asarray(seg.object_center)[m, :2], box[1][:2], atol=0.01)
    np.testing.assert_allclose(np.asarray(seg.object_height)[m], 2 * box[2][2], atol=0.004)


def test_adjusted_rand_index_against_pair_counting(rng):
  a, b = rng.integers(0, 3, 40), rng.integers(0, 4, 40)
  i, j = np.triu_indices(40, 1)
  same_a, same_b = a[i] == a[j], b[i] == b[j]
  n11, total = np.sum(same_a & same_b), len(i)
  expected = same_a.sum() * same_b.sum() / total
  reference = (n11 - expected) / (0.5 * (same_a.sum() + same_b.sum()) - expected)
  np.testing.assert_allclose(sg.adjusted_rand_index(a, b), reference, rtol=1e-9)
  assert sg.adjusted_rand_index(a, a + 5) == 1.0


def test_largest_connected_part_against_scipy_labelling(rng):
  from scipy import ndimage
  h, w = 24, 20
  v, u = np.mgrid[0:h, 0:w]
  grid = np.stack([0.005 * u, 0.005 * v, np.zeros((h, w))], -1).astype(np.float32)
  # random blocky supervoxel labels with holes (-1): each label is split into several parts
  labels = rng.integers(-1, 4, (h // 4, w // 4)).repeat(4, 0).repeat(4, 1)
  labels[rng.random((h, w)) < 0.15] = -1
  # a depth step wider than the gap cuts the grid: neighbours across it are not connected
  step = int(rng.integers(5, 15))
  grid[:, step:, 2] += 0.05
  out = np.asarray(sg.largest_connected_part(grid, labels.reshape(-1), 4, max_gap=0.015,
                                             iterations=h * w))
  expect = np.full((h, w), -1)
  for s in range(4):
    parts, n = np.zeros((h, w), int), 0
    for side in (u < step, u >= step):  # 4-connected parts on each side of the step
      p, k = ndimage.label((labels == s) & side)
      parts[p > 0] = p[p > 0] + n
      n += k
    if n:
      sizes = np.bincount(parts.ravel(), minlength=n + 1)[1:]
      expect[np.isin(parts, 1 + np.flatnonzero(sizes == sizes.max()))] = s
  assert np.any((labels.reshape(-1) >= 0) & (expect.reshape(-1) < 0))  # some part was cut
  np.testing.assert_array_equal(out, expect.reshape(-1))
