"""What the robot sees in one state (Boularias §3): a depth image ray-cast in JAX
(`mjx_envs.camera`, the robot excluded), unprojected to an organised point cloud and segmented.

    world = World()                       # the paper's scene, its executor, the camera
    grid, valid, seg_ids, seg = world.observe(key)
    object_ari(seg_ids, seg.labels, world.scene)
"""

from __future__ import annotations

import jax
import numpy as np

from clutter import segmentation as sg
from clutter.primitives import Executor
from clutter.scene import ClutterScene, paper_scene, wall_groups
from mjx_envs import camera

# Straight down onto the corridor, 90 cm above the table: 5 mm pixels at the table.
CAMERA = camera.Camera.look_at((0.56, 0.0, 0.9), (0.56, 0.0001, 0.0), fovy=30.0, width=96,
                               height=96)


class World:
  """The scene, its executor, the camera and the perception of one state."""

  def __init__(self, scene: ClutterScene | None = None, cam: camera.Camera = CAMERA):
    self.scene = paper_scene() if scene is None else scene
    self.camera = cam
    self.exec = Executor(self.scene)
    self.exec.reset()
    model = self.scene.model
    robot = self.scene.robot_bodies

    @jax.jit
    def render(xpos, xmat):
      return camera.render(cam, model, camera.GeomPoses(xpos, xmat), bodyexclude=robot)

    self._render = render

  def observe(self, key):
    """Renders and segments the current state.

    Returns:
      grid: [H, W, 3] world points; valid: [H, W] bool; seg_ids: [H, W] geom id of each pixel (the
      ground truth of `object_ari`); seg: the `segmentation.Segmentation`, as numpy arrays.
    """
    d = self.exec.data
    img = self._render(np.asarray(d.geom_xpos, np.float32),
                       np.asarray(d.geom_xmat, np.float32).reshape(-1, 3, 3))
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
