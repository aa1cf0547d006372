"""The physics backends: native (MuJoCo's C engine) against a float64 MuJoCo loop and against MJX.

What is compared, and how tightly:

* native vs. a plain float64 `mj_step` loop on the task's model, same initial state and the same
  float32 controls: bit-identical (the float64 state is carried between control steps as bits; the
  float32 fields JAX sees are its rounding), sensors too, except the frame sensors, which the task
  recomputes at the final qpos: those equal MuJoCo's at the final state within float32 forward
  kinematics (`sensor_reference.FRAME_ATOL`).
* every backend (here native and MJX; warp in test_warp_backend.py): a step ends with the final
  state's poses in its frame sensors, observation and readers (`sensor_reference`).
* native vs. MJX, contact-free arm motion with smooth commands (no actuator force at its
  `forcerange`): qpos within 5e-5 rad, qvel 5e-4 rad/s, joint forces 1e-2 N, gripper pose 5e-5,
  for 30 control steps (measured: 5e-6 rad, 3e-5 rad/s, 1.3e-3 N, 3e-6). This is float32 (MJX)
  against float64 (C) arithmetic.
* native vs. MJX, scripted grasp (contacts, and full-scale commands whose actuator forces saturate):
  loose. MuJoCo's C engine (since 3.5.0) drops the velocity derivative of a force-clamped actuator
  from the implicitfast integrator and MJX-JAX does not (mjx/_src/derivative.py), so a saturating step differs by
  up to ~0.03 rad; contact forces then differ and trajectories drift. Both must grasp and lift the
  cube, and agree on its final position within 5 mm (measured 1.1 mm) and on the arm within 0.06 rad.
"""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

import mjx_envs
from mjx_envs import native, scripted
from sensor_reference import FRAME_ATOL, assert_steps_end_at_final_poses, frame_columns, sensors_at

TASK = "reach_random_cube"


@pytest.fixture(scope="module")
def envs():
  return {b: mjx_envs.make(TASK, backend=b) for b in ("mjx", "native")}


@pytest.fixture(scope="module")
def jitted(envs):
  return {b: (jax.jit(e.reset), jax.jit(e.step)) for b, e in envs.items()}


def _smooth_actions(steps=30, seed=0):
  """Joint-velocity commands ramping from 0 by <= 0.04 per step (|a| <= 0.5), gripper open."""
  rng = np.random.default_rng(seed)
  arm = np.clip(np.cumsum(rng.uniform(-0.04, 0.04, (steps, 7)), axis=0), -0.5, 0.5)
  return np.concatenate([arm, -np.ones((steps, 1))], axis=1).astype(np.float32)


def _exact(data):
  return np.asarray(data.exact).view(np.float64)


def test_native_is_bit_identical_to_a_float64_mujoco_loop(envs, jitted):
  env = envs["native"]
  reset, step = jitted["native"]
  rng = np.random.default_rng(1)
  actions = rng.uniform(-1, 1, (30, 8)).astype(np.float32)  # full scale: saturating forces
  state = reset(jax.random.key(5))

  model = env.model
  d = mujoco.MjData(model)
  d.qpos[:] = np.asarray(state.data.qpos, np.float64)
  d.qvel[:] = np.asarray(state.data.qvel, np.float64)
  d.act[:] = np.asarray(state.data.act, np.float64)
  d.ctrl[:] = np.asarray(state.data.ctrl, np.float64)
  mujoco.mj_forward(model, d)
  np.testing.assert_array_equal(np.asarray(state.data.sensordata), d.sensordata.astype(np.float32))

  controls = jax.jit(env.controls)
  offset, size = native._component_offsets(model, native.CARRIED_SPEC)[
      mujoco.mjtState.mjSTATE_QPOS.value]
  qpos_cols = slice(offset, offset + size)
  frame = frame_columns(model)
  other = np.setdiff1d(np.arange(model.nsensordata), frame)
  for action in actions:
    ctrl = np.asarray(controls(jnp.asarray(action)))
    state = step(state, jnp.asarray(action))
    d.ctrl[:] = ctrl.astype(np.float64)
    for _ in range(env.physics.n_substeps):
      mujoco.mj_step(model, d)
    exact = _exact(state.data)
    np.testing.assert_array_equal(exact[qpos_cols], d.qpos)
    np.testing.assert_array_equal(np.asarray(state.data.qpos), d.qpos.astype(np.float32))
    np.testing.assert_array_equal(np.asarray(state.data.qvel), d.qvel.astype(np.float32))
    np.testing.assert_array_equal(np.asarray(state.data.act), d.act.astype(np.float32))
    sensordata = np.asarray(state.data.sensordata)
    np.testing.assert_array_equal(sensordata[other], d.sensordata[other].astype(np.float32))
    final = sensors_at(model, d.qpos, d.qvel, d.act, d.ctrl)
    np.testing.assert_allclose(sensordata[frame], final[frame], rtol=0, atol=FRAME_ATOL)
  expected = np.zeros(mujoco.mj_stateSize(model, native.CARRIED_SPEC))
  mujoco.mj_getState(model, d, expected, native.CARRIED_SPEC)
  np.testing.assert_array_equal(_exact(state.data), expected)  # incl. time and qacc_warmstart


@pytest.mark.parametrize("backend", ["native", "mjx"])
def test_a_step_ends_with_the_final_states_poses(backend, envs, jitted):
  assert_steps_end_at_final_poses(envs[backend], *jitted[backend], jax.random.key(4))


def test_contact_free_arm_motion_matches_mjx(envs, jitted):
  actions = _smooth_actions()
  obs = {}
  for backend, (reset, step) in jitted.items():
    state = reset(jax.random.key(3))
    seq = [state.obs]
    for action in actions:
      state = step(state, jnp.asarray(action))
      seq.append(state.obs)
    obs[backend] = np.stack([np.asarray(o) for o in seq])
  mjx_obs, nat = obs["mjx"], obs["native"]
  # The arm really moved, and nothing touched anything (pads untouched, cube resting: it settles
  # ~0.1 mm into the soft table contact).
  assert np.abs(nat[-1, :7] - nat[0, :7]).max() > 0.3
  assert np.all(nat[:, 30:32] == 0) and np.abs(nat[:, 32:35] - nat[0, 32:35]).max() < 1e-3
  # Observation layout (Table 3.1): q 0:7, qd 7:14, joint forces 14:21, tcp pose 21:28,
  # finger q 28:30, pad touch 30:32, cube position and zone centre 32:38.
  for name, cols, atol in [("qpos", slice(0, 7), 5e-5), ("qvel", slice(7, 14), 5e-4),
                           ("joint force", slice(14, 21), 1e-2), ("tcp pose", slice(21, 28), 5e-5),
                           ("fingers", slice(28, 30), 1e-5), ("touch", slice(30, 32), 1e-5),
                           ("task", slice(32, 38), 1e-5)]:
    np.testing.assert_allclose(mjx_obs[:, cols], nat[:, cols], rtol=0, atol=atol, err_msg=name)


def test_scripted_grasp_matches_mjx_loosely(envs, jitted):
  result = {}
  for backend, env in envs.items():
    reset, step = jitted[backend]
    state = reset(jax.random.key(2))
    cube0 = np.asarray(env.cube_pos(state.data, 0))
    quat = np.asarray(env.cube_quat(state.data, 0))
    yaw = 2 * np.arctan2(quat[3], quat[0])
    policy = scripted.PickAndCarry(env.model, carry_to=cube0[:2], lift=0.15)
    qpos = []
    for _ in range(50):
      action = policy(np.asarray(state.data.qpos), np.asarray(env.cube_pos(state.data, 0)), yaw)
      state = step(state, jnp.asarray(action, jnp.float32))
      qpos.append(np.asarray(state.data.qpos))
    cube = np.asarray(env.cube_pos(state.data, 0))
    assert cube[2] > cube0[2] + 0.1, f"{backend}: cube not lifted ({cube0[2]:.3f} -> {cube[2]:.3f})"
    assert float(state.metrics["grasped"]) == 1.0, backend
    result[backend] = np.stack(qpos), cube
  np.testing.assert_allclose(result["mjx"][1], result["native"][1], atol=5e-3)
  np.testing.assert_allclose(result["mjx"][0][:, :7], result["native"][0][:, :7], atol=0.06)


def _batched_rollout(env, n, steps):
  batched = mjx_envs.BatchedEnv(env, n)

  def rollout(key):
    state = batched.reset(key)

    def body(state, k):
      action = jax.random.uniform(k, (n, batched.action_size), minval=-1.0, maxval=1.0)
      nxt = batched.step(state, action)
      return nxt, (nxt.obs, nxt.done, nxt.truncated, nxt.info["step"], nxt.data.qpos)

    return jax.lax.scan(body, state, jax.random.split(key, steps))

  return rollout


def test_native_under_jit_vmap_with_auto_reset():
  env = mjx_envs.make(TASK, backend="native", episode_length=5)
  n, steps = 8, 60
  rollout = jax.jit(_batched_rollout(env, n, steps))
  state, (obs, done, truncated, step, qpos) = rollout(jax.random.key(4))
  obs, done, step = np.asarray(obs), np.asarray(done), np.asarray(step)
  assert obs.shape == (steps, n, env.observation_size)
  assert np.all(np.isfinite(obs))
  assert float(jnp.max(state.metrics["physics_unstable"])) == 0.0
  assert done.sum() >= n * steps // 5 - n
  assert np.all(step[done > 0] == 0)
  assert np.all(np.asarray(truncated) <= done)
  # A fresh random cube after every reset.
  cubes = {tuple(np.round(obs[t, e, 32:35], 5)) for t, e in zip(*np.nonzero(done))}
  assert len(cubes) == int(done.sum())
  # After a reset the arm is back home.
  t, e = np.argwhere(done > 0)[0]
  np.testing.assert_allclose(np.asarray(qpos)[t, e, :7], mjx_envs.panda.HOME_QPOS, atol=1e-6)

  # Deterministic, and nested vmap (as in PPO sweeps) gives each run's own trajectory.
  again = rollout(jax.random.key(4))
  np.testing.assert_array_equal(np.asarray(again[1][4]), np.asarray(qpos))
  keys = jax.random.split(jax.random.key(9), 2)
  nested = jax.jit(jax.vmap(_batched_rollout(env, n, 10)))(keys)
  single_run = jax.jit(_batched_rollout(env, n, 10))
  for i in range(2):
    single = single_run(keys[i])
    np.testing.assert_array_equal(np.asarray(nested[1][4][i]), np.asarray(single[1][4]))


def test_native_results_do_not_depend_on_thread_count(envs):
  env = envs["native"]
  state = jax.vmap(env.reset)(jax.random.split(jax.random.key(0), 6))
  action = jax.random.uniform(jax.random.key(1), (6, 8), minval=-1, maxval=1)
  ctrl = jax.vmap(env.controls)(action)
  outs = []
  for nthread in (1, 2, 3):
    physics = native.NativePhysics(env.model, env.physics.n_substeps, nthread=nthread)
    outs.append(jax.jit(jax.vmap(physics.step))(state.data, ctrl))
  for out in outs[1:]:
    for a, b in zip(jax.tree.leaves(outs[0]), jax.tree.leaves(out)):
      np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_native_instability_is_reported_as_nan_and_terminates(envs, tmp_path, monkeypatch):
  monkeypatch.chdir(tmp_path)  # MuJoCo appends its warning to MUJOCO_LOG.TXT in the cwd
  env = envs["native"]
  state = jax.jit(env.reset)(jax.random.key(0))
  exploded = state.replace(data=state.data.replace(qvel=state.data.qvel.at[0].set(1e12)))
  nxt = jax.jit(env.step)(exploded, jnp.zeros(8))  # MuJoCo warns (on stderr) and resets
  assert np.all(np.isnan(np.asarray(nxt.data.qpos)))
  assert float(nxt.metrics["physics_unstable"]) == 1.0 and float(nxt.done) == 1.0
  assert np.all(np.isfinite(np.asarray(nxt.obs))) and float(nxt.reward) == 0.0


def test_native_float32_edits_take_precedence(envs):
  env = envs["native"]
  state = jax.jit(env.reset)(jax.random.key(0))
  step = jax.jit(env.step)
  moved = state.data.replace(qpos=state.data.qpos.at[0].add(0.5))
  a = step(state.replace(data=moved), jnp.zeros(8))
  b = step(state, jnp.zeros(8))
  assert abs(float(a.data.qpos[0]) - float(b.data.qpos[0])) > 0.3


@pytest.mark.parametrize("backend", ["mjx", "native"])
def test_nan_action_ends_the_episode_flagged_alike_on_every_backend(envs, jitted, backend):
  """A NaN action entry is simulated as 0 and ends the episode flagged `invalid_action` with reward 0
  (issue 17, item 5: it ended the episode as unstable physics on mjx, and zeroed every control on native)."""
  reset, step = jitted[backend]
  rng = np.random.default_rng()
  state = reset(jax.random.key(int(rng.integers(2**31))))
  action = rng.uniform(-1, 1, 8).astype(np.float32)
  nan_action = action.copy()
  nan_action[rng.integers(8)] = np.nan
  reference = step(state, jnp.asarray(np.nan_to_num(nan_action, nan=0.0)))  # the same entry as 0
  got = step(state, jnp.asarray(nan_action))
  assert float(got.done) == 1.0 and float(got.truncated) == 0.0 and float(got.reward) == 0.0
  assert float(got.metrics["invalid_action"]) == 1.0 and float(got.metrics["physics_unstable"]) == 0.0
  np.testing.assert_array_equal(np.asarray(got.data.qpos), np.asarray(reference.data.qpos))
  np.testing.assert_array_equal(np.asarray(got.obs), np.asarray(reference.obs))
  assert np.all(np.isfinite(np.asarray(got.data.qpos)))
  assert float(reference.metrics["invalid_action"]) == 0.0 and float(reference.done) == 0.0


@pytest.mark.parametrize("backend", ["mjx", "native"])
def test_action_of_the_wrong_shape_is_a_clear_error(envs, jitted, backend):
  """A 7- or 9-vector is refused (issue 17, item 5: a 7th entry drove the gripper, a 9th was ignored)."""
  reset, step = jitted[backend]
  state = reset(jax.random.key(0))
  for shape in ((7,), (9,), (1, 8)):
    with pytest.raises(ValueError, match=r"action must have shape \(8,\)"):
      step(state, jnp.zeros(shape))
    with pytest.raises(ValueError, match=r"action must have shape \(8,\)"):
      envs[backend].step(state, jnp.zeros(shape))
