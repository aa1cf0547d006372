"""Random piles (clutter.scene.random_pile / redrop) as the experiment's second scene: they settle
in the camera's view, re-pile to new poses, and segment into their objects (ARI)."""

import jax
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
  for rep in rng.integers(0, 1000, 2):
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
