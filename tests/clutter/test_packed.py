"""A pile that needs pushes (clutter.scene.random_packed): boxes and pipes at rest in a touching row
on the open table, no two boxes side by side, each wider than the hand opens; no candidate grasp
of a start succeeds and some push makes one succeed."""

import jax
import numpy as np

from clutter import experiment as ex
from clutter import scene as sc
from mjx_envs import panda


def test_packed_objects_rest_touching_in_a_row(rng):
  center = tuple(rng.uniform([0.5, -0.05], [0.6, 0.05]))
  scene = sc.random_packed(rng, center)
  kinds = [o.kind for o in scene.objects]
  lo, hi = sc.PACKED_OBJECTS
  assert lo <= len(kinds) <= hi and set(kinds) <= {"box", "cylinder"}
  assert all(kinds[i:i + 2] != ["box", "box"] for i in range(len(kinds) - 1))
  assert not scene.walls
  start = scene.initial_qpos()
  settled = sc.settle(scene, start)
  at = settled[np.add.outer(scene.object_qpos, np.arange(3))]
  np.testing.assert_allclose(at, start[np.add.outer(scene.object_qpos, np.arange(3))], atol=2e-3)
  assert not sc.left_workspace(at, center).any()
  for o in scene.objects:
    assert 2 * o.size[1] > 2 * panda.FINGER_OPEN  # wider than the hand opens across the row
  # the row touches: neighbours' centres lie their half depths (box depth, pipe radius) apart, on
  # one line through `center`
  centers = np.array([o.pos[:2] for o in scene.objects])
  gaps = np.linalg.norm(np.diff(centers, axis=0), axis=1)
  depths = np.array([o.size[0] for o in scene.objects])
  np.testing.assert_allclose(gaps, depths[:-1] + depths[1:], atol=1e-9)
  ends = centers[[0, -1]] + np.array([-1, 1])[:, None] * depths[[0, -1], None] * (
      (centers[-1] - centers[0]) / np.linalg.norm(centers[-1] - centers[0]))
  np.testing.assert_allclose(ends.mean(0), center, atol=1e-9)


def test_a_packed_start_needs_a_push(rng):
  """What makes the family test a learner's credit of a push, as the paper's scene does and
  `random_pile` does not: every candidate grasp of a repetition's first scene fails, and some
  candidate push makes a grasp succeed (all candidates, `push_need`)."""
  rep = int(rng.integers(1000))
  need = ex.push_need(ex.Config(scene="packed"), rep, jax.random.key(rep))
  assert need["grasps"] and not any(need["grasps"]), need["grasps"]
  assert any(any(p["grasps"]) for p in need["pushes"] if not p["left"]), need["pushes"]


def test_a_packed_scene_is_reset_to_its_layout(rng):
  rep = int(rng.integers(1000))
  # without the experimenter's jitter (`Config.reset_jitter`), which lays it a few mm off each time
  cfg = ex.Config(scene="packed", reset_jitter=(0.0, 0.0))
  setting = ex._Setting(cfg, rep)  # pylint: disable=protected-access
  world = setting.world
  start = world.exec.object_positions()
  q = world.exec.data.qpos.copy()
  adr = world.scene.object_qpos[0]
  q[adr:adr + 2] += 0.5  # out of the camera's view
  world.exec.reset(q)
  assert setting.left()
  assert setting.after_action(0, stuck=False) == (False, True)
  np.testing.assert_allclose(world.exec.object_positions(), start, atol=1e-6)
  assert not setting.left()


def test_a_jittered_reset_is_a_function_of_repetition_and_step(rng):
  """Issue #36: with the default `Config.reset_jitter` each reset lays the row a few mm off its
  layout, the same for the same (repetition, step) and another for another step."""
  rep, t = int(rng.integers(1000)), int(rng.integers(100))
  starts, after = [], []
  for _ in range(2):
    setting = ex._Setting(ex.Config(scene="packed"), rep)  # pylint: disable=protected-access
    starts.append(setting.world.exec.object_positions())
    setting.reset(t)
    after.append(setting.world.exec.object_positions())
  np.testing.assert_array_equal(starts[0], starts[1])
  np.testing.assert_array_equal(after[0], after[1])
  layout = np.array([s.pos for s in setting.world.scene.objects])
  for positions in (starts[0], after[0]):
    assert np.max(np.abs(positions[:, :2] - layout[:, :2])) < 0.012
  assert np.max(np.abs(after[0] - starts[0])) > 1e-4
