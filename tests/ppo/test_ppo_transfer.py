"""Curriculum transfer: a policy widened to a longer observation acts as the source did on the shared
entries; the sweep starts every run from it; incompatible policies are refused by name."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import ppo
from ppo import normalization, transfer

HIDDEN = (16, 16)


def _policy(observation_size, key, action_size=3, hidden=HIDDEN, count=1e6):
  config = ppo.PPOConfig(hidden_sizes=hidden)
  networks = ppo.make_networks(config, action_size)
  params = networks.init(jax.random.PRNGKey(key), observation_size, -0.7)
  rng = np.random.default_rng(key)
  # Non-trivial weights everywhere (the init's output layer is nearly zero).
  params = jax.tree.map(lambda x: jnp.asarray(rng.normal(size=x.shape), jnp.float32), params)
  stats = normalization.RunningStats(jnp.asarray(rng.normal(size=observation_size), jnp.float32),
                                     jnp.asarray(rng.uniform(0.5, 2.0, observation_size), jnp.float32),
                                     jnp.float32(count))
  meta = {"action_size": action_size, "observation_size": observation_size}
  return ppo.Policy(networks, params, stats, config, meta)


def test_widened_policy_acts_as_the_source_on_the_shared_entries():
  source, fresh = _policy(5, key=0), _policy(9, key=1)
  runs = 2
  batched = jax.tree.map(lambda x: jnp.stack([x] * runs), fresh.params)
  first_stats = normalization.RunningStats(jnp.stack([fresh.obs_stats.mean] * runs),
                                           jnp.stack([fresh.obs_stats.var] * runs), jnp.full((runs,), 128.0))
  params, stats = transfer.warm_start(batched, first_stats, source, max_count=1000.0)
  obs = jnp.asarray(np.random.default_rng().normal(size=(11, 9)) * 3, jnp.float32)
  for r in range(runs):
    run = jax.tree.map(lambda x, r=r: jnp.asarray(x[r]), params)
    mean, log_std = fresh.networks.policy(run, obs)
    ref_mean, ref_log_std = source.networks.policy(source.params, obs[:, :5])  # the source, on its entries
    np.testing.assert_allclose(mean, ref_mean, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(log_std, ref_log_std)
    np.testing.assert_allclose(fresh.networks.value(run, obs), source.networks.value(source.params, obs[:, :5]),
                               rtol=1e-5, atol=1e-5)
    # The shared entries' statistics are the source's, the new ones the fresh run's; the count is capped.
    np.testing.assert_allclose(stats.mean[r, :5], source.obs_stats.mean)
    np.testing.assert_allclose(stats.var[r, 5:], fresh.obs_stats.var[5:])
    assert stats.count[r] == 1000.0


@pytest.mark.parametrize("change,match", [
    ({"observation_size": 12}, "longer than this task's"),
    ({"action_size": 2}, "action_size"),
    ({"hidden": (16, 8)}, "hidden_sizes"),
])
def test_incompatible_policy_is_rejected(change, match):
  kw = {"observation_size": 9, "action_size": 3, "hidden": HIDDEN, **change}
  source = _policy(kw["observation_size"], 0, kw["action_size"], kw["hidden"])
  with pytest.raises(ValueError, match=match):
    transfer.check_compatible(source, 9, 3, ppo.PPOConfig(hidden_sizes=HIDDEN))


@pytest.mark.slow
def test_sweep_starts_every_run_from_the_saved_policy(tmp_path):
  """A point_reach policy trained to success starts a new sweep: its first update already succeeds,
  where a fresh sweep's does not."""
  base = ppo.SweepConfig(task="point_reach", learning_rates=(1e-3,), seeds=2, total_steps=16 * 50,
                         updates_per_chunk=1, ppo=ppo.PPOConfig(num_envs=16, num_minibatches=8),
                         tensorboard=False)
  ppo.run_sweep(dataclasses.replace(base, out=tmp_path / "source", total_steps=80_000), progress=False)
  fresh = ppo.run_sweep(dataclasses.replace(base, out=tmp_path / "fresh"), progress=False)
  warm = ppo.run_sweep(dataclasses.replace(base, out=tmp_path / "warm", init_policy=str(tmp_path / "source")),
                       progress=False)
  first = lambda result: result.metrics["charts/success_rate"][0, :, 0]
  assert np.all(first(fresh) < 0.3), first(fresh)
  assert np.all(first(warm) > 0.8), first(warm)
