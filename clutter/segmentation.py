"""Depth-image segmentation into objects (Boularias §3), as fixed-size array stages that jit.

The input is an *organised* point cloud: the world points [H, W, 3] unprojected from one depth image
(and a [H, W] validity mask), so image neighbours give the local connectivity. The stages:

  support_plane     RANSAC plane (Fischler & Bolles), refined by least squares on its inliers
  point_normals     normals from image-neighbour differences, oriented toward the viewpoint
  supervoxels       local k-means on position and normal, seeded on an image grid (VCCS-like)
  supervoxel_graph  supervoxels adjacent iff image-neighbour pixels of both are close in 3D
  mean_shift        v_i <- sum_j exp(-alpha acos(v_i.v_j)) v_j / eta over the graph (alpha = 10)
  facets            connected components of adjacent supervoxels with (shifted) parallel normals
  facet_weights     w_ij = max{v_i.(c_i - c_j), v_j.(c_j - c_i), 0} (convex joints only)
  spectral_objects  eigenvectors of the normalised Laplacian with eigenvalue < eps (0.01), k-means

Every count is a static maximum (S supervoxel seeds, at most S facets, M objects) with validity
masks; `segment` runs the list and returns a `Segmentation`.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np


class Segmentation(NamedTuple):
  """The stages' outputs for one image (P = H W pixels, S supervoxel slots, M object slots).

  Attributes:
    plane: [4] (n, d) of the support plane n.p + d = 0, |n| = 1, n toward the viewpoint.
    height: [P] signed distance of each point above the plane (0 where invalid).
    object_mask: [P] bool, valid points more than `min_height` above the plane.
    normals: [P, 3] unit point normals.
    supervoxel: [P] int supervoxel of each object point, -1 elsewhere.
    supervoxel_valid: [S] bool; supervoxel_center, supervoxel_normal: [S, 3].
    adjacency: [S, S] bool supervoxel graph.
    shifted_normal: [S, 3] normals after mean-shift.
    facet: [S] int facet of each supervoxel (the smallest supervoxel index in it).
    facet_valid: [S] bool (slot f holds a facet iff f is its own facet id).
    facet_center, facet_normal: [S, 3].
    facet_weights: [S, S] convexity weights of the facet graph.
    eigenvalues: [S] of the normalised Laplacian (padded slots at 2).
    num_objects: [] int, eigenvalues below eps (at most M).
    facet_object: [S] int object of each facet, -1 for invalid slots.
    labels: [P] int object of each pixel, -1 for background (support plane, invalid, tiny objects).
    object_valid: [M] bool; object_center: [M, 3] centroid of its points; object_height: [M] its
      highest point above the plane; object_size: [M] its number of points; object_axis: [M, 2]
      unit principal direction of its points in the plane's x-y (world x-y for a level plane).
  """

  plane: jax.Array
  height: jax.Array
  object_mask: jax.Array
  normals: jax.Array
  supervoxel: jax.Array
  supervoxel_valid: jax.Array
  supervoxel_center: jax.Array
  supervoxel_normal: jax.Array
  adjacency: jax.Array
  shifted_normal: jax.Array
  facet: jax.Array
  facet_valid: jax.Array
  facet_center: jax.Array
  facet_normal: jax.Array
  facet_weights: jax.Array
  eigenvalues: jax.Array
  num_objects: jax.Array
  facet_object: jax.Array
  labels: jax.Array
  object_valid: jax.Array
  object_center: jax.Array
  object_height: jax.Array
  object_size: jax.Array
  object_axis: jax.Array


def _unit(v, axis=-1):
  return v / jnp.maximum(jnp.linalg.norm(v, axis=axis, keepdims=True), 1e-12)


# -- support surface -------------------------------------------------------------------------------

def support_plane(key, points, valid, viewpoint, *, num_hypotheses=128, inlier_tol=0.005):
  """RANSAC plane of the support surface (the plane with the most inliers among random triples),
  refined by a least-squares fit (smallest principal axis) of its inliers.

  Args:
    key: PRNG key.
    points: [P, 3] points; valid: [P] bool.
    viewpoint: [3] camera position; the normal is oriented toward it.
    num_hypotheses: random triples tried.
    inlier_tol: [m] distance of an inlier to the plane.

  Returns:
    [4] (n, d) with n.p + d = 0 on the plane, |n| = 1, n.viewpoint + d > 0.
  """
  p = points.shape[0]
  weights = valid.astype(jnp.float32)
  idx = jax.random.choice(key, p, (num_hypotheses, 3), p=weights / jnp.maximum(weights.sum(), 1))
  tri = points[idx]                                                        # [H, 3, 3]
  normal = jnp.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
  degenerate = jnp.linalg.norm(normal, axis=-1) < 1e-9
  normal = _unit(normal)
  offset = -jnp.sum(normal * tri[:, 0], axis=-1)
  inliers = (jnp.abs(points @ normal.T + offset) < inlier_tol) & valid[:, None]   # [P, H]
  count = jnp.where(degenerate, -1, jnp.sum(inliers, axis=0))
  best = inliers[:, jnp.argmax(count)].astype(jnp.float32)
  centroid = (best @ points) / jnp.maximum(best.sum(), 1.0)
  centred = (points - centroid) * best[:, None]
  _, vecs = jnp.linalg.eigh(centred.T @ centred)
  n = vecs[:, 0]
  n = jnp.where(jnp.dot(n, viewpoint - centroid) < 0, -n, n)
  return jnp.concatenate([n, -jnp.dot(n, centroid)[None]])


# -- normals ---------------------------------------------------------------------------------------

def point_normals(grid, viewpoint):
  """[H, W, 3] unit normals of an organised cloud grid [H, W, 3]: the cross product of the
  horizontal and vertical neighbour differences, each taken on the side with the nearer neighbour
  (so a normal does not straddle a depth discontinuity), oriented toward `viewpoint`."""
  def nearer(forward, backward):
    use_forward = jnp.linalg.norm(forward, axis=-1) <= jnp.linalg.norm(backward, axis=-1)
    return jnp.where(use_forward[..., None], forward, backward)

  pad = jnp.pad(grid, ((1, 1), (1, 1), (0, 0)), mode="edge")
  du = nearer(pad[1:-1, 2:] - grid, grid - pad[1:-1, :-2])
  dv = nearer(pad[2:, 1:-1] - grid, grid - pad[:-2, 1:-1])
  n = _unit(jnp.cross(du, dv))
  flip = jnp.sum(n * (viewpoint - grid), axis=-1) < 0
  return jnp.where(flip[..., None], -n, n)


# -- supervoxels -----------------------------------------------------------------------------------

def _grid_cells(h, w, stride):
  rows, cols = -(-h // stride), -(-w // stride)
  ci = np.minimum(np.arange(h) // stride, rows - 1)
  cj = np.minimum(np.arange(w) // stride, cols - 1)
  cell = (ci[:, None] * cols + cj[None, :]).reshape(-1)
  # The 3 x 3 block of cells around each pixel's cell: the seeds it may join (local k-means).
  near = []
  for di in (-1, 0, 1):
    for dj in (-1, 0, 1):
      ni = np.clip(ci[:, None] + di, 0, rows - 1)
      nj = np.clip(cj[None, :] + dj, 0, cols - 1)
      near.append((ni * cols + nj).reshape(-1))
  return cell, np.stack(near, axis=-1), rows * cols


def supervoxels(points, normals, mask, image_shape, *, stride=6, resolution=0.02,
                plane_weight=0.002, normal_weight=0.5, iterations=5, min_points=4,
                max_distance=12.0, max_gap=0.015):
  """Local k-means of the masked points into supervoxels (after VCCS, Papon et al. 2013).

  Seeds start at one point per stride x stride image cell; a point joins the nearest seed of
  the 3 x 3 cells around its own, under the distance
      |p - c|^2 / resolution^2 + (n_c.(p - c))^2 / plane_weight^2 + |n - n_c|^2 / normal_weight^2,
  whose plane term keeps points off the seed's tangent plane (another object's surface across a
  depth step) out of it. A supervoxel then keeps only its largest connected part (see
  `largest_connected_part`).

  Args:
    points, normals: [P, 3]; mask: [P] bool, the points to cluster.
    image_shape: (H, W), static.
    stride: seed spacing in pixels; S = ceil(H / stride) ceil(W / stride) slots.
    resolution, plane_weight: [m]; normal_weight: unitless.
    iterations: k-means iterations.
    min_points: supervoxels with fewer points are dropped (their points unlabelled).
    max_distance: points farther than this (in the units of the distance) from every seed
      around them stay unlabelled.
    max_gap: [m] neighbouring pixels farther apart than this in 3D are not connected. Wider than
      the graph's: on a steep flank (the pipe's) neighbouring pixels lie over 6 mm apart, and two
      objects a gap apart are kept apart by the unlabelled support pixels between them.

  Returns:
    (labels [P] int or -1, valid [S] bool, centers [S, 3], normals [S, 3], counts [S]).
  """
  h, w = image_shape
  cell, near, s = _grid_cells(h, w, stride)
  # Each seed starts at one point, the object pixel nearest its cell's centre: a seed at a cell's
  # mean could sit between two surfaces and keep both.
  v, u = np.mgrid[0:h, 0:w]
  off = ((v % stride) - stride // 2) ** 2 + ((u % stride) - stride // 2) ** 2
  rank = jnp.asarray(off.reshape(-1).astype(np.int64) * (h * w) + np.arange(h * w), jnp.int32)
  big = jnp.iinfo(jnp.int32).max
  best = jax.ops.segment_min(jnp.where(mask, rank, big), jnp.asarray(cell), s)
  seeded = best < big
  seed_pixel = jnp.where(seeded, best % (h * w), 0)
  cell, near = jnp.asarray(cell), jnp.asarray(near)
  weight = mask.astype(jnp.float32)

  def update(labels):
    w = weight * (labels >= 0)
    seg = jnp.where(labels >= 0, labels, 0)
    count = jax.ops.segment_sum(w, seg, s)
    center = jax.ops.segment_sum(points * w[:, None], seg, s) / jnp.maximum(count, 1)[:, None]
    normal = _unit(jax.ops.segment_sum(normals * w[:, None], seg, s))
    return count, center, normal

  def assign(count, center, normal):
    c, nc = center[near], normal[near]                                     # [P, 9, 3]
    diff = points[:, None] - c
    dist = (jnp.sum(diff * diff, -1) / resolution**2
            + jnp.sum(diff * nc, -1) ** 2 / plane_weight**2
            + jnp.sum((normals[:, None] - nc) ** 2, -1) / normal_weight**2)
    dist = jnp.where(count[near] > 0, dist, jnp.inf)
    best = jnp.take_along_axis(near, jnp.argmin(dist, axis=-1)[:, None], -1)[:, 0]
    # A point far from every nearby seed (another surface, no seed of its own) stays unlabelled.
    return jnp.where(mask & (jnp.min(dist, -1) < max_distance), best, -1)

  labels = assign(seeded.astype(jnp.float32), points[seed_pixel], normals[seed_pixel])
  for _ in range(iterations):
    labels = assign(*update(labels))
  labels = largest_connected_part(points.reshape(h, w, 3), labels, s, max_gap=max_gap,
                                  iterations=6 * stride)
  count, center, normal = update(labels)
  valid = count >= min_points
  labels = jnp.where((labels >= 0) & valid[jnp.maximum(labels, 0)], labels, -1)
  count, center, normal = update(labels)
  return labels, count > 0, center, normal, count


def largest_connected_part(grid, labels, num_supervoxels, *, max_gap, iterations):
  """[P] labels with each supervoxel cut down to its largest connected part; the rest -1.

  VCCS grows supervoxels through adjacent voxels, so each is connected; the k-means above is not,
  and one supervoxel could take points of two surfaces a gap apart (the flank of the pipe and the
  top of a wall 12 mm beside it, whose distances to the centre, plane and normal are all small),
  which fused the two objects. Connected: 4-neighbour pixels of the supervoxel within `max_gap`
  [m] in 3D, found by propagating the smallest pixel index `iterations` times (at least a
  supervoxel's diameter in pixels).
  """
  h, w, _ = grid.shape
  lab = labels.reshape(h, w)
  none = h * w
  right = (lab[:, :-1] >= 0) & (lab[:, :-1] == lab[:, 1:]) & (
      jnp.linalg.norm(grid[:, :-1] - grid[:, 1:], axis=-1) < max_gap)
  down = (lab[:-1] >= 0) & (lab[:-1] == lab[1:]) & (
      jnp.linalg.norm(grid[:-1] - grid[1:], axis=-1) < max_gap)

  def spread(_, root):
    out = root.at[:, :-1].min(jnp.where(right, root[:, 1:], none))
    out = out.at[:, 1:].min(jnp.where(right, root[:, :-1], none))
    out = out.at[:-1].min(jnp.where(down, root[1:], none))
    return out.at[1:].min(jnp.where(down, root[:-1], none))

  start = jnp.where(lab >= 0, jnp.arange(h * w).reshape(h, w), none)
  root = jax.lax.fori_loop(0, iterations, spread, start).reshape(-1)
  on = labels >= 0
  size = jax.ops.segment_sum(on.astype(jnp.int32), jnp.where(on, root, 0), h * w)[
      jnp.where(on, root, 0)]
  sv = jnp.where(on, labels, 0)
  largest = jax.ops.segment_max(jnp.where(on, size, 0), sv, num_supervoxels)[sv]
  return jnp.where(on & (size == largest), labels, -1)


def supervoxel_graph(grid, labels, num_supervoxels, *, max_gap=0.006):
  """[S, S] bool: supervoxels a != b are adjacent iff some horizontally or vertically neighbouring
  pixels belong to a and b and lie within `max_gap` [m] of each other in 3D."""
  h, w, _ = grid.shape
  lab = labels.reshape(h, w)
  s = num_supervoxels
  adj = jnp.zeros((s, s), bool)
  for a, b, pa, pb in ((lab[:, :-1], lab[:, 1:], grid[:, :-1], grid[:, 1:]),
                       (lab[:-1], lab[1:], grid[:-1], grid[1:])):
    ok = (a >= 0) & (b >= 0) & (a != b) & (jnp.linalg.norm(pa - pb, axis=-1) < max_gap)
    i, j = jnp.where(ok, a, 0).reshape(-1), jnp.where(ok, b, 0).reshape(-1)
    adj = adj.at[i, j].max(ok.reshape(-1)).at[j, i].max(ok.reshape(-1))
  return adj & ~jnp.eye(s, dtype=bool)


# -- facets ----------------------------------------------------------------------------------------

def mean_shift(normals, adjacency, valid, *, alpha=10.0, iterations=20):
  """Mean-shift of supervoxel normals over the graph (Boularias §3):
  v_i <- sum_{j in N(i) + i} exp(-alpha acos(v_i.v_j)) v_j / eta, renormalised. The paper's sum
  runs over N(i); i itself is included here so that a supervoxel with one neighbour does not just
  copy it."""
  link = (adjacency | jnp.eye(adjacency.shape[0], dtype=bool)) & valid[:, None] & valid[None, :]

  def body(_, v):
    angle = jnp.arccos(jnp.clip(v @ v.T, -1.0, 1.0))
    k = jnp.where(link, jnp.exp(-alpha * angle), 0.0)
    return _unit(k @ v / jnp.maximum(k.sum(-1, keepdims=True), 1e-12))

  return jax.lax.fori_loop(0, iterations, body, normals)


def connected_components(link, valid):
  """[S] int: the smallest index of each node's connected component in the graph `link` [S, S]
  (label propagation to a fixed point); invalid nodes keep their own index."""
  s = link.shape[0]
  link = link & valid[:, None] & valid[None, :]
  big = jnp.iinfo(jnp.int32).max

  def body(state):
    labels, _ = state
    nxt = jnp.minimum(labels, jnp.min(jnp.where(link, labels[None, :], big), axis=1))
    nxt = nxt[nxt]  # pointer jumping: follow the label's own label
    return nxt, jnp.any(nxt != labels)

  labels, _ = jax.lax.while_loop(lambda st: st[1], body, (jnp.arange(s), jnp.array(True)))
  return labels


def facets(shifted, adjacency, valid, *, max_angle=0.2):
  """[S] facet id of each supervoxel: components of adjacent supervoxels whose shifted normals
  differ by less than `max_angle` [rad]."""
  close = jnp.arccos(jnp.clip(shifted @ shifted.T, -1.0, 1.0)) < max_angle
  return connected_components(adjacency & close, valid)


def facet_graph(facet, sv_valid, sv_center, sv_normal, sv_count, adjacency):
  """Facet centres, normals and the facet graph with the convexity weights of Boularias §3,
  w_ij = max{v_i.(c_i - c_j), v_j.(c_j - c_i), 0}.

  Returns:
    (valid [S], center [S, 3], normal [S, 3], weights [S, S]).
  """
  s = facet.shape[0]
  w = sv_count * sv_valid
  count = jax.ops.segment_sum(w, facet, s)
  center = jax.ops.segment_sum(sv_center * w[:, None], facet, s) / jnp.maximum(count, 1)[:, None]
  normal = _unit(jax.ops.segment_sum(sv_normal * w[:, None], facet, s))
  valid = count > 0
  member = (facet[:, None] == jnp.arange(s)[None, :]) & sv_valid[:, None]     # [S sv, S facet]
  m = member.astype(jnp.float32)
  linked = (m.T @ adjacency.astype(jnp.float32) @ m) > 0
  linked = linked & ~jnp.eye(s, dtype=bool) & valid[:, None] & valid[None, :]
  delta = center[:, None, :] - center[None, :, :]                           # c_i - c_j
  convex = jnp.maximum(jnp.maximum(jnp.sum(normal[:, None] * delta, -1),
                                   jnp.sum(normal[None, :] * -delta, -1)), 0.0)
  return valid, center, normal, jnp.where(linked, convex, 0.0)


# -- objects ---------------------------------------------------------------------------------------

def normalised_laplacian(weights, valid):
  """L = D^-1/2 (D - W) D^-1/2 over the valid nodes (an isolated valid node gives a 0 row, so it
  is a component of its own); padded slots get 2 on the diagonal, above every eps of interest."""
  degree = weights.sum(-1)
  inv_sqrt = jnp.where(degree > 0, 1.0 / jnp.sqrt(jnp.maximum(degree, 1e-30)), 0.0)
  lap = jnp.diag(degree) - weights
  lap = inv_sqrt[:, None] * lap * inv_sqrt[None, :]
  return jnp.where(jnp.diag(~valid), 2.0, jnp.where(valid[:, None] & valid[None, :], lap, 0.0))


def kmeans(x, valid, k, max_clusters, *, iterations=10):
  """Lloyd's k-means of the valid rows of x [S, E] into k (traced, <= max_clusters) clusters,
  seeded by farthest-point sampling from the first valid row. Returns [S] cluster ids (-1 for
  invalid rows)."""
  first = jnp.argmax(valid)

  def seed(i, centers):
    d = jnp.min(jnp.sum((x[:, None] - centers[None]) ** 2, -1)
                + jnp.where(jnp.arange(max_clusters) < i, 0.0, jnp.inf)[None], axis=1)
    return centers.at[i].set(x[jnp.argmax(jnp.where(valid, d, -1.0))])

  centers = jax.lax.fori_loop(1, max_clusters, seed, jnp.broadcast_to(x[first], (max_clusters,
                                                                               x.shape[1])))
  active = jnp.arange(max_clusters) < k

  def lloyd(_, centers):
    d = jnp.sum((x[:, None] - centers[None]) ** 2, -1)
    assign = jnp.argmin(jnp.where(active[None], d, jnp.inf), axis=1)
    w = valid.astype(jnp.float32)
    total = jax.ops.segment_sum(x * w[:, None], assign, max_clusters)
    count = jax.ops.segment_sum(w, assign, max_clusters)
    return jnp.where((count > 0)[:, None], total / jnp.maximum(count, 1)[:, None], centers)

  centers = jax.lax.fori_loop(0, iterations, lloyd, centers)
  d = jnp.sum((x[:, None] - centers[None]) ** 2, -1)
  return jnp.where(valid, jnp.argmin(jnp.where(active[None], d, jnp.inf), axis=1), -1)


def spectral_objects(weights, valid, *, eps=0.01, max_objects=8):
  """Objects as clusters of facets (Ng, Jordan & Weiss 2001; Boularias §3): the eigenvectors of
  the normalised Laplacian with eigenvalues below eps, rows normalised, k-means with k = their
  number (at most `max_objects`).

  Returns:
    (eigenvalues [S], k [], facet_object [S] int, -1 for invalid slots).
  """
  values, vectors = jnp.linalg.eigh(normalised_laplacian(weights, valid))
  k = jnp.clip(jnp.sum(values < eps), 1, max_objects)
  embed = jnp.where(jnp.arange(max_objects)[None] < k, vectors[:, :max_objects], 0.0)
  embed = _unit(embed)
  return values, k, kmeans(embed, valid, k, max_objects)


def object_summaries(points, height, labels, max_objects, *, min_points):
  """Per object: validity (>= min_points points), centroid, top height, size, principal x-y axis."""
  w = (labels >= 0).astype(jnp.float32)
  seg = jnp.where(labels >= 0, labels, 0)
  count = jax.ops.segment_sum(w, seg, max_objects)
  center = jax.ops.segment_sum(points * w[:, None], seg, max_objects) / jnp.maximum(count, 1)[:, None]
  top = jax.ops.segment_max(jnp.where(labels >= 0, height, -jnp.inf), seg, max_objects)
  d = (points[:, :2] - center[seg, :2]) * w[:, None]
  cov = jax.ops.segment_sum(d[:, :, None] * d[:, None, :], seg, max_objects)   # [M, 2, 2]
  _, vecs = jnp.linalg.eigh(cov + 1e-12 * jnp.eye(2))
  axis = vecs[:, :, 1]
  valid = count >= min_points
  return valid, center, jnp.where(valid, top, 0.0), count, axis


@functools.partial(jax.jit, static_argnames=("stride", "max_objects", "iterations"))
def segment(key, grid, valid, viewpoint, *, stride=6, max_objects=8, iterations=20, alpha=10.0,
            eps=0.01, min_height=0.008, min_object_points=30, max_grazing_cos=0.25) -> Segmentation:
  """Segments one organised point cloud into objects (Boularias §3).

  Args:
    key: PRNG key (RANSAC).
    grid: [H, W, 3] world points of the depth image's pixels.
    valid: [H, W] bool, pixels with a depth reading.
    viewpoint: [3] camera position.
    stride: supervoxel seed spacing [pixels]; S = ceil(H/stride) ceil(W/stride).
    max_objects: M object slots.
    iterations: mean-shift iterations; alpha: its sharpness (10 in the paper).
    eps: eigenvalue threshold of the spectral clustering (0.01 in the paper).
    min_height: [m] points this close to the support plane are support surface.
    min_object_points: smaller objects are left unlabelled (noise, slivers).
    max_grazing_cos: points whose normal makes a cosine below this with the viewing ray are not
      clustered (grazing views).
  """
  h, w, _ = grid.shape
  points, valid = grid.reshape(-1, 3), valid.reshape(-1)
  points = jnp.where(valid[:, None], points, 0.0)
  plane = support_plane(key, points, valid, viewpoint)
  height = jnp.where(valid, points @ plane[:3] + plane[3], 0.0)
  normals = point_normals(jnp.where(valid.reshape(h, w, 1), grid, 0.0), viewpoint).reshape(-1, 3)
  # Surfaces seen at a grazing angle have unreliable normals (and unreliable depth on a real
  # sensor); they are left out of the objects' supervoxels.
  facing = jnp.sum(normals * _unit(viewpoint - points), -1) > max_grazing_cos
  object_mask = valid & (height > min_height) & facing
  sv, sv_valid, sv_center, sv_normal, sv_count = supervoxels(points, normals, object_mask, (h, w),
                                                             stride=stride)
  s = sv_valid.shape[0]
  adjacency = supervoxel_graph(points.reshape(h, w, 3), sv, s)
  shifted = mean_shift(sv_normal, adjacency, sv_valid, alpha=alpha, iterations=iterations)
  facet = facets(shifted, adjacency, sv_valid)
  f_valid, f_center, f_normal, f_weights = facet_graph(facet, sv_valid, sv_center, shifted,
                                                       sv_count, adjacency)
  eigenvalues, k, facet_object = spectral_objects(f_weights, f_valid, eps=eps,
                                                  max_objects=max_objects)
  labels = jnp.where(sv >= 0, facet_object[facet[jnp.maximum(sv, 0)]], -1)
  o_valid, o_center, o_top, o_size, o_axis = object_summaries(points, height, labels, max_objects,
                                                              min_points=min_object_points)
  labels = jnp.where((labels >= 0) & o_valid[jnp.maximum(labels, 0)], labels, -1)
  return Segmentation(plane, height, object_mask, normals, sv, sv_valid, sv_center, sv_normal,
                      adjacency, shifted, facet, f_valid, f_center, f_normal, f_weights,
                      eigenvalues, k, facet_object, labels, o_valid, o_center, o_top, o_size,
                      o_axis)


def adjusted_rand_index(truth, predicted) -> float:
  """Adjusted Rand index (Hubert & Arabie 1985) of two labellings of the same items (numpy)."""
  truth, predicted = np.asarray(truth).ravel(), np.asarray(predicted).ravel()
  _, t = np.unique(truth, return_inverse=True)
  _, p = np.unique(predicted, return_inverse=True)
  table = np.zeros((t.max() + 1, p.max() + 1), np.int64)
  np.add.at(table, (t, p), 1)
  comb = lambda n: n * (n - 1) / 2.0
  index = comb(table).sum()
  rows, cols = comb(table.sum(1)).sum(), comb(table.sum(0)).sum()
  expected = rows * cols / comb(truth.size) if truth.size > 1 else 0.0
  maximum = 0.5 * (rows + cols)
  if maximum == expected:
    return 1.0
  return float((index - expected) / (maximum - expected))
