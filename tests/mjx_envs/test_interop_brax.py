"""Brax interop both ways: our PPO on an env that ships with Brax (`fast`, against its closed-form
optimum), and Brax's PPO trainer on our task (`point_reach`, against the NumPy model)."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from brax import envs as brax_envs

import mjx_envs
import ppo
from ppo.evaluate import episode_statistics
from mjx_envs.interop.brax_env import (BraxEnv, FromBrax, brax_trainer_compat,
                                       require_brax_trainer, wrap_for_training)
from point_reach_reference import OPTIONS, point_reach_step

FAST_LENGTH = 20


def fast_return(accelerate: np.ndarray) -> float:
  """Brax's `fast` by hand: velocity += dt where the action is > 0, position += dt * velocity,
  reward = position; the return of one episode of [T] accelerations in {0, 1} (or their means)."""
  dt, vel, pos, total = 0.02, 0.0, 0.0, 0.0
  for a in accelerate:
    vel += dt * a
    pos += dt * vel
    total += pos
  return total


def test_from_brax_steps_brax_env_with_a_time_limit():
  env = FromBrax(brax_envs.get_environment("fast"), episode_length=FAST_LENGTH)
  assert (env.observation_size, env.action_size) == (2, 1)
  rng = np.random.default_rng()
  actions = rng.uniform(-1, 1, (FAST_LENGTH, 1)).astype(np.float32)
  state = env.reset(jax.random.PRNGKey(int(rng.integers(2**31))))
  step = jax.jit(env.step)
  total = 0.0
  for t, action in enumerate(actions):
    state = step(state, jnp.asarray(action))
    total += float(state.reward)
    assert float(state.done) == float(state.truncated) == float(t == FAST_LENGTH - 1)
    assert float(state.metrics["success"]) == 0.0  # `fast` has no success metric
  np.testing.assert_allclose(total, fast_return(actions[:, 0] > 0), rtol=1e-4)
  with pytest.raises(ValueError, match="no metric"):
    FromBrax(brax_envs.get_environment("fast"), FAST_LENGTH, success_metric="solved")


def test_our_ppo_trains_brax_fast_to_its_optimum():
  """Eight seeds in one program (a run's deterministic policy reaches the optimum in about two
  runs of three after 20 updates): the best reaches it, and they do far better than chance."""
  env = FromBrax(brax_envs.get_environment("fast"), episode_length=FAST_LENGTH)
  trainer = ppo.make_train(env, ppo.PPOConfig(num_envs=16, n_steps=FAST_LENGTH, num_minibatches=4),
                           total_steps=16 * FAST_LENGTH * 20)
  hparams = ppo.HParams(learning_rate=1e-3)
  keys = jax.random.split(jax.random.PRNGKey(int(np.random.default_rng().integers(2**31))), 8)

  def train_and_evaluate(key):
    state, metrics = trainer.train(key, hparams)
    policy = ppo.Policy(trainer.networks, state.params, state.obs_stats, trainer.config, {})
    stats = episode_statistics(env, policy.act, jax.random.fold_in(key, 1), 4)
    return metrics["charts/episode_return"][0], stats["mean_return"]

  first, deterministic = map(np.asarray, jax.jit(jax.vmap(train_and_evaluate))(keys))
  best = fast_return(np.ones(FAST_LENGTH))  # always accelerating: 0.616
  chance = fast_return(np.full(FAST_LENGTH, 0.5))  # accelerating half the time: 0.308
  assert first.mean() < 0.8 * best, first
  np.testing.assert_allclose(deterministic.max(), best, rtol=1e-3)
  assert deterministic.mean() > chance + 0.1, deterministic


def test_wrap_for_training_fresh_resets_and_episode_info_match_the_reference():
  """The batched env Brax's trainer gets: done at termination or the time limit, `truncation`
  only at the latter, `steps` and episode sums restarting, fresh random episodes after a reset."""
  length, num_envs = OPTIONS["episode_length"], 5
  env = BraxEnv("point_reach", **OPTIONS)
  with brax_trainer_compat():
    batched = wrap_for_training(env, episode_length=length)
  rng = np.random.default_rng()
  keys = jax.random.split(jax.random.PRNGKey(int(rng.integers(2**31))), num_envs)
  state = jax.jit(batched.reset)(keys)
  step = jax.jit(batched.step)
  obs, steps, sums = np.asarray(state.obs), np.zeros(num_envs), np.zeros(num_envs)
  ends = np.zeros(2, int)  # terminations, truncations
  for _ in range(3 * length):
    action = np.clip(obs[:, 2:] * 10 + rng.normal(0, 0.5, (num_envs, 2)), -1, 1)
    want_obs, want_reward, success = point_reach_step(obs, action)
    state = step(state, jnp.asarray(action, jnp.float32))
    steps, sums = steps + 1, sums + want_reward
    time_limit = ~success & (steps == length)
    done = success | time_limit
    np.testing.assert_array_equal(np.asarray(state.done), done)
    np.testing.assert_array_equal(np.asarray(state.info["truncation"]), time_limit)
    np.testing.assert_array_equal(np.asarray(state.info["steps"]), steps)
    np.testing.assert_allclose(state.info["episode_metrics"]["sum_reward"], sums, atol=1e-4)
    np.testing.assert_allclose(state.info["episode_metrics"]["success"], success, atol=0)
    obs = np.asarray(state.obs)
    np.testing.assert_allclose(obs[~done], want_obs[~done], atol=1e-5)
    for i in np.flatnonzero(done):
      assert not np.allclose(obs[i], want_obs[i], atol=1e-3)  # a fresh episode, not a cached one
    steps[done], sums[done] = 0, 0
    ends += success.sum(), time_limit.sum()
  assert ends.min() > 0


def test_wrap_for_training_says_what_it_needs(monkeypatch):
  env = BraxEnv("point_reach", episode_length=4)
  monkeypatch.delattr(jax, "device_put_replicated", raising=False)
  with pytest.raises(RuntimeError, match="brax_trainer_compat"):
    wrap_for_training(env, episode_length=4)
  with brax_trainer_compat():
    require_brax_trainer()
    with pytest.raises(ValueError, match="episode_length=5"):
      wrap_for_training(env, episode_length=5)
    with pytest.raises(ValueError, match="action_repeat"):
      wrap_for_training(env, episode_length=4, action_repeat=2)
    with pytest.raises(ValueError, match="BraxEnv"):
      wrap_for_training(brax_envs.get_environment("fast"), episode_length=4)
  assert not hasattr(jax, "device_put_replicated")  # the block leaves JAX as it found it


def test_brax_ppo_trains_our_task():
  """`brax.training.agents.ppo.train` on our point_reach, a tiny budget: the deterministic policy's
  evaluation return rises from the untrained one's."""
  from brax.training.agents.ppo import networks as brax_networks
  from brax.training.agents.ppo import train as brax_ppo

  env = BraxEnv("point_reach", episode_length=20)
  evals = []
  with brax_trainer_compat():
    brax_ppo.train(
        environment=env, wrap_env_fn=wrap_for_training, episode_length=env.episode_length,
        num_timesteps=1000, num_envs=16, batch_size=16, num_minibatches=4, unroll_length=10,
        num_updates_per_batch=2, learning_rate=3e-3, num_evals=2, num_eval_envs=16,
        deterministic_eval=True, seed=int(np.random.default_rng().integers(2**16)),
        network_factory=functools.partial(brax_networks.make_ppo_networks,
                                          policy_hidden_layer_sizes=(32, 32),
                                          value_hidden_layer_sizes=(32, 32)),
        progress_fn=lambda step, metrics: evals.append(
            (step, float(metrics["eval/episode_reward"]), float(metrics["eval/episode_success"]))),
    )
  (_, before, _), (steps, after, _) = evals
  assert steps >= 1000
  assert after > before + 2.0, evals


def test_brax_env_step_updates_the_metrics_wrappers_added(rng):
  """A metric a Brax wrapper put into the state (EvalWrapper: `reward`) survives the step, and the task's
  metrics are those of our step (issue 17, item 4: BraxEnv.step replaced state.metrics)."""
  env = BraxEnv("point_reach", **OPTIONS)
  state = env.reset(jax.random.PRNGKey(int(rng.integers(2**31))))
  marker = float(rng.normal())
  state.metrics["reward"] = jnp.float32(marker)
  state.metrics["wrapper_count"] = jnp.float32(3.0)
  action = jnp.asarray(rng.uniform(-1, 1, 2), jnp.float32)
  stepped = jax.jit(env.step)(state, action)
  ours = env.task.step(mjx_envs.State(state.pipeline_state["data"], state.obs, state.reward, state.done,
                                      jnp.zeros(()), {}, state.pipeline_state["info"]), action)
  assert set(stepped.metrics) == set(ours.metrics) | {"reward", "wrapper_count"}
  # The jitted step against the task's eager one: float32 arithmetic in another order (CI's fresh
  # clone of 2026-12-23 saw `progress` 1.08e-6 apart relatively, past the 1e-6 this test had).
  for key, value in ours.metrics.items():
    np.testing.assert_allclose(stepped.metrics[key], value, rtol=1e-5, atol=1e-7, err_msg=key)
  assert float(stepped.metrics["wrapper_count"]) == 3.0
  assert float(stepped.metrics["reward"]) == pytest.approx(marker)  # left to the wrapper that owns it


def test_brax_ppo_trains_our_task_with_its_default_wrapping():
  """Brax's PPO with its own wrappers (Vmap, Episode, AutoReset; EvalWrapper in its evaluator) and no
  wrap_env_fn: it failed inside a scan, the step dropping EvalWrapper's `reward` metric."""
  from brax.training.agents.ppo import networks as brax_networks
  from brax.training.agents.ppo import train as brax_ppo

  env = BraxEnv("point_reach", episode_length=20)
  evals = []
  with brax_trainer_compat():
    brax_ppo.train(
        environment=env, episode_length=env.episode_length,
        num_timesteps=640, num_envs=16, batch_size=16, num_minibatches=4, unroll_length=10,
        num_updates_per_batch=1, learning_rate=3e-3, num_evals=2, num_eval_envs=8,
        seed=int(np.random.default_rng().integers(2**16)),
        network_factory=functools.partial(brax_networks.make_ppo_networks, policy_hidden_layer_sizes=(16,),
                                          value_hidden_layer_sizes=(16,)),
        progress_fn=lambda step, metrics: evals.append(
            (step, float(metrics["eval/episode_reward"]), float(metrics["eval/episode_success"]))),
    )
  assert len(evals) == 2 and evals[-1][0] >= 640
  for _, reward, success in evals:
    assert np.isfinite(reward) and 0.0 <= success <= 1.0  # an episode succeeds at most once
