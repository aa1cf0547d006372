"""scripts/diagnose.py on a saved policy of an easier task: it acts on the first entries of the task's
longer observation, as the policy widened by `--init-from` (`ppo.transfer.warm_start`) does before
training, deterministic and sampled; a policy that could not be widened so is refused by name."""

import importlib.util
import pathlib
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import ppo
from ppo import normalization, transfer
from ppo.networks import env_action, sample_action

ROOT = pathlib.Path(__file__).resolve().parents[2]


SPEC = importlib.util.spec_from_file_location("diagnose_cli", ROOT / "scripts" / "diagnose.py")
diagnose = importlib.util.module_from_spec(SPEC)
sys.modules[SPEC.name] = diagnose  # dataclasses look their module up
SPEC.loader.exec_module(diagnose)


def _policy(observation_size, rng, action_size=3):
  config = ppo.PPOConfig(hidden_sizes=(16, 16))
  networks = ppo.make_networks(config, action_size)
  params = networks.init(jax.random.PRNGKey(0), observation_size, -0.7)
  # Weights small enough that most actions stay inside the [-1, 1] bounds.
  params = jax.tree.map(lambda x: jnp.asarray(0.3 * rng.normal(size=x.shape), jnp.float32), params)
  stats = normalization.RunningStats(jnp.asarray(rng.normal(size=observation_size), jnp.float32),
                                     jnp.asarray(rng.uniform(0.5, 2.0, observation_size), jnp.float32),
                                     jnp.float32(1e4))
  return ppo.Policy(networks, params, stats, config, {"action_size": action_size,
                                                       "observation_size": observation_size})


def _widened(source, fresh):
  """`source` started in `fresh`'s shapes, as a sweep with --init-from starts its runs."""
  batched = jax.tree.map(lambda x: jnp.stack([x]), fresh.params)
  first = normalization.RunningStats(fresh.obs_stats.mean[None], fresh.obs_stats.var[None], jnp.full((1,), 64.0))
  params, stats = transfer.warm_start(batched, first, source, max_count=1e4)
  unbatch = lambda tree: jax.tree.map(lambda x: jnp.asarray(x[0]), tree)
  return ppo.Policy(fresh.networks, unbatch(params), unbatch(stats), fresh.config, fresh.meta)


def test_a_shorter_policy_acts_as_its_widened_self(rng):
  source, fresh = _policy(5, rng), _policy(9, rng)
  reference = _widened(source, fresh)
  obs = jnp.asarray(rng.normal(size=(13, 9)) * 3, jnp.float32)
  key = jax.random.PRNGKey(int(rng.integers(2**31)))
  act = diagnose.saved_policy_action(source, 9, 3, stochastic=False)
  expected = reference.act(obs)
  assert np.mean(np.abs(expected) < 0.999) > 0.3  # the comparison is not only of clipped bounds
  np.testing.assert_allclose(act(obs, key), expected, rtol=1e-5, atol=1e-6)
  sampled = diagnose.saved_policy_action(source, 9, 3, stochastic=True)
  mean, log_std = reference.networks.policy(reference.params, normalization.normalize(reference.obs_stats, obs))
  np.testing.assert_allclose(sampled(obs, key), env_action(sample_action(key, mean, log_std)[0]),
                             rtol=1e-5, atol=1e-6)
  same = diagnose.saved_policy_action(source, 5, 3, stochastic=False)
  np.testing.assert_allclose(same(obs[:, :5], key), source.act(obs[:, :5]), rtol=1e-6)


@pytest.mark.parametrize("sizes, match", [
    ((9, 5, 3), r"--policy: its observation \(9\) is longer than this task's \(5\)"),
    ((5, 9, 2), r"--policy: action_size 3 != this task's 2"),
])
def test_a_policy_that_transfer_could_not_widen_is_refused(rng, sizes, match):
  saved_size, task_size, task_actions = sizes
  with pytest.raises(ValueError, match=match):
    diagnose.saved_policy_action(_policy(saved_size, rng), task_size, task_actions, stochastic=False)
