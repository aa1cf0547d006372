"""clutter.Executor.state / set_state restore MuJoCo's data bit for bit, the derived quantities
that the camera and the object positions read included (MuJoCo leaves them at the start of the last
mj_step, one step behind qpos; a restore by mj_forward put them one step later, and a resumed
experiment's depth image, ARI and then its actions came out otherwise than the uninterrupted run's)."""

import mujoco
import numpy as np
import pytest

import clutter
from clutter import primitives as pr


def _random_action(ex, rng):
  at = ex.object_positions()[int(rng.integers(len(ex.scene.objects)))]
  point = (at[0] + rng.uniform(-0.01, 0.01), at[1] + rng.uniform(-0.01, 0.01), 0.06)
  if rng.random() < 0.5:
    return pr.Grasp(point, rng.uniform(0, np.pi))
  return pr.Push(point, rng.uniform(-np.pi, np.pi), 0.03)


def _run(ex, action):
  return ex.grasp(action) if isinstance(action, pr.Grasp) else ex.push(action)


FIELDS = ("qpos", "qvel", "act", "ctrl", "qacc", "qacc_warmstart", "xpos", "xquat", "xmat",
          "geom_xpos", "geom_xmat", "site_xpos", "sensordata", "time")


@pytest.mark.parametrize("scene", ["paper", "pile"])
def test_a_restored_state_continues_as_the_original(scene, rng):
  if scene == "paper":
    model_scene, qpos = clutter.paper_scene(), None
  else:
    model_scene, qpos = clutter.random_pile(np.random.default_rng(int(rng.integers(1 << 30))), 3,
                                            center=(0.56, 0.0), spread=0.05)
  ex = pr.Executor(model_scene)
  ex.reset(qpos)
  for _ in range(int(rng.integers(1, 3))):
    _run(ex, _random_action(ex, rng))
  state = ex.state()
  restored = pr.Executor(model_scene)
  restored.reset(qpos)
  _run(restored, _random_action(restored, rng))  # some other history before the restore
  restored.set_state(state)
  for name in FIELDS:
    np.testing.assert_array_equal(getattr(restored.data, name), getattr(ex.data, name), err_msg=name)
  np.testing.assert_array_equal(restored.removed, ex.removed)
  np.testing.assert_array_equal(restored.state(), state)
  action = _random_action(ex, rng)
  assert _run(restored, action) == _run(ex, action)
  for name in FIELDS:
    np.testing.assert_array_equal(getattr(restored.data, name), getattr(ex.data, name), err_msg=name)


def test_a_state_of_another_scene_is_refused():
  ex = pr.Executor(clutter.paper_scene())
  ex.reset()
  pile = pr.Executor(clutter.random_pile(np.random.default_rng(0), 4, center=(0.56, 0.0),
                                         spread=0.05)[0])
  with pytest.raises(ValueError, match=r"state must have shape \[\d+\].*another scene's"):
    pile.set_state(ex.state())
  n = mujoco.mj_stateSize(ex.model, mujoco.mjtState.mjSTATE_INTEGRATION.value)
  assert ex.state().shape == (1 + n + len(ex.scene.objects),)
