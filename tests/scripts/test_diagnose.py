"""scripts/diagnose.py on a saved policy of an easier task: it acts on the first entries of the task's
longer observation, as the policy widened by `--init-from` (`ppo.transfer`) does, and a policy whose
observation is longer than the task's is refused by name."""

import importlib.util
import pathlib
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import ppo
from ppo import normalization, transfer

ROOT = pathlib.Path(__file__).resolve().parents[2]


def _diagnose():
  spec = importlib.util.spec_from_file_location("diagnose_cli", ROOT / "scripts/diagnose.py")
  module = importlib.util.module_from_spec(spec)
  sys.modules[spec.name] = module
  spec.loader.exec_module(module)
  return module


def _policy(observation_size, rng, action_size=3):
  config = ppo.PPOConfig(hidden_sizes=(16, 16))
  networks = ppo.make_networks(config, action_size)
  params = networks.init(jax.random.PRNGKey(0), observation_size, -0.7)
  params = jax.tree.map(lambda x: jnp.asarray(rng.normal(size=x.shape), jnp.float32), params)
  stats = normalization.RunningStats(jnp.asarray(rng.normal(size=observation_size), jnp.float32),
                                     jnp.asarray(rng.uniform(0.5, 2.0, observation_size), jnp.float32),
                                     jnp.float32(1e4))
  return ppo.Policy(networks, params, stats, config, {"action_size": action_size,
                                                       "observation_size": observation_size})


def test_a_shorter_policy_acts_as_its_widened_self(rng):
  source, wide = _policy(5, rng), _policy(9, rng)
  widened = type(wide.params)(actor=transfer.widen_inputs(source.params.actor, wide.params.actor),
                              critic=transfer.widen_inputs(source.params.critic, wide.params.critic),
                              log_std=source.params.log_std)
  stats = normalization.RunningStats(jnp.concatenate([source.obs_stats.mean, wide.obs_stats.mean[5:]]),
                                     jnp.concatenate([source.obs_stats.var, wide.obs_stats.var[5:]]),
                                     source.obs_stats.count)
  reference = ppo.Policy(wide.networks, widened, stats, wide.config, wide.meta)
  obs = jnp.asarray(rng.normal(size=(13, 9)) * 3, jnp.float32)
  act = _diagnose().saved_policy_action(source, 9, stochastic=False)
  np.testing.assert_allclose(act(obs, jax.random.PRNGKey(0)), reference.act(obs), rtol=1e-5, atol=1e-6)
  same = _diagnose().saved_policy_action(source, 5, stochastic=False)
  np.testing.assert_allclose(same(obs[:, :5], jax.random.PRNGKey(0)), source.act(obs[:, :5]), rtol=1e-6)


def test_a_longer_policy_is_refused(rng):
  with pytest.raises(ValueError, match=r"--policy: its observation \(9\) is longer than the task's \(5\)"):
    _diagnose().saved_policy_action(_policy(9, rng), 5, stochastic=False)
