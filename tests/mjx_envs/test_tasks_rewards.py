"""Every task's reward terms, flags, grasp stage and random layouts on constructed states (no physics
step), against values computed by hand in the tests."""

import dataclasses

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from flax import struct

import mjx_envs
from mjx_envs import panda
from mjx_envs.tasks import common, distractors, extraction, isolation, remove_from_zone, slide

H = 0.025  # cube half-size
HOME_TCP = (0.307, 0.0, 0.489)


@struct.dataclass
class FakeData:
  """The fields task code may read of a physics state."""

  qpos: jax.Array
  qvel: jax.Array
  ctrl: jax.Array
  sensordata: jax.Array


_ENVS = {}


def env_of(name, **overrides):
  key = (name, tuple(sorted(overrides.items())))
  if key not in _ENVS:
    _ENVS[key] = mjx_envs.make(name, **overrides)
  return _ENVS[key]


def fake_data(env, cubes, tcp=HOME_TCP, quats=None, velocities=None, contacts=None, closed=False,
              pads=None, arm=panda.HOME_QPOS):
  """A state with cube i at cubes[i] (quat quats[i], linear velocity velocities[i]), the TCP sensor
  at `tcp`, pad-contact sensors `contacts[i] = (left, right)`, pad sensors `pads = (left, right)`."""
  n = len(env.cubes)
  qpos = np.zeros(env.model.nq, np.float32)
  qvel = np.zeros(env.model.nv, np.float32)
  sd = np.zeros(env.model.nsensordata, np.float32)
  qpos[:7] = arm
  qpos[7:9] = 0.0 if closed else panda.FINGER_OPEN
  put = lambda name, value: sd.__setitem__(env.sensor.slice(name), value)
  put("tcp_pos", tcp)
  put("tcp_quat", (0.0, 1.0, 0.0, 0.0))
  if pads is not None:
    put("left_pad_pos", pads[0])
    put("right_pad_pos", pads[1])
  for i, cube in enumerate(env.cubes):
    quat = (1.0, 0.0, 0.0, 0.0) if quats is None else quats[i]
    qpos[9 + 7 * i:16 + 7 * i] = [*cubes[i], *quat]
    if velocities is not None:
      qvel[9 + 6 * i:12 + 6 * i] = velocities[i]
    put(f"{cube.name}_pos", cubes[i])
    put(f"{cube.name}_quat", quat)
    left, right = (0, 0) if contacts is None else contacts[i]
    put(f"{cube.name}_left_contact", left)
    put(f"{cube.name}_right_contact", right)
  finger = 0.0 if closed else panda.FINGER_OPEN
  ctrl = np.array([0.0] * 7 + [finger, finger], np.float32)
  assert n == len(cubes)
  return FakeData(*(jnp.asarray(a) for a in (qpos, qvel, ctrl, sd)))


def info_of(env, grasped=None, key=0, **extra):
  """The task's initial info (as reset builds it), with `grasped` [n_cubes] and overrides."""
  n = len(env.cubes)
  _, info = env.initial_objects(jax.random.key(key))
  grasped = np.zeros(n, bool) if grasped is None else np.asarray(grasped, bool)
  return dict(info, step=jnp.ones((), jnp.int32), rng=jax.random.key(0), grasped=jnp.asarray(grasped),
              attach_offset=jnp.zeros((n, 7)), **extra)


def scaled_reward(env, terms):
  return sum(env.config.reward_scales[k] * float(v) for k, v in terms.items())


def floats(d):
  return {k: float(v) for k, v in d.items()}


# ---- slide cube to target (eqs 3.1-3.5) ---------------------------------------------------------
def test_slide_terms_by_hand():
  rng = np.random.default_rng()
  tcp, cube, target = rng.uniform(-0.5, 0.5, (3, 3))
  for speed, moving in ((0.02, 1.0), (0.005, 0.0)):
    velocity = speed * np.array([0.6, 0.8, 0.0])
    for success in (True, False):
      terms = floats(slide.slide_terms(tcp, cube, velocity, target, jnp.asarray(success), 0.01))
      np.testing.assert_allclose(terms["gripper_to_cube"], -np.sqrt(np.sum((tcp - cube) ** 2)),
                                 rtol=1e-5)
      np.testing.assert_allclose(terms["cube_to_target"], -np.sqrt(np.sum((cube - target) ** 2)),
                                 rtol=1e-5)
      assert terms["cube_velocity"] == moving
      assert terms["task_complete"] == float(success)


def test_slide_success_is_the_cube_centre_in_the_target_square():
  env = env_of("slide_cube_to_target")
  assert env.config.target_center == (0.62, 0.0) and env.config.target_half_side == 0.05
  tcp = (0.4, 0.0, 0.1)
  for cube_xy, inside in (((0.669, 0.049), True), ((0.571, -0.049), True), ((0.672, 0.0), False),
                          ((0.62, -0.052), False), ((0.45, 0.0), False)):
    data = fake_data(env, [(*cube_xy, H)], tcp=tcp, velocities=[(0.0, 0.03, 0.0)])
    terms, flags, _ = env.evaluate(data, data, info_of(env))
    assert bool(flags["success"]) == inside, cube_xy
    # Eq. 3.5 with alpha = 1, beta = 10, and the hand-computed distances.
    d_gripper = np.linalg.norm(np.subtract((*cube_xy, H), tcp))
    d_target = np.linalg.norm(np.subtract(cube_xy, (0.62, 0.0)))
    expected = -1.0 * d_gripper - 10.0 * d_target + 1.0 + 1000.0 * inside
    np.testing.assert_allclose(scaled_reward(env, terms), expected, rtol=1e-5)


# ---- remove from zone (eqs 3.6-3.13) -------------------------------------------------------------
def test_remove_from_zone_terms_by_hand():
  center, r, height = jnp.array([0.5, 0.0, H]), 0.12, 0.1
  cubes = jnp.array([[0.5, 0.05, H], [0.45, -0.02, H], [0.7, 0.0, H]])  # in, in, out
  velocities = jnp.array([[0.1, 0.0, 0.0], [0.0, 0.0, 0.001], [0.2, 0.0, 0.0]])  # moving, still, moving
  before = jnp.zeros(3, bool)
  call = lambda tcp, speed, exited=before: remove_from_zone.remove_from_zone_terms(
      jnp.asarray(tcp), jnp.asarray(speed), cubes, velocities, exited, center, r, height, 0.01)

  terms, success, exited = call((0.3, 0.0, 0.3), 0.5)  # TCP outside the zone
  t = floats(terms)
  np.testing.assert_allclose(t["gripper_to_zone"], -np.sqrt(0.2**2 + (0.3 - H) ** 2), rtol=1e-5)
  assert t["gripper_movement_in_zone"] == 0.0
  assert t["cube_velocity"] == 1.0          # only the moving cube inside the zone counts (eq. 3.8)
  assert t["cube_exit"] == 1.0              # cube 2 leaves for the first time
  assert t["task_complete"] == 0.0 and not success
  np.testing.assert_array_equal(exited, [False, False, True])

  t = floats(call((0.52, 0.03, 0.05), 0.5)[0])  # TCP in the zone and moving
  assert t["gripper_to_zone"] == 0.0 and t["gripper_movement_in_zone"] == 1.0
  t = floats(call((0.52, 0.03, 0.05), 0.005)[0])  # in the zone, still
  assert t["gripper_movement_in_zone"] == 0.0
  t = floats(call((0.5, 0.0, 0.2), 0.5)[0])  # above the zone's height: not in it
  np.testing.assert_allclose(t["gripper_to_zone"], -(0.2 - H), rtol=1e-5)
  # Cube 2 already out: no second bonus.
  assert float(call((0.3, 0.0, 0.3), 0.5, jnp.array([False, False, True]))[0]["cube_exit"]) == 0.0


def test_remove_from_zone_exit_bonus_is_paid_once_per_cube():
  env = env_of("remove_from_zone")
  inside = [(0.5, 0.05, H), (0.45, -0.03, H), (0.55, -0.04, H)]
  out = {0: (0.5, 0.2, H), 1: (0.3, -0.05, H), 2: (0.7, 0.0, H)}
  sequence = [  # cube positions per step -> expected cube_exit, success
      ([out[0], inside[1], inside[2]], 1, False),
      ([out[0], inside[1], inside[2]], 0, False),   # still out
      ([inside[0], inside[1], inside[2]], 0, False),  # back in
      ([out[0], inside[1], inside[2]], 0, False),   # out again: no second bonus
      ([out[0], out[1], out[2]], 2, True),
  ]
  info = info_of(env)
  prev = fake_data(env, inside)
  for cubes, exits, success in sequence:
    data = fake_data(env, cubes)
    terms, flags, info = env.evaluate(prev, data, info)
    assert float(terms["cube_exit"]) == exits
    assert bool(flags["success"]) == success
    prev = data
  # The last step's reward, TCP at home (outside the zone), nothing moving: eq. 3.13 by hand.
  d = np.linalg.norm(np.subtract(HOME_TCP, (0.5, 0.0, H)))
  np.testing.assert_allclose(scaled_reward(env, terms), -d + 2 * 500 + 1000, rtol=1e-5)


def test_remove_from_zone_tcp_speed_is_the_displacement_per_control_step():
  env = env_of("remove_from_zone")
  cubes = [(0.5, 0.05, H), (0.45, -0.03, H), (0.55, -0.04, H)]
  prev = fake_data(env, cubes, tcp=(0.5, 0.0, 0.05))
  for dx, moving in ((0.001, 1.0), (0.0004, 0.0)):  # 0.02 m/s and 0.008 m/s over 0.05 s
    data = fake_data(env, cubes, tcp=(0.5 + dx, 0.0, 0.05))
    terms, _, _ = env.evaluate(prev, data, info_of(env))
    assert float(terms["gripper_movement_in_zone"]) == moving


# ---- grasp extraction (eqs 3.14-3.17) -------------------------------------------------------------
def test_extraction_terms_by_hand():
  rng = np.random.default_rng()
  tcp, cube, center = rng.uniform(-0.3, 0.3, (3, 3))
  for grasped in (True, False):
    t = floats(extraction.extraction_terms(tcp, cube, center, jnp.asarray(grasped)))
    np.testing.assert_allclose(t["gripper_to_cube"], 1 / (100 * np.linalg.norm(tcp - cube) + 1),
                               rtol=1e-5)
    expected = np.linalg.norm(cube - center) if grasped else 0.0
    np.testing.assert_allclose(t["cube_from_center"], expected, rtol=1e-5)


def test_grasp_extraction_success_needs_the_grasp_outside_the_zone():
  env = env_of("grasp_extraction")
  out, inside = (0.5, 0.13, 0.1), (0.5, 0.11, 0.1)  # the zone: radius 0.12 around (0.5, 0)
  for cube, grasped, success in ((out, True, True), (out, False, False), (inside, True, False)):
    tcp = np.add(cube, (0.0, 0.0, 0.005))
    data = fake_data(env, [cube], tcp=tuple(tcp))
    terms, flags, _ = env.evaluate(data, data, info_of(env, grasped=[grasped]))
    assert bool(flags["success"]) == success
    d_center = np.linalg.norm(np.subtract(cube, (0.5, 0.0, H)))
    expected = 10 / (100 * 0.005 + 1) + 10 * d_center * grasped + 1000 * success
    np.testing.assert_allclose(scaled_reward(env, terms), expected, rtol=1e-5)


@pytest.mark.parametrize("name", ["reach_random_cube", "grasp_random_cube"])
def test_random_cube_reward_is_eqs_3_14_to_3_17_with_alpha_10(name):
  """Both random-cube tasks score eq. 3.17 with grasp extraction's alpha = 10 and beta = 10
  (docs/tasks.md: with alpha = 1 one reach seed of three never succeeded), the zone centred on the
  cube's initial position; reach succeeds within 5 cm of the cube's centre, grasp on the grasp."""
  env = env_of(name)
  rng = np.random.default_rng()
  info = info_of(env, key=int(rng.integers(1 << 30)))
  start = np.asarray(info["zone_center"])
  for grasped in (True, False):
    cube = start + np.append(rng.uniform(-0.1, 0.1, 2), rng.uniform(0.0, 0.1))
    tcp = cube + rng.uniform(-0.06, 0.06, 3)
    data = fake_data(env, [tuple(cube)], tcp=tuple(tcp))
    terms, flags, _ = env.evaluate(data, data, dict(info, grasped=jnp.asarray([grasped])))
    d = np.linalg.norm(tcp - cube)
    success = d < 0.05 if name == "reach_random_cube" else grasped
    assert bool(flags["success"]) == success
    expected = 10 / (100 * d + 1) + 10 * np.linalg.norm(cube - start) * grasped + 1000 * success
    np.testing.assert_allclose(scaled_reward(env, terms), expected, rtol=1e-5)


# ---- extraction with improved grasping (eqs 3.18-3.20) ---------------------------------------------
def _yaw_quat(yaw):
  return (np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2))


def test_grasp_area_points_follow_the_cube_orientation():
  env = env_of("extraction_grasp_areas_2pairs")
  yaw, cube = 0.5, (0.52, -0.03, H)
  data = fake_data(env, [cube], quats=[_yaw_quat(yaw)])
  points = np.asarray(env.area_points(data))
  ex, ey = np.array([np.cos(yaw), np.sin(yaw), 0]), np.array([-np.sin(yaw), np.cos(yaw), 0])
  expected = np.array([[cube + H * ex, cube - H * ex], [cube + H * ey, cube - H * ey]])
  np.testing.assert_allclose(points, expected, atol=1e-6)
  obs = np.asarray(env.task_observation(data, info_of(env)))
  assert obs.shape == (3 + 3 + 12,)
  np.testing.assert_allclose(obs[6:], expected.ravel(), atol=1e-6)
  assert env_of("extraction_grasp_areas_1pair").observation_size == 32 + 6 + 6
  assert env.observation_size == 32 + 6 + 12


@pytest.mark.parametrize("name", ["extraction_grasp_areas_1pair", "extraction_grasp_areas_2pairs"])
def test_good_grasp_and_the_2000_bonus(name):
  env = env_of(name)
  yaw, cube = 0.3, np.array([0.5, 0.14, 0.08])  # out of the zone
  ex, ey = np.array([np.cos(yaw), np.sin(yaw), 0]), np.array([-np.sin(yaw), np.cos(yaw), 0])
  behind = 0.006  # a pad's centre sits 6 mm behind the face it touches
  on_x = (cube + (H + behind) * ex, cube - (H + behind) * ex)
  on_y = (cube + (H + behind) * ey, cube - (H + behind) * ey)
  off = (on_x[0] + 0.025 * np.array([0, 0, 1.0]), on_x[1])  # one pad 2.5 cm up: off the area
  two_pairs = name.endswith("2pairs")
  cases = [(on_x, True, True), (on_x[::-1], True, True), (on_y, True, two_pairs),
           (off, True, False), (on_x, False, False)]
  tcp = tuple(cube)
  for pads, grasped, good in cases:
    data = fake_data(env, [tuple(cube)], tcp=tcp, quats=[_yaw_quat(yaw)], pads=pads)
    terms, flags, _ = env.evaluate(data, data, info_of(env, grasped=[grasped]))
    assert bool(flags["good_grasp"]) == good
    assert bool(flags["success"]) == grasped
    assert bool(flags["success_good_grasp"]) == (grasped and good)
    d_center = np.linalg.norm(cube - (0.5, 0.0, H))
    expected = 10.0 + 10 * d_center * grasped + 10 * good + 1000 * grasped + 1000 * (grasped and good)
    np.testing.assert_allclose(scaled_reward(env, terms), expected, rtol=1e-5)


# ---- extraction with distractors (eqs 3.21-3.23) -------------------------------------------------
def test_formations_are_inside_the_zone_and_separated():
  for name, n in (("extraction_distractors_a", 5), ("extraction_distractors_b", 3)):
    env = env_of(name)
    poses, info = env.initial_objects(jax.random.key(0))
    xy = np.asarray(poses[:, :2])
    assert xy.shape == (1 + n, 2)
    np.testing.assert_allclose(xy[0], (0.5, 0.0))
    assert np.all(np.linalg.norm(xy - (0.5, 0.0), axis=1) < env.config.zone_radius)
    # The cubes rest at yaw 0 (axis-aligned): at least 2 cm between any two faces.
    faces = np.abs(xy[:, None] - xy[None]).max(-1) - 2 * H + np.eye(1 + n)
    assert faces.min() >= 0.02 - 1e-6
    assert env.observation_size == 32 + 6 + 3 * n
  # A surrounds the target: a distractor in every quadrant and one on the far side (+x), gaps of
  # 11 cm (> the 7.4 cm of a hand closed on a cube) between neighbouring corners.
  a = np.asarray(distractors.FORMATION_A)
  assert {(np.sign(x), np.sign(y)) for x, y in a if y != 0} == {(1, 1), (1, -1), (-1, 1), (-1, -1)}
  assert (0.115, 0.0) in set(map(tuple, a))
  corners = a[a[:, 1] != 0]
  gaps = [np.abs(p - q).max() - 2 * H for p in corners for q in corners if np.sum(np.abs(p - q) > 1e-9) == 1]
  assert min(gaps) >= 0.11 - 1e-9
  # B has distractors on one side (+y) only, 5 cm from the target's face.
  b = np.asarray(distractors.FORMATION_B)
  assert np.all(b[:, 1] > 0) and np.allclose(b[:, 1] - 2 * H, 0.05)


def test_distractor_penalty_fires_once_per_distractor():
  env = env_of("extraction_distractors_b")  # the cubes are placed by hand below
  start = [(0.5, 0.0, H), (0.415, 0.085, H), (0.5, 0.085, H), (0.585, 0.085, H)]
  moved = lambda **cubes: [cubes.get(f"c{i}", p) for i, p in enumerate(start)]
  target_out = (0.5, -0.16, 0.1)
  sequence = [  # cubes -> expected distractor_exit, success
      (moved(c0=(0.5, -0.1, H)), 0, False),
      (moved(c0=(0.5, -0.1, H), c1=(0.4, 0.16, H)), 1, False),    # distractor 1 leaves
      (moved(c0=(0.5, -0.1, H), c1=(0.4, 0.17, H)), 0, False),    # still out: no second penalty
      (moved(c0=(0.5, -0.1, H), c2=(0.5, 0.2, H), c3=(0.6, 0.2, H)), 2, False),  # 1 back; 2, 3 out
      (moved(c0=target_out), 0, False),  # target out and all back inside: they left, no success
  ]
  info = info_of(env)
  for cubes, exits, success in sequence:
    data = fake_data(env, cubes)
    terms, flags, info = env.evaluate(data, data, info)
    assert float(terms["distractor_exit"]) == exits
    assert bool(flags["success"]) == success
  d_gripper = np.linalg.norm(np.subtract(HOME_TCP, start[0]))
  data = fake_data(env, moved(c1=(0.4, 0.16, H)))
  terms, _, _ = env.evaluate(data, data, info_of(env))
  np.testing.assert_allclose(scaled_reward(env, terms), 10 / (100 * d_gripper + 1) - 100, rtol=1e-5)
  # Success: the target out (pushed, not grasped: it counts) with every distractor still inside.
  data = fake_data(env, moved(c0=target_out))
  terms, flags, _ = env.evaluate(data, data, info_of(env))
  assert bool(flags["success"]) and float(terms["task_complete"]) == 1.0


# ---- object isolation ------------------------------------------------------------------------------
def test_isolation_terms_by_hand():
  target = jnp.array([0.5, 0.0, H])
  d = jnp.array([[0.6, 0.0, H], [0.5, 0.09, H], [0.35, 0.0, H], [0.5, -0.2, H], [0.7, 0.1, H]])
  tcp = jnp.array([0.5, 0.12, 0.05])  # nearest offender: distractor 1 (0.03 m in y, 0.025 in z)
  before = jnp.array([False, False, False, True, True])  # 3 and 4 started outside
  call = lambda dist, tgt=target, rec=before, paid=0.0: isolation.isolation_terms(
      tcp, tgt, dist, rec, jnp.float32(paid), 0.12, (0.3, -0.3), (0.7, 0.3))
  terms, flags, cleared, paid = call(d)
  t = floats(terms)
  np.testing.assert_allclose(t["gripper_to_offender"], 1 / (100 * np.hypot(0.03, 0.025) + 1),
                             rtol=1e-5)
  assert t["distractor_cleared"] == 1.0  # distractor 2 at 0.15 m: first clearance
  assert t["target_left_area"] == 0.0 and t["task_complete"] == 0.0
  assert float(flags["offending"]) == 2.0 and not flags["success"] and not flags["failure"]
  np.testing.assert_array_equal(cleared, [False, False, True, True, True])
  assert float(paid) == 1.0 and t["cleared_refund"] == 0.0
  # Everything cleared, distractor 2 for the second time: only 0 and 1 earn the bonus.
  far = d.at[0].set(jnp.array([0.63, 0.0, H])).at[1].set(jnp.array([0.5, 0.13, H]))
  terms, flags, _, paid_after = call(far, rec=cleared, paid=paid)
  t = floats(terms)
  assert t["distractor_cleared"] == 2.0 and t["gripper_to_offender"] == 0.0
  assert t["task_complete"] == 1.0 and flags["success"] and float(paid_after) == 3.0
  # Instead the target pushed out of the work area, clearing 0 and 1 on the way: failure, no success,
  # and the episode's three bonuses (distractor 2's earlier, 0's and 1's now) are taken back, so that
  # the episode nets the failure's -100 and the shaping.
  terms, flags, _, _ = call(far + jnp.array([0.3, 0, 0]), tgt=jnp.array([0.75, 0.0, H]), rec=cleared, paid=paid)
  t = floats(terms)
  assert t["target_left_area"] == 1.0 and flags["failure"] and not flags["success"]
  assert t["cleared_refund"] == 3.0 and t["distractor_cleared"] == 2.0
  env = env_of("object_isolation")
  np.testing.assert_allclose(scaled_reward(env, terms),
                             floats(terms)["gripper_to_offender"] + 500 * 2 - 100 - 500 * 3, rtol=1e-5)


def test_isolation_needs_four_distractors():
  with pytest.raises(ValueError, match="n_distractors >= 4"):
    mjx_envs.make("object_isolation", n_distractors=3)


# ---- random layouts ----------------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["remove_from_zone", "extraction_distractors_random",
                                  "object_isolation", "reach_random_cube"])
def test_random_layouts_never_overlap(name):
  env = env_of(name)
  seed = int(np.random.default_rng().integers(2**31))
  poses, info = jax.jit(jax.vmap(env.initial_objects))(jax.random.split(jax.random.key(seed), 4096))
  xy, z = np.asarray(poses[..., :2]), np.asarray(poses[..., 2])
  n = xy.shape[1]
  np.testing.assert_allclose(z, H)
  np.testing.assert_allclose(np.linalg.norm(np.asarray(poses[..., 3:]), axis=-1), 1.0, rtol=1e-5)
  if n > 1:  # centres farther apart than the footprint diameter 2 sqrt(2) h = 0.0707 m, plus margin
    d = np.linalg.norm(xy[:, :, None] - xy[:, None], axis=-1) + 9 * np.eye(n)
    assert d.min() >= 0.08 - 1e-6, f"seed {seed}: cubes {d.min():.4f} m apart"
  # Every layout is a fresh draw.
  assert len(np.unique(np.round(xy.reshape(len(xy), -1), 6), axis=0)) == len(xy)
  # Reachable: inside the table area in front of the robot.
  assert xy[..., 0].min() >= 0.3 and xy[..., 0].max() <= 0.7 and np.abs(xy[..., 1]).max() <= 0.3
  c = env.config
  if name == "remove_from_zone":
    assert np.linalg.norm(xy - c.zone_center, axis=-1).max() <= c.placement_radius + 1e-6
  if name == "extraction_distractors_random":
    assert np.linalg.norm(xy - c.zone_center, axis=-1).max() <= c.random_radius + 1e-6
  if name == "object_isolation":
    r = np.linalg.norm(xy[:, 1:] - xy[:, :1], axis=-1)
    assert (r <= c.isolation_radius).sum(axis=1).min() >= c.n_start_inside  # never isolated at start
    np.testing.assert_array_equal(np.asarray(info["cleared"]), r > c.isolation_radius)


def test_sample_separated_keeps_clear_of_fixed_points():
  fixed = jnp.array([[0.0, 0.0]])
  draw = common.uniform_in_box((-0.1, -0.1), (0.1, 0.1))
  pts = jax.jit(jax.vmap(lambda k: common.sample_separated(k, [draw] * 3, 0.06, fixed=fixed)))(
      jax.random.split(jax.random.key(3), 512))
  all_pts = np.concatenate([np.zeros((512, 1, 2)), np.asarray(pts)], axis=1)
  d = np.linalg.norm(all_pts[:, :, None] - all_pts[:, None], axis=-1) + np.eye(4)
  assert d.min() >= 0.06 - 1e-6
  assert np.abs(np.asarray(pts)).max() <= 0.1


# ---- the grasp stage ----------------------------------------------------------------------------------
def test_grasp_detection_needs_both_pads_and_a_closed_gripper():
  env = env_of("grasp_extraction")
  prev = fake_data(env, [(0.5, 0.0, H)])
  for contacts, closed, grasped in (((1, 1), True, True), ((1, 0), True, False),
                                    ((0, 1), True, False), ((1, 1), False, False)):
    data = fake_data(env, [(0.5, 0.0, H)], contacts=[contacts], closed=closed)
    out, info = env.grasp_stage(prev, data, info_of(env))
    assert bool(info["grasped"][0]) == grasped
    np.testing.assert_array_equal(np.asarray(out.qpos), np.asarray(data.qpos))  # friction: no override


def _tcp_by_mujoco(model, qpos):
  d = mujoco.MjData(model)
  d.qpos[:] = np.asarray(qpos, float)
  mujoco.mj_kinematics(model, d)
  site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "tcp")
  return d.site_xpos[site].copy(), d.site_xmat[site].reshape(3, 3).copy()


def test_attach_locks_the_cube_to_the_hand_until_the_gripper_opens():
  env = env_of("grasp_extraction", attach=True)
  model = env.model
  info = info_of(env)
  arm0 = np.array(panda.HOME_QPOS)
  cube0 = (0.31, 0.01, 0.38)
  prev = fake_data(env, [cube0], arm=arm0)
  # 1. Both pads touch, gripper closed: attached, offset = the cube's pose in the TCP frame.
  data = fake_data(env, [cube0], contacts=[(1, 1)], closed=True, arm=arm0)
  data, info = env.grasp_stage(prev, data, info)
  assert bool(info["grasped"][0])
  p0, r0 = _tcp_by_mujoco(model, data.qpos)
  np.testing.assert_allclose(np.asarray(info["attach_offset"][0, :3]), r0.T @ (np.array(cube0) - p0),
                             atol=1e-5)
  np.testing.assert_allclose(np.asarray(data.qpos[9:12]), cube0, atol=1e-6)  # unchanged on attach
  # 2. The arm moves, the cube slipped (and lost contact), gripper still closed: still attached, the
  #    cube is put back at the offset from the new TCP pose; sensors and velocity follow.
  arm1 = arm0 + np.array([0.3, 0.2, -0.1, 0.25, 0.1, -0.2, 0.4])
  prev = data
  data = fake_data(env, [(0.4, 0.1, 0.03)], contacts=[(0, 0)], closed=True, arm=arm1)
  data, info = env.grasp_stage(prev, data, info)
  assert bool(info["grasped"][0])
  p1, r1 = _tcp_by_mujoco(model, data.qpos)
  expected = p1 + r1 @ (r0.T @ (np.array(cube0) - p0))
  np.testing.assert_allclose(np.asarray(data.qpos[9:12]), expected, atol=1e-5)
  np.testing.assert_allclose(np.asarray(env.cube_pos(data, 0)), expected, atol=1e-5)
  np.testing.assert_allclose(np.asarray(data.qvel[9:12]), (expected - cube0) / env.control_dt,
                             rtol=1e-3, atol=1e-4)
  rot = np.zeros(9)
  mujoco.mju_quat2Mat(rot, np.asarray(data.qpos[12:16], float))
  np.testing.assert_allclose(rot.reshape(3, 3), r1 @ r0.T, atol=1e-5)  # the cube turned with the hand
  # 3. The gripper opens: released, the physics' cube pose is kept.
  data = fake_data(env, [(0.4, 0.1, 0.2)], contacts=[(1, 1)], closed=False, arm=arm1)
  data, info = env.grasp_stage(prev, data, info)
  assert not bool(info["grasped"][0])
  np.testing.assert_allclose(np.asarray(data.qpos[9:12]), (0.4, 0.1, 0.2), atol=1e-6)


def test_tcp_kinematics_match_mujoco():
  env = env_of("grasp_extraction")
  rng = np.random.default_rng()
  pose = jax.jit(env.tcp_pose)
  for _ in range(5):
    qpos = np.zeros(env.model.nq)
    qpos[:7] = rng.uniform(panda.JOINT_LOWER, panda.JOINT_UPPER)
    pos, quat = pose(jnp.asarray(qpos, jnp.float32))
    p, r = _tcp_by_mujoco(env.model, qpos)
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, np.asarray(quat, float))
    np.testing.assert_allclose(np.asarray(pos), p, atol=1e-5)
    np.testing.assert_allclose(rot.reshape(3, 3), r, atol=1e-5)


def test_frame_sensors_match_mujoco_at_random_states():
  """`frame_sensors_fn` on random arm, finger and free-cube states (unnormalised cube quaternions
  too) equals MuJoCo's mj_forward sensors for every frame sensor and leaves the others alone."""
  env = env_of("object_isolation")
  model, d = env.model, mujoco.MjData(env.model)
  update = jax.jit(common.frame_sensors_fn(model))
  rng = np.random.default_rng()
  for _ in range(5):
    qpos = np.zeros(model.nq)
    qpos[:7] = rng.uniform(panda.JOINT_LOWER, panda.JOINT_UPPER)
    qpos[7:9] = rng.uniform(0.0, panda.FINGER_OPEN, 2)
    for i in range(len(env.cubes)):
      qpos[9 + 7 * i:16 + 7 * i] = [*rng.uniform(-1, 1, 3), *rng.normal(size=4)]
    d.qpos[:] = qpos
    mujoco.mj_forward(model, d)
    filler = rng.normal(size=model.nsensordata).astype(np.float32)
    out = np.asarray(update(jnp.asarray(qpos, jnp.float32), jnp.asarray(filler)))
    for name in env.sensor.names:
      cols = env.sensor.slice(name)
      if name.endswith(("_pos", "_quat")):  # framepos / framequat
        np.testing.assert_allclose(out[cols], d.sensordata[cols], atol=2e-6, err_msg=name)
      else:
        np.testing.assert_array_equal(out[cols], filler[cols], err_msg=name)


def test_frame_sensors_refuse_what_they_cannot_compute():
  xml = """<mujoco><worldbody><site name="s"/><body name="b"><joint type="ball"/>
    <geom size="0.1"/></body></worldbody><sensor>{}</sensor></mujoco>"""
  for sensor, message in (('<framepos objtype="site" objname="s" reftype="body" refname="b"/>',
                           "world-frame"),
                          ('<framepos objtype="body" objname="b"/>', "free joint")):
    model = mujoco.MjModel.from_xml_string(xml.format(sensor))
    with pytest.raises(ValueError, match=message):
      common.frame_sensors_fn(model)


def test_marker_shape_is_checked():
  with pytest.raises(ValueError, match="marker shape"):
    panda.build_scene(markers=(panda.Marker("m", (0.5, 0.0), 0.1, shape="triangle"),))


def test_every_term_has_a_scale_and_sizes_are_as_documented():
  sizes = {"slide_cube_to_target": 38, "remove_from_zone": 44, "grasp_extraction": 38,
           "extraction_grasp_areas_1pair": 44, "extraction_grasp_areas_2pairs": 50,
           "extraction_distractors_a": 53, "extraction_distractors_b": 47,
           "extraction_distractors_random": 50, "reach_random_cube": 38, "grasp_random_cube": 38,
           "object_isolation": 50,
           # robot part + a 64 x 64 image of rgb (3), depth (1) and the cube's mask (1)
           "vision_extraction_any": 32 + 64 * 64 * 5, "vision_extraction_grasp": 32 + 64 * 64 * 5,
           # beyond the thesis: object_isolation seen as the robot part + a 64 x 64 rgb + depth image
           "vision_object_isolation": 32 + 64 * 64 * 4}
  lengths = {"slide_cube_to_target": 30, "remove_from_zone": 40, "grasp_extraction": 50,
             "extraction_grasp_areas_1pair": 60, "extraction_grasp_areas_2pairs": 60,
             "extraction_distractors_a": 80, "extraction_distractors_b": 80,
             "extraction_distractors_random": 80, "reach_random_cube": 60, "grasp_random_cube": 60,
             "object_isolation": 150, "vision_extraction_any": 50, "vision_extraction_grasp": 50,
             "vision_object_isolation": 150}
  # Every Panda task: all but the toy `point_reach`.
  thesis_tasks = [name for name in mjx_envs.registered() if name != "point_reach"]
  assert sorted(sizes) == thesis_tasks
  for name in thesis_tasks:
    env = env_of(name)
    assert env.observation_size == sizes[name], name
    assert env.episode_length == lengths[name], name
    terms, _ = jax.eval_shape(env._probe, jax.random.key(0))  # pylint: disable=protected-access
    assert set(terms) == set(env.config.reward_scales), name
