"""The Gymnasium adapters against Gymnasium's own API checker and a NumPy model of `point_reach`
(an independent reference for every step: dynamics, reward, terminated/truncated, auto-reset)."""

import gymnasium  # in the [test] extra, so that CI exercises the adapter
import numpy as np
import pytest

from mjx_envs.interop.gym_env import GymEnv, GymVectorEnv
from mjx_envs.tasks import point_reach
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
    if done.any():
      np.testing.assert_array_equal(infos["_final_obs"], done)
      np.testing.assert_array_equal(infos["_final_info"], done)
      np.testing.assert_array_equal(infos["final_info"]["is_success"][done], success[done])
    else:
      assert "final_obs" not in infos and "final_info" not in infos  # as Gymnasium's SyncVectorEnv
    # Finished envs: the reference's next observation is the final one, and a fresh episode
    # starts (a new random target); the others continue as the reference says.
    for i in np.flatnonzero(done):
      np.testing.assert_allclose(infos["final_obs"][i], want_obs[i], atol=1e-5)
      assert not np.allclose(obs[i], want_obs[i], atol=1e-3)
    np.testing.assert_allclose(obs[~done], want_obs[~done], atol=1e-5)
    if not done.all():
      np.testing.assert_array_equal(infos["_is_success"], ~done)  # finished envs: their reset's (empty) info
      np.testing.assert_array_equal(infos["is_success"][~done], success[~done])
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


# point_reach where one step of action (target - pos) / MAX_SPEED lands on the target and action 0 stays
# put: which envs end, and how, is the same whatever the random targets, so that our vector env and
# Gymnasium's SyncVectorEnv over GymEnvs (its own reference implementation) can be run side by side.
MAX_SPEED, LENGTH = 4.0, 5
STEERED = {"episode_length": LENGTH, "max_speed": MAX_SPEED, "success_radius": 1e-3}


def _steered_actions(obs, t, resetting=None):
  """Env 0 never reaches (time limit); env i > 0 jumps to its target every (i + 2)-th step."""
  reach = np.array([i > 0 and t % (i + 2) == i for i in range(len(obs))])
  return np.where(reach[:, None], obs[:, 2:] / MAX_SPEED, 0.0).astype(np.float32)


def _assert_same_infos(got, want, where):
  assert sorted(got) == sorted(want), where
  for key, value in want.items():
    if isinstance(value, dict):
      _assert_same_infos(got[key], value, f"{where}/{key}")
    elif key == "final_obs":
      assert got[key].dtype == object and [x is None for x in got[key]] == [x is None for x in value], where
      for g in got[key][[x is not None for x in value]]:
        assert g.dtype == np.float32 and g.shape == (4,), where
    else:
      assert got[key].dtype == value.dtype and got[key].shape == value.shape, (where, key)
      if key.startswith("_") or key in ("success", "is_success", "success_bonus"):
        np.testing.assert_array_equal(got[key], value, err_msg=f"{where} {key}")


@pytest.mark.parametrize("mode", [gymnasium.vector.AutoresetMode.SAME_STEP, gymnasium.vector.AutoresetMode.NEXT_STEP])
def test_vector_env_follows_gymnasiums_sync_vector_env(mode):
  """Episode ends, observations, rewards and every info key and mask (final_obs, final_info, _final_info
  under SAME_STEP; the reset step under NEXT_STEP) as Gymnasium's SyncVectorEnv gives them, and the
  observations against the NumPy model (issue 17, item 3: no final_info, and no NEXT_STEP mode)."""
  num_envs, config = 4, point_reach.PointReachConfig(**STEERED)
  ours = GymVectorEnv("point_reach", num_envs, autoreset_mode=mode, **STEERED)
  assert ours.metadata["autoreset_mode"] == mode
  reference = gymnasium.vector.SyncVectorEnv([lambda: GymEnv("point_reach", **STEERED)] * num_envs,
                                             autoreset_mode=mode)
  seed = int(np.random.default_rng().integers(2**31))
  obs, info = ours.reset(seed=seed)
  ref_obs, ref_info = reference.reset(seed=seed)
  assert info == ref_info == {}
  resetting = np.zeros(num_envs, bool)
  ends = np.zeros(2, int)
  for t in range(4 * LENGTH):
    action, ref_action = _steered_actions(obs, t), _steered_actions(ref_obs, t)
    want_obs, want_reward, _ = point_reach_step(obs, action, config)
    obs_before = obs
    obs, reward, terminated, truncated, infos = ours.step(action)
    ref_obs, ref_reward, ref_terminated, ref_truncated, ref_infos = reference.step(ref_action)
    np.testing.assert_array_equal(terminated, ref_terminated, err_msg=f"step {t}")
    np.testing.assert_array_equal(truncated, ref_truncated, err_msg=f"step {t}")
    assert reward.dtype == ref_reward.dtype and obs.dtype == ref_obs.dtype
    _assert_same_infos(infos, ref_infos, f"step {t}")
    done = terminated | truncated
    stepped = ~resetting
    np.testing.assert_allclose(reward[stepped], want_reward[stepped], atol=1e-4)
    if mode == gymnasium.vector.AutoresetMode.SAME_STEP:
      for i in np.flatnonzero(done):
        np.testing.assert_allclose(infos["final_obs"][i], want_obs[i], atol=1e-5)
      np.testing.assert_allclose(obs[~done], want_obs[~done], atol=1e-5)
    else:
      np.testing.assert_allclose(obs[stepped], want_obs[stepped], atol=1e-5)  # ending steps: the last obs
      assert (reward[resetting] == 0).all() and (ref_reward[resetting] == 0).all()
      for i in np.flatnonzero(resetting):  # a new episode's first observation (a new random target)
        assert not np.allclose(obs[i], obs_before[i], atol=1e-3)
      resetting = done
    ends += terminated.sum(), truncated.sum()
  assert ends.min() > 0


def test_gymnasium_vector_wrappers_take_the_vector_env():
  """RecordEpisodeStatistics counts the episodes SyncVectorEnv gives it in either mode, and the
  stateful observation wrappers (NEXT_STEP only in Gymnasium 1.x) take the NEXT_STEP env."""
  from gymnasium.wrappers import vector as vector_wrappers

  counts = {}
  for mode in (gymnasium.vector.AutoresetMode.SAME_STEP, gymnasium.vector.AutoresetMode.NEXT_STEP):
    venvs = {"ours": GymVectorEnv("point_reach", 3, autoreset_mode=mode, **STEERED),
             "gymnasium": gymnasium.vector.SyncVectorEnv([lambda: GymEnv("point_reach", **STEERED)] * 3,
                                                         autoreset_mode=mode)}
    for name, venv in venvs.items():
      stats = vector_wrappers.RecordEpisodeStatistics(venv)
      obs, _ = stats.reset(seed=0)
      for t in range(3 * LENGTH):
        obs, *_ = stats.step(_steered_actions(obs, t))
      counts[mode, name] = (stats.episode_count, sorted(stats.length_queue))
    assert counts[mode, "ours"] == counts[mode, "gymnasium"] and counts[mode, "ours"][0] > 0
  normalized = vector_wrappers.NormalizeObservation(
      GymVectorEnv("point_reach", 3, autoreset_mode=gymnasium.vector.AutoresetMode.NEXT_STEP, **STEERED))
  obs, _ = normalized.reset(seed=0)
  for t in range(2 * LENGTH):
    obs, *_ = normalized.step(np.zeros((3, 2), np.float32))
  assert np.isfinite(obs).all()
  with pytest.raises(ValueError, match="autoreset_mode must be"):
    GymVectorEnv("point_reach", 3, autoreset_mode="Disabled")


def _other_shapes(shape, rng):
  """Shapes with as many entries as `shape` but not `shape` (what a reshape would silently accept)."""
  size = int(np.prod(shape))
  shapes = {(size,), (1, size), (size, 1), (1,) + tuple(shape), tuple(shape) + (1,), tuple(shape)[::-1]}
  shapes.discard(tuple(shape))
  return [s for s in sorted(shapes) if rng.random() < 0.8] or [(1, size)]


def test_gym_env_refuses_an_action_of_another_shape(rng):
  """Issue 35, item 3: GymEnv.step flattened (2, 4) and (1, 8) actions, which the core env refuses;
  the refused step leaves the episode where it was (the next step matches the NumPy model)."""
  panda = GymEnv("reach_random_cube", backend="native")
  panda.reset(seed=0)
  for shape in ((2, 4), (1, 8), (8, 1)):
    with pytest.raises(ValueError, match=r"action must have shape \(8,\)"):
      panda.step(np.zeros(shape, np.float32))
  env = GymEnv("point_reach", **OPTIONS)
  obs, _ = env.reset(seed=int(rng.integers(2**31)))
  for shape in _other_shapes((2,), rng):
    with pytest.raises(ValueError, match=rf"action must have shape \(2,\), got \({shape[0]},"):
      env.step(rng.uniform(-1, 1, shape).astype(np.float32))
  action = rng.uniform(-1, 1, 2).astype(np.float32)
  want_obs, _, _ = point_reach_step(obs, action)
  np.testing.assert_allclose(env.step(action)[0], want_obs, atol=1e-5)


@pytest.mark.parametrize("mode", [gymnasium.vector.AutoresetMode.SAME_STEP, gymnasium.vector.AutoresetMode.NEXT_STEP])
def test_vector_env_refuses_actions_of_another_shape(rng, mode):
  num_envs = int(rng.integers(2, 5))
  venv = GymVectorEnv("point_reach", num_envs, autoreset_mode=mode, **OPTIONS)
  obs, _ = venv.reset(seed=int(rng.integers(2**31)))
  for shape in _other_shapes((num_envs, 2), rng):
    with pytest.raises(ValueError, match=rf"actions must have shape \({num_envs}, 2\) \(num_envs, action_size\)"):
      venv.step(np.zeros(shape, np.float32))
  action = rng.uniform(-1, 1, (num_envs, 2)).astype(np.float32)
  want_obs, _, _ = point_reach_step(obs, action)
  obs, _, terminated, truncated, _ = venv.step(action)
  np.testing.assert_allclose(obs[~(terminated | truncated)], want_obs[~(terminated | truncated)], atol=1e-5)
