"""PPO throughput: env steps/s *including learning* for 1, 4 and 16 configurations in one program.

    python benchmarks/ppo_throughput.py                       # point_reach, 64 envs per configuration
    python benchmarks/ppo_throughput.py --quick --json out.json
    python benchmarks/ppo_throughput.py --task reach_random_cube --num-envs 256
    python benchmarks/ppo_throughput.py --task vision_extraction_any --network cnn --configs 1

Each grid size is one program, the sweep's own (`ppo.sweep.run_functions` on one device;
configurations differ in ent_coef, one seed each). Compile time is reported apart; run time is the best
of `--repeats` timed chunks after one warm-up chunk. The ratio column is the grid's total steps/s over the 1-configuration program's, measured in the
same process.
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
  return {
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


def main() -> None:
  cfg = tyro.cli(BenchConfig)
  if cfg.quick:
    cfg = dataclasses.replace(cfg, updates=1, repeats=1,
                              ppo=dataclasses.replace(cfg.ppo, num_envs=16, num_minibatches=4))
  mjx_envs.configure_cpu()  # before the first JAX computation
  env = make_env(cfg.task, cfg.task_options, cfg.ppo.num_envs)
  device = jax.devices()[0]
  print(f"task {cfg.task}, {cfg.ppo.num_envs} envs per configuration, {cfg.updates} updates per chunk; "
        f"device {device.device_kind} ({device.platform}), {os.cpu_count()} CPU cores")

  print(f"physics: {physics_record(env)}")
  rows = [bench_grid(cfg, c) for c in cfg.configs]
  base = rows[0]["steps_per_s"]
  print(f"{'configs':>7} {'compile s':>9} {'run s':>7} {'steps/s':>11} {'per config':>11} {'ratio':>6}")
  for row in rows:
    row["ratio_vs_first"] = row["steps_per_s"] / base
    print(f"{row['configs']:>7} {row['compile_s']:>9.1f} {row['run_s']:>7.3f} {row['steps_per_s']:>11,.0f} "
          f"{row['steps_per_s_per_config']:>11,.0f} {row['ratio_vs_first']:>6.2f}")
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
