"""The online agent: the loop, capacity doubling, and resuming a killed run without losing a step."""

import os
import subprocess
import sys
import textwrap

import jax
import numpy as np
import pytest

import kernel_rl as kr
import toy_clutter
from compile_counter import CompileCounter

K, F = 6, 4
AGENT = dict(feature_dim=F, num_candidates=K, initial_capacity=8, seed=3)


def _same_history(a, b):
  ha, hb = a.history(), b.history()
  assert ha.keys() == hb.keys()
  for name in ha:
    np.testing.assert_array_equal(ha[name], hb[name], err_msg=name)
  np.testing.assert_array_equal(a.eps, b.eps)


@pytest.fixture(scope="module")
def uninterrupted():
  agent = kr.KernelRLAgent(**AGENT)
  choices = toy_clutter.run(agent, toy_clutter.ToyClutter(7, K, F), 20)
  return agent, choices


def test_loop_records_the_dataset(uninterrupted):
  agent, choices = uninterrupted
  h = agent.history()
  assert agent.t == 20 and agent.capacity == 32  # 8 -> 16 -> 32
  np.testing.assert_array_equal(h["executed"], choices)
  # sequences are episodes: the id steps after every terminal transition
  np.testing.assert_array_equal(h["sequence"], np.concatenate([[0], np.cumsum(h["terminal"][:-1])]))
  assert np.all(h["rewards"][~h["terminal"]] == 0)
  assert agent.last_search is not None and np.all(agent.eps >= 0)


def test_resume_in_a_new_agent_continues_identically(tmp_path, uninterrupted):
  reference, choices = uninterrupted
  path = tmp_path / "run.npz"
  first = kr.KernelRLAgent(**AGENT, path=path)
  env = toy_clutter.ToyClutter(7, K, F)
  part = toy_clutter.run(first, env, 11)
  del first, env
  resumed = kr.KernelRLAgent.load(path)
  assert resumed.t == 11
  env = toy_clutter.ToyClutter(7, K, F)
  toy_clutter.replay(env, resumed.history())
  rest = toy_clutter.run(resumed, env, 20)
  assert part + rest == choices
  _same_history(resumed, reference)
  assert [p.name for p in tmp_path.iterdir()] == ["run.npz"]  # no temporary left behind


def test_killed_process_resumes_without_losing_a_step(tmp_path, uninterrupted):
  reference, choices = uninterrupted
  path = tmp_path / "run.npz"
  script = textwrap.dedent(f"""
      import sys
      sys.path[:0] = [{os.path.dirname(__file__)!r}, {os.getcwd()!r}]
      import kernel_rl as kr, toy_clutter
      agent = kr.KernelRLAgent(**{AGENT!r}, path={str(path)!r})
      toy_clutter.run(agent, toy_clutter.ToyClutter(7, {K}, {F}), 20, kill_after_choose_at=13)
  """)
  proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                        timeout=300, check=False)
  assert proc.returncode == -9, proc.stderr[-2000:]  # SIGKILL mid-step
  resumed = kr.KernelRLAgent.load(path)
  assert resumed.t == 13  # every completed step survived; the interrupted one is redone
  env = toy_clutter.ToyClutter(7, K, F)
  toy_clutter.replay(env, resumed.history())
  rest = toy_clutter.run(resumed, env, 20)
  assert rest == choices[13:]
  _same_history(resumed, reference)


def test_value_regression_agent_runs(tmp_path):
  agent = kr.KernelRLAgent(**AGENT, learner="value_regression", path=tmp_path / "vr.npz")
  toy_clutter.run(agent, toy_clutter.ToyClutter(1, K, F), 6)
  assert kr.KernelRLAgent.load(tmp_path / "vr.npz").config["learner"] == "value_regression"


def test_agent_bad_input(tmp_path):
  agent = kr.KernelRLAgent(**AGENT)
  with pytest.raises(RuntimeError, match="choose"):
    agent.observe(1.0, True)
  with pytest.raises(ValueError, match="features"):
    agent.choose(np.zeros((K, F + 1)), np.zeros(K, int))
  with pytest.raises(ValueError, match="features"):
    agent.choose(np.zeros((K + 1, F)), np.zeros(K + 1, int))
  with pytest.raises(ValueError, match="types"):
    agent.choose(np.zeros((K, F)), np.full(K, 3))
  with pytest.raises(ValueError, match="at least one"):
    agent.choose(np.zeros((K, F)), np.zeros(K, int), np.zeros(K, bool))
  with pytest.raises(ValueError, match="gamma"):
    kr.KernelRLAgent(F, K, gamma=1.0)
  with pytest.raises(ValueError, match="learner"):
    kr.KernelRLAgent(F, K, learner="sarsa")
  np.savez(tmp_path / "other.npz", meta=np.asarray('{"format": "x"}'))
  with pytest.raises(ValueError, match="not a kernel_rl agent file"):
    kr.KernelRLAgent.load(tmp_path / "other.npz")


@pytest.mark.parametrize("learner", kr.LEARNERS)
def test_lists_agent_decides_as_the_dense_kernel(rng, learner):
  """Each step of the incremental lists (one state, one transition at a time) and the warm-started
  value iteration against today's dense decision on the same data, on fresh random worlds."""
  env = toy_clutter.ToyClutter(int(rng.integers(1 << 30)), K, F)
  agent = kr.KernelRLAgent(F, K, learner=learner, initial_capacity=24, seed=int(rng.integers(99)))
  for _ in range(20):
    features, types = env.candidates()
    key = jax.random.fold_in(jax.random.key(agent.config["seed"]), agent.t)
    eps = agent.eps.copy()
    action = agent.choose(features, types)
    data = jax.tree.map(np.array, agent.dataset)  # copies: the agent donates its buffers
    dense = kr.decide(data, eps, key, learner=learner)
    got = agent.last_decision
    np.testing.assert_array_equal(np.asarray(got.counts), np.asarray(dense.counts))
    np.testing.assert_allclose(np.asarray(got.q), np.asarray(dense.q), atol=2e-5)
    scores = np.sort(np.asarray(dense.scores)[np.isfinite(dense.scores)])
    if np.any(np.isposinf(dense.scores)) or len(scores) < 2 or scores[-1] - scores[-2] > 1e-4:
      assert action == int(dense.action)
    agent.observe(*env.step(action))
  lists = agent.neighbours
  want = kr.neighbour_lists(jax.tree.map(np.array, agent.dataset), lists.width)
  np.testing.assert_array_equal(np.asarray(lists.sq_dist)[: agent.t + 1],
                                np.asarray(want.sq_dist)[: agent.t + 1])
  np.testing.assert_array_equal(np.asarray(lists.index)[: agent.t + 1],
                                np.asarray(want.index)[: agent.t + 1])


def test_nothing_compiles_after_the_first_decision():
  env = toy_clutter.ToyClutter(5, K, F)
  agent = kr.KernelRLAgent(F, K, initial_capacity=16, seed=1)
  features, types = env.candidates()
  agent.observe(*env.step(agent.choose(features, types)))  # compiles everything
  with CompileCounter() as counter:
    toy_clutter.run(agent, env, 14)
  assert counter.count == 0


def test_from_history_continues_like_the_agent_that_recorded_it():
  env = toy_clutter.ToyClutter(9, K, F)
  recorded = kr.KernelRLAgent(**AGENT)
  toy_clutter.run(recorded, env, 12)
  rebuilt = kr.KernelRLAgent.from_history(recorded.history(), eps=recorded.eps, **AGENT)
  _same_history(recorded, rebuilt)
  t = recorded.t
  for name in ("index", "sq_dist"):
    np.testing.assert_array_equal(np.asarray(getattr(rebuilt.neighbours, name))[:t],
                                  np.asarray(getattr(recorded.neighbours, name))[:t])
  features, types = env.candidates()
  key = jax.random.key(11)
  assert rebuilt.choose(features, types, key=key) == recorded.choose(features, types, key=key)
  np.testing.assert_allclose(np.asarray(rebuilt.last_decision.q),
                             np.asarray(recorded.last_decision.q), atol=2e-5)


def test_search_window_keeps_the_latest_whole_sequences(rng):
  """The windowed search equals the full search on the latest sequences cut out by hand."""
  env = toy_clutter.ToyClutter(int(rng.integers(1 << 30)), K, F)
  full = kr.KernelRLAgent(F, K, initial_capacity=48, retune_every=0, seed=2)
  toy_clutter.run(full, env, 40)
  window = 17
  h = full.history()
  starts = [i for i in range(full.t) if i == 0 or h["terminal"][i - 1]]
  start = min(i for i in starts if i >= full.t - window)
  cut = {name: x[start:] for name, x in h.items()}
  cut["sequence"] = cut["sequence"] - cut["sequence"][0]
  small = kr.KernelRLAgent.from_history(cut, feature_dim=F, num_candidates=K,
                                        initial_capacity=full.t - start + 1)
  windowed = kr.KernelRLAgent.from_history(h, feature_dim=F, num_candidates=K,
                                           initial_capacity=full.t + 1, search_window=window)
  want, got = small.retune(), windowed.retune()
  np.testing.assert_allclose(np.asarray(got.eps), np.asarray(want.eps), rtol=1e-6)
  np.testing.assert_allclose(np.asarray(got.push_ladder_error), np.asarray(want.push_ladder_error),
                             rtol=1e-4, atol=1e-7)
