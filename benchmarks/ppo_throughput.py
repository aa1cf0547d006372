"""PPO throughput: env steps/s *including learning* for 1, 4 and 16 configurations in one program.

    python benchmarks/ppo_throughput.py                       # point_reach, 64 envs per configuration
    python benchmarks/ppo_throughput.py --quick --json out.json
    python benchmarks/ppo_throughput.py --task reach_random_cube --num-envs 256
    python benchmarks/ppo_throughput.py --task vision_extraction_any --network cnn --configs 1

Each grid size is one program, the sweep's own (`ppo.sweep.run_functions` on one device;
configurations differ in ent_coef, one seed each). Compile time is reported apart; run time is the best
of `--repeats` timed chunks after one warm-up chunk. The ratio column is the grid's total steps/s over the 1-configuration program's, measured in the
same process.

At scale (one run at several env counts, each beside the task's bare physics in the same process):

    python benchmarks/ppo_throughput.py --task reach_random_cube --task-options '{"backend": "warp"}' \
        --configs 1 --envs 8192 16384 32768 65536 --n-steps 10 --n-epochs 4 --num-minibatches 8 --physics

`--physics` adds, per row, `vmap(env.physics.step)` of the same env object from its reset states under
random controls (benchmarks/env_throughput.py's program), and `vs_physics`: PPO env steps/s (learning
included) over the bare physics' env steps/s. Memory per env is the compiled chunk's arguments, outputs
and temporaries (XLA's memory analysis) over its envs, and the device's peak bytes in use where it
reports them (GPU).
"""

from __future__ import annotations

import dataclasses
import json
import os
import pathlib
import platform
import sys
import time
from typing import Annotated

import jax
import numpy as np
import tyro

import mjx_envs
import ppo
import atomicio
from ppo import sharding
from ppo.sweep import TaskOptions, make_env, physics_record, run_functions


@dataclasses.dataclass(frozen=True)
class BenchConfig:
  """PPO env steps/s including learning, for several configurations in one compiled program."""

  task: str = "point_reach"
  """Registered task."""
  task_options: TaskOptions = dataclasses.field(default_factory=dict)
  """Task options, on the command line a JSON object, e.g. '{"image_size": [128, 128]}'."""
  configs: tuple[int, ...] = (1, 4, 16)
  """Grid sizes (configurations in one program)."""
  ppo: Annotated[ppo.PPOConfig, tyro.conf.OmitArgPrefixes] = ppo.PPOConfig(num_envs=64)
  """Each configuration's PPO settings (num_envs: environments per configuration; network 'cnn' for a
  task with image observations)."""
  envs: tuple[int, ...] | None = None
  """Env counts per configuration, one row each (None: `num_envs` alone)."""
  physics: bool = False
  """Also time the task's bare physics at each row's env count in this process (see the docstring)."""
  updates: int = 2
  """Updates per timed chunk."""
  repeats: int = 3
  """Timed chunks per grid size (the best is reported)."""
  quick: bool = False
  """Smoke-test size: 16 envs, 1 update per chunk, 1 repeat, 4 minibatches."""
  json: pathlib.Path | None = None
  """Also write the results here."""


def bench_grid(cfg: BenchConfig, num_configs: int) -> dict:
  ppo_cfg = cfg.ppo
  env = make_env(cfg.task, cfg.task_options, num_configs * ppo_cfg.num_envs)
  row = _bench_ppo(cfg, env, num_configs)
  if cfg.physics:
    row.update(_bench_physics(cfg, env, num_configs * ppo_cfg.num_envs))
    row["vs_physics"] = row["steps_per_s"] / row["physics_env_steps_per_s"]
  return row


def _bench_ppo(cfg: BenchConfig, env, num_configs: int) -> dict:
  ppo_cfg = cfg.ppo
  steps_per_update = ppo_cfg.num_envs * ppo_cfg.rollout_length(env.episode_length)
  trainer = ppo.make_train(env, ppo_cfg, cfg.updates * steps_per_update, updates_per_chunk=cfg.updates)
  hparams = ppo.stack_hparams([ppo.HParams(ent_coef=e) for e in np.linspace(0.0, 0.01, num_configs)])
  keys = ppo.run_keys([0], num_configs)[:, 0]  # one seed: run r = configuration r
  init, run_chunk = run_functions(trainer, sharding.run_mesh(1))  # the sweep's program, on one device

  tic = time.perf_counter()
  state = jax.block_until_ready(init(keys, hparams))
  compiled = run_chunk.lower(state, hparams).compile()
  compile_s = time.perf_counter() - tic

  state, _ = jax.block_until_ready(compiled(state, hparams))  # warm-up
  times = []
  for _ in range(cfg.repeats):
    tic = time.perf_counter()
    state, metrics = jax.block_until_ready(compiled(state, hparams))
    times.append(time.perf_counter() - tic)
  run_s = min(times)
  steps = num_configs * cfg.updates * trainer.steps_per_update
  memory = compiled.memory_analysis()
  chunk_bytes = memory and (memory.argument_size_in_bytes + memory.output_size_in_bytes
                            + memory.temp_size_in_bytes - memory.alias_size_in_bytes)
  stats = jax.devices()[0].memory_stats() or {}
  return {
      "n_epochs": ppo_cfg.n_epochs,
      "num_minibatches": ppo_cfg.num_minibatches,
      "chunk_bytes_per_env": chunk_bytes and chunk_bytes / (num_configs * ppo_cfg.num_envs),
      "device_peak_bytes": stats.get("peak_bytes_in_use"),
      "configs": num_configs,
      "num_envs": ppo_cfg.num_envs,
      "n_steps": trainer.n_steps,
      "env_steps_per_chunk": steps,
      "compile_s": compile_s,
      "run_s": run_s,
      "steps_per_s": steps / run_s,
      "steps_per_s_per_config": steps / run_s / num_configs,
      "final_return_mean": float(np.nanmean(np.asarray(metrics["charts/episode_return"]))),
  }


def _bench_physics(cfg: BenchConfig, env, num_envs: int) -> dict:
  """The bare physics of `env` at `num_envs`, benchmarks/env_throughput.py's program and timing."""
  sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
  import env_throughput  # pylint: disable=import-outside-toplevel

  n_substeps = env.config.n_substeps
  steps = env_throughput.steps_for(num_envs, n_substeps, 50 * num_envs * n_substeps)  # 50 control steps
  init, rollout = env_throughput.task_physics_program(env, num_envs, steps)
  compile_s, samples = env_throughput.time_program(init, rollout, cfg.repeats)
  env_steps_per_s = num_envs * steps / min(samples)
  return {"physics_compile_s": compile_s, "physics_env_steps_per_s": env_steps_per_s,
          "physics_steps_per_s": env_steps_per_s * n_substeps}


def main() -> None:
  cfg = tyro.cli(BenchConfig)
  if cfg.quick:
    cfg = dataclasses.replace(cfg, updates=1, repeats=1,
                              ppo=dataclasses.replace(cfg.ppo, num_envs=16, num_minibatches=4))
  mjx_envs.configure_cpu()  # before the first JAX computation
  env = make_env(cfg.task, cfg.task_options, cfg.ppo.num_envs)
  device = jax.devices()[0]
  print(f"task {cfg.task}, {cfg.envs or cfg.ppo.num_envs} envs per configuration, {cfg.updates} updates per chunk; "
        f"device {device.device_kind} ({device.platform}), {os.cpu_count()} CPU cores")

  print(f"physics: {physics_record(env)}")
  rows = []
  for num_envs in cfg.envs or (cfg.ppo.num_envs,):
    sized = dataclasses.replace(cfg, ppo=dataclasses.replace(cfg.ppo, num_envs=num_envs))
    for c in cfg.configs:
      rows.append(bench_grid(sized, c))
      print(f"  {num_envs} envs x {c} configs: {rows[-1]['steps_per_s']:,.0f} env steps/s, compile "
            f"{rows[-1]['compile_s']:.1f} s", flush=True)
  base = rows[0]["steps_per_s"]
  print(f"{'configs':>7} {'envs':>6} {'compile s':>9} {'run s':>7} {'steps/s':>11} {'per config':>11} {'ratio':>6}"
        f" {'MB/env':>7}" + (f" {'physics/s':>11} {'vs phys':>7}" if cfg.physics else ""))
  for row in rows:
    row["ratio_vs_first"] = row["steps_per_s"] / base
    per_env = row["chunk_bytes_per_env"]
    line = (f"{row['configs']:>7} {row['num_envs']:>6} {row['compile_s']:>9.1f} {row['run_s']:>7.3f} "
            f"{row['steps_per_s']:>11,.0f} {row['steps_per_s_per_config']:>11,.0f} {row['ratio_vs_first']:>6.2f}"
            f" {per_env / 2**20 if per_env else float('nan'):>7.3f}")
    if cfg.physics:
      line += f" {row['physics_env_steps_per_s']:>11,.0f} {row['vs_physics']:>7.2f}"
    print(line)
  if cfg.json is not None:
    record = {
        "benchmark": "ppo_throughput",
        "command": " ".join(["python", *sys.argv]),
        "config": json.loads(json.dumps(dataclasses.asdict(cfg), default=str)),
        "device": {"kind": device.device_kind, "platform": device.platform, "cpu_count": os.cpu_count(),
                   "machine": platform.machine(), "jax": jax.__version__},
        "physics": physics_record(env),
        "rows": rows,
    }
    atomicio.write_json(cfg.json, record, allow_nan=True)


if __name__ == "__main__":
  main()
