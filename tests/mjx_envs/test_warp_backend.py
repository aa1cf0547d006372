"""The warp physics backend (MJX's MuJoCo Warp implementation), on the CPU, against native MuJoCo.

Warp runs its kernels on the CPU too, so CI checks the same code that runs on a GPU:

* contact-free arm motion with smooth commands: the same trajectory as the native backend (float64 C)
  within float32 rounding, at the tolerances `test_backends.py` uses for MJX-JAX;
* a scripted grasp (contacts, saturating actuators): both grasp and lift the cube and agree on its
  final position within 5 mm;
* under `BatchedEnv` (jit, auto-reset, nested vmap as in PPO sweeps) and inside the PPO program;
* a step ends with the final state's poses in its frame sensors and observation (`sensor_reference`);
* a contact budget that is too small is reported as `physics_overflow` and ends the episode, never
  passes silently; a BatchedEnv larger than the buffers' `max_worlds` is refused.
"""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

pytest.importorskip("warp")

import mjx_envs  # noqa: E402
from mjx_envs import scripted  # noqa: E402
from sensor_reference import assert_steps_end_at_final_poses  # noqa: E402

TASK = "reach_random_cube"


@pytest.fixture(scope="module")
def envs():
  return {b: mjx_envs.make(TASK, backend=b, max_worlds=8) for b in ("warp", "native")}


@pytest.fixture(scope="module")
def jitted(envs):
  return {b: (jax.jit(e.reset), jax.jit(e.step)) for b, e in envs.items()}


def _smooth_actions(steps=30, seed=0):
  rng = np.random.default_rng(seed)
  arm = np.clip(np.cumsum(rng.uniform(-0.04, 0.04, (steps, 7)), axis=0), -0.5, 0.5)
  return np.concatenate([arm, -np.ones((steps, 1))], axis=1).astype(np.float32)


def test_config_records_the_backend_and_budget(envs):
  env = envs["warp"]
  assert env.config.backend == "warp" and env.physics.name == "warp"
  assert env.config.contacts_per_world >= 12 and env.config.constraints_per_world >= 48
  assert env.physics.naconmax == env.config.contacts_per_world * 8
  assert mjx_envs.make(TASK, backend="auto").config.backend in ("mjx", "warp")


def test_contact_free_arm_motion_matches_native(jitted):
  actions = _smooth_actions(seed=int(np.random.default_rng().integers(1 << 16)))
  obs = {}
  for backend, (reset, step) in jitted.items():
    state = reset(jax.random.key(3))
    seq = [state.obs]
    for action in actions:
      state = step(state, jnp.asarray(action))
      seq.append(state.obs)
    obs[backend] = np.stack([np.asarray(o) for o in seq])
  warp, nat = obs["warp"], obs["native"]
  assert np.abs(nat[-1, :7] - nat[0, :7]).max() > 0.2
  assert np.all(nat[:, 30:32] == 0)
  for name, cols, atol in [("qpos", slice(0, 7), 5e-5), ("qvel", slice(7, 14), 5e-4),
                           ("joint force", slice(14, 21), 1e-2), ("tcp pose", slice(21, 28), 5e-5),
                           ("fingers", slice(28, 30), 1e-5), ("touch", slice(30, 32), 1e-5),
                           ("task", slice(32, 38), 1e-4)]:
    np.testing.assert_allclose(warp[:, cols], nat[:, cols], rtol=0, atol=atol, err_msg=name)


def test_a_step_ends_with_the_final_states_poses(envs, jitted):
  assert_steps_end_at_final_poses(envs["warp"], *jitted["warp"], jax.random.key(4))


def test_scripted_grasp_matches_native(envs, jitted):
  result = {}
  for backend, env in envs.items():
    reset, step = jitted[backend]
    state = reset(jax.random.key(2))
    cube0 = np.asarray(env.cube_pos(state.data, 0))
    quat = np.asarray(env.cube_quat(state.data, 0))
    policy = scripted.PickAndCarry(env.model, carry_to=cube0[:2], lift=0.15)
    for _ in range(50):
      action = policy(np.asarray(state.data.qpos), np.asarray(env.cube_pos(state.data, 0)),
                      scripted.cube_yaw(quat))
      state = step(state, jnp.asarray(action, jnp.float32))
    cube = np.asarray(env.cube_pos(state.data, 0))
    assert cube[2] > cube0[2] + 0.1, f"{backend}: cube not lifted ({cube0[2]:.3f} -> {cube[2]:.3f})"
    assert float(state.metrics["grasped"]) == 1.0, backend
    assert float(state.metrics["physics_overflow"]) == 0.0, backend
    result[backend] = cube
  np.testing.assert_allclose(result["warp"], result["native"], atol=5e-3)


def _rollout(batched, steps):
  n = batched.num_envs

  def rollout(key):
    state = batched.reset(key)

    def body(state, k):
      action = jax.random.uniform(k, (n, batched.action_size), minval=-1.0, maxval=1.0)
      nxt = batched.step(state, action)
      return nxt, (nxt.obs, nxt.done, nxt.data.qpos, nxt.metrics["physics_overflow"])

    return jax.lax.scan(body, state, jax.random.split(key, steps))

  return rollout


def test_batched_auto_reset_and_nested_vmap():
  env = mjx_envs.make(TASK, backend="warp", episode_length=4, max_worlds=8)
  batched = mjx_envs.BatchedEnv(env, 4)
  _, (obs, done, qpos, overflow) = jax.jit(_rollout(batched, 12))(jax.random.key(4))
  obs, done = np.asarray(obs), np.asarray(done)
  assert np.all(np.isfinite(obs)) and not np.asarray(overflow).any()
  assert done.sum() == 4 * 3  # every episode ends by its time limit
  cubes = {tuple(np.round(obs[t, e, 32:35], 5)) for t, e in zip(*np.nonzero(done))}
  assert len(cubes) == int(done.sum())  # a fresh random cube after every reset
  # Two runs vmapped around the BatchedEnv (8 worlds share the buffer) = each run alone.
  keys = jax.random.split(jax.random.key(9), 2)
  nested = jax.jit(jax.vmap(_rollout(batched, 6)))(keys)
  single = jax.jit(_rollout(batched, 6))
  for i in range(2):
    np.testing.assert_allclose(np.asarray(nested[1][2][i]), np.asarray(single(keys[i])[1][2]), atol=1e-5)


def test_too_small_contact_budget_is_reported():
  env = mjx_envs.make(TASK, backend="warp", contacts_per_world=1, max_worlds=2)
  state = jax.vmap(env.reset)(jax.random.split(jax.random.key(0), 2))
  nxt = jax.jit(jax.vmap(env.step))(state, jnp.zeros((2, 8)))  # the resting cube makes 4 contacts
  assert np.all(np.asarray(nxt.metrics["physics_overflow"]) == 1.0)
  assert np.all(np.asarray(nxt.done) == 1.0) and np.all(np.asarray(nxt.reward) == 0.0)
  ok = mjx_envs.make(TASK, backend="warp", max_worlds=2)
  fine = jax.jit(jax.vmap(ok.step))(jax.vmap(ok.reset)(jax.random.split(jax.random.key(0), 2)),
                                    jnp.zeros((2, 8)))
  assert np.all(np.asarray(fine.metrics["physics_overflow"]) == 0.0)


def test_batched_env_larger_than_the_buffers_is_refused():
  env = mjx_envs.make(TASK, backend="warp", max_worlds=2)
  with pytest.raises(ValueError, match="max_worlds"):
    mjx_envs.BatchedEnv(env, 4)


def _warp_sweep(out, **task_options):
  import ppo  # pylint: disable=import-outside-toplevel

  options = dict(backend="warp", episode_length=4, **task_options)
  return ppo.SweepConfig(
      task=TASK, out=out, ent_coefs=(0.0, 0.01), seeds=1, total_steps=4 * 8, updates_per_chunk=1,
      eval_episodes=3, tensorboard=False, task_options=options,
      ppo=ppo.PPOConfig(num_envs=4, n_steps=8, n_epochs=1, num_minibatches=2))


def test_sweep_trains_on_warp_and_records_the_physics(tmp_path):
  import ppo  # pylint: disable=import-outside-toplevel

  result = ppo.run_sweep(_warp_sweep(tmp_path / "ok"), progress=False)
  record = json.loads((tmp_path / "ok" / "config.json").read_text())
  # 2 runs x max(4 envs, 3 eval episodes) worlds share the contact buffer; the backend is recorded.
  assert record["physics"]["backend"] == "warp" and record["physics"]["max_worlds"] == 8
  assert np.all(result.metrics["charts/physics_overflow"] == 0)
  assert np.all(np.isfinite(result.metrics["losses/value_loss"]))
  assert all(0.0 <= e["eval_success_rate"] <= 1.0 for e in result.summary)


def test_sweep_stops_on_a_contact_overflow(tmp_path):
  import ppo  # pylint: disable=import-outside-toplevel

  with pytest.raises(RuntimeError, match="contacts_per_world=1"):
    ppo.run_sweep(_warp_sweep(tmp_path / "overflow", contacts_per_world=1), progress=False)
