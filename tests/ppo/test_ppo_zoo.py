"""The model zoo: the index is consistent with its files, a bad entry is refused naming its field, and
each shipped policy, loaded with the public API, succeeds on fresh CPU episodes as often as its index
entry says (a binomial bound, not equality). grasp_extraction runs by default, the others under -m slow."""

import json
import math
import pathlib

import jax
import numpy as np
import pytest

import mjx_envs
import ppo
from ppo import zoo

ZOO = pathlib.Path(__file__).resolve().parents[2] / "zoo"
FAST = {"grasp_extraction"}  # one entry in the default run; the rest are slow
ALPHA = 1e-3  # chance of failing a policy as good as its index says


def _entries() -> list[dict]:
  return json.loads((ZOO / "index.json").read_text())["entries"]


def binomial_cdf(k: int, n: int, p: float) -> float:
  """P(X <= k) for X ~ Binomial(n, p), summed term by term."""
  return sum(math.comb(n, i) * p**i * (1 - p)**(n - i) for i in range(k + 1))


def lower_bound(k: int, n: int, alpha: float) -> float:
  """One-sided Clopper-Pearson lower bound of a rate observed as k of n: the p with P(X >= k | p) = alpha
  (bisection)."""
  if k == 0:
    return 0.0
  lo, hi = 0.0, 1.0
  for _ in range(60):
    mid = (lo + hi) / 2
    if 1.0 - binomial_cdf(k - 1, n, mid) < alpha:
      lo = mid
    else:
      hi = mid
  return lo


def test_lower_bound_against_closed_forms(rng):
  n = int(rng.integers(5, 300))
  np.testing.assert_allclose(lower_bound(n, n, 0.01), 0.01 ** (1 / n), rtol=1e-9)  # P(all n) = p^n
  k = int(rng.integers(1, n))
  p = lower_bound(k, n, ALPHA)
  assert 1.0 - binomial_cdf(k - 1, n, p) == pytest.approx(ALPHA, rel=1e-6)


def test_index_is_consistent_with_its_files():
  entries = zoo.read_index(ZOO)
  assert entries, "zoo/index.json holds no entry"
  tasks = [e.task for e in entries]
  assert len(set(tasks)) == len(tasks)
  assert set(tasks) <= set(mjx_envs.registered())
  folders = {p.name for p in ZOO.iterdir() if p.is_dir()}
  assert folders == set(tasks), f"folders without an entry: {folders - set(tasks)}, entries without one: {set(tasks) - folders}"
  for entry in entries:
    policy = ppo.load_policy(ZOO / entry.task / "best_policy.msgpack")  # the public API, as a user loads it
    assert policy.meta["task"] == entry.task
    assert policy.meta.get("task_options", {}) == entry.task_options
    assert entry.task_options["backend"] == entry.backend
    assert 0 < entry.env_steps and 0 < entry.eval_episodes
    assert 0.0 <= entry.train_success <= 1.0 and 0.0 <= entry.deterministic_success <= 1.0
    assert entry.command.startswith("python scripts/")
    if entry.init_from is not None:
      assert "--init-from" in entry.command


@pytest.mark.parametrize("field, value, message", [
    ("deterministic_success", 1.5, "deterministic_success must be a number in"),
    ("task", "no_such_task", "is not registered"),
    ("env_steps", -3, "env_steps must be a positive integer"),
    ("backend", "warp", "differs from task_options"),
    ("command", "", "command must be"),
])
def test_a_bad_entry_is_refused_naming_its_field(tmp_path, field, value, message):
  entries = _entries()
  entries[0] = dict(entries[0], **{field: value})
  (tmp_path / "index.json").write_text(json.dumps({"entries": entries}))
  with pytest.raises(ValueError, match=message) as info:
    zoo.read_index(tmp_path)
  assert "entries[0]" in str(info.value)


def test_an_entry_with_a_missing_or_extra_field_is_refused(tmp_path, rng):
  entries = _entries()
  field = sorted(entries[0])[rng.integers(len(entries[0]))]
  entries[0] = {k: v for k, v in entries[0].items() if k != field}
  (tmp_path / "index.json").write_text(json.dumps({"entries": entries}))
  with pytest.raises(ValueError, match=f"fields missing \\['{field}'\\]"):
    zoo.read_index(tmp_path)


def test_add_entry_refuses_a_row_of_another_task(tmp_path):
  row = {"task": "reach_random_cube", "task_options": {"backend": "native", "attach": True}}
  (tmp_path / "row.json").write_text(json.dumps(row))
  with pytest.raises(ValueError, match="give the row of the run that wrote the policy"):
    zoo.add_entry(tmp_path / "row.json", ZOO / "grasp_extraction" / "best_policy.msgpack", tmp_path / "zoo")
  assert not (tmp_path / "zoo").exists()


def deterministic_successes(policy: ppo.Policy, key: jax.Array, episodes: int) -> int:
  """Episodes of the policy's task (its options, native backend) that end in success under the
  deterministic action, stepped side by side to each one's first end: a plain loop, not ppo.evaluate."""
  env = mjx_envs.make(policy.meta["task"], **policy.meta["task_options"])
  state = jax.jit(jax.vmap(env.reset))(jax.random.split(key, episodes))
  step = jax.jit(lambda s: jax.vmap(env.step)(s, policy.act(s.obs)))
  running, success = np.ones(episodes, bool), np.zeros(episodes, bool)
  for _ in range(env.episode_length):
    state = step(state)
    done = np.asarray(state.done) > 0
    success = np.where(running & done, np.asarray(state.metrics["success"]) > 0, success)
    running &= ~done
    if not running.any():
      break
  assert not running.any(), "an episode ran past the task's episode_length"
  return int(success.sum())


@pytest.mark.parametrize("task", [
    pytest.param(e["task"], marks=() if e["task"] in FAST else pytest.mark.slow) for e in _entries()])
def test_zoo_policy_succeeds_as_its_index_says(task, rng):
  entry = next(e for e in zoo.read_index(ZOO) if e.task == task)
  assert entry.backend == "native"
  policy = ppo.load_policy(ZOO / task / "best_policy.msgpack")
  episodes = 24
  seed = int(rng.integers(2**31))
  assert seed != entry.eval_seed  # fresh episodes, not the index's
  k = deterministic_successes(policy, jax.random.PRNGKey(seed), episodes)
  p = lower_bound(zoo.successes(entry), entry.eval_episodes, ALPHA)  # the index's rate, taken low
  assert binomial_cdf(k, episodes, p) >= ALPHA, (
      f"{task}: {k} of {episodes} fresh episodes succeeded; the index's {entry.deterministic_success} of "
      f"{entry.eval_episodes} (at least {p:.3f}) makes that less likely than {ALPHA}")

