"""Train curriculum tasks one after another, each as one sweep program, and write the results rows.

    python scripts/curriculum.py --tasks reach_random_cube grasp_extraction --total-steps 1000000 \
        --out runs/curriculum --results results

For every task: a grid of entropy coefficients x clip ranges x seeds trained in one compiled program
(`ppo.run_sweep`), then the deterministic policy of every run on fresh episodes. Each task's row is
written atomically to `<results>/<task>.json` as soon as it finishes (success rate of each
configuration as mean +- std over seeds, the best configuration, env steps, wall-clock including
compilation, env steps/s, the device) with the command that regenerates it. The next task compiles in
a background thread while the current one trains (`--no-pipeline` to compile each in turn, as the warp
backend always does). `--time-budget` stops
before a task that would not fit, so a lease-limited GPU call always returns finished rows.
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import json
import pathlib
import shlex
import sys
import time
from typing import Annotated

import tyro

from ppo.config import HParams, PPOConfig
from ppo.sweep import TaskOptions


@dataclasses.dataclass
class CurriculumConfig:
  tasks: tuple[str, ...] = ("reach_random_cube",)
  """Tasks to train, in order."""
  total_steps: int = 1_000_000
  """Env steps per run."""
  ent_coefs: tuple[float, ...] = (0.0, 0.005, 0.01)
  """Entropy coefficients (the thesis's sweep)."""
  clip_ranges: tuple[float, ...] = (0.1, 0.2)
  """Clip ranges."""
  seeds: int = 3
  """Seeds per configuration."""
  first_seed: int = 0
  """The first seed (first_seed, first_seed + 1, ...): more seeds of a grid already run."""
  episodes_per_rollout: int = 1
  """Rollout length per update in episodes of the task (n_steps = this x episode length), unless
  --n-steps gives it."""
  init_from: str = "{}"
  """JSON object {task: source}: start that task's runs from a saved policy whose observation is a prefix
  of the task's (ppo.transfer); source is an earlier task of --tasks (its best policy in --out) or a
  path to a best_policy.msgpack / run directory."""
  updates_per_chunk: int = 10
  """Updates per compiled chunk (progress and checkpoint between chunks)."""
  eval_episodes: int = 1000
  """Fresh episodes for each run's deterministic evaluation."""
  task_options: TaskOptions = dataclasses.field(default_factory=dict)
  """Task config overrides applied to every task (a JSON object on the command line)."""
  train_seconds: float = 0.0
  """Training wall-clock budget per task (0 = none): a task's training stops after the chunk that crosses
  it, and its row reports the env steps actually done (see `SweepConfig.train_seconds`)."""
  time_budget: float = 0.0
  """Seconds for the whole curriculum (0 = unlimited); a task starts only if the previous task's
  wall-clock still fits in what is left."""
  pipeline: bool = True
  """Compile the next task's programs in a background thread while this task trains (XLA compiles on the
  host's cores while the device trains); a task's compile_s then overlapped the previous task. Not on
  the warp backend, whose CUDA graph capture a compile in another thread breaks (`_on_warp`)."""
  out: pathlib.Path = pathlib.Path("runs/curriculum")
  """Sweep output directories go here, one per task."""
  results: pathlib.Path = pathlib.Path("results")
  """Result rows (JSON) go here, one file per task."""
  ppo: Annotated[PPOConfig, tyro.conf.OmitArgPrefixes] = PPOConfig(num_minibatches=8)
  """Every task's PPO settings (n_steps from episodes_per_rollout unless given)."""
  hparams: Annotated[HParams, tyro.conf.OmitArgPrefixes] = HParams(reward_scale=0.01)
  """Every run's hyperparameters but the swept ent_coefs and clip_ranges (reward_scale 0.01: the thesis's
  bonuses are 500-2000)."""


def _row(task, cfg, result, wall, trainer_steps, device):
  import numpy as np  # pylint: disable=import-outside-toplevel

  configs = {}
  for entry in result.summary:
    key = (entry["ent_coef"], entry["clip_range"])
    configs.setdefault(key, []).append(entry)
  per_config = []
  for (ent, clip), runs in configs.items():
    success = np.array([r["eval_success_rate"] for r in runs])
    train = np.array([np.nan if r["final_success_rate"] is None else r["final_success_rate"] for r in runs])
    per_config.append({
        "ent_coef": ent, "clip_range": clip,
        "eval_success_mean": float(success.mean()), "eval_success_std": float(success.std()),
        "eval_success_per_seed": success.tolist(),
        # training success: the stochastic policy's episodes of the last 10 % of updates (thesis figures)
        "train_final_success_mean": float(np.nanmean(train)), "train_final_success_std": float(np.nanstd(train)),
        "train_final_success_per_seed": [None if np.isnan(x) else float(x) for x in train],
    })
  best = max(per_config, key=lambda c: c["eval_success_mean"])
  runs = len(result.summary)
  return {
      "task": task,
      "device": device,
      "best": best,
      "configs": per_config,
      "env_steps_per_run": trainer_steps,
      "env_steps_planned_per_run": cfg.total_steps,
      "num_envs_per_run": cfg.ppo.num_envs,
      "task_options": cfg.task_options,
      "network": cfg.ppo.network,
      "init_policy": result_init_policy(task, cfg),
      "seeds": list(dict.fromkeys(int(entry["seed"]) for entry in result.summary)),  # the seeds that ran
      "runs": runs,
      "env_steps_total": trainer_steps * runs,
      "wall_clock_s": wall,
      "compile_s": result.compile_seconds,
      "train_s": result.run_seconds,
      "env_steps_per_s": trainer_steps * runs / result.run_seconds,
      "eval_episodes": cfg.eval_episodes,
      "command": "python scripts/curriculum.py " + shlex.join(sys.argv[1:]),
  }


def result_init_policy(task: str, cfg: CurriculumConfig) -> str | None:
  """The source --init-from gives `task` (as written there), or None."""
  return json.loads(cfg.init_from).get(task)


def _init_policies(cfg: CurriculumConfig) -> dict[str, str]:
  """{task: policy path} from --init-from, checked up front."""
  try:
    init_from = json.loads(cfg.init_from)
  except json.JSONDecodeError as e:
    raise ValueError(f"--init-from is not valid JSON ({e}): {cfg.init_from!r}") from None
  if not isinstance(init_from, dict):
    raise ValueError(f"--init-from must be a JSON object {{task: source}}, got {cfg.init_from!r}")
  paths = {}
  for task, source in init_from.items():
    if task not in cfg.tasks:
      raise ValueError(f"--init-from names {task!r}, which is not in --tasks {list(cfg.tasks)}")
    if source in cfg.tasks:
      if cfg.tasks.index(source) >= cfg.tasks.index(task):
        raise ValueError(f"--init-from: {task!r} starts from {source!r}, which must come before it in --tasks")
      paths[task] = str(cfg.out / source / "best_policy.msgpack")
    elif pathlib.Path(source).exists():
      paths[task] = str(source)
    else:
      raise ValueError(f"--init-from: {source!r} (for {task!r}) is neither an earlier task of --tasks nor a "
                       "saved policy")
  return paths


def main(cfg: CurriculumConfig) -> None:
  if len(set(cfg.tasks)) != len(cfg.tasks):
    raise ValueError(f"--tasks names a task twice: {cfg.tasks}")
  init_policies = _init_policies(cfg)
  import mjx_envs  # pylint: disable=import-outside-toplevel

  mjx_envs.configure_cpu()
  import jax  # pylint: disable=import-outside-toplevel

  import ppo  # pylint: disable=import-outside-toplevel
  from ppo import checkpoint  # pylint: disable=import-outside-toplevel

  device = f"{jax.devices()[0].platform}:{jax.devices()[0].device_kind}"
  sweeps = [_sweep_config(task, cfg, mjx_envs, ppo, init_policies.get(task)) for task in cfg.tasks]  # every task checked up front
  pipeline = cfg.pipeline and not _on_warp(cfg, mjx_envs)
  if cfg.pipeline and not pipeline:
    print("compiling each task in turn: the warp backend captures CUDA graphs, which a compile in another "
          "thread breaks", flush=True)
  start = time.perf_counter()
  last_wall = 0.0
  # One worker compiles the next task's programs while this one trains (`ppo.prepare_sweep`).
  with concurrent.futures.ThreadPoolExecutor(1) as compiler:
    pending = compiler.submit(ppo.prepare_sweep, sweeps[0]) if pipeline else None
    for i, (task, sweep) in enumerate(zip(cfg.tasks, sweeps)):
      left = cfg.time_budget - (time.perf_counter() - start)
      if cfg.time_budget and left < last_wall:  # later tasks fit no better: skip them all
        print(f"skipping {', '.join(cfg.tasks[i:])}: {left:.0f} s left, the previous task took "
              f"{last_wall:.0f} s", flush=True)
        if pending is not None:
          pending.cancel()
        break
      tic = time.perf_counter()
      prepared = pending and pending.result()
      pending = None
      if pipeline and i + 1 < len(sweeps):
        pending = compiler.submit(ppo.prepare_sweep, sweeps[i + 1])
      result = ppo.run_sweep(sweep, progress=sys.stdout.isatty(), prepared=prepared)
      last_wall = time.perf_counter() - tic
      steps = int(result.metrics["charts/env_steps"][0, 0, -1])
      row = _row(task, cfg, result, last_wall, steps, device)
      row["compile_overlapped"] = bool(i and pipeline)  # compiled while the previous task trained
      row["physics"] = json.loads((pathlib.Path(sweep.out) / "config.json").read_text())["physics"]
      cfg.results.mkdir(parents=True, exist_ok=True)
      checkpoint.write_json(cfg.results / f"{task}.json", row)
      for name, suffix in (("metrics.npz", "_metrics.npz"), ("curves.png", "_curves.png")):  # the curves
        if (sweep.out / name).exists():
          checkpoint.atomic_write(cfg.results / f"{task}{suffix}", lambda f, n=name: f.write((sweep.out / n).read_bytes()))
      best = row["best"]
      print(f"{task}: best ent={best['ent_coef']} clip={best['clip_range']} eval success "
            f"{best['eval_success_mean']:.2f} +- {best['eval_success_std']:.2f}; {row['env_steps_total']:,} env "
            f"steps in {last_wall:.0f} s (compile {row['compile_s']:.0f} s"
            f"{', overlapping the previous task' if row['compile_overlapped'] else ''}), "
            f"{row['env_steps_per_s']:,.0f} env steps/s", flush=True)
  print(f"curriculum: {len(cfg.tasks)} tasks in {time.perf_counter() - start:.0f} s", flush=True)


def _on_warp(cfg, mjx_envs) -> bool:
  """Whether a task of `cfg` runs on the warp backend. MJX's Warp implementation records its kernels as
  CUDA graphs at a program's first run; a compile in another thread loads modules and allocates memory
  meanwhile, which invalidates the capture (an H200 call failed with "Warp CUDA error 1: invalid
  argument (in function wp_cuda_graph_create_exec)" while the next task compiled; docs/results.md), so
  on warp the tasks compile in turn."""
  backends = {getattr(mjx_envs.default_config(task, **cfg.task_options), "backend", "auto") for task in cfg.tasks}
  return any(mjx_envs.resolve_backend(b) == "warp" for b in backends)


def _sweep_config(task, cfg, mjx_envs, ppo, init_policy=None):
  episode_length = mjx_envs.default_config(task, **cfg.task_options).episode_length
  n_steps = cfg.ppo.n_steps or cfg.episodes_per_rollout * episode_length
  return ppo.SweepConfig(
      task=task, out=cfg.out / task, ent_coefs=cfg.ent_coefs, clip_ranges=cfg.clip_ranges, seeds=cfg.seeds,
      first_seed=cfg.first_seed,
      total_steps=cfg.total_steps, updates_per_chunk=cfg.updates_per_chunk, task_options=cfg.task_options,
      eval_episodes=cfg.eval_episodes, train_seconds=cfg.train_seconds, init_policy=init_policy,
      ppo=dataclasses.replace(cfg.ppo, n_steps=n_steps), hparams=cfg.hparams,
  )


if __name__ == "__main__":
  main(tyro.cli(CurriculumConfig))
