"""The ray-cast camera against independent references.

* `mujoco.mj_multiRay` (MuJoCo's C ray caster, float64) on the same state: every pixel's geom id,
  depth and surface normal (through the shading formula), on random arm, finger and cube poses.
* Closed form: a camera looking straight down at a cube on the table sees the top face at
  (camera height - cube height) and the table at the camera height; the cube covers exactly the
  pixels whose centres project inside its top face.
* `mujoco.Renderer` (OpenGL rasteriser), when an EGL context can be made: its depth of the cube's
  top face.
"""

import os
import subprocess
import sys

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from mujoco import mjx

from mjx_envs import camera, panda

HALF = 0.025


@pytest.fixture(scope="module")
def scene():
  cube = panda.Cube("cube", half_size=HALF)
  zone = panda.Marker("zone", (0.5, 0.0), 0.12)
  model = panda.build_scene((cube,), (zone,))
  return model, mjx.put_model(model)


def _random_state(model, rng):
  d = mujoco.MjData(model)
  d.qpos[:7] = panda.HOME_QPOS + rng.uniform(-0.4, 0.4, 7)
  d.qpos[7:9] = rng.uniform(0, panda.FINGER_OPEN, 2)
  yaw, tilt = rng.uniform(-np.pi, np.pi), rng.uniform(-0.5, 0.5)
  quat = np.zeros(4)
  mujoco.mju_axisAngle2Quat(quat, np.array([np.cos(yaw), np.sin(yaw), 0.3]) / np.hypot(1, 0.3), tilt)
  d.qpos[9:16] = [*rng.uniform([0.4, -0.1, 0.03], [0.6, 0.1, 0.15]), *quat]
  mujoco.mj_forward(model, d)
  return d


def _reference(model, d, cam):
  """mj_multiRay from the camera through every pixel centre: (geom id, z-depth, unit normal)."""
  dirs = camera.ray_directions(cam).reshape(-1, 3)
  norms = np.linalg.norm(dirs, axis=1)
  n = len(dirs)
  gid, dist, normal = np.zeros(n, np.int32), np.zeros(n), np.zeros(3 * n)
  group = np.array(camera.VISIBLE_GROUPS, np.uint8)
  mujoco.mj_multiRay(model, d, np.array(cam.pos), (dirs / norms[:, None]).ravel(), group, True, -1,
                     gid, dist, normal, n, 1e9)
  depth = np.where(gid >= 0, dist / norms, np.inf)
  shape = (cam.height, cam.width)
  return gid.reshape(shape), depth.reshape(shape), normal.reshape(shape + (3,))


def _render(cam, model, d, **kwargs):
  """Renders the host state `d` (its geom poses after mj_kinematics), jitted."""
  mujoco.mj_kinematics(model, d)
  fn = jax.jit(lambda poses: camera.render(cam, model, poses, **kwargs))
  return jax.device_get(fn(camera.GeomPoses(jnp.asarray(d.geom_xpos, jnp.float32),
                                            jnp.asarray(d.geom_xmat, jnp.float32))))


def test_shapes_and_dtypes(scene):
  cam = camera.Camera.look_at((1.0, -0.4, 0.7), (0.45, 0.0, 0.1), width=48, height=32)
  out = _render(cam, scene[0], mujoco.MjData(scene[0]))
  assert out["depth"].shape == (32, 48) and out["depth"].dtype == jnp.float32
  assert out["segmentation"].shape == (32, 48) and out["segmentation"].dtype == jnp.int32
  assert out["rgb"].shape == (32, 48, 3) and out["rgb"].dtype == jnp.uint8


@pytest.mark.parametrize("seed", [0, 1])
def test_matches_mujoco_ray_casting(scene, seed):
  model, _ = scene
  rng = np.random.default_rng(seed)
  cam = camera.Camera.look_at(rng.uniform([0.9, -0.6, 0.5], [1.2, 0.6, 0.9]),
                              (0.45, 0.0, 0.1), fovy=rng.uniform(40, 70), width=40, height=30)
  d = _random_state(model, rng)
  out = _render(cam, model, d)
  gid, depth, normal = _reference(model, d, cam)
  # float32 against float64: only rays grazing a silhouette may pick a different geom.
  agree = out["segmentation"] == gid
  assert agree.mean() >= 0.995, np.argwhere(~agree)
  assert len(np.unique(gid)) >= 4  # table, zone, cube and robot parts in view
  both = agree & (gid >= 0)
  np.testing.assert_allclose(out["depth"][both], depth[both], rtol=0, atol=1e-4)
  assert np.all(np.isinf(out["depth"][gid < 0]) == np.isinf(depth[gid < 0]))
  # RGB: the geom's colour times the headlight term of MuJoCo's normal.
  dirs = camera.ray_directions(cam)
  cos = -np.sum(normal * dirs, -1) / np.linalg.norm(dirs, axis=-1)
  light = camera.AMBIENT + (1 - camera.AMBIENT) * np.clip(cos, 0, 1)
  expected = np.clip(model.geom_rgba[np.maximum(gid, 0), :3] * light[..., None], 0, 1) * 255
  expected = np.where((gid >= 0)[..., None], expected, 0)
  err = np.abs(out["rgb"].astype(float) - expected)[both]
  assert np.quantile(err, 0.99) <= 1.0 and err.max() <= 40  # edges of a box: face choice


def test_known_box_face_depth_and_mask(scene):
  """Straight down from 0.6 m above the cube at (0.5, 0.02), yaw 0: exact depths and mask."""
  model, _ = scene
  height, centre = 0.6, np.array([0.5, 0.02])
  cam = camera.Camera.look_at((*centre, height), (*centre, 0.0), up=(1, 0, 0), fovy=30,
                              width=64, height=64)
  d = mujoco.MjData(model)
  d.qpos[:7] = panda.HOME_QPOS
  d.qpos[:1] = 2.5  # swing the arm out of view
  d.qpos[9:16] = [*centre, HALF, 1, 0, 0, 0]
  out = _render(cam, model, d)
  cube_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "cube_geom")
  table_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "table")
  # Pixel centres that project inside the top face (|x|, |y| < HALF at depth height - 2 HALF).
  pts = camera.camera_points(cam, jnp.full((64, 64), height - 2 * HALF))
  inside = np.all(np.abs(np.asarray(pts)[..., :2]) < HALF, axis=-1)
  assert 64 <= inside.sum() < 4096 - 64
  seg = out["segmentation"]
  np.testing.assert_array_equal(seg == cube_id, inside)
  assert np.all((seg == table_id) | (seg == cube_id) | (seg == 1))  # 1: the zone disc under it
  np.testing.assert_allclose(out["depth"][inside], height - 2 * HALF, atol=1e-5)
  np.testing.assert_allclose(out["depth"][seg == table_id], height, atol=1e-5)
  # Seen head-on, the top face is fully lit: the cube's colour exactly.
  expected = np.round(np.asarray(model.geom_rgba[cube_id, :3]) * 255)
  assert np.all(np.abs(out["rgb"][inside].astype(int) - expected) <= 1)


_GL_REFERENCE = """
import sys, numpy as np, mujoco
from mjx_envs import panda
model = panda.build_scene((panda.Cube("cube", half_size=%r),), (panda.Marker("zone", (0.5, 0.0), 0.12),))
d = mujoco.MjData(model)
d.qpos[:] = np.load(sys.argv[1])["qpos"]
mujoco.mj_forward(model, d)
r = mujoco.Renderer(model, 48, 64)
r.enable_depth_rendering()
r.update_scene(d, camera="top")
np.save(sys.argv[2], r.render())
"""


def test_depth_matches_mujoco_renderer(scene, tmp_path):
  """OpenGL's depth (mujoco.Renderer on EGL, in a subprocess: the GL platform is chosen when
  mujoco is first imported) of the cube's top face and the table, from the model's `top` camera."""
  model, _ = scene
  d = mujoco.MjData(model)
  d.qpos[:7] = panda.HOME_QPOS
  d.qpos[9:16] = [0.52, -0.03, HALF, 1, 0, 0, 0]
  np.savez(tmp_path / "state.npz", qpos=d.qpos)
  env = dict(os.environ, MUJOCO_GL="egl", PYOPENGL_PLATFORM="egl")
  run = subprocess.run([sys.executable, "-c", _GL_REFERENCE % HALF, str(tmp_path / "state.npz"),
                        str(tmp_path / "depth.npy")], env=env, capture_output=True, text=True,
                       timeout=120)
  if run.returncode:
    pytest.skip(f"mujoco.Renderer unavailable here: {run.stderr.strip().splitlines()[-1:]}")
  reference = np.load(tmp_path / "depth.npy")
  out = _render(camera.Camera.from_model(model, "top", width=64, height=48), model, d)
  cube_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "cube_geom")
  top = out["segmentation"] == cube_id
  assert top.sum() >= 4
  np.testing.assert_allclose(out["depth"][top], reference[top], atol=2e-3)
  table = out["segmentation"] == 0
  assert table.sum() > 1000
  np.testing.assert_allclose(out["depth"][table], reference[table], rtol=3e-3)


def test_unprojection_recovers_the_hit_points(scene):
  model, _ = scene
  rng = np.random.default_rng(3)
  cam = camera.Camera.look_at((1.0, 0.3, 0.8), (0.5, 0.0, 0.0), fovy=50, width=32, height=24)
  d = _random_state(model, rng)
  out = _render(cam, model, d)
  gid, depth, _ = _reference(model, d, cam)
  hit = gid >= 0
  dirs = camera.ray_directions(cam)
  expected = np.asarray(cam.pos) + depth[..., None] * dirs  # MuJoCo's hit points
  world = np.asarray(camera.unproject(cam, jnp.asarray(out["depth"])))
  agree = hit & (out["segmentation"] == gid)
  np.testing.assert_allclose(world[agree], expected[agree], atol=2e-4)
  table = agree & (gid == 0)
  np.testing.assert_allclose(world[table][:, 2], 0.0, atol=1e-4)
  # Optical-frame points re-project through K to their pixel centres.
  pts = np.asarray(camera.camera_points(cam, jnp.asarray(out["depth"])))[agree]
  uvw = pts @ camera.intrinsics(cam).T
  rows, cols = np.nonzero(agree)
  np.testing.assert_allclose(uvw[:, 0] / uvw[:, 2], cols + 0.5, atol=1e-3)
  np.testing.assert_allclose(uvw[:, 1] / uvw[:, 2], rows + 0.5, atol=1e-3)


def test_vmap_of_kinematics_and_render_matches_mujoco(scene):
  """The in-program path (MJX kinematics from qpos, then render, vmapped over envs) against
  rendering each env's host-side mj_kinematics poses."""
  model, mjx_model = scene
  rng = np.random.default_rng(4)
  cam = camera.Camera.look_at((1.0, -0.4, 0.7), (0.45, 0.0, 0.1), width=16, height=16)
  states = [_random_state(model, rng) for _ in range(3)]
  qpos = jnp.asarray(np.stack([d.qpos for d in states]), jnp.float32)
  render = lambda q: camera.render(cam, model, camera.geom_poses(mjx_model, q))
  batched = jax.device_get(jax.jit(jax.vmap(render))(qpos))
  assert batched["rgb"].shape == (3, 16, 16, 3)
  for i, d in enumerate(states):
    one = _render(cam, model, d)
    assert (batched["segmentation"][i] == one["segmentation"]).mean() >= 0.99
    same = batched["segmentation"][i] == one["segmentation"]
    np.testing.assert_allclose(batched["depth"][i][same], one["depth"][same], atol=1e-4)


def test_geomgroup_and_bodyexclude_hide_geoms(scene):
  model, _ = scene
  cam = camera.Camera.look_at((1.0, 0.0, 0.8), (0.45, 0.0, 0.1), width=24, height=24)
  d = mujoco.MjData(model)
  seen = _render(cam, model, d)["segmentation"]
  hidden = _render(cam, model, d, bodyexclude=(0,))["segmentation"]
  assert np.any(seen == 0) and np.any(seen == 1)
  assert not np.any(hidden == 0) and not np.any(hidden == 1)  # table and zone: world body
  nothing = _render(cam, model, d, geomgroup=(0, 1, 1, 0, 0, 0))  # every geom is in group 0
  assert np.all(nothing["segmentation"] == -1) and np.all(np.isinf(nothing["depth"]))


def test_bad_input_is_a_clear_error(scene):
  model, _ = scene
  with pytest.raises(ValueError, match="no camera"):
    camera.Camera.from_model(model, "nope")
  with pytest.raises(ValueError, match="image size"):
    camera.Camera.look_at((1, 0, 1), (0, 0, 0), width=0)
  with pytest.raises(ValueError, match="parallel"):
    camera.Camera.look_at((0, 0, 1), (0, 0, 0))
  mesh = mujoco.MjModel.from_xml_string(
      "<mujoco><asset><mesh name='m' vertex='0 0 0 1 0 0 0 1 0 0 0 1'/></asset>"
      "<worldbody><geom type='mesh' mesh='m'/></worldbody></mujoco>")
  cam = camera.Camera.look_at((1, 0, 1), (0, 0, 0), width=4, height=4)
  data = mujoco.MjData(mesh)
  mujoco.mj_forward(mesh, data)
  with pytest.raises(ValueError, match="primitive geoms only"):
    camera.render(cam, mesh, data)
