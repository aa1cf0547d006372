"""The Gymnasium adapters against Gymnasium's own API checker and a NumPy model of `point_reach`
(an independent reference for every step: dynamics, reward, terminated/truncated, auto-reset)."""

import gymnasium  # in the [test] extra, so that CI exercises the adapter
import numpy as np
import pytest

import ppo  # noqa: F401  (registers point_reach)
from mjx_envs.interop.gym_env import GymEnv, GymVectorEnv
from point_reach_reference import OPTIONS, point_reach_step

EPISODE_LENGTH = OPTIONS["episode_length"]


@pytest.mark.filterwarnings("ignore:.*infinity")  # unbounded observations, as MuJoCo's own envs
def test_gym_env_passes_gymnasiums_checker_on_a_panda_task():
  from gymnasium.utils.env_checker import check_env

  env = GymEnv("reach_random_cube", backend="native", episode_length=3)
  check_env(env, skip_render_check=True)  # spaces, dtypes, seeding determinism, step API
  obs, _ = env.reset(seed=int(np.random.default_rng().integers(2**31)))
  assert obs.shape == (38,) and obs.dtype == np.float32 and obs.flags.writeable
  for t in range(3):
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    assert isinstance(reward, float) and not terminated
    assert truncated == (t == 2)
    assert {"success", "is_success", "gripper_to_cube"} <= set(info)


def test_gym_env_steps_match_the_numpy_reference():
  env = GymEnv("point_reach", **OPTIONS)
  rng = np.random.default_rng()
  obs, _ = env.reset(seed=int(rng.integers(2**31)))
  for t in range(EPISODE_LENGTH):
    action = rng.uniform(-1.5, 1.5, 2).astype(np.float32)  # out of range: the task clips
    want_obs, want_reward, success = point_reach_step(obs, action)
    obs, reward, terminated, truncated, info = env.step(action)
    np.testing.assert_allclose(obs, want_obs, atol=1e-5)
    np.testing.assert_allclose(reward, want_reward, atol=1e-4)
    assert terminated == bool(success) and info["is_success"] == bool(success)
    assert truncated == (not success and t == EPISODE_LENGTH - 1)
    if terminated:
      break
  with pytest.raises(RuntimeError, match="reset"):
    GymEnv("point_reach").step(np.zeros(2))


def test_vector_env_same_step_autoreset_matches_the_numpy_reference():
  num_envs = 5
  venv = GymVectorEnv("point_reach", num_envs=num_envs, **OPTIONS)
  assert venv.metadata["autoreset_mode"] == gymnasium.vector.AutoresetMode.SAME_STEP
  assert venv.action_space.shape == (num_envs, 2)
  assert venv.single_observation_space.shape == (4,)
  rng = np.random.default_rng()
  obs, _ = venv.reset(seed=int(rng.integers(2**31)))
  steps = np.zeros(num_envs, int)
  ends = np.zeros(2, int)  # terminations, truncations
  for _ in range(3 * EPISODE_LENGTH):
    # Mostly towards the target, so that some episodes terminate and others are truncated.
    action = np.clip(obs[:, 2:] * 10 + rng.normal(0, 0.5, (num_envs, 2)), -1, 1)
    want_obs, want_reward, success = point_reach_step(obs, action)
    obs, reward, terminated, truncated, infos = venv.step(action)
    steps += 1
    done = terminated | truncated
    np.testing.assert_array_equal(terminated, success)
    np.testing.assert_array_equal(truncated, ~success & (steps == EPISODE_LENGTH))
    np.testing.assert_allclose(reward, want_reward, atol=1e-4)
    np.testing.assert_array_equal(infos["_final_obs"], done)
    # Finished envs: the reference's next observation is the final one, and a fresh episode
    # starts (a new random target); the others continue as the reference says.
    np.testing.assert_allclose(infos["final_obs"][done], want_obs[done], atol=1e-5)
    np.testing.assert_allclose(obs[~done], want_obs[~done], atol=1e-5)
    for i in np.flatnonzero(done):
      assert not np.allclose(obs[i], want_obs[i], atol=1e-3)
    np.testing.assert_array_equal(infos["is_success"], success)
    steps[done] = 0
    ends += terminated.sum(), truncated.sum()
  assert ends.min() > 0  # the loop exercised both kinds of end and their auto-resets
  with pytest.raises(ValueError, match="shape"):
    venv.step(np.zeros((num_envs + 1, 2)))


def test_vector_env_reset_seed_is_deterministic():
  venv = GymVectorEnv("point_reach", num_envs=3)
  seed = int(np.random.default_rng().integers(2**31))
  a, _ = venv.reset(seed=seed)
  b, _ = venv.reset(seed=seed)
  c, _ = venv.reset()
  np.testing.assert_array_equal(a, b)
  assert not np.array_equal(a, c)
  assert len(np.unique(a[:, 0])) == 3  # every env its own initial state
