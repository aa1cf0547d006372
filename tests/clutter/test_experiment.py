"""The experimenter's rules of clutter.experiment (Boularias §8): a scene with nothing to act on is
set up again, like one an object has left."""

import jax
import numpy as np

from clutter import experiment as ex
from clutter import scene as sc


def test_a_scene_with_nothing_eligible_is_reset(rng):
  """The paper's scene with the pipe removed and the box tipped onto its lowest side (5 cm: at the
  threshold above the walls, detected as eligible or not by the depth noise; one run found it
  not for 58 steps): a step that found nothing eligible resets the scene."""
  setting = ex._Setting(ex.Config(scene="paper"), int(rng.integers(1000)))  # pylint: disable=protected-access
  world = setting.world
  box = world.scene.objects[0]
  height, quat = sc.rest_pose(box, np.pi / 2 + rng.uniform(-0.05, 0.05))  # long side along x
  q = world.scene.initial_qpos()
  adr = world.scene.object_qpos[0]
  q[adr:adr + 3] = (0.572 + rng.uniform(-0.005, 0.005), rng.uniform(-0.005, 0.005), height + 1e-3)
  q[adr + 3:adr + 7] = quat
  world.exec.reset(q)
  world.exec._park(1)  # pylint: disable=protected-access  # the pipe was grasped
  assert abs(world.exec.object_positions()[0, 2] - 0.025) < 2e-3
  assert height <= sc.MIN_OBJECT_HEIGHT / 2 + 1e-9  # the box lies no taller than the threshold
  _, _, ids, seg = world.observe(jax.random.key(int(rng.integers(1 << 30))))
  top = np.max(seg.height[ids.ravel() == world.scene.object_geoms[0]])
  assert abs(top - sc.MIN_OBJECT_HEIGHT) < 3e-3  # the box's top is on the threshold
  assert not setting.left()  # in the corridor: only the stuck rule resets it
  cleared, left = setting.after_action(7, stuck=True)
  assert (cleared, left) == (False, True)
  assert not world.exec.removed.any()
  np.testing.assert_allclose(world.exec.object_positions()[:, :2],
                             np.array([s.pos[:2] for s in world.scene.objects]), atol=5e-3)
