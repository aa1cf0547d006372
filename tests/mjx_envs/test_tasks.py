"""Every registered task under jit(vmap): a full episode per task (random and do-nothing actions),
and scripted policies that reach each success criterion.

Compiling a task's reset and step is the cost here, so the module compiles each once (`compiled`)
for a batch of two envs and every test reuses it; a test drives the two envs with different policies
side by side. The tests run on the native backend (MuJoCo's C engine inside the jitted program:
seconds to compile on CPU, where an MJX compile takes minutes); the task code, shared by both backends,
is the same. The full-episode test also runs the MJX backend on `MJX_TASKS` (the most cubes), and
tests/mjx_envs/test_backends.py checks that the two backends step alike.
"""

import math

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

import mjx_envs
from mjx_envs import scripted

N_ENVS = 2
THESIS_TASKS = [
    "slide_cube_to_target", "remove_from_zone", "grasp_extraction",
    "extraction_grasp_areas_1pair", "extraction_grasp_areas_2pairs",
    "extraction_distractors_a", "extraction_distractors_b", "extraction_distractors_random",
    "reach_random_cube", "grasp_random_cube", "object_isolation",
]


MJX_TASKS = ["object_isolation"]


@pytest.fixture(scope="module")
def compiled():
  """(name, backend) -> (env, jit(vmap(reset)), jit(vmap(step))), built once per task for this module."""
  cache = {}

  def get(name, backend="native"):
    if (name, backend) not in cache:
      env = mjx_envs.make(name, backend=backend)
      cache[name, backend] = env, jax.jit(jax.vmap(env.reset)), jax.jit(jax.vmap(env.step))
    return cache[name, backend]

  return get


def test_every_thesis_task_is_registered():
  assert set(THESIS_TASKS) <= set(mjx_envs.registered())


def _cube_state(env, state, e, i=0):
  """(qpos, cube position, cube yaw) of env `e` of a batched state, as numpy."""
  data = jax.tree.map(lambda x: x[e], state.data)
  quat = np.asarray(env.cube_quat(data, i))
  return np.asarray(data.qpos), np.asarray(env.cube_pos(data, i)), scripted.cube_yaw(quat)


def _run(env, step, state, policies, steps):
  """Steps the batch `steps` times, env e acting by `policies[e](env, state, e)`; returns the final
  state and the per-step metrics, rewards and observations stacked [steps, N_ENVS]."""
  metrics, rewards, obs = [], [], []
  for _ in range(steps):
    actions = np.stack([policy(env, state, e) for e, policy in enumerate(policies)])
    state = step(state, jnp.asarray(actions, jnp.float32))
    metrics.append({k: np.asarray(v) for k, v in state.metrics.items()})
    rewards.append(np.asarray(state.reward))
    obs.append(np.asarray(state.obs))
  stacked = {k: np.stack([m[k] for m in metrics]) for k in metrics[0]}
  return state, stacked, np.stack(rewards), np.stack(obs)


def do_nothing(env, state, e):
  return np.zeros(env.action_size)


def random_actions(seed):
  rng = np.random.default_rng(seed)
  return lambda env, state, e: rng.uniform(-1.0, 1.0, env.action_size)


# The Panda tasks (every registered task with a physics backend; the toy point_reach has none).
PANDA_TASKS = [n for n in mjx_envs.registered() if hasattr(mjx_envs.default_config(n), "backend")]


@pytest.mark.parametrize("name,backend", [(n, "native") for n in PANDA_TASKS] + [(n, "mjx") for n in MJX_TASKS])
def test_full_episode_under_jit_vmap(name, backend, compiled):
  """Env 0 acts at random, env 1 does nothing, for a whole episode: finite observations of a fixed
  size, `success` and every reward term in the metrics, reward = sum of scaled terms, stable
  physics, and no success without acting (the episode ends by the time limit). The stepped state
  has the reset state's structure, shapes and dtypes (as `BatchedEnv`'s auto-reset needs)."""
  env, reset, step = compiled(name, backend)
  seed = int(np.random.default_rng().integers(2**31))
  first = reset(jax.random.split(jax.random.key(seed), N_ENVS))
  assert first.obs.shape == (N_ENVS, env.observation_size)
  assert np.all(np.isfinite(np.asarray(first.obs)))
  assert "success" in first.metrics
  state, metrics, rewards, obs = _run(env, step, first, [random_actions(seed), do_nothing],
                                      env.episode_length)
  assert jax.tree.structure(state) == jax.tree.structure(first)
  for a, b in zip(jax.tree.leaves(state), jax.tree.leaves(first)):
    assert a.shape == b.shape and a.dtype == b.dtype
  assert obs.shape == (env.episode_length, N_ENVS, env.observation_size)
  assert np.all(np.isfinite(obs)), f"seed {seed}"
  assert metrics["physics_unstable"].max() == 0.0, f"seed {seed}"
  scales = env.config.reward_scales
  assert set(scales) <= set(metrics)
  np.testing.assert_allclose(rewards, sum(s * metrics[k] for k, s in scales.items()), rtol=1e-4,
                             atol=1e-3)
  # Doing nothing never succeeds (nor fails); the time limit ends the episode.
  assert metrics["success"][:, 1].max() == 0.0
  assert metrics.get("failure", np.zeros((1, 2)))[:, 1].max() == 0.0
  assert float(state.truncated[1]) == 1.0 and float(state.done[1]) == 1.0


def test_scripted_slide_reaches_the_target(compiled):
  env, reset, step = compiled("slide_cube_to_target")
  state = reset(jax.random.split(jax.random.key(0), N_ENVS))
  slide = scripted.SlideToTarget(env.model, target=np.asarray(env.config.target_center))

  def push(env, state, e):
    qpos, cube, _ = _cube_state(env, state, e)
    return slide(qpos, cube)

  _, metrics, rewards, _ = _run(env, step, state, [push, do_nothing], env.episode_length)
  first = int(np.argmax(metrics["success"][:, 0]))
  assert metrics["success"][first, 0] == 1.0, "the pushed cube never reached the target"
  assert metrics["cube_velocity"][:first + 1, 0].max() == 1.0  # eq. 3.3 fired while pushing
  assert rewards[first, 0] > 1000 - 1.0  # eq. 3.4 (1000) and the distance penalties (< 1)
  assert metrics["success"][:, 1].max() == 0.0


def _extraction_policy(env, zone_radius, **kw):
  policy = None

  def act(env, state, e):
    nonlocal policy
    qpos, cube, yaw = _cube_state(env, state, e)
    if policy is None:
      center = np.asarray(state.info["zone_center"][e])
      policy = scripted.GraspAndExtract(env.model, center, zone_radius, **kw)
    return policy(qpos, cube, yaw)

  return act


def test_scripted_grasp_extraction_succeeds(compiled):
  env, reset, step = compiled("grasp_extraction")
  state = reset(jax.random.split(jax.random.key(0), N_ENVS))
  policy = _extraction_policy(env, env.config.zone_radius, direction=(0.0, 1.0))
  _, metrics, rewards, _ = _run(env, step, state, [policy, do_nothing], env.episode_length)
  first = int(np.argmax(metrics["success"][:, 0]))
  assert metrics["success"][first, 0] == 1.0, "the grasped cube never left the zone"
  assert metrics["grasped"][first, 0] == 1.0  # by friction: attach is off by default
  assert metrics["cube_from_center"][first, 0] > env.config.zone_radius  # eq. 3.15 while grasped
  assert rewards[first, 0] > 1000
  assert metrics["success"][:, 1].max() == 0.0 and metrics["grasped"][:, 1].max() == 0.0


@pytest.mark.parametrize("name", ["extraction_grasp_areas_1pair", "extraction_grasp_areas_2pairs"])
def test_scripted_grasp_areas_success_with_good_grasp(name, compiled):
  """Env 0 grasps with the hand turned by 90 degrees (pads on the cube's +-x faces, the one pair),
  env 1 at the home yaw (pads on the +-y faces: the second pair, a good grasp only there)."""
  env, reset, step = compiled(name)
  state = reset(jax.random.split(jax.random.key(0), N_ENVS))
  r = env.config.zone_radius
  policies = [_extraction_policy(env, r, yaw_offset=math.pi / 2), _extraction_policy(env, r)]
  _, metrics, rewards, _ = _run(env, step, state, policies, env.episode_length)
  done = metrics["success"].argmax(axis=0)
  assert metrics["success"][done, [0, 1]].min() == 1.0
  good = metrics["success_good_grasp"][done, [0, 1]]
  two_pairs = name.endswith("2pairs")
  np.testing.assert_array_equal(good, [1.0, 1.0 if two_pairs else 0.0])
  assert rewards[done[0], 0] > 2000  # eq. 3.19 with a good grasp
  assert metrics["grasping_pos"][:, 0].sum() >= 5  # eq. 3.18 paid while holding well


@pytest.mark.parametrize("direction,through", [((-1.0, 0.0), True), ((0.0, 1.0), True), ((0.0, -1.0), True),
                                               ((1.0, 0.0), False)])
def test_formation_a_lets_the_target_out_between_the_distractors(direction, through, compiled):
  """Carried 1.2 cm above the table (below the distractors' tops), the target leaves formation A
  through each of its three gaps, toward the robot and to either side, with the hand at either yaw
  (env 0 home, env 1 turned by 90 degrees), and no distractor leaves the zone; the far side is
  closed: carried that way the target pushes a distractor out (thesis Fig. 4.5: "out between the
  distractors")."""
  env, reset, step = compiled("extraction_distractors_a")
  state = reset(jax.random.split(jax.random.key(0), N_ENVS))
  r = env.config.zone_radius
  policies = [_extraction_policy(env, r, direction=direction, lift=0.012, yaw_offset=offset)
              for offset in (0.0, math.pi / 2)]
  _, metrics, _, _ = _run(env, step, state, policies, env.episode_length)
  for e in range(N_ENVS):
    ended = np.flatnonzero(metrics["success"][:, e])
    before = ended[0] + 1 if len(ended) else env.episode_length
    if through:
      assert len(ended), f"env {e}: the target never left the zone"
      assert metrics["distractor_left"][:before, e].max() == 0.0
      assert metrics["grasped"][ended[0], e] == 1.0
    else:
      assert not len(ended) and metrics["distractor_left"][:, e].max() == 1.0


def test_formation_b_lets_the_target_out_away_from_the_wall(compiled):
  """Carried 1.2 cm above the table away from B's wall (-y), at the hand's home yaw (the wall-side
  finger descends 2.2 cm from the wall) and turned by 90 degrees."""
  env, reset, step = compiled("extraction_distractors_b")
  state = reset(jax.random.split(jax.random.key(0), N_ENVS))
  policies = [_extraction_policy(env, env.config.zone_radius, direction=(0.0, -1.0), lift=0.012, yaw_offset=offset)
              for offset in (0.0, math.pi / 2)]
  _, metrics, _, _ = _run(env, step, state, policies, env.episode_length)
  assert metrics["success"].max(axis=0).min() == 1.0
  assert metrics["distractor_exit"].max() == 0.0


@pytest.mark.parametrize("name", ["extraction_distractors_a", "extraction_distractors_b",
                                  "extraction_distractors_random", "object_isolation"])
def test_task_scripts_solve_the_distractor_tasks_and_isolation(name, compiled):
  """`scripted.task_policy`: the target out of the zone along the widest way out of the formation
  without a distractor leaving it, and isolation by carrying the target to the free spot of the work
  area (two layouts each; the random tasks draw theirs from a fixed key)."""
  env, reset, step = compiled(name)
  state = reset(jax.random.split(jax.random.key(3), N_ENVS))
  scripts = [scripted.task_policy(env) for _ in range(N_ENVS)]
  policies = [lambda env, state, e: scripts[e](jax.tree.map(lambda x: x[e], state))] * N_ENVS
  _, metrics, rewards, _ = _run(env, step, state, policies, env.episode_length)
  first = metrics["success"].argmax(axis=0)
  assert metrics["success"][first, range(N_ENVS)].min() == 1.0
  for e in range(N_ENVS):
    assert metrics.get("distractor_left", np.zeros_like(rewards))[:first[e] + 1, e].max() == 0.0
    assert metrics.get("failure", np.zeros_like(rewards))[:first[e] + 1, e].max() == 0.0
    assert rewards[first[e], e] > 1000


def test_attach_holds_the_cube_in_the_hand_through_a_fast_lift(compiled):
  """With `attach`, the cube's pose in the TCP frame (TCP by MuJoCo's kinematics of qpos) stays
  what it was at the grasp while a stiff controller yanks it up at > 1 m/s, and the cube drops
  once the gripper opens."""
  _, reset, _ = compiled("grasp_extraction")  # the same reset: attach only changes the step
  env = mjx_envs.make("grasp_extraction", attach=True, backend="native")
  step = jax.jit(jax.vmap(env.step))
  state = reset(jax.random.split(jax.random.key(0), N_ENVS))
  pick = scripted.PickAndCarry(env.model, carry_to=np.array([0.5, 0.1]), lift=0.3)
  pick.controller.gain = 12.0
  fk = scripted.CartesianController(env.model)
  t_release = 45

  def act(env, state, e):
    qpos, cube, yaw = _cube_state(env, state, e)
    action = pick(qpos, cube, yaw)
    if pick.t > t_release:
      action[7] = -1.0  # open
    return action

  rel, tcp_z, cube_z, grasped = [], [], [], []
  for _ in range(t_release + 12):
    state, metrics, _, _ = _run(env, step, state, [act, do_nothing], 1)
    qpos, cube, _ = _cube_state(env, state, 0)
    fk.data.qpos[:] = qpos
    mujoco.mj_kinematics(env.model, fk.data)
    p, r = fk.data.site_xpos[fk.site], fk.data.site_xmat[fk.site].reshape(3, 3)
    rel.append(r.T @ (cube - p))
    tcp_z.append(p[2])
    cube_z.append(cube[2])
    grasped.append(metrics["grasped"][0, 0])
  grasped, rel, tcp_z, cube_z = map(np.asarray, (grasped, rel, tcp_z, cube_z))
  held = np.flatnonzero(grasped)
  assert len(held) > 10 and np.all(np.diff(held) == 1)
  speed = np.abs(np.diff(tcp_z[held])) / env.control_dt
  assert speed.max() > 1.0, f"lift not fast: {speed.max():.2f} m/s"
  np.testing.assert_allclose(rel[held], np.broadcast_to(rel[held[0]], rel[held].shape), atol=2e-4)
  assert cube_z[held].max() > 0.25
  # Released: it falls back to the table.
  assert grasped[-1] == 0.0 and cube_z[-1] < 0.05
