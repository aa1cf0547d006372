"""obs_mode='vision' and the two vision extraction tasks, on the native backend (compiles in
seconds); the image block of the observation is compared with `mujoco.mj_multiRay` of the same
state, so the whole path (native state -> MJX kinematics -> ray casting -> channel encoding) is
checked against MuJoCo."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

import mjx_envs
from mjx_envs import camera
from mjx_envs.tasks import common

H, W = 24, 32


@pytest.fixture(scope="module")
def env():
  return mjx_envs.make("vision_extraction_any", backend="native", image_size=(H, W))


@pytest.fixture(scope="module")
def rollout(env):
  """Two envs, reset then 6 random steps under BatchedEnv (auto-reset included)."""
  batched = mjx_envs.BatchedEnv(env, 2)
  step = jax.jit(batched.step)
  state = jax.jit(batched.reset)(jax.random.key(int(np.random.default_rng().integers(1 << 30))))
  states = [state]
  for i in range(6):
    action = jax.random.uniform(jax.random.key(i), (2, env.action_size), minval=-1.0, maxval=1.0)
    states.append(step(states[-1], action))
  return states


def _mujoco_image(env, qpos):
  """(geom id, z-depth) of every pixel by mj_multiRay at `qpos`."""
  model = env.model
  d = mujoco.MjData(model)
  d.qpos[:] = qpos
  mujoco.mj_kinematics(model, d)
  cam = env.camera
  dirs = camera.ray_directions(cam).reshape(-1, 3)
  norms = np.linalg.norm(dirs, axis=1)
  n = len(dirs)
  gid, dist = np.zeros(n, np.int32), np.zeros(n)
  mujoco.mj_multiRay(model, d, np.array(cam.pos), (dirs / norms[:, None]).ravel(),
                     np.array(camera.VISIBLE_GROUPS, np.uint8), True, -1, gid, dist, None, n, 1e9)
  depth = np.where(gid >= 0, dist / norms, np.inf)
  return gid.reshape(H, W), depth.reshape(H, W)


def test_observation_layout_shapes_and_ranges(env, rollout):
  assert env.image_shape == (H, W, 3 + 1 + 1)
  assert env.observation_size == 32 + H * W * 5
  for state in rollout:
    obs = np.asarray(state.obs)
    assert obs.shape == (2, env.observation_size) and obs.dtype == np.float32
    image = obs[:, 32:].reshape(2, H, W, 5)
    assert np.all((image[..., :3] >= 0) & (image[..., :3] <= 1))
    assert np.all((image[..., 3] > 0) & (image[..., 3] <= env.config.depth_far))
    assert set(np.unique(image[..., 4])) <= {0.0, 1.0}
  # The vector part is Table 3.1's robot part, as in the state mode.
  state_env = mjx_envs.make("grasp_extraction", backend="native")
  data = jax.tree.map(lambda x: x[0], rollout[-1].data)
  np.testing.assert_allclose(np.asarray(rollout[-1].obs[0, :32]),
                             np.asarray(state_env.robot_observation(data)), rtol=1e-6)


def test_image_matches_mujoco_ray_casting(env, rollout):
  for state in (rollout[0], rollout[-1]):
    for e in range(2):
      image = np.asarray(state.obs[e, 32:]).reshape(H, W, 5)
      gid, depth = _mujoco_image(env, np.asarray(state.data.qpos[e], np.float64))
      cube = mujoco.mj_name2id(env.model, mujoco.mjtObj.mjOBJ_GEOM, "cube_geom")
      mask = image[..., 4] > 0.5
      # float32 kinematics and rays against float64: a grazing ray may switch geoms.
      assert (mask == (gid == cube)).mean() >= 0.995
      assert mask.sum() >= 4, "the cube must be in view"
      same = (mask == (gid == cube)) & (gid >= 0)
      expected = np.minimum(depth, env.config.depth_far)
      np.testing.assert_allclose(image[..., 3][same], expected[same], atol=2e-4)
      colour = env.model.geom_rgba[np.maximum(gid, 0), :3]
      # RGB: the hit geom's colour, shaded (a factor in [AMBIENT, 1], the same for r, g, b).
      shade = image[..., :3] / np.maximum(colour, 1e-6)
      hit = same & np.all(colour > 0.05, axis=-1)
      assert np.all(shade[hit] >= camera.AMBIENT - 0.01) and np.all(shade[hit] <= 1.01)
      assert np.quantile(np.ptp(shade[hit], axis=-1), 0.99) < 0.03


def test_segmentation_mask_separates_the_cube_from_the_table(env, rollout):
  """The mask's pixels unproject onto the cube (inside its bounding sphere), the others onto the
  table plane, the zone disc or the robot, never onto the cube."""
  state = rollout[0]
  image = np.asarray(state.obs[0, 32:]).reshape(H, W, 5)
  mask = image[..., 4] > 0.5
  points = np.asarray(camera.unproject(env.camera, jnp.asarray(image[..., 3])))
  cube = np.asarray(env.cube_pos(jax.tree.map(lambda x: x[0], state.data), 0))
  radius = np.sqrt(3) * env.cubes[0].half_size
  dist = np.linalg.norm(points - cube, axis=-1)
  assert np.all(dist[mask] <= radius + 1e-3)
  on_table = np.abs(points[..., 2]) <= 1.1e-3  # the table at 0, the zone disc's top at 1 mm
  assert on_table[~mask].mean() > 0.5
  assert not np.any(on_table & mask)


def test_channels_and_options(env):
  depth_only = mjx_envs.make("vision_extraction_grasp", backend="native", image_size=(8, 12),
                             image_channels=("depth",))
  assert depth_only.image_shape == (8, 12, 1) and depth_only.observation_size == 32 + 96
  state = depth_only.reset(jax.random.key(0))
  assert state.obs.shape == (32 + 96,)
  low_dim = mjx_envs.make("vision_extraction_any", backend="native", obs_mode="state")
  assert low_dim.image_shape is None and low_dim.observation_size == 38  # grasp extraction's
  assert mjx_envs.make("grasp_extraction", backend="native").image_shape is None
  with pytest.raises(ValueError, match="obs_mode"):
    mjx_envs.make("grasp_extraction", backend="native", obs_mode="pixels")
  with pytest.raises(ValueError, match="image_channels"):
    mjx_envs.make("grasp_extraction", backend="native", obs_mode="vision", image_channels=("rgbd",))


@pytest.mark.parametrize("name,any_means", [("vision_extraction_any", True),
                                            ("vision_extraction_grasp", False)])
def test_success_by_any_means_or_by_grasping(name, any_means):
  """A cube pushed 0.2 m out of the zone, not grasped: success for 'any', not for 'grasp';
  the distance term pays only for 'any'. Grasped and out: success for both."""
  env = mjx_envs.make(name, backend="native", image_size=(8, 8))
  state = env.reset(jax.random.key(0))
  qpos = state.data.qpos.at[9:11].set(jnp.array([0.5, 0.2]))
  data = env.physics.init(qpos, state.data.qvel, state.data.act, state.data.ctrl)
  terms, flags, _ = env.evaluate(state.data, data, state.info)
  center = np.asarray(state.info["zone_center"])
  assert not bool(common.in_zone(jnp.array([0.5, 0.2]), center[:2], env.config.zone_radius))
  assert bool(flags["success"]) == any_means
  assert float(terms["task_complete"]) == float(any_means)
  np.testing.assert_allclose(float(terms["cube_from_center"]), 0.2 if any_means else 0.0, atol=1e-5)
  grasped = dict(state.info, grasped=jnp.array([True]))
  _, flags, _ = env.evaluate(state.data, data, grasped)
  assert bool(flags["success"])
