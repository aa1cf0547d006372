"""MuJoCo's own sensors at a state, the reference for what a Panda task's step ends with.

A control step must end with the poses of its final state (mjx_envs/tasks/base.py, "Sensors"):
every frame sensor (`framepos` / `framequat`: TCP, pads, cubes) as MuJoCo's `mj_forward`
computes it at the final qpos, while MuJoCo's step itself leaves them one physics step behind.
"""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

# float32 forward kinematics through the arm's 10 bodies against MuJoCo's float64 (measured 2e-7).
FRAME_ATOL = 5e-6


def frame_columns(model):
  """Indices of `sensordata` that belong to frame sensors (framepos, framequat)."""
  kinds = (int(mujoco.mjtSensor.mjSENS_FRAMEPOS), int(mujoco.mjtSensor.mjSENS_FRAMEQUAT))
  return np.concatenate([np.arange(model.sensor_adr[i], model.sensor_adr[i] + model.sensor_dim[i])
                         for i in range(model.nsensor) if int(model.sensor_type[i]) in kinds])


def sensors_at(model, qpos, qvel, act, ctrl):
  """MuJoCo's (float64) sensordata after mj_forward at this state."""
  d = mujoco.MjData(model)
  for field, value in (("qpos", qpos), ("qvel", qvel), ("act", act), ("ctrl", ctrl)):
    getattr(d, field)[:] = np.asarray(value, np.float64)
  mujoco.mj_forward(model, d)
  return d.sensordata.copy()


def falling_cube_start(env, reset, key, height=0.15):
  """A reset state of a one-cube task with the cube lifted `height` above the table, so that it
  falls during the next steps (its pose sensors then lag too)."""
  state = reset(key)
  return state.replace(data=state.data.replace(qpos=state.data.qpos.at[11].add(height)))


def assert_steps_end_at_final_poses(env, reset, step, key, steps=6):
  """Full-speed arm motion with a falling cube: after every step the state's frame sensors, the
  observation's gripper pose and the task's readers equal MuJoCo's sensors at the final state,
  while the bare physics step's own sensordata is behind by > 1 mm (what the task read before)."""
  physics = jax.jit(lambda data, action: env.physics.step(data, env.controls(action)))
  cols = frame_columns(env.model)
  action = jnp.asarray([1.0, -1.0, 1.0, 1.0, 1.0, -1.0, 1.0, -1.0], jnp.float32)  # full speed
  state = falling_cube_start(env, reset, key)
  lag = 0.0
  for _ in range(steps):
    raw = physics(state.data, action)
    state = step(state, action)
    d = state.data
    want = sensors_at(env.model, d.qpos, d.qvel, d.act, d.ctrl)
    got = np.asarray(d.sensordata)
    np.testing.assert_allclose(got[cols], want[cols], rtol=0, atol=FRAME_ATOL)
    tcp = env.sensor.slice("tcp_pos")
    quat = env.sensor.slice("tcp_quat")
    obs = np.asarray(state.obs)
    np.testing.assert_allclose(obs[21:24], want[tcp], rtol=0, atol=FRAME_ATOL)  # Table 3.1 pose
    np.testing.assert_allclose(obs[24:28], want[quat], rtol=0, atol=FRAME_ATOL)
    np.testing.assert_allclose(np.asarray(env.tcp_pos(d)), want[tcp], rtol=0, atol=FRAME_ATOL)
    np.testing.assert_allclose(np.asarray(env.cube_pos(d, 0)), np.asarray(d.qpos[9:12]), rtol=0,
                               atol=FRAME_ATOL)
    lag = max(lag, float(np.abs(np.asarray(raw.sensordata)[cols] - want[cols]).max()))
  assert lag > 1e-3, f"the physics' own sensors were not behind ({lag:.1e}): the test shows nothing"
