"""vision_object_isolation: object_isolation observed through the camera (rgb + depth). On the native backend,
from the same key and actions it steps through object_isolation's states with its rewards, success and
failure; both are checked against a NumPy reference of the isolation terms (mjx_envs/tasks/isolation.py's
docstring), and the image against MuJoCo's ray caster."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

import mjx_envs
from mjx_envs import camera

H, W = 12, 16


@pytest.fixture(scope="module")
def envs():
  return (mjx_envs.make("vision_object_isolation", backend="native", image_size=(H, W)),
          mjx_envs.make("object_isolation", backend="native"))


def _reference_terms(tcp, target, distractors, cleared_before, bonus_before, c):
  """The isolation terms in NumPy, from the docstring of mjx_envs/tasks/isolation.py."""
  offending = np.linalg.norm(distractors[:, :2] - target[:2], axis=-1) <= c.isolation_radius
  d = np.linalg.norm(distractors - tcp, axis=-1)
  nearest = d[offending].min() if offending.any() else np.inf
  first = ~offending & ~cleared_before
  in_area = bool(np.all(target[:2] >= c.work_area_low) and np.all(target[:2] <= c.work_area_high))
  bonus = bonus_before + first.sum()
  success = not offending.any() and in_area
  terms = {"gripper_to_offender": 0.0 if np.isinf(nearest) else 1.0 / (100.0 * nearest + 1.0),
           "distractor_cleared": float(first.sum()), "target_left_area": float(not in_area),
           "cleared_refund": 0.0 if in_area else float(bonus), "task_complete": float(success)}
  return terms, success, not in_area, cleared_before | first, bonus


def _positions(model, qpos):
  """(tcp, target, distractors [5, 3]) by MuJoCo's own kinematics at qpos."""
  d = mujoco.MjData(model)
  d.qpos[:] = qpos
  mujoco.mj_kinematics(model, d)
  tcp = d.site_xpos[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "tcp")].copy()
  body = lambda n: d.xpos[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, n)].copy()
  return tcp, body("target"), np.stack([body(f"distractor{i}") for i in range(5)])


def test_steps_as_object_isolation_with_the_reference_rewards(envs):
  vision, state_env = envs
  rng = np.random.default_rng()
  key = jax.random.key(int(rng.integers(1 << 30)))
  steps = [jax.jit(e.step) for e in envs]
  states = [jax.jit(e.reset)(key) for e in envs]
  c = vision.config
  qpos0 = np.asarray(states[1].data.qpos, np.float64)
  _, target0, distractors0 = _positions(state_env.model, qpos0)
  cleared = np.linalg.norm(distractors0[:, :2] - target0[:2], axis=-1) > c.isolation_radius
  bonus = 0.0
  assert vision.observation_size == 32 + H * W * 4 and vision.image_shape == (H, W, 4)
  for t in range(12):
    # sweep the arm down into the cubes (random joint velocities, gripper closed): distractors move
    action = jnp.asarray(np.r_[rng.uniform(-1, 1, 7), -1.0], jnp.float32)
    states = [step(s, action) for step, s in zip(steps, states)]
    v, s = states
    np.testing.assert_array_equal(np.asarray(v.data.qpos), np.asarray(s.data.qpos))
    for k in ("reward", "done", "truncated"):
      assert float(getattr(v, k)) == float(getattr(s, k)), (t, k)
    for k in s.metrics:
      np.testing.assert_array_equal(np.asarray(v.metrics[k]), np.asarray(s.metrics[k]), err_msg=k)
    tcp, target, distractors = _positions(vision.model, np.asarray(v.data.qpos, np.float64))
    terms, success, failure, cleared, bonus = _reference_terms(tcp, target, distractors, cleared, bonus, c)
    for k, value in terms.items():
      np.testing.assert_allclose(float(v.metrics[k]), value, rtol=1e-4, atol=1e-5, err_msg=f"step {t}: {k}")
    assert bool(v.metrics["success"]) == success and bool(v.metrics["failure"]) == failure
    expected = sum(c.reward_scales[k] * terms[k] for k in terms)
    np.testing.assert_allclose(float(v.reward), expected, rtol=1e-4, atol=1e-3)
    if float(v.done):
      break
  # The observation: robot part as object_isolation's, then the image (rgb in [0, 1], depth in (0, far]).
  np.testing.assert_allclose(np.asarray(v.obs[:32]), np.asarray(s.obs[:32]), rtol=1e-6)
  image = np.asarray(v.obs[32:]).reshape(H, W, 4)
  assert np.all((image[..., :3] >= 0) & (image[..., :3] <= 1))
  assert np.all((image[..., 3] > 0) & (image[..., 3] <= c.depth_far))


@pytest.mark.slow
def test_every_cube_is_in_view_and_the_depth_is_mujocos(envs):
  vision = envs[0]
  wide = mjx_envs.make("vision_object_isolation", backend="native", image_size=(48, 48))
  key = jax.random.key(int(np.random.default_rng().integers(1 << 30)))
  qpos = np.asarray(jax.jit(wide.reset)(key).data.qpos, np.float64)
  images = camera.render(wide.camera, wide.model, camera.geom_poses(wide._camera_model, jnp.asarray(qpos)))
  seg = np.asarray(images["segmentation"])
  for cube in wide.cubes:
    gid = mujoco.mj_name2id(wide.model, mujoco.mjtObj.mjOBJ_GEOM, f"{cube.name}_geom")
    assert (seg == gid).sum() >= 5, f"{cube.name} out of view"
  # the observation's depth channel against mj_multiRay at the same state
  state = jax.jit(vision.reset)(key)
  depth = np.asarray(state.obs[32:]).reshape(H, W, 4)[..., 3]
  d = mujoco.MjData(vision.model)
  d.qpos[:] = np.asarray(state.data.qpos, np.float64)
  mujoco.mj_kinematics(vision.model, d)
  dirs = camera.ray_directions(vision.camera).reshape(-1, 3)
  norms = np.linalg.norm(dirs, axis=1)
  gid, dist = np.zeros(len(dirs), np.int32), np.zeros(len(dirs))
  mujoco.mj_multiRay(vision.model, d, np.array(vision.camera.pos), (dirs / norms[:, None]).ravel(),
                     np.array(camera.VISIBLE_GROUPS, np.uint8), True, -1, gid, dist, None, len(dirs), 1e9)
  expected = np.minimum(np.where(gid >= 0, dist / norms, np.inf), vision.config.depth_far).reshape(H, W)
  close = np.abs(depth - expected) <= 2e-4
  assert close.mean() >= 0.99  # float32 against float64: a grazing ray may switch geoms


def test_options_and_bad_channels():
  depth_only = mjx_envs.make("vision_object_isolation", backend="native", image_size=(8, 8),
                             image_channels=("depth",))
  assert depth_only.image_shape == (8, 8, 1)
  assert mjx_envs.make("vision_object_isolation", backend="native", obs_mode="state").observation_size == 50
  with pytest.raises(ValueError, match="image_channels"):
    mjx_envs.make("vision_object_isolation", backend="native", image_channels=("infrared",))
