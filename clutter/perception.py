"""What the robot sees in one state (Boularias §3): a depth image ray-cast in JAX
(`mjx_envs.camera`, the robot excluded), corrupted as a structured-light sensor's (`DepthNoise`,
the paper's Kinect by default), unprojected to an organised point cloud and segmented.

    world = World()                       # the paper's scene, its executor, the camera
    grid, valid, seg_ids, seg = world.observe(key)
    object_ari(seg_ids, seg.labels, world.scene)
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from clutter import segmentation as sg
from clutter.primitives import Executor
from clutter.scene import ClutterScene, paper_scene, wall_groups
from mjx_envs import camera

# Straight down onto the corridor, 90 cm above the table: 5 mm pixels at the table.
CAMERA = camera.Camera.look_at((0.56, 0.0, 0.9), (0.56, 0.0001, 0.0), fovy=30.0, width=96,
                               height=96)


@dataclasses.dataclass(frozen=True)
class DepthNoise:
  """Per-pixel depth noise of a structured-light camera (the paper's Kinect, §3), on the z-depth.

  Axial noise (Nguyen, Izadi & Lovell, "Modeling Kinect Sensor Noise for Improved 3D
  Reconstruction and Tracking", 3DIMPVT 2012, eq. 6, the Kinect v1 at 0.4-3 m and surface angles
  below 60 deg): z + sigma(z) n, n ~ N(0, 1) per pixel, sigma(z) = axial_base + axial_quad
  (z - axial_z0)^2, 1.7 mm at the table (0.9 m). Then the disparity's quantisation (Khoshelham &
  Elberink, "Accuracy and Resolution of Kinect Depth Data", Sensors 2012, eq. 10 and §4: the depth
  resolution grows as the square of the depth, 7 cm at 5 m): the inverse depth is rounded to
  steps of `quantisation` [1/m], so the depth takes values 1 / (k quantisation), k integer,
  about quantisation z^2 apart (2.3 mm at 0.9 m). Lateral noise and missing pixels are left out.
  """

  axial_base: float = 0.0012  # [m]
  axial_quad: float = 0.0019  # [1/m]
  axial_z0: float = 0.4  # [m]
  quantisation: float = 2.85e-3  # [1/m], the step of 1/z (Khoshelham & Elberink's 2.85e-3 z^2 m)

  def __post_init__(self):
    for name in ("axial_base", "axial_quad", "quantisation"):
      if not getattr(self, name) >= 0.0:
        raise ValueError(f"DepthNoise.{name} must be >= 0, got {getattr(self, name)!r}")

  def sigma(self, z):
    """[m] the axial noise's standard deviation at z-depth z [m]."""
    return self.axial_base + self.axial_quad * (z - self.axial_z0) ** 2

  def apply(self, key, depth):
    """[H, W] noisy, quantised z-depth of `depth` [H, W] (inf stays inf): a pure function of
    `key`."""
    hit = jnp.isfinite(depth)
    z = jnp.where(hit, depth, 1.0)
    z = z + self.sigma(z) * jax.random.normal(key, z.shape, z.dtype)
    if self.quantisation > 0.0:
      z = 1.0 / (self.quantisation * jnp.round(1.0 / (self.quantisation * z)))
    return jnp.where(hit, z, depth)


KINECT_V1 = DepthNoise()


def bilateral_filter(depth, *, radius: int = 2, sigma_space: float = 1.5,
                     sigma_range: float = 0.005):
  """[H, W] depth smoothed by a bilateral filter (Tomasi & Manduchi 1998), as KinectFusion
  smooths a Kinect's raw depth before it computes normals (Newcombe et al., ISMAR 2011, §3.2):
  each pixel the average of its (2 radius + 1)^2 window weighted by exp(-d_px^2 / 2 sigma_space^2)
  exp(-(z_j - z_i)^2 / 2 sigma_range^2) [m], so depth steps between objects are kept. Pixels of
  infinite depth are left out and stay infinite. The defaults keep the segmentation's ARI near
  the noise-free one (measured in the commit that set them); wider windows or ranges blur the
  boundary of two touching objects of one height (the box and the pipe)."""
  h, w = depth.shape
  hit = jnp.isfinite(depth)
  z = jnp.where(hit, depth, 0.0)
  pad = lambda a: jnp.pad(a, radius)
  zp, hp = pad(z), pad(hit)
  total = jnp.zeros_like(z)
  weight = jnp.zeros_like(z)
  for di in range(-radius, radius + 1):
    for dj in range(-radius, radius + 1):
      zj = jax.lax.dynamic_slice(zp, (radius + di, radius + dj), (h, w))
      ok = jax.lax.dynamic_slice(hp, (radius + di, radius + dj), (h, w))
      k = (np.exp(-(di * di + dj * dj) / (2 * sigma_space**2))
           * jnp.exp(-((zj - z) ** 2) / (2 * sigma_range**2)) * ok)
      total, weight = total + k * zj, weight + k
  return jnp.where(hit, total / jnp.maximum(weight, 1e-12), depth)
# The noise's key is folded from the observation's: a pure function of the run's (repetition,
# step) key, and the segmentation's own draws are those of a noise-free observation.
_NOISE_STREAM = 0x6E6F6973


class World:
  """The scene, its executor, the camera and the perception of one state.

  `noise`: the depth sensor's (`KINECT_V1` by default; None: the noise-free ray cast);
  `abandon_blocked`: the executor's grasp (`primitives.Executor`)."""

  def __init__(self, scene: ClutterScene | None = None, cam: camera.Camera = CAMERA,
               noise: DepthNoise | None = KINECT_V1, abandon_blocked: bool = True):
    self.scene = paper_scene() if scene is None else scene
    self.camera = cam
    self.noise = noise
    self.exec = Executor(self.scene, abandon_blocked=abandon_blocked)
    self.exec.reset()
    model = self.scene.model
    robot = self.scene.robot_bodies

    @jax.jit
    def render(xpos, xmat, key):
      img = camera.render(cam, model, camera.GeomPoses(xpos, xmat), bodyexclude=robot)
      if noise is not None:
        raw = noise.apply(jax.random.fold_in(key, _NOISE_STREAM), img["depth"])
        img = dict(img, depth=bilateral_filter(raw))
      return img

    self._render = render

  def observe(self, key):
    """Renders (with the sensor's noise, drawn from `key`) and segments the current state.

    Returns:
      grid: [H, W, 3] world points; valid: [H, W] bool; seg_ids: [H, W] geom id of each pixel (the
      ground truth of `object_ari`); seg: the `segmentation.Segmentation`, as numpy arrays.
    """
    d = self.exec.data
    img = self._render(np.asarray(d.geom_xpos, np.float32),
                       np.asarray(d.geom_xmat, np.float32).reshape(-1, 3, 3), key)
    depth = np.asarray(img["depth"])
    valid = np.isfinite(depth)
    grid = np.asarray(camera.unproject(self.camera, np.where(valid, depth, 0.0)))
    seg = sg.segment(key, grid, valid, np.asarray(self.camera.pos, np.float32))
    return grid, valid, np.asarray(img["segmentation"]), jax.tree.map(np.asarray, seg)


def object_ari(segmentation_ids, labels, scene: ClutterScene) -> float:
  """ARI of the segmentation on the pixels of objects and walls; touching walls are one object
  (`clutter.scene.wall_groups`), as the depth image shows them. NaN if no such pixel is in view."""
  gt = np.full(segmentation_ids.shape, -1)
  for i, g in enumerate(scene.object_geoms):
    gt[segmentation_ids == g] = i
  for j, group in enumerate(wall_groups(scene)):
    gt[segmentation_ids == scene.model.geom(f"wall{j}").id] = 100 + group
  on = gt.ravel() >= 0
  return sg.adjusted_rand_index(gt.ravel()[on], labels[on]) if on.any() else np.nan
