"""Random piles (clutter.scene.random_pile / redrop) as the experiment's second scene: they settle
in the camera's view, re-pile to new poses, and segment into their objects (ARI)."""

import jax
import mujoco
import numpy as np

import clutter
from clutter import actions as act
from clutter import experiment as ex
from clutter import scene as sc


def test_redrop_piles_the_same_objects_at_new_poses(rng):
  scene, settled = sc.random_pile(rng, 3, center=ex.PILE_CENTER, spread=ex.PILE_SPREAD)
  again = sc.redrop(scene, rng, ex.PILE_CENTER, ex.PILE_SPREAD)
  pos = lambda q: np.stack([q[a:a + 3] for a in scene.object_qpos])
  assert np.abs(pos(again) - pos(settled)).max() > 1e-3  # moved
  for q in (settled, again):  # at rest on the table: no object floats above the others' height
    assert np.all(pos(q)[:, 2] > 0.0) and np.all(pos(q)[:, 2] < 0.15)


def test_pile_segments_into_its_objects(rng):
  """The experiment's pile (4 objects, in view) through the camera and the segmentation: the ARI of
  object pixels against the geoms, and candidate actions on the detected objects."""
  aris = []
  # 641: a near-spherical ellipsoid rolls out of view in all 20 drops (put back by hand).
  for rep in (641, *rng.integers(0, 1000, 2)):
    setting = ex._Setting(ex.Config(scene="pile"), int(rep))  # pylint: disable=protected-access
    world = setting.world
    positions = world.exec.object_positions()
    assert not sc.left_workspace(positions, ex.PILE_CENTER).any()
    grid, _, ids, seg = world.observe(jax.random.key(int(rep)))
    aris.append(clutter.object_ari(ids, seg.labels, world.scene))
    actions, features, types = act.candidates(grid, seg, np.random.default_rng(0))
    assert int(np.sum(seg.object_valid)) >= 2 and len(actions) >= 6
    assert features.shape == (len(actions), clutter.features.FEATURE_DIM)
  assert np.mean(aris) > 0.6, aris


def _support_below(shape, quat) -> float:
  """How far `shape` at orientation `quat` reaches below its centre [m] (its support function
  along -z), from the rotation matrix alone."""
  rot = np.zeros(9)
  mujoco.mju_quat2Mat(rot, np.asarray(quat, float))
  down = rot.reshape(3, 3).T @ np.array([0.0, 0.0, -1.0])  # -z in the body's frame
  if shape.kind == "box":
    return float(np.sum(np.asarray(shape.size) * np.abs(down)))
  if shape.kind == "ellipsoid":
    return float(np.linalg.norm(np.asarray(shape.size) * down))
  r, h = shape.size
  return float(r * np.sqrt(max(0.0, 1 - down[2]**2)) + h * abs(down[2]))


def test_rest_pose_puts_the_shortest_extent_vertical_and_touches_the_table(rng):
  for kind in ("box", "ellipsoid", "cylinder"):
    for _ in range(5):
      size = tuple(rng.uniform(0.01, 0.05, 2 if kind == "cylinder" else 3))
      shape = sc.Shape(kind, size, (0.0, 0.0, 0.0))
      height, quat = sc.rest_pose(shape, rng.uniform(0, 2 * np.pi))
      assert abs(np.linalg.norm(quat) - 1) < 1e-12
      np.testing.assert_allclose(_support_below(shape, quat), height, atol=1e-12)
      lowest = size[1] if kind == "cylinder" else min(size)  # upright cylinder; flattest side down
      np.testing.assert_allclose(height, lowest, atol=1e-12)


def test_place_back_sets_objects_down_in_view_and_a_whole_pile_at_rest(rng):
  scene, settled = sc.random_pile(rng, 4, center=ex.PILE_CENTER, spread=ex.PILE_SPREAD)
  pos = lambda q: np.stack([q[a:a + 3] for a in scene.object_qpos])
  q = settled.copy()
  for i in rng.choice(4, 2, replace=False):  # rolled off far, out of the camera's view
    q[scene.object_qpos[i]:scene.object_qpos[i] + 2] += rng.choice([-1, 1], 2) * 0.8
  away = np.where(sc.left_workspace(pos(q), ex.PILE_CENTER))[0]  # and any the drop rolled off
  back = sc.place_back(scene, q, away, rng, ex.PILE_CENTER, 2 * ex.PILE_SPREAD)
  # in view (one still rolling from the drop may bump them, and may leave itself)
  assert not sc.left_workspace(pos(back)[away], ex.PILE_CENTER).any()
  every = sc.place_back(scene, q, np.arange(4), rng, ex.PILE_CENTER, 2 * ex.PILE_SPREAD)
  assert not sc.left_workspace(pos(every), ex.PILE_CENTER).any()
  later = sc.settle(scene, every, 400)  # all set down by hand: another 2 s moves nothing 1 mm
  assert np.abs(pos(later) - pos(every)).max() < 1e-3
  assert np.all(pos(every)[:, 2] > 0.0) and np.all(pos(every)[:, 2] < 0.15)


def test_a_pile_still_rolling_away_after_the_put_back_is_set_down_whole():
  """Repetition 8's reset after step 57: 20 drops leave objects out of view, and after the two out
  of view are put back a third, an ellipsoid still rolling, leaves too; every object is then set
  down by hand."""
  setting = ex._Setting(ex.Config(scene="pile"), 8)  # pylint: disable=protected-access
  setting.reset(57)
  assert not setting.left()
  assert not sc.left_workspace(setting.world.exec.object_positions(), ex.PILE_CENTER).any()
