"""The Stable-Baselines3 `VecEnv` adapter: SB3's step semantics against the NumPy model of
`point_reach`, and SB3's PPO learning through it on a tiny budget (needs the `[sb3]` extra)."""

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from mjx_envs.interop.sb3 import SB3VecEnv  # noqa: E402
import ppo  # noqa: E402
from point_reach_reference import OPTIONS, point_reach_step  # noqa: E402

EPISODE_LENGTH = OPTIONS["episode_length"]


def test_sb3_vec_env_dones_and_terminal_observations_match_the_reference():
  num_envs = 6
  venv = SB3VecEnv("point_reach", num_envs=num_envs, **OPTIONS)
  rng = np.random.default_rng()
  venv.seed(int(rng.integers(2**31)))
  obs = venv.reset()
  assert obs.shape == (num_envs, 4) and venv.action_space.shape == (2,)
  steps = np.zeros(num_envs, int)
  truncations = terminations = 0
  for _ in range(3 * EPISODE_LENGTH):
    action = np.clip(obs[:, 2:] * 10 + rng.normal(0, 0.5, (num_envs, 2)), -1, 1)
    want_obs, want_reward, success = point_reach_step(obs, action)
    obs, reward, dones, infos = venv.step(action)
    steps += 1
    time_limit = ~success & (steps == EPISODE_LENGTH)
    np.testing.assert_array_equal(dones, success | time_limit)
    np.testing.assert_allclose(reward, want_reward, atol=1e-4)
    for i, info in enumerate(infos):
      assert info["is_success"] == bool(success[i])
      if dones[i]:
        np.testing.assert_allclose(info["terminal_observation"], want_obs[i], atol=1e-5)
        assert info["TimeLimit.truncated"] == bool(time_limit[i])  # SB3 bootstraps only there
      else:
        assert "terminal_observation" not in info
        np.testing.assert_allclose(obs[i], want_obs[i], atol=1e-5)
    steps[dones] = 0
    truncations += time_limit.sum()
    terminations += success.sum()
  assert truncations > 0 and terminations > 0
  assert venv.get_attr("episode_length") == [EPISODE_LENGTH] * num_envs


@pytest.mark.slow  # 5 s on an idle 2-core machine, minutes on a loaded one (torch updates)
def test_sb3_ppo_learns_point_reach_on_a_tiny_budget():
  from stable_baselines3 import PPO
  from stable_baselines3.common.evaluation import evaluate_policy
  from stable_baselines3.common.vec_env import VecMonitor

  venv = VecMonitor(SB3VecEnv("point_reach", num_envs=16, episode_length=20))
  seed = int(np.random.default_rng().integers(2**16))
  model = PPO("MlpPolicy", venv, n_steps=20, batch_size=80, seed=seed)  # SB3's 2 x 64 tanh MLP
  before, _ = evaluate_policy(model, venv, n_eval_episodes=32, deterministic=True)
  model.learn(10_000)
  after, _ = evaluate_policy(model, venv, n_eval_episodes=32, deterministic=True)
  # The return is 10 x the distance closed (+1 on success); the arena's distances are ~1.
  assert after > before + 3.0, (before, after)


def test_ppo_kwargs_build_sb3s_ppo_with_our_settings():
  import jax
  from stable_baselines3 import PPO

  from mjx_envs.interop import sb3

  config = ppo.PPOConfig(num_envs=6, n_steps=10, n_epochs=3, num_minibatches=5, hidden_sizes=(32, 16))
  hparams = ppo.HParams(ent_coef=0.01, clip_range=0.1, log_std_init=-0.5, learning_rate=1e-3)
  venv = sb3.make_vec_env("point_reach", config, episode_length=10)
  model = PPO("MlpPolicy", venv, **sb3.ppo_kwargs(config, hparams, episode_length=10))
  assert (model.n_steps, model.batch_size, model.n_epochs) == (10, 12, 3)  # 6 * 10 / 5
  assert model.ent_coef == 0.01 and model.clip_range(1.0) == 0.1 and model.clip_range_vf is None
  ours = ppo.make_networks(config, 2).init(jax.random.PRNGKey(0), 4, -0.5)
  ours_sizes = sorted(x.size for x in jax.tree.leaves(ours))
  theirs = {k: v.detach().numpy() for k, v in model.policy.state_dict().items()}
  assert sorted(v.size for v in theirs.values()) == ours_sizes  # the same two MLPs and log-std
  np.testing.assert_allclose(theirs["log_std"], -0.5)
  with pytest.raises(ValueError, match="reward_scales"):
    sb3.ppo_kwargs(config, ppo.HParams(reward_scale=0.01), episode_length=10)
