"""A warp sweep split over processes, one device each: every process trains its share of the runs.

The warp backend's program is not sharded (MuJoCo Warp models live on one device), so under
`jax.distributed` a sweep on it is not one program over every device (`ppo.sharding`) but one program
per process: the flattened runs (run r = c * S + s) are cut into `num_processes` contiguous shares
(`shares`), and process k trains its share on its own local device, with exactly the keys and
hyperparameters the one-process sweep gives those runs (`ppo.sweep.run_keys`). Its state lives in a
normal resumable run folder of its own:

    out/processes/<k>/.lock, checkpoint.npz   (its runs' state and metrics after every chunk)
    out/processes/<k>/evaluation.npz          (eval_episodes > 0: its runs' deterministic statistics)

When every process has trained its share (a barrier of jax.distributed's coordination service), process 0
merges the shares into `out` exactly as a one-process sweep writes it (config.json, checkpoint.npz,
metrics.npz, summary.json, best_policy.msgpack, curves.png, tensorboard/; config.json's `devices`
record says `"split": "processes"`). A killed process makes the others stop (jax.distributed ends every
process when one is lost); the same command with --resume continues every share from its last chunk.

`out` must be one folder that every process sees (on several hosts, a shared filesystem). The merged
checkpoint.npz is a one-process sweep's, so `out` may also be resumed by one process (it rewrites the
files). Only `ppo.run_sweep` calls this (`splits` says when); TensorBoard events are written at the
merge, not per chunk, and `train_seconds` is refused (the processes would stop at different chunks).
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
import pathlib
import time
from typing import Any, Callable

import jax
import numpy as np
from jax._src import distributed  # the coordination service's barrier, as jax.experimental's checkpointing uses it
from jax.sharding import Mesh

import mjx_envs
from ppo import checkpoint, event_log, plots, run_dir, sharding
from ppo import sweep as sweep_lib
from ppo.evaluate import run_statistics

PROCESSES_DIR = "processes"
EVALUATION_NAME = "evaluation.npz"
BARRIER_TIMEOUT_MS = 7 * 24 * 3600 * 1000  # shares may finish hours apart; a lost process ends the wait sooner
_barriers = itertools.count()


def splits(cfg: sweep_lib.SweepConfig) -> bool:
  """Whether `cfg` runs as shares over processes: the warp backend under several processes."""
  if jax.process_count() == 1:
    return False
  task_config = mjx_envs.default_config(cfg.task, **sweep_lib._task_options(cfg))
  backend = getattr(task_config, "backend", None)
  return backend is not None and mjx_envs.physics.resolve_backend(backend) == "warp"


def shares(num_runs: int, num_processes: int) -> list[np.ndarray]:
  """The runs [0, num_runs) in `num_processes` contiguous blocks, sizes differing by at most one.

  Raises:
    ValueError: for fewer runs than processes (a process would have nothing to train).
  """
  if num_runs < num_processes:
    raise ValueError(f"the sweep has {num_runs} run(s) (configurations x seeds) for {num_processes} processes: "
                     "give at least one run per process (more --seeds), or start fewer processes")
  return np.array_split(np.arange(num_runs), num_processes)


def share_folder(out: pathlib.Path, process: int) -> pathlib.Path:
  return pathlib.Path(out) / PROCESSES_DIR / str(process)


def run_split_sweep(cfg: sweep_lib.SweepConfig, progress: bool = True,
                    on_chunk: Callable[[int], None] | None = None) -> sweep_lib.SweepResult:
  """Trains this process's share of `cfg`'s runs, waits for every process, and on process 0 merges the
  shares into `cfg.out` (see the module docstring). Returns on every process the whole sweep's result
  (process 0: summary and metrics [C, S, U]) or this process's share of it (the others: no summary, the
  metrics [R_k, U] of its runs).

  Raises:
    ValueError: for `train_seconds`, `devices` > 1, a process that sees several devices, or fewer runs
      than processes; and what `ppo.sweep.prepare_sweep` raises for a bad sweep or output folder.
  """
  if cfg.train_seconds:
    raise ValueError(f"train_seconds={cfg.train_seconds:g}: a sweep split over processes trains every run to "
                     "total_steps (each process would stop at another chunk); leave train_seconds at 0")
  if cfg.devices > 1:
    raise ValueError(f"devices={cfg.devices}: a warp sweep over processes trains on one device per process; "
                     "leave --devices at 0 (or 1) and start one process per device")
  local = jax.local_devices()
  if len(local) > 1:
    raise ValueError(f"process {jax.process_index()} sees {len(local)} {local[0].platform} devices, but a warp "
                     "sweep runs one process per device: give each process one (CUDA_VISIBLE_DEVICES, or "
                     "SLURM's --gpus-per-task=1)")
  grid = sweep_lib.build_grid(cfg)
  task_options = sweep_lib._task_options(cfg)
  run_config = sweep_lib.run_identity(cfg, task_options)
  num_chunks = run_config["schedule"]["num_chunks"]
  process, num_processes = jax.process_index(), jax.process_count()
  runs = shares(len(grid.configs) * len(grid.seeds), num_processes)[process]
  merged = None  # process 0 holds `out` from the start, so that a second sweep on it is refused at once
  if process == 0:
    merged = run_dir.claim(cfg.out, cfg.resume, run_config, num_chunks)
  try:
    tic = time.perf_counter()
    share_config = {**run_config, "share": {"runs": runs.tolist(), "processes": num_processes}}
    folder = share_folder(cfg.out, process)
    share_run = run_dir.claim(folder, cfg.resume, share_config, num_chunks)
    try:
      prepared = _prepare_share(cfg, grid, task_options, share_config, share_run, runs, local[0])
      prepared.compile_seconds = time.perf_counter() - tic
      if merged is not None:
        checkpoint.write_json(pathlib.Path(cfg.out) / "config.json", config_record(prepared, run_config))
      state, history, stats, compile_seconds, run_seconds = _train_share(
          prepared, runs, folder, progress and process == 0, on_chunk)
    finally:
      share_run.release()
    # Every share is on disk before process 0 reads them (the folder must be shared between hosts).
    _barrier(cfg.out, "every share trained")
    if merged is not None:
      summary, history = merge(prepared, run_config, num_processes)
    # and every process ends once `out` is complete (jax.distributed's shutdown allows them a few minutes)
    _barrier(cfg.out, "shares merged")
    if merged is None:
      return sweep_lib.SweepResult([], history, compile_seconds, run_seconds)
    return sweep_lib.SweepResult(summary, history, compile_seconds, run_seconds)
  finally:
    if merged is not None:
      merged.release()


def _share_inputs(grid: sweep_lib.Grid, runs: np.ndarray) -> tuple[Any, Any]:
  """(keys [R_k, 2], hparams with leaves [R_k]) of `runs`: the one-process sweep's inputs of those runs."""
  return jax.tree.map(lambda x: np.asarray(x)[runs], sweep_lib._run_inputs(grid))


def _prepare_share(cfg: sweep_lib.SweepConfig, grid: sweep_lib.Grid, task_options: dict[str, Any],
                   share_config: dict[str, Any], run: run_dir.RunDir, runs: np.ndarray,
                   device: jax.Device) -> sweep_lib.PreparedSweep:
  """The programs of this process's runs on `device` alone (a mesh of one: nothing is sharded)."""
  layout = sharding.RunLayout(Mesh(np.array([device]), (sharding.AXIS,)), len(runs))
  worlds = len(runs) * max(cfg.ppo.num_envs, cfg.eval_episodes)
  env, trainer, init, run_chunk = sweep_lib._program(
      cfg.task, json.dumps(task_options, sort_keys=True), cfg.ppo, cfg.total_steps, cfg.updates_per_chunk,
      layout.mesh, worlds)
  keys, hparams = layout.abstract(_share_inputs(grid, runs))
  state = layout.abstract(jax.eval_shape(init, keys, hparams))
  compiled = run_chunk.lower(state, hparams).compile()
  evaluate = None
  if cfg.eval_episodes > 0:
    evaluate = sharding.parallel(run_statistics(env, trainer.networks, cfg.ppo, cfg.eval_episodes), layout.mesh)
  return sweep_lib.PreparedSweep(cfg, grid, task_options, share_config, run, layout, env, trainer, init, compiled,
                                 evaluate, 0.0)


def _train_share(prepared: sweep_lib.PreparedSweep, runs: np.ndarray, folder: pathlib.Path, progress: bool,
                 on_chunk: Callable[[int], None] | None):
  """Trains `runs` chunk by chunk, checkpointing into `folder` after every chunk, then evaluates them.

  Returns:
    (host state [R_k, ...], metrics history [R_k, U], evaluation statistics [R_k] or None,
     compile seconds, run seconds).
  """
  cfg, layout, trainer = prepared.cfg, prepared.layout, prepared.trainer
  keys, run_hparams = _share_inputs(prepared.grid, runs)
  start = time.perf_counter()
  hparams = layout.shard(run_hparams)
  if prepared.run.resuming:
    template = jax.eval_shape(jax.vmap(trainer.init), keys, run_hparams)
    host_state, history, chunks_done = checkpoint.load_checkpoint(folder / run_dir.CHECKPOINT_NAME, template)
    state = layout.shard(host_state)
  else:
    state, history, chunks_done = prepared.init(layout.shard(keys), hparams), {}, 0
    if cfg.init_policy:
      state = layout.shard(sweep_lib._warm_started(jax.device_get(state), cfg, prepared))
    host_state = jax.device_get(state)
  jax.block_until_ready(state)
  compile_seconds = prepared.compile_seconds + time.perf_counter() - start

  run_seconds = 0.0
  run_steps = trainer.updates_per_chunk * trainer.steps_per_update
  with sweep_lib._Progress(progress, trainer.total_steps * len(runs), chunks_done * run_steps * len(runs)) as bar:
    for chunk in range(chunks_done, trainer.num_chunks):
      tic = time.perf_counter()
      state, metrics = prepared.run_chunk(state, hparams)
      metrics = jax.device_get(metrics)
      sweep_lib.check_physics(metrics, prepared.env)
      seconds = time.perf_counter() - tic
      run_seconds += seconds
      metrics["charts/sps"] = np.full(metrics["charts/env_steps"].shape, run_steps / seconds, np.float32)
      history = {k: np.concatenate([history[k], v], -1) if k in history else v for k, v in metrics.items()}
      host_state = jax.device_get(state)
      checkpoint.save_checkpoint(folder / run_dir.CHECKPOINT_NAME, host_state, history, chunk + 1,
                                 prepared.run_config)
      bar.advance(run_steps * len(runs), seconds, metrics)
      if on_chunk is not None:
        on_chunk(chunk + 1)

  stats = None
  if prepared.evaluate is not None:
    tic = time.perf_counter()
    eval_keys = layout.shard(np.broadcast_to(jax.random.PRNGKey(sweep_lib.EVAL_SEED), (len(runs), 2)))
    stats = jax.device_get(prepared.evaluate(state.params, state.obs_stats, eval_keys))
    sweep_lib.check_physics({"charts/physics_overflow": stats["physics_overflow"]}, prepared.env)
    stats = {k: np.asarray(stats[k]) for k in ("success_rate", "mean_return")}
    checkpoint.write_npz(folder / EVALUATION_NAME, stats)
    run_seconds += time.perf_counter() - tic
  return host_state, history, stats, compile_seconds, run_seconds


def _load_share(prepared: sweep_lib.PreparedSweep, process: int, runs: np.ndarray, num_processes: int):
  """(state [R_k, ...], history [R_k, U], evaluation or None) of process `process`'s finished share."""
  folder = share_folder(prepared.cfg.out, process)
  path = folder / run_dir.CHECKPOINT_NAME
  share_config = {**prepared.run_config, "share": {"runs": runs.tolist(), "processes": num_processes}}
  header = checkpoint.read_header(path)
  if header.run_hash != checkpoint.config_hash(share_config) or header.chunks_done != prepared.trainer.num_chunks:
    raise ValueError(f"{path} is not the finished share of process {process} of this sweep ({header.chunks_done} "
                     f"of {prepared.trainer.num_chunks} chunks): run the sweep again with --resume on every process")
  keys, hparams = _share_inputs(prepared.grid, runs)
  template = jax.eval_shape(jax.vmap(prepared.trainer.init), keys, hparams)
  state, history, _ = checkpoint.load_checkpoint(path, template)
  stats = None
  if prepared.cfg.eval_episodes > 0:
    with np.load(folder / EVALUATION_NAME) as data:
      stats = {k: data[k] for k in data.files}
  return state, history, stats


def merge(prepared: sweep_lib.PreparedSweep, run_config: dict[str, Any], num_processes: int):
  """Process 0: the shares of every process joined into `out`, as a one-process sweep writes it.

  Args:
    prepared: this process's share (its env, trainer and grid are every share's).
    run_config: the sweep's identity record (`ppo.sweep.run_identity`), which the merged checkpoint holds.
  Returns:
    (summary, metrics history [C, S, U]).
  """
  cfg, grid = prepared.cfg, prepared.grid
  shape = (len(grid.configs), len(grid.seeds))
  parts = [_load_share(prepared, k, runs, num_processes)
           for k, runs in enumerate(shares(math.prod(shape), num_processes))]
  joined = lambda *leaves: np.concatenate(leaves).reshape(shape + leaves[0].shape[1:])
  state = jax.tree.map(joined, *[p[0] for p in parts])
  history = jax.tree.map(joined, *[p[1] for p in parts])
  summary = sweep_lib.summarize(history, grid)
  if cfg.eval_episodes > 0:
    success = np.concatenate([p[2]["success_rate"] for p in parts])
    returns = np.concatenate([p[2]["mean_return"] for p in parts])
    for entry, s, r in zip(summary, success, returns):
      entry.update(eval_success_rate=float(s), eval_return=float(r), eval_episodes=cfg.eval_episodes)

  out = pathlib.Path(cfg.out)
  whole = dataclasses.replace(prepared, run_config=run_config)
  checkpoint.save_checkpoint(out / run_dir.CHECKPOINT_NAME, state, history, prepared.trainer.num_chunks, run_config)
  if cfg.tensorboard:
    event_log.SweepEventLog(out, grid.labels, grid.seeds, history).close()
  checkpoint.write_npz(out / "metrics.npz", sweep_lib._with_axes(history, grid), compress=True)
  checkpoint.write_json(out / "summary.json", summary)
  sweep_lib._save_best_policy(out / "best_policy.msgpack", state, history, summary, grid, cfg, whole)
  plots.plot_curves(history, grid.labels, out / "curves.png", title=cfg.task)
  return summary, history


def config_record(prepared: sweep_lib.PreparedSweep, run_config: dict[str, Any]) -> dict[str, Any]:
  """The merged folder's config.json: a one-process sweep's, its `devices` record naming the split."""
  record = sweep_lib._config_record(dataclasses.replace(prepared, run_config=run_config))
  record["devices"] = {"platform": prepared.layout.mesh.devices.flat[0].platform, "count": jax.process_count(),
                       "processes": jax.process_count(),
                       "padded_runs": len(prepared.grid.configs) * len(prepared.grid.seeds), "split": "processes"}
  return record


def _barrier(out: pathlib.Path, name: str) -> None:
  """Waits until every process gets here. Not `multihost_utils.sync_global_devices`: its CPU collective
  (gloo) gives up when the processes arrive more than 30 s apart, as shares that train for hours do."""
  client = distributed.global_state.client
  if client is not None:
    client.wait_at_barrier(f"ppo.multiprocess {out} {name} {next(_barriers)}", timeout_in_ms=BARRIER_TIMEOUT_MS)
