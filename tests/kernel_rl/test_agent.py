"""The online agent: the loop, capacity doubling, and resuming a killed run without losing a step."""

import os
import subprocess
import sys
import textwrap
import zipfile

import jax
import numpy as np
import pytest

import atomicio
import kernel_rl as kr
import kernel_rl_reference as ref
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


def _boundary_pairs(data, eps):
  """[N, K, N] bool: (candidate, executed action) pairs of a type whose float64 squared distance is
  within float32 rounding of eps_type^2. There the box kernel's d <= eps is decided by how d^2 was
  rounded, and the lists (sums of squared differences) and the dense kernel (norms minus twice the
  dot product) may round either way."""
  f = data.features.astype(np.float64)
  t = int(data.t)
  g = f[np.arange(len(f)), data.executed]  # [N, F] executed actions
  d2 = np.sum(np.square(f[:, :, None, :] - g[None, None, :, :]), axis=-1)
  scale = np.sum(f * f, axis=-1)[:, :, None] + np.sum(g * g, axis=-1)[None, None, :]
  eps2 = np.where(data.types == kr.GRASP, eps[0], eps[1]).astype(np.float64)[..., None] ** 2
  same = data.types[:, :, None] == data.types[np.arange(len(f)), data.executed][None, None, :]
  return same & (np.abs(d2 - eps2) <= 1e-5 * (eps2 + scale)) & (np.arange(len(f)) < t)


def _reference_q(kernel, data, learner, gamma=0.5):
  """Q_hat(s_t, .) and the kernel counts of the current state from a given [N, K, N] kernel, by
  the package's separate stages: policy iteration with LU solves ("model") or eq. 1 on the
  completed returns ("value_regression")."""
  n = data.features.shape[0]
  t = int(data.t)
  counts = kernel[t].sum(-1).astype(np.float32)
  if learner == "model":
    plan = kr.policy_iteration(kernel, data.rewards, data.terminal, gamma, data.candidate_mask,
                               np.arange(n) <= t)
    return np.asarray(plan.q)[t], counts
  returns, complete = map(np.asarray, kr.discounted_returns(data.rewards, data.terminal, t, gamma))
  w = (kernel[t] & complete[None, :]).astype(np.float64)
  q = np.where(w.sum(-1) > 0, w @ returns / np.maximum(w.sum(-1), 1), 0.0)
  return np.where(data.candidate_mask[t], q, 0.0), counts


@pytest.mark.parametrize("learner", kr.LEARNERS)
def test_lists_agent_decides_as_the_dense_kernel(rng, learner):
  """Each step of the incremental lists (one state, one transition at a time) and the warm-started
  value iteration against today's dense decision on the same data, on fresh random worlds.

  The kernels must agree at every pair off the eps boundary. A pair on it (the bandwidth search
  puts eps at data distances: the top of its ladder is the largest one) may fall either side in
  float32, and does in about one step in six; at such a step Q is checked against policy iteration
  (or eq. 1) on the lists' kernel instead of against the dense decision."""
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
    n = len(data.rewards)
    lists_kernel = ref.kernel_from_lists(agent.neighbours, n, data.types, data.candidate_mask
                                         & (np.arange(n) <= int(data.t))[:, None], eps)
    differ = lists_kernel != np.asarray(kr.candidate_kernel(data, eps))
    assert not np.any(differ & ~_boundary_pairs(data, eps)), np.argwhere(differ)
    if differ.any():
      q, counts = _reference_q(lists_kernel, data, learner)
    else:
      q, counts = np.asarray(dense.q), np.asarray(dense.counts)
      scores = np.sort(np.asarray(dense.scores)[np.isfinite(dense.scores)])
      if np.any(np.isposinf(dense.scores)) or len(scores) < 2 or scores[-1] - scores[-2] > 1e-4:
        assert action == int(dense.action)
    np.testing.assert_array_equal(np.asarray(got.counts), counts)
    np.testing.assert_allclose(np.asarray(got.q), q, atol=2e-5)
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


def _non_finite(rng):
  """NaN, +-inf, or a finite float64 that overflows float32 (the agent's buffers)."""
  return [np.nan, np.inf, -np.inf, float(rng.choice([-1, 1])) * 1e39][int(rng.integers(4))]


def test_non_finite_reward_is_refused_and_the_agent_stays_usable(rng):
  """Issue 35, item 1: observe(nan) was recorded, Q turned NaN everywhere within a few steps and
  choose kept returning actions. The refused step leaves nothing behind: the agent continues
  exactly as one that never saw the bad reward (an independent agent on the same world)."""
  seed, steps = int(rng.integers(1 << 30)), int(rng.integers(3, 7))
  reference, agent = kr.KernelRLAgent(**AGENT), kr.KernelRLAgent(**AGENT)
  worlds = toy_clutter.ToyClutter(seed, K, F), toy_clutter.ToyClutter(seed, K, F)
  toy_clutter.run(reference, worlds[0], steps)
  toy_clutter.run(agent, worlds[1], steps)
  actions = [a.choose(*env.candidates()) for env, a in zip(worlds, (reference, agent))]
  bad = _non_finite(rng)
  with pytest.raises(ValueError, match=r"reward must be a finite float32.*got"):
    agent.observe(bad, bool(rng.integers(2)))
  assert agent.t == steps
  for env, a, action in zip(worlds, (reference, agent), actions):
    a.observe(*env.step(action))
  assert toy_clutter.run(agent, worlds[1], steps + 4) == toy_clutter.run(reference, worlds[0], steps + 4)
  _same_history(agent, reference)
  assert np.all(np.isfinite(np.asarray(agent.last_decision.q)))


def test_non_finite_features_are_refused_naming_the_entry(rng, tmp_path):
  """A NaN or inf in any candidate's features (a masked one too: it is recorded) is refused naming
  the candidate and the entry, before anything is recorded; the next choose goes on as if the bad
  call had not been made."""
  seed = int(rng.integers(1 << 30))
  reference, agent = kr.KernelRLAgent(**AGENT), kr.KernelRLAgent(**AGENT, path=tmp_path / "a.npz")
  worlds = toy_clutter.ToyClutter(seed, K, F), toy_clutter.ToyClutter(seed, K, F)
  toy_clutter.run(reference, worlds[0], 3)
  toy_clutter.run(agent, worlds[1], 3)
  features, types = worlds[1].candidates()
  bad = np.array(features, np.float64)
  k, j = int(rng.integers(K)), int(rng.integers(F))
  bad[k, j] = _non_finite(rng)
  mask = np.ones(K, bool)
  mask[k] = bool(rng.integers(2))
  mask[(k + 1) % K] = True
  with pytest.raises(ValueError, match=rf"features\[{k}, {j}\] \(candidate {k}\) is .*finite"):
    agent.choose(bad, types, mask)
  assert agent.t == 3
  actions = [agent.choose(features, types), reference.choose(*worlds[0].candidates())]
  assert actions[0] == actions[1]
  for env, a, action in zip(worlds, (agent, reference), actions):
    a.observe(*env.step(action))
  _same_history(agent, reference)
  assert kr.KernelRLAgent.load(tmp_path / "a.npz").t == 4


def test_from_history_refuses_non_finite_features_and_rewards(rng):
  env = toy_clutter.ToyClutter(int(rng.integers(1 << 30)), K, F)
  recorded = kr.KernelRLAgent(**AGENT)
  toy_clutter.run(recorded, env, 5)
  for name in ("features", "rewards"):
    history = recorded.history()
    bad = history[name].astype(np.float64)
    index = tuple(int(rng.integers(n)) for n in bad.shape)
    bad[index] = _non_finite(rng)
    history[name] = bad
    with pytest.raises(ValueError, match=rf"history\['{name}'\]\[{', '.join(map(str, index))}\] is"):
      kr.KernelRLAgent.from_history(history, **AGENT)


def _damaged_copies(path, tmp_path, rng):
  """Copies of the .npz at `path` as files get damaged: cut short at a random byte, random noise,
  and bytes flipped inside its largest array (the zip's CRC-32 finds them)."""
  data = path.read_bytes()
  with zipfile.ZipFile(path) as z:
    member = max(z.infolist(), key=lambda i: i.compress_size)
  start = member.header_offset + 30 + len(member.filename.encode()) + len(member.extra)
  flipped = bytearray(data)
  for i in rng.integers(start, start + member.compress_size, 4):
    flipped[i] ^= 0xFF
  copies = {"truncated": data[:int(rng.integers(1, len(data) - 1))], "noise": rng.bytes(len(data)),
            "flipped": bytes(flipped)}
  out = {}
  for name, content in copies.items():
    out[name] = tmp_path / f"{name}.agent.npz"
    out[name].write_bytes(content)
  return out


def test_damaged_agent_file_is_named_with_what_to_do(rng, tmp_path):
  """Issue 35, item 2: load and resume on a damaged .agent.npz raised a bare BadZipFile or zlib
  error naming neither the file nor a remedy; the project's CorruptFileError (atomicio) does both."""
  path = tmp_path / "run.agent.npz"
  saved = kr.KernelRLAgent(**AGENT, path=path)
  toy_clutter.run(saved, toy_clutter.ToyClutter(int(rng.integers(1 << 30)), K, F), 4)
  for kind, damaged in _damaged_copies(path, tmp_path, rng).items():
    for read in (kr.KernelRLAgent.load, kr.KernelRLAgent.resume):
      with pytest.raises(atomicio.CorruptFileError) as e:
        read(damaged)
      message = str(e.value)
      assert str(damaged) in message and "move it aside" in message, (kind, message)
      assert "allow_pickle" not in message
  np.savez(tmp_path / "pickled.npz", meta=np.asarray('{"format": "kernel_rl.agent/1"}'),
           eps=np.array([None], dtype=object))
  with pytest.raises(atomicio.CorruptFileError, match="pickled.npz.*Python objects"):
    kr.KernelRLAgent.load(tmp_path / "pickled.npz")
  _same_history(kr.KernelRLAgent.load(path), saved)  # the undamaged file still loads
