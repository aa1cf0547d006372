"""A sweep's memory estimate (`ppo.memory`): against the compiled program's own buffer sizes, a sweep that
cannot fit refused before it compiles with the largest num_envs that fits, and the host's memory read."""

import json
import re
import time

import jax
import pytest

import ppo
from ppo import memory, sharding, sweep

# The estimate against XLA's buffer assignment of the compiled chunk (arguments + outputs + temporaries,
# less the donated aliases): measured 0.67-0.88 of the estimate on point_reach and reach_random_cube
# (native) configurations on CPU; a factor of 2 either way is the claim.
FACTOR = 2.0


def _abstract_program(cfg: ppo.SweepConfig):
  grid = sweep.build_grid(cfg)
  layout = sharding.RunLayout(sharding.run_mesh(0), len(grid.configs) * len(grid.seeds))
  options = json.dumps(dict(cfg.task_options), sort_keys=True)
  env, trainer, init, run_chunk = sweep._program(cfg.task, options, cfg.ppo, cfg.total_steps, 1, layout.mesh,
                                                 layout.padded_runs * cfg.ppo.num_envs)
  keys, hparams = layout.abstract(sweep._run_inputs(grid))
  state = layout.abstract(jax.eval_shape(init, keys, hparams))
  return env, trainer, run_chunk, state, hparams


def _estimate(env, trainer, state):
  return memory.estimate(state, jax.tree.leaves(state)[0].shape[0], trainer.config.num_envs, trainer.n_steps,
                         trainer.config.num_minibatches, env.observation_size, env.action_size,
                         memory.network_bytes_per_sample(trainer.networks, env.observation_size))


def test_estimate_is_within_a_factor_of_the_compiled_programs_buffers(rng):
  num_envs, n_steps = int(rng.integers(2, 17)) * 16, int(rng.integers(20, 81))
  num_minibatches = int(rng.choice([m for m in (2, 4, 8, 16) if num_envs * n_steps % m == 0]))
  width = int(rng.choice([32, 64, 128]))
  cfg = ppo.SweepConfig(task="point_reach", seeds=int(rng.integers(1, 4)), total_steps=num_envs * n_steps,
                        ppo=ppo.PPOConfig(num_envs=num_envs, n_steps=n_steps, num_minibatches=num_minibatches,
                                          n_epochs=1, hidden_sizes=(width, width)))
  env, trainer, run_chunk, state, hparams = _abstract_program(cfg)
  est = _estimate(env, trainer, state)
  stats = run_chunk.lower(state, hparams).compile().memory_analysis()
  measured = (stats.argument_size_in_bytes + stats.output_size_in_bytes - stats.alias_size_in_bytes
              + stats.temp_size_in_bytes)
  print(f"num_envs={num_envs} n_steps={n_steps} minibatches={num_minibatches} width={width}: "
        f"measured {measured} B, estimated {est.total} B, ratio {measured / est.total:.2f}")
  assert est.total / FACTOR <= measured <= est.total * FACTOR


def test_a_sweep_that_cannot_fit_is_refused_before_it_compiles(tmp_path, monkeypatch, rng):
  def no_compile(*args, **kwargs):
    raise AssertionError("compiled a sweep that cannot fit")

  monkeypatch.setattr(jax.stages.Lowered, "compile", no_compile)
  # A fixed limit (this host's MemAvailable moves with other processes): 1-4 GB of host memory.
  limit = memory.Limit(int(rng.integers(1e9, 4e9)), "test", shared=True)
  monkeypatch.setattr(memory, "available", lambda device: limit)
  cfg = ppo.SweepConfig(task="point_reach", out=tmp_path / "huge", ppo=ppo.PPOConfig(num_envs=10_000_000))
  tic = time.perf_counter()
  with pytest.raises(ValueError, match=r"num_envs=10000000 x n_steps=\d+ .* available .* largest num_envs") as e:
    ppo.prepare_sweep(cfg)
  assert time.perf_counter() - tic < 60
  with pytest.raises(ValueError, match="num_envs=10000000"):  # the folder was released: not 'in use'
    ppo.prepare_sweep(cfg)

  # The num_envs it offers fits, by the estimate of its own (abstract) train state, and is allowed.
  largest = int(re.search(r"largest num_envs that fits is about (\d+)", str(e.value)).group(1))
  fitting = ppo.SweepConfig(task="point_reach", out=tmp_path / "fits", ppo=ppo.PPOConfig(num_envs=largest))
  env, trainer, _, state, _ = _abstract_program(fitting)
  assert _estimate(env, trainer, state).total <= limit.bytes
  ppo.config.validate_config(fitting.ppo, env.episode_length)


def test_check_fits_counts_shared_memory_once_for_every_device(rng):
  runs, num_envs, n_steps = int(rng.integers(1, 9)), int(rng.integers(100, 10_000)), int(rng.integers(1, 300))
  est = memory.Estimate(runs=runs, state=int(rng.integers(1e6, 1e8)), per_env=int(rng.integers(1e3, 1e5)),
                        num_envs=num_envs, n_steps=n_steps, state_per_env=int(rng.integers(10, 1000)))
  devices = int(rng.integers(2, 9))
  need_each = est.total // devices
  memory.check_fits(est, memory.Limit(need_each + 1, "test", shared=False), devices, devices, 1)
  with pytest.raises(ValueError, match=f"num_envs={num_envs} x n_steps={n_steps} x {runs} run"):
    memory.check_fits(est, memory.Limit(need_each + 1, "test", shared=True), devices, devices, 1)
  memory.check_fits(est, memory.Limit(est.total, "test", shared=True), devices, devices, 1)
  memory.check_fits(est, None, devices, devices, 1)  # nothing says: no refusal


def test_largest_num_envs_is_the_last_that_fits(rng):
  est = memory.Estimate(runs=int(rng.integers(1, 5)), state=int(rng.integers(1e5, 1e6)),
                        per_env=int(rng.integers(100, 10_000)), num_envs=1000, n_steps=10,
                        state_per_env=int(rng.integers(10, 100)))
  limit, multiple = int(rng.integers(1e8, 1e9)), int(rng.choice([1, 4, 32]))
  largest = est.largest_num_envs(limit, multiple)

  def total(n):  # the estimate of the same sweep with n envs, summed part by part
    fixed = est.state - est.state_per_env * est.num_envs * est.runs
    return fixed + est.runs * n * (est.state_per_env + est.per_env)

  assert largest % multiple == 0 and total(largest) <= limit < total(largest + multiple)


def test_host_available_takes_the_lower_of_meminfo_and_the_cgroup(tmp_path, rng):
  available_kb, cap, used = (int(x) for x in rng.integers(1e6, 1e8, 3))
  meminfo = tmp_path / "meminfo"
  meminfo.write_text(f"MemTotal: {available_kb * 2} kB\nMemFree: 1 kB\nMemAvailable: {available_kb} kB\n")
  cgroup = tmp_path / "cgroup"
  cgroup.mkdir()
  (cgroup / "memory.max").write_text("max\n")
  (cgroup / "memory.current").write_text(f"{used}\n")
  assert memory.host_available(meminfo, cgroup).bytes == available_kb * 1024
  (cgroup / "memory.max").write_text(f"{cap + used}\n")
  limit = memory.host_available(meminfo, cgroup)
  assert limit.bytes == min(available_kb * 1024, cap) and limit.shared
