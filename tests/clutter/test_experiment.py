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
  pipe = world.scene.object_qpos[1]  # parked before reset homes the arm: the tipped box overlaps the
  q[pipe:pipe + 3] = sc.PARK + [0.3, 0, 0]  # pipe's start, which rode it up to 2.9 cm (TEST_SEED=330223202)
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
  # at the layout, jittered by at most 5 mm and 5 degrees (`Config.reset_jitter`) and pushed apart
  np.testing.assert_allclose(world.exec.object_positions()[:, :2],
                             np.array([s.pos[:2] for s in world.scene.objects]), atol=1.2e-2)


def test_push_need_of_the_paper_scene_is_a_push_along_the_corridor(rng):
  """`push_need` measures what the paper's scene was built for (§8: neither object can be grasped
  until one is pushed): no candidate grasp of the start succeeds; after the box's forward push (which
  rolls the pipe away) a grasp does; no sideways push (into a side wall) frees anything."""
  # the noise-free camera: with the Kinect's noise the pipe merged with a side wall in the
  # segmentation of 2 of 3 starts (issue #36), and the scene's mechanics are what is tested here
  cfg = ex.Config(scene="paper", depth_noise=False)
  need = ex.push_need(cfg, int(rng.integers(1000)), jax.random.key(int(rng.integers(1 << 30))))
  assert need["grasps"] and not any(need["grasps"])
  on_box = lambda p: abs(p["point"][0] - sc.BOX_CENTER_X) < 0.02
  forward = [p for p in need["pushes"] if on_box(p) and np.cos(p["angle"]) > 0.99]
  assert len(forward) == 1 and any(forward[0]["grasps"]), need["pushes"]
  sideways = [p for p in need["pushes"] if abs(np.cos(p["angle"])) < 0.1]
  assert len(sideways) == 4 and not any(any(p["grasps"]) for p in sideways), need["pushes"]
  # A sideways push starts inside a wall: its guarded descent is blocked. A push whose descent
  # reached the pushing height drives its object (the primitive then moves the hand 10 cm).
  assert not any(p["descended"] for p in sideways), need["pushes"]
  assert all(p["moved"] > 0.02 for p in need["pushes"] if p["descended"]), need["pushes"]
  # no failed grasp frees a grasp or moves an object by 5 mm (the blocked grasp lifts away)
  assert need["after_failed"] and not any(any(f["grasps"]) for f in need["after_failed"])
  assert all(f["moved"] < 0.005 for f in need["after_failed"]), need["after_failed"]
