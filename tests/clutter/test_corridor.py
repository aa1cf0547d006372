"""The paper scene's random family (clutter.scene.random_corridor): objects at rest in a touching
row in the corridor, each wider than the hand opens, and no candidate grasp of a start succeeds."""

import jax
import numpy as np

from clutter import experiment as ex
from clutter import scene as sc
from mjx_envs import panda


def test_corridor_objects_rest_touching_in_a_row(rng):
  scene = sc.random_corridor(rng)
  kinds = tuple(o.kind for o in scene.objects)
  assert kinds in sc.CORRIDOR_KINDS
  start = scene.initial_qpos()
  settled = sc.settle(scene, start)
  for adr, o in zip(scene.object_qpos, scene.objects):
    np.testing.assert_allclose(settled[adr:adr + 3], start[adr:adr + 3], atol=2e-3)  # at rest
    assert 2 * o.size[1] > 2 * panda.FINGER_OPEN  # wider than the hand opens along y
  back, front = scene.objects
  # each object's x half extent is its first size (box depth, pipe radius); the row touches
  assert abs((front.pos[0] - front.size[0]) - (back.pos[0] + back.size[0])) < 1e-9
  assert abs(back.pos[0] - back.size[0] - (sc.BOX_CENTER_X - 0.025)) < 1e-9  # BACK_GAP behind
  assert not sc.left_corridor(settled[np.add.outer(scene.object_qpos, np.arange(3))]).any()


def test_no_grasp_of_a_random_corridor_succeeds_from_the_start(rng):
  """The property that makes the scene test a learner's credit of a push: every candidate grasp of
  a repetition's first scene fails (measured over all candidates, `push_need`)."""
  rep = int(rng.integers(1000))
  # the noise-free camera: with the Kinect's noise an object merged with a side wall in the
  # segmentation of 4 of 10 starts (issue #36); the scene's mechanics are what is tested here
  need = ex.push_need(ex.Config(scene="corridor", depth_noise=False), rep, jax.random.key(rep))
  assert need["grasps"] and not any(need["grasps"]), need
