"""The world's premises of issue #36: the depth sensor's noise (clutter.perception.DepthNoise,
bilateral_filter) and the experimenter's jittered reset (clutter.scene.jitter)."""

import jax
import mujoco
import numpy as np
import pytest

import clutter
from clutter import perception as pc
from clutter import scene as sc


def _nguyen_sigma(z):
  """Kinect v1 axial noise [m] at z-depth z (Nguyen, Izadi & Lovell 2012, eq. 6)."""
  return 0.0012 + 0.0019 * (z - 0.4) ** 2


def _plane(rng, n=20000):
  """A flat plane facing the camera at a random depth in the table's range, with a few pixels of
  no reading."""
  z = float(rng.uniform(0.5, 1.5))
  depth = np.full((n // 100, 100), z, np.float32)
  depth[rng.random(depth.shape) < 0.01] = np.inf
  return z, depth


def test_axial_noise_has_the_kinect_models_mean_and_spread(rng):
  noise = pc.DepthNoise(quantisation=0.0)
  for _ in range(4):
    z, depth = _plane(rng)
    out = np.asarray(noise.apply(jax.random.key(int(rng.integers(1 << 30))), depth))
    hit = np.isfinite(depth)
    assert np.array_equal(np.isfinite(out), hit)  # no reading stays no reading
    v = out[hit].astype(np.float64)
    sigma = _nguyen_sigma(z)
    assert abs(v.mean() - z) < 5 * sigma / np.sqrt(v.size)
    np.testing.assert_allclose(v.std(), sigma, rtol=0.05)


def test_quantisation_steps_grow_as_the_square_of_the_depth(rng):
  """Khoshelham & Elberink 2012: the depth resolution is 2.85e-3 z^2 m; with the axial noise the
  spread is sqrt(sigma^2 + step^2 / 12) (Sheppard's correction, exact here to 1e-4) and the mean
  stays unbiased."""
  noise = pc.KINECT_V1
  for _ in range(4):
    z, depth = _plane(rng)
    out = np.asarray(noise.apply(jax.random.key(int(rng.integers(1 << 30))), depth))
    v = out[np.isfinite(out)].astype(np.float64)
    levels = np.unique(v)
    near = levels[np.argsort(np.abs(levels - z))[:2]]
    np.testing.assert_allclose(abs(near[1] - near[0]), 2.85e-3 * z**2, rtol=0.02)
    # every value is a level 1 / (k c) of the inverse depth's lattice
    k = 1.0 / (2.85e-3 * v)
    np.testing.assert_allclose(k, np.round(k), rtol=0, atol=1e-3)
    step = 2.85e-3 * z**2
    np.testing.assert_allclose(v.std(), np.sqrt(_nguyen_sigma(z) ** 2 + step**2 / 12), rtol=0.05)
    assert abs(v.mean() - z) < 5 * v.std() / np.sqrt(v.size)


def test_noise_is_a_pure_function_of_its_key(rng):
  _, depth = _plane(rng, 2000)
  seed = int(rng.integers(1 << 30))
  a, b = (np.asarray(pc.KINECT_V1.apply(jax.random.key(seed), depth)) for _ in range(2))
  np.testing.assert_array_equal(a, b)
  c = np.asarray(pc.KINECT_V1.apply(jax.random.key(seed + 1), depth))
  assert not np.array_equal(a, c)


def test_a_world_observes_the_same_image_for_the_same_key_and_another_for_another():
  world = pc.World()
  key = jax.random.fold_in(jax.random.key(1000), 3)
  grids = [world.observe(k)[0] for k in (key, key, jax.random.fold_in(key, 1))]
  np.testing.assert_array_equal(grids[0], grids[1])
  assert not np.array_equal(grids[0], grids[2])


def _bilateral_reference(depth, radius, sigma_space, sigma_range):
  h, w = depth.shape
  out = depth.astype(np.float64).copy()
  for i in range(h):
    for j in range(w):
      if not np.isfinite(depth[i, j]):
        continue
      total = weight = 0.0
      for di in range(-radius, radius + 1):
        for dj in range(-radius, radius + 1):
          a, b = i + di, j + dj
          if 0 <= a < h and 0 <= b < w and np.isfinite(depth[a, b]):
            k = (np.exp(-(di * di + dj * dj) / (2 * sigma_space**2))
                 * np.exp(-(float(depth[a, b]) - float(depth[i, j])) ** 2 / (2 * sigma_range**2)))
            total, weight = total + k * depth[a, b], weight + k
      out[i, j] = total / weight
  return out


def test_bilateral_filter_matches_a_loop_and_keeps_depth_steps(rng):
  h, w = int(rng.integers(6, 12)), int(rng.integers(6, 12))
  depth = (0.9 + 0.05 * (np.arange(w) >= w // 2)[None] + 0.002 * rng.normal(size=(h, w)))
  depth = depth.astype(np.float32)
  depth[rng.random((h, w)) < 0.1] = np.inf
  radius, sigma_space, sigma_range = int(rng.integers(1, 4)), rng.uniform(1, 3), rng.uniform(0.003, 0.01)
  got = np.asarray(pc.bilateral_filter(depth, radius=radius, sigma_space=sigma_space,
                                       sigma_range=sigma_range))
  want = _bilateral_reference(depth, radius, sigma_space, sigma_range)
  np.testing.assert_array_equal(np.isfinite(got), np.isfinite(depth))
  hit = np.isfinite(depth)
  np.testing.assert_allclose(got[hit], want[hit], rtol=0, atol=2e-6)
  near = np.where(np.arange(w) >= w // 2, 0.95, 0.9)[None].repeat(h, 0)
  assert np.max(np.abs(got[hit] - near[hit])) < 0.01  # the 5 cm step is kept


def _apart_boxes(rng, n=3):
  """Boxes far apart on the table (nothing to press together)."""
  return tuple(clutter.Shape("box", tuple(float(v) for v in rng.uniform(0.015, 0.03, 3)),
                             (0.45 + 0.12 * i, float(rng.uniform(-0.1, 0.1)), 0.05))
               for i in range(n))


def _yaw(q):
  return 2 * np.arctan2(q[3], q[0])


def test_jitter_moves_each_object_within_its_bounds_and_is_seeded(rng):
  scene = clutter.build(_apart_boxes(rng))
  q0 = scene.initial_qpos()
  position, yaw = rng.uniform(0.002, 0.01), rng.uniform(1.0, 10.0)
  seed = int(rng.integers(1 << 30))
  q = sc.jitter(scene, q0, np.random.default_rng(seed), position, yaw)
  shifts, turns = [], []
  for adr in scene.object_qpos:
    shifts.append(q[adr:adr + 2] - q0[adr:adr + 2])
    turns.append(np.rad2deg(_yaw(q[adr + 3:adr + 7]) - _yaw(q0[adr + 3:adr + 7])))
    np.testing.assert_allclose(q[adr + 2], q0[adr + 2])  # the height is the rest's
  assert np.all(np.abs(shifts) <= position) and np.all(np.abs(turns) <= yaw + 1e-9)
  assert np.all(np.abs(shifts) > 0) and np.all(np.abs(turns) > 0)
  np.testing.assert_array_equal(q, sc.jitter(scene, q0, np.random.default_rng(seed), position, yaw))
  assert not np.array_equal(q, sc.jitter(scene, q0, np.random.default_rng(seed + 1), position, yaw))
  with pytest.raises(ValueError, match="position and yaw_deg must be >= 0"):
    sc.jitter(scene, q0, np.random.default_rng(seed), -0.001, yaw)


def test_jittered_touching_objects_do_not_penetrate(rng):
  """A corridor's touching row, jittered: no object penetrates another by more than 0.1 mm or
  comes nearer a wall than `WALL_CLEARANCE` (the segmentation merges what is nearer), and none is
  moved more than the jitter and the moves apart it caused (2 cm)."""
  scene = sc.random_corridor(np.random.default_rng(int(rng.integers(1 << 30))))
  q0 = scene.initial_qpos()
  q = sc.jitter(scene, q0, np.random.default_rng(int(rng.integers(1 << 30))))
  data = mujoco.MjData(scene.model)
  data.qpos[:] = q
  mujoco.mj_forward(scene.model, data)
  objects = set(int(g) for g in scene.object_geoms)
  table = scene.model.geom("table").id
  for c in data.contact[:data.ncon]:
    if (c.geom1 in objects or c.geom2 in objects) and table not in (c.geom1, c.geom2):
      assert c.dist > -1.5e-4, (c.geom1, c.geom2, c.dist)
  for adr in scene.object_qpos:
    assert np.linalg.norm(q[adr:adr + 2] - q0[adr:adr + 2]) < 0.02
  fromto = np.zeros(6)
  for g in scene.object_geoms:
    for j in range(len(scene.walls)):
      gap = mujoco.mj_geomDistance(scene.model, data, int(g), scene.model.geom(f"wall{j}").id,
                                   0.05, fromto)
      assert gap > sc.WALL_CLEARANCE - 2e-4, (g, j, gap)
