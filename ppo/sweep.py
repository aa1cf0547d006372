"""A grid of PPO configurations x seeds trained in one compiled program, chunk by chunk.

`run_sweep(SweepConfig(...))` builds the grid (validated before anything compiles), flattens its runs
(run r = c * S + s), splits them into equal blocks over every visible device (`ppo.sharding`: padded
with repeated runs whose outputs are dropped when the device count does not divide them), compiles
`jit(shard_map(vmap(run_chunk)))` once, and after every chunk of updates writes, atomically, into `out`:

    config.json          the sweep's settings, the derived schedule and the grid
    checkpoint.npz       the whole gridded train state + metrics so far (what `resume` continues from)
    metrics.npz          per metric [C, S, U] arrays, with the grid's axes (ent_coef [C], seed [S], ...)
    tensorboard/         TensorBoard event files, one run per configuration x seed (`ppo.event_log`)
and at the end:
    summary.json         one entry per run: ent_coef, clip_range, learning_rate, seed, final_success_rate,
                         final_return
    best_policy.msgpack  parameters + observation statistics of the run with the best final success rate
    curves.png           return and success rate against env steps, one line per configuration

Before anything compiles, `out` is checked and locked for this process (`ppo.run_dir`: a file, an
unwritable folder, a folder another process holds, or a checkpoint without `resume` is refused), and a
checkpoint to resume must carry this run's identity record (every setting that shapes the result; the
checkpoint stores it and its hash). A killed run resumed with `resume=True` continues from its last
complete chunk and gives the same result as an uninterrupted one (the program is deterministic, and its
whole state is checkpointed); its TensorBoard events are rewritten from the checkpoint's history, and
metrics.npz, summary.json, best_policy.msgpack and curves.png are rewritten at the end (a resume of a
finished run rewrites them from its checkpoint).
The checkpoint holds the unpadded [C, S, ...] state, so a run may resume on another number of devices
(then equal to the uninterrupted run within float rounding, see `ppo.sharding`).
With several processes (`jax.distributed`), every process runs the same program on its own devices and
process 0 alone writes the files.
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import functools
import itertools
import json
import math
import pathlib
import time
from typing import Annotated, Any, Callable, Mapping

import jax
import jax.numpy as jnp
import numpy as np
import tyro

import mjx_envs
from mjx_envs import compile_cache
from ppo import checkpoint, event_log, memory, plots, run_dir, sharding, transfer
from ppo.evaluate import Policy, run_statistics
from ppo.evaluate import load as load_policy
from ppo.evaluate import save as save_policy
from ppo.config import HParams, PPOConfig, stack_hparams, validate_config, validate_hparams
from ppo.train import Trainer, make_train, schedule

_DEFAULT = HParams()
SWEPT = {"learning_rate": "learning_rates", "ent_coef": "ent_coefs", "clip_range": "clip_ranges"}
EVAL_SEED = 12345  # seed of the fresh evaluation episodes (as scripts/evaluate.py)
FINAL_FRACTION = 0.1  # final_* statistics pool the episodes of the last 10 % of updates
LAUNCH_FIELDS = ("out", "devices", "train_seconds", "tensorboard", "target_success",
                 "check_every")  # how to run, not what: may differ on resume

TaskOptions = Annotated[dict[str, Any], tyro.constructors.PrimitiveConstructorSpec(
    nargs=1, metavar="JSON", instance_from_str=lambda args: mjx_envs.options.from_json(args[0]),
    is_instance=lambda x: isinstance(x, dict), str_from_instance=lambda options: [json.dumps(options)])]
"""Task config overrides: a mapping in the library, a JSON object on the command line (tyro parses it)."""


@dataclasses.dataclass(frozen=True)
class SweepConfig:
  """Train a grid of PPO configurations x seeds in one compiled program."""

  task: str = "point_reach"
  """Registered task name (see mjx_envs.registered())."""
  out: pathlib.Path = pathlib.Path("runs/sweep")
  """Output directory."""
  ent_coefs: tuple[float, ...] | None = None
  """Entropy coefficients to sweep (they replace `hparams.ent_coef`); None: `hparams.ent_coef` alone."""
  clip_ranges: tuple[float, ...] | None = None
  """Clip ranges to sweep (they replace `hparams.clip_range`); None: `hparams.clip_range` alone."""
  learning_rates: tuple[float, ...] | None = None
  """Learning rates to sweep (they replace `hparams.learning_rate`); None: `hparams.learning_rate` alone."""
  seeds: int = 1
  """Seeds per configuration (first_seed, first_seed + 1, ...)."""
  first_seed: int = 0
  """The first seed."""
  total_steps: int = 2_000_000
  """Env steps per run (rounded up to whole chunks of updates, with a warning saying to what)."""
  updates_per_chunk: int = 5
  """Updates per compiled call; progress, metrics and checkpoint are written between chunks."""
  eval_episodes: int = 0
  """After training, the deterministic policy of every run on this many fresh episodes (0 = skip);
  adds `eval_success_rate` / `eval_return` to summary.json."""
  resume: bool = False
  """Continue the run in `out` from its last checkpoint (starts afresh where there is none)."""
  train_seconds: float = 0.0
  """Wall-clock budget for training (0 = none): after the chunk that crosses it, training stops short
  of `total_steps`; the metrics, summary and evaluation then cover the steps actually done."""
  target_success: float | None = None
  """Stop once every run's deterministic success rate on `eval_episodes` fresh episodes (new ones at each
  check) reaches this, checked every `check_every` chunks (None = train to `total_steps`, which caps it)."""
  check_every: int = 1
  """Chunks between two checks of `target_success`."""
  devices: int = 0
  """Devices to spread the runs over: 0 = every visible device (of every process under jax.distributed),
  N = the first N; a run count they do not divide is padded with repeated runs whose outputs are dropped.
  On CPU, scripts/sweep.py --devices N makes N host devices (0: as XLA_FLAGS says, 1 by default)."""
  tensorboard: bool = True
  """Also write TensorBoard event files of every run to `out`/tensorboard after every chunk."""
  task_options: TaskOptions = dataclasses.field(default_factory=dict)
  """Task config overrides, e.g. {"episode_length": 30} (on the command line the JSON object
  '{"episode_length": 30}')."""
  init_policy: str | None = None
  """Start every run from this saved policy of an easier task (a best_policy.msgpack or its run
  directory) whose observation is a prefix of this task's (ppo.transfer); None: fresh networks."""
  ppo: Annotated[PPOConfig, tyro.conf.OmitArgPrefixes] = PPOConfig()
  hparams: Annotated[HParams, tyro.conf.OmitArgPrefixes] = HParams()
  """The hyperparameters of every run, but for the swept ones that `ent_coefs`, `clip_ranges` and
  `learning_rates` give."""


@dataclasses.dataclass(frozen=True)
class Grid:
  """The configurations (C) and seeds (S) of a sweep."""

  configs: list[dict[str, float]]  # the swept values of each configuration
  hparams: HParams  # leaves [C]
  seeds: list[int]
  labels: list[str]

  def keys(self) -> jax.Array:
    return run_keys(self.seeds, len(self.configs))


def run_keys(seeds: list[int], num_configs: int) -> jax.Array:
  """[C, S, 2] run keys: run (c, s) uses PRNGKey(seeds[s]) whatever c, as a lone run with that seed does."""
  keys = jnp.stack([jax.random.PRNGKey(s) for s in seeds])
  return jnp.broadcast_to(keys, (num_configs,) + keys.shape)


def swept_values(cfg: SweepConfig) -> dict[str, tuple[float, ...]]:
  """{field: values} of the three swept hyperparameters: `cfg.ent_coefs` etc., or where None the one
  value of `cfg.hparams`.

  Raises:
    ValueError: for an empty tuple, or a tuple given beside a non-default `hparams` value it would hide.
  """
  values = {}
  for field, flag in SWEPT.items():
    given, single = getattr(cfg, flag), getattr(cfg.hparams, field)
    if given is not None and not given:
      raise ValueError(f"{flag} is empty: the sweep grid needs at least one {field} value")
    if given is not None and single != getattr(_DEFAULT, field):
      raise ValueError(f"{field}={single} and {flag}={tuple(given)} are both given: {flag} replaces {field}, "
                       "give one of them")
    values[field] = (float(single),) if given is None else tuple(float(v) for v in given)
  return values


def build_grid(cfg: SweepConfig) -> Grid:
  """The cartesian grid of the swept values; raises ValueError naming the field before any compiling."""
  swept = swept_values(cfg)
  if cfg.seeds < 1:
    raise ValueError(f"seeds must be >= 1, got {cfg.seeds}")
  if cfg.eval_episodes < 0:
    raise ValueError(f"eval_episodes must be >= 0, got {cfg.eval_episodes}")
  if cfg.train_seconds < 0:
    raise ValueError(f"train_seconds must be >= 0, got {cfg.train_seconds}")
  if cfg.target_success is not None and cfg.eval_episodes < 1:
    raise ValueError(f"target_success={cfg.target_success} is checked on fresh episodes: give eval_episodes >= 1")
  if cfg.check_every < 1:
    raise ValueError(f"check_every must be >= 1 chunk, got {cfg.check_every}")
  configs = [dict(zip(swept, combo)) for combo in itertools.product(*swept.values())]
  grid = [cfg.hparams.replace(**c) for c in configs]
  for hparams in grid:
    validate_hparams(hparams)
  varied = [f for f, values in swept.items() if len(values) > 1]
  labels = [", ".join(f"{f}={c[f]:g}" for f in varied) or "default" for c in configs]
  seeds = list(range(cfg.first_seed, cfg.first_seed + cfg.seeds))
  return Grid(configs=configs, hparams=stack_hparams(grid), seeds=seeds, labels=labels)


def run_functions(trainer: Trainer, mesh: jax.sharding.Mesh) -> tuple[Callable, Callable]:
  """The sweep's `init(keys, hparams)` and `run_chunk(state, hparams)` over runs [R, ...] split over
  `mesh` (`sharding.parallel`; `run_chunk` donates its state)."""
  return sharding.parallel(trainer.init, mesh), sharding.parallel(trainer.run_chunk, mesh, donate_argnums=0)


def make_env(task: str, options: dict[str, Any], worlds: int, num_devices: int = 1) -> mjx_envs.Env:
  """`mjx_envs.make(task, **options)` for a program that steps `worlds` envs per device in one call: the
  warp backend's shared contact buffer is sized for them (unless `options` sets max_worlds), and it is
  refused on several devices (MuJoCo Warp models are not sharded across devices)."""
  env = mjx_envs.make_for_worlds(task, worlds, **options)
  if getattr(getattr(env, "config", None), "backend", None) == "warp" and num_devices > 1:
    raise ValueError(
        f"backend 'warp' runs on one device per process (MuJoCo Warp models are not sharded across "
        f"devices), but the sweep's mesh has {num_devices}: start one process per GPU with --distributed "
        "(each trains its share of the runs, ppo.multiprocess), or use --devices 1 or backend 'mjx'")
  return env


@functools.lru_cache(maxsize=8)
def _program(task: str, task_options: str, config: PPOConfig, total_steps: int, updates_per_chunk: int,
             mesh: jax.sharding.Mesh, worlds: int):
  """(env, trainer, init, run_chunk) for these static settings (`task_options` as canonical JSON text, a
  hashable key), built once per process: a later sweep with other swept *values* (or a resume) reuses the
  compiled programs, since those values are traced.
  `init` and `run_chunk` map runs [padded_runs, ...] split over `mesh` (`sharding.parallel`); `worlds`
  is the most envs one device steps in one call (its runs x envs), which the warp backend's shared
  contact buffer is sized for."""
  env = make_env(task, json.loads(task_options), worlds, mesh.size)
  trainer = make_train(env, config, total_steps, updates_per_chunk)
  return (env, trainer) + run_functions(trainer, mesh)


@dataclasses.dataclass
class SweepResult:
  """What `run_sweep` wrote, in memory."""

  summary: list[dict[str, Any]]
  metrics: dict[str, np.ndarray]  # [C, S, U]
  compile_seconds: float  # building and compiling the programs (0 when cached) and init / loading
  run_seconds: float
  checks: list[dict[str, Any]] = dataclasses.field(default_factory=list)  # target_success checks, in order


@dataclasses.dataclass
class PreparedSweep:
  """A sweep's compiled programs, built by `prepare_sweep` before (or while something else) trains.

  Compiling needs only the shapes and shardings of the train state, not its values, so a sweep can be
  compiled in a background thread while another one trains (`scripts/curriculum.py` compiles the next
  task this way): XLA compiles off the GIL, on the host's cores, while the device trains.
  """

  cfg: SweepConfig
  grid: Grid
  task_options: dict[str, Any]
  run_config: dict[str, Any]  # the run's identity record (`run_identity`), stored in its checkpoint
  run: run_dir.RunDir | None  # the claimed output folder (None on processes that do not write)
  layout: sharding.RunLayout
  env: Any
  trainer: Trainer
  init: Callable  # jitted init(keys, hparams) over runs [padded_runs, ...]
  run_chunk: Callable  # the compiled training chunk (state, hparams) -> (state, metrics); donates state
  evaluate: Callable | None  # the compiled evaluation (params, obs_stats, keys), None when eval_episodes = 0
  compile_seconds: float  # building the env and the trainer, tracing and compiling both programs


def prepare_sweep(cfg: SweepConfig) -> PreparedSweep:
  """Validates `cfg`, claims its output folder (`ppo.run_dir.claim`, before anything compiles: it holds
  the folder's lock until `run_sweep` ends) and compiles its training chunk and (if `cfg.eval_episodes`)
  its evaluation, side by side in two threads, from abstract inputs; nothing runs on the device.

  Raises:
    ValueError: on a bad grid, task option or PPO setting, a checkpoint that is not this run's, or a
      sweep whose memory estimate exceeds the device's (`ppo.memory`).
    And what `ppo.run_dir.claim` raises for an output folder that cannot be used.
  """
  tic = time.perf_counter()
  grid = build_grid(cfg)
  task_options = _task_options(cfg)
  run_config = run_identity(cfg, task_options)
  layout = sharding.RunLayout(sharding.run_mesh(cfg.devices), len(grid.configs) * len(grid.seeds))
  worlds = layout.padded_runs // layout.num_devices * max(cfg.ppo.num_envs, cfg.eval_episodes)
  run = None
  if sharding.is_writer():
    run = run_dir.claim(cfg.out, cfg.resume, run_config, run_config["schedule"]["num_chunks"])
  try:
    env, trainer, init, run_chunk = _program(
        cfg.task, json.dumps(task_options, sort_keys=True), cfg.ppo, cfg.total_steps, cfg.updates_per_chunk,
        layout.mesh, worlds,
    )
    # The inputs as `run_sweep` will pass them: leaves [padded_runs, ...] split over the mesh.
    keys, hparams = layout.abstract(_run_inputs(grid))
    state = layout.abstract(jax.eval_shape(init, keys, hparams))
    memory.check_sweep(env, trainer, layout.mesh, state)  # refuses what cannot fit, before the compile
    evaluate = None
    if cfg.eval_episodes > 0:
      evaluate = sharding.parallel(
          run_statistics(env, trainer.networks, cfg.ppo, cfg.eval_episodes), layout.mesh
      )
    with concurrent.futures.ThreadPoolExecutor(2) as pool:
      train_job = pool.submit(lambda: run_chunk.lower(state, hparams).compile())
      eval_job = evaluate and pool.submit(lambda: evaluate.lower(state.params, state.obs_stats, keys).compile())
      compiled, evaluate = train_job.result(), eval_job and eval_job.result()
  except BaseException:
    if run is not None:
      run.release()
    raise
  return PreparedSweep(cfg, grid, task_options, run_config, run, layout, env, trainer, init, compiled, evaluate,
                       time.perf_counter() - tic)


def run_identity(cfg: SweepConfig, task_options: Mapping[str, Any]) -> dict[str, Any]:
  """What makes a sweep's result: its settings (less how it is launched, `LAUNCH_FIELDS`), the task's whole
  config (defaults included) and the schedule; built without compiling. A checkpoint holds it, so that a
  resume of other settings is refused. Raises ValueError for a bad task option or PPO setting."""
  task_config = mjx_envs.default_config(cfg.task, **task_options)
  validate_config(cfg.ppo, task_config.episode_length)
  steps_per_update = cfg.ppo.num_envs * cfg.ppo.rollout_length(task_config.episode_length)
  updates_per_chunk, num_chunks = schedule(cfg.total_steps, steps_per_update, cfg.updates_per_chunk)
  sweep = {k: v for k, v in _settings_record(cfg, task_options).items() if k not in LAUNCH_FIELDS}
  record = {
      "sweep": sweep,
      "task_config": dataclasses.asdict(task_config),
      "schedule": {"steps_per_update": steps_per_update, "updates_per_chunk": updates_per_chunk,
                   "num_chunks": num_chunks},
  }
  return json.loads(json.dumps(record))  # tuples -> lists, as they read back


def run_sweep(
    cfg: SweepConfig,
    progress: bool = True,
    on_chunk: Callable[[int], None] | None = None,
    prepared: PreparedSweep | None = None,
) -> SweepResult:
  """Trains the grid of `cfg` chunk by chunk into `cfg.out` (see the module docstring).

  On the warp backend under several processes (`jax.distributed`), every process trains its share of the
  runs on its own device instead and process 0 merges them (`ppo.multiprocess`).

  Args:
    cfg: the sweep.
    progress: show a rich progress bar.
    on_chunk: called with the number of chunks done after each chunk's files are written.
    prepared: `prepare_sweep(cfg)` done beforehand (e.g. while another sweep trained); compiled here if
      None. Its compile time is then reported in `compile_seconds` although it overlapped something else.
  """
  from ppo import multiprocess  # pylint: disable=import-outside-toplevel  (it builds on this module)

  if prepared is None and multiprocess.splits(cfg):  # warp under several processes: one share each
    return multiprocess.run_split_sweep(cfg, progress, on_chunk)
  if prepared is None:
    prepared = prepare_sweep(cfg)
  elif prepared.cfg != cfg:
    raise ValueError(f"prepared is the program of another sweep ({prepared.cfg.task}), not of this one ({cfg.task})")
  if prepared.run is not None and prepared.run.released:
    raise ValueError("this PreparedSweep has trained already (its output folder is released): prepare it again")
  try:
    return _train(prepared, progress, on_chunk)
  finally:
    if prepared.run is not None:
      prepared.run.release()


def _train(prepared: PreparedSweep, progress: bool, on_chunk: Callable[[int], None] | None) -> SweepResult:
  cfg, grid, layout, trainer = prepared.cfg, prepared.grid, prepared.layout, prepared.trainer
  shape = (len(grid.configs), len(grid.seeds))
  writer = sharding.is_writer()
  out = pathlib.Path(cfg.out)
  if writer:
    resuming = prepared.run.resuming
    checkpoint.write_json(out / "config.json", _config_record(prepared))
  else:
    resuming = cfg.resume and (out / run_dir.CHECKPOINT_NAME).exists()

  keys, run_hparams = _run_inputs(grid)
  start = time.perf_counter()
  hparams = layout.shard(run_hparams)
  if resuming:
    template = jax.tree.map(
        lambda x: jax.ShapeDtypeStruct(shape + x.shape[1:], x.dtype),
        jax.eval_shape(jax.vmap(trainer.init), keys, run_hparams),
    )
    host_state, history, chunks_done = checkpoint.load_checkpoint(out / run_dir.CHECKPOINT_NAME, template)
    state = layout.shard(_runs(host_state))
  else:
    state, history, chunks_done = prepared.init(layout.shard(keys), hparams), {}, 0
    if cfg.init_policy:
      state = layout.shard(_warm_started(layout.gather(state), cfg, prepared))
  jax.block_until_ready(state)
  compile_seconds = prepared.compile_seconds + time.perf_counter() - start
  compiled, evaluate = prepared.run_chunk, prepared.evaluate
  eval_keys = evaluate and layout.shard(np.broadcast_to(jax.random.PRNGKey(EVAL_SEED), (layout.num_runs, 2)))

  run_seconds, checks = 0.0, []
  run_steps = trainer.updates_per_chunk * trainer.steps_per_update
  events = None
  if cfg.tensorboard and writer:  # rewritten from the history this session starts from
    events = event_log.SweepEventLog(out, grid.labels, grid.seeds, history)
  try:
    with _Progress(progress and writer, trainer.total_steps * math.prod(shape),
                   chunks_done * run_steps * math.prod(shape)) as bar:
      for chunk in range(chunks_done, trainer.num_chunks):
        tic = time.perf_counter()
        state, metrics = compiled(state, hparams)
        metrics = _grid_shaped(layout.gather(metrics), shape)
        check_physics(metrics, prepared.env)
        seconds = time.perf_counter() - tic
        run_seconds += seconds
        metrics["charts/sps"] = np.full(metrics["charts/env_steps"].shape, run_steps / seconds, np.float32)
        history = {k: np.concatenate([history[k], v], -1) if k in history else v for k, v in metrics.items()}
        host_state = _grid_shaped(layout.gather(state), shape)
        if events is not None:  # before the checkpoint: the events never hold less than it
          events.write(metrics)
        if writer:
          checkpoint.save_checkpoint(out / run_dir.CHECKPOINT_NAME, host_state, history, chunk + 1,
                                     prepared.run_config)
          checkpoint.write_npz(out / "metrics.npz", _with_axes(history, grid))  # stored: no deflate per chunk
        bar.advance(run_steps * math.prod(shape), seconds, metrics)
        if on_chunk is not None:
          on_chunk(chunk + 1)
        if cfg.target_success is not None and ((chunk + 1) % cfg.check_every == 0 or chunk + 1 == trainer.num_chunks):
          tic = time.perf_counter()
          keys = layout.shard(np.broadcast_to(jax.random.fold_in(jax.random.PRNGKey(EVAL_SEED), chunk + 1),
                                              (layout.num_runs, 2)))
          success = layout.gather(evaluate(state.params, state.obs_stats, keys))["success_rate"]
          run_seconds += time.perf_counter() - tic
          checks.append({"chunks": chunk + 1, "env_steps": int(np.max(metrics["charts/env_steps"])),
                         "success_rate": [float(x) for x in success], "time": time.time(),
                         "run_seconds": run_seconds})
          if min(success) >= cfg.target_success:
            print(f"{cfg.task}: target_success={cfg.target_success:g} reached after {chunk + 1} of "
                  f"{trainer.num_chunks} chunks; stopping", flush=True)
            break
        if cfg.train_seconds and run_seconds >= cfg.train_seconds and chunk + 1 < trainer.num_chunks:
          print(f"{cfg.task}: train_seconds={cfg.train_seconds:g} reached after {chunk + 1} of "
                f"{trainer.num_chunks} chunks; stopping early", flush=True)
          break
  finally:
    if events is not None:
      events.close()

  summary = summarize(history, grid)
  if evaluate is not None:
    tic = time.perf_counter()
    stats = layout.gather(evaluate(state.params, state.obs_stats, eval_keys))
    check_physics({"charts/physics_overflow": stats["physics_overflow"]}, prepared.env)
    for entry, success, ret in zip(summary, stats["success_rate"], stats["mean_return"]):
      entry.update(eval_success_rate=float(success), eval_return=float(ret), eval_episodes=cfg.eval_episodes)
    run_seconds += time.perf_counter() - tic
  if writer:
    # deflated at the end (also when resuming a finished run), as results keep it; not per chunk (atomicio)
    checkpoint.write_npz(out / "metrics.npz", _with_axes(history, grid), compress=True)
    checkpoint.write_json(out / "summary.json", summary)
    _save_best_policy(out / "best_policy.msgpack", host_state, history, summary, grid, cfg, prepared)
    plots.plot_curves(history, grid.labels, out / "curves.png", title=cfg.task)
  return SweepResult(summary, history, compile_seconds, run_seconds, checks)


def check_physics(metrics: dict[str, np.ndarray], env: Any) -> None:
  """Raises when a chunk had transitions whose contacts overflowed the physics' buffers (warp backend):
  MuJoCo Warp drops the contacts that do not fit, so such a run would learn other physics."""
  overflows = int(np.nansum(metrics.get("charts/physics_overflow", 0)))
  if overflows:
    config = getattr(env, "config", None)
    raise RuntimeError(
        f"{overflows} transitions overflowed the physics' contact or constraint buffers (contacts_per_world="
        f"{getattr(config, 'contacts_per_world', '?')}, constraints_per_world="
        f"{getattr(config, 'constraints_per_world', '?')}): raise them with --task-options, e.g. "
        "'{\"contacts_per_world\": 64, \"constraints_per_world\": 320}'; those episodes ended with "
        "metrics['physics_overflow'] = 1")


def _warm_started(state, cfg: SweepConfig, prepared: PreparedSweep):
  """The initial host state [R, ...] with every run's networks from `cfg.init_policy` (ppo.transfer)."""
  path = pathlib.Path(cfg.init_policy)
  source = load_policy(path / "best_policy.msgpack" if path.is_dir() else path)
  env = prepared.env
  transfer.check_compatible(source, env.observation_size, env.action_size, cfg.ppo)
  params, obs_stats = transfer.warm_start(state.params, state.obs_stats, source,
                                          max_count=prepared.trainer.steps_per_update)
  return state.replace(params=params, obs_stats=obs_stats)


def _run_inputs(grid: Grid) -> tuple[Any, HParams]:
  """(keys [R, 2], hparams with leaves [R]) of every run, run r = (c, s) = divmod(r, S)."""
  return _runs(grid.keys()), jax.tree.map(lambda x: np.repeat(x, len(grid.seeds)), grid.hparams)


def _runs(tree: Any) -> Any:
  """Host leaves [C, S, ...] -> [C * S, ...], run r = c * S + s."""
  return jax.tree.map(lambda x: np.reshape(x, (-1,) + np.shape(x)[2:]), tree)


def _grid_shaped(tree: Any, shape: tuple[int, int]) -> Any:
  """Host leaves [C * S, ...] -> [C, S, ...]."""
  return jax.tree.map(lambda x: np.reshape(x, shape + np.shape(x)[1:]), tree)


def summarize(metrics: dict[str, np.ndarray], grid: Grid) -> list[dict[str, Any]]:
  """One entry per run, with the final statistics pooled over the episodes of the last 10 % of updates."""
  num_updates = metrics["charts/episodes"].shape[-1]
  window = slice(num_updates - max(1, math.ceil(FINAL_FRACTION * num_updates)), None)
  episodes = metrics["charts/episodes"][..., window]

  def pooled(key):
    values = np.nan_to_num(metrics[key][..., window]) * episodes
    with np.errstate(invalid="ignore", divide="ignore"):
      return values.sum(-1) / episodes.sum(-1)  # NaN where no episode finished in the window

  success, returns = pooled("charts/success_rate"), pooled("charts/episode_return")
  summary = []
  for c, config in enumerate(grid.configs):
    for s, seed in enumerate(grid.seeds):
      summary.append({
          **{k: float(v) for k, v in config.items()},
          "seed": seed,
          "final_success_rate": _json_float(success[c, s]),
          "final_return": _json_float(returns[c, s]),
      })
  return summary


def _task_options(cfg: SweepConfig) -> dict[str, Any]:
  if not isinstance(cfg.task_options, Mapping):
    raise ValueError(f"task_options must be a mapping of task config overrides, got {cfg.task_options!r}")
  return dict(cfg.task_options)


def _json_float(x) -> float | None:
  return None if not np.isfinite(x) else float(x)


def physics_record(env: Any) -> dict[str, Any]:
  """The physics a run used: the resolved backend ('auto' picks one per machine) and its budgets."""
  config = getattr(env, "config", None)
  fields = ("backend", "timestep", "n_substeps", "contacts_per_world", "constraints_per_world", "max_worlds")
  return {f: getattr(config, f) for f in fields if hasattr(config, f)}


def _settings_record(cfg: SweepConfig, task_options: Mapping[str, Any]) -> dict[str, Any]:
  """`cfg`'s settings (less `resume`) in the layout the identity record has always had, so that runs
  checkpointed before still resume: the swept values resolved, the other hyperparameters flat beside them
  (`clip_range_vf` None for no clipping, as JSON has no inf), task_options as JSON text."""
  sweep = {k: v for k, v in dataclasses.asdict(cfg).items() if k not in ("resume", "hparams")}
  sweep.update({SWEPT[field]: list(values) for field, values in swept_values(cfg).items()})
  for field in dataclasses.fields(HParams):
    if field.name not in SWEPT:
      sweep[field.name] = float(getattr(cfg.hparams, field.name))
  if math.isinf(sweep["clip_range_vf"]):
    sweep["clip_range_vf"] = None
  sweep["task_options"] = json.dumps(dict(task_options))  # the text it was when SweepConfig took a string
  sweep["out"] = str(cfg.out)
  return sweep


def _config_record(prepared: PreparedSweep) -> dict[str, Any]:
  cfg, trainer, grid, layout = prepared.cfg, prepared.trainer, prepared.grid, prepared.layout
  sweep = _settings_record(cfg, prepared.task_options)
  return {
      "sweep": json.loads(json.dumps(sweep)),  # tuples -> lists, as they read back
      "task_options": prepared.task_options,
      "task_config": prepared.run_config["task_config"],
      "run_hash": checkpoint.config_hash(prepared.run_config),
      "physics": physics_record(prepared.env),
      "schedule": {
          "n_steps": trainer.n_steps,
          "steps_per_update": trainer.steps_per_update,
          "updates_per_chunk": trainer.updates_per_chunk,
          "num_chunks": trainer.num_chunks,
          "num_updates": trainer.num_updates,
          "total_steps_per_run": trainer.total_steps,
      },
      "grid": grid.configs,
      "seeds": grid.seeds,
      "devices": {
          "platform": layout.mesh.devices.flat[0].platform,
          "count": layout.num_devices,
          "processes": jax.process_count(),
          "padded_runs": layout.padded_runs,
      },
      "compile_cache": compile_cache.current_dir(),  # None: off (mjx_envs.compile_cache)
  }


def _with_axes(history: dict[str, np.ndarray], grid: Grid) -> dict[str, np.ndarray]:
  axes = {f: np.array([c[f] for c in grid.configs]) for f in SWEPT}
  return {**history, **axes, "seed": np.array(grid.seeds), "label": np.array(grid.labels)}


def _save_best_policy(path, state, history, summary, grid, cfg, prepared) -> None:
  """Saves the run with the highest final success rate (ties: highest final return)."""
  missing_last = lambda x: -math.inf if x is None else x  # None: no episode finished in the window
  rank = lambda e: (missing_last(e["final_success_rate"]), missing_last(e["final_return"]))
  best = max(range(len(summary)), key=lambda i: rank(summary[i]))
  c, s = divmod(best, len(grid.seeds))
  pick = lambda tree: jax.tree.map(lambda x: x[c, s], tree)
  meta = {
      "task": cfg.task,
      "task_options": prepared.task_options,
      "env_steps": int(history["charts/env_steps"][c, s, -1]),  # the steps done (see train_seconds)
      **summary[best],
  }
  policy = Policy(prepared.trainer.networks, pick(state.params), pick(state.obs_stats), cfg.ppo, meta)
  save_policy(path, policy, prepared.env)


class _Progress:
  """A rich progress bar over env steps (all runs together) with steps/s, return and success rate."""

  def __init__(self, enabled: bool, total: int, completed: int):
    self.enabled, self.total, self.completed = enabled, total, completed

  def __enter__(self):
    if self.enabled:
      from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

      self.bar = Progress(
          TextColumn("[bold]PPO"), BarColumn(), TextColumn("{task.completed:.3g}/{task.total:.3g} steps"),
          TimeRemainingColumn(), TextColumn("{task.fields[stats]}"),
      )
      self.bar.__enter__()
      self.task = self.bar.add_task("train", total=self.total, completed=self.completed, stats="compiled")
    return self

  def advance(self, steps: int, seconds: float, metrics: dict[str, np.ndarray]) -> None:
    if not self.enabled:
      return
    with np.errstate(invalid="ignore"):
      last = lambda k: np.nanmean(metrics[k][..., -1]) if np.isfinite(metrics[k][..., -1]).any() else np.nan
      stats = f"{steps / seconds:,.0f} steps/s  return {last('charts/episode_return'):.2f}  success {last('charts/success_rate'):.2f}"
    self.bar.update(self.task, advance=steps, stats=stats)

  def __exit__(self, *exc):
    if self.enabled:
      self.bar.__exit__(*exc)
