"""Our PPO beside Stable-Baselines3's PPO on the same task, same CPU, same run (issues #8, #11).

    python benchmarks/sb3_comparison.py --json sb3.json            # reach_random_cube, 153,600 steps
    python benchmarks/sb3_comparison.py --quick --json quick.json  # 38,400 steps

Both train the same env (our task on the native backend: ours inside its one compiled program, SB3
through `mjx_envs.interop.sb3.SB3VecEnv`, one jitted `BatchedEnv.step` per vector step) with the same
settings (`mjx_envs.interop.sb3.ppo_kwargs`: rollout, minibatch size, epochs, losses, 2 x 64 tanh networks, running
observation normalisation) for the same number of env steps; rewards are scaled in the task
(`--reward-factor` x every reward_scales entry), which both see. Reported per trainer: compile time
apart (ours: building and XLA-compiling the training program; SB3: the adapter's jitted reset and
first step, and building the model), the training wall-clock and env steps/s (env steps include
learning), and the deterministic policy's success rate on the same fresh episodes
(`gym_env.first_episode_success`, one episode per env of a `--eval-envs` vector env). Training
runs in `--chunks` timed pieces, alternating between the trainers (a chunk continues the same run:
`run_chunk` on the carried state; SB3's `learn(..., reset_num_timesteps=False)`), so that on a
shared machine both meet the same load; the ratio is ours / SB3's env steps/s over the whole run,
with its range over chunks and the load average between chunks. Needs the `[sb3]` extra.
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

import tyro

import mjx_envs
from ppo.config import PPOConfig
from ppo.sweep import TaskOptions


@dataclasses.dataclass(frozen=True)
class BenchConfig:
  """PPO env steps/s and success at the same env steps: ours vs Stable-Baselines3."""

  task: str = "reach_random_cube"
  """Registered task."""
  task_options: TaskOptions = dataclasses.field(default_factory=lambda: {"backend": "native"})
  """Task config overrides (a JSON object on the command line)."""
  total_steps: int = 153_600
  """Env steps each trainer trains (rounded up to whole rollouts by both)."""
  ppo: Annotated[PPOConfig, tyro.conf.OmitArgPrefixes] = PPOConfig(num_envs=64, n_steps=60, num_minibatches=4)
  """Both trainers' settings (SB3 batch_size = num_envs * n_steps / num_minibatches)."""
  reward_factor: float = 0.01
  """Factor on every reward scale of the task (the thesis's 1000-point bonuses; 1 = as registered)."""
  chunks: int = 4
  """Timed pieces per trainer, run alternately (ours, SB3, ours, ...); must divide the updates."""
  seed: int = 0
  """Seed of both trainers."""
  eval_envs: int = 200
  """Fresh episodes for each trainer's deterministic evaluation."""
  quick: bool = False
  """Smoke-test size: 38,400 steps in 2 chunks, 64 evaluation episodes."""
  json: pathlib.Path | None = None
  """Also write the results here (atomically)."""


def task_options(cfg: BenchConfig) -> dict:
  options = dict(cfg.task_options)
  if cfg.reward_factor != 1.0:
    scales = getattr(mjx_envs.default_config(cfg.task), "reward_scales", None)
    if scales is None:
      raise ValueError(f"task {cfg.task!r} has no reward_scales: use --reward-factor 1")
    scales = {**scales, **options.get("reward_scales", {})}
    options["reward_scales"] = {k: v * cfg.reward_factor for k, v in scales.items()}
  return options


def load() -> float:
  """The 1-minute load average."""
  return os.getloadavg()[0]


class Ours:
  """Our PPO: `make_train` chunked into `chunks` equal pieces of one compiled `run_chunk`."""

  name = "ours"

  def __init__(self, cfg, options, config, hparams, updates_per_chunk):
    import jax  # pylint: disable=import-outside-toplevel

    import ppo  # pylint: disable=import-outside-toplevel

    self.hparams, self.config = hparams, config
    env = mjx_envs.make(cfg.task, **options)
    self.trainer = ppo.make_train(env, config, cfg.total_steps, updates_per_chunk)
    self.state = jax.block_until_ready(jax.jit(self.trainer.init)(jax.random.PRNGKey(cfg.seed), hparams))
    self.compiled = jax.jit(self.trainer.run_chunk).lower(self.state, hparams).compile()
    self.env_steps, self.success = 0, []

  def chunk(self) -> int:
    import jax  # pylint: disable=import-outside-toplevel

    self.state, metrics = jax.block_until_ready(self.compiled(self.state, self.hparams))
    steps = self.trainer.updates_per_chunk * self.trainer.steps_per_update
    self.env_steps += steps
    self.success = metrics["charts/success_rate"]
    return steps

  def act(self):
    import jax  # pylint: disable=import-outside-toplevel
    import numpy as np  # pylint: disable=import-outside-toplevel

    import ppo  # pylint: disable=import-outside-toplevel

    policy = ppo.Policy(self.trainer.networks, self.state.params, self.state.obs_stats, self.config, {})
    act = jax.jit(policy.act)
    return lambda obs: np.asarray(act(obs))

  def describe(self) -> dict:
    import numpy as np  # pylint: disable=import-outside-toplevel

    return {"trainer": "ours (pure-JAX PPO, one compiled program per chunk)",
            "train_success_last_update": float(np.asarray(self.success)[-1])}


class SB3:
  """Stable-Baselines3's PPO through the adapter, `learn` continued chunk by chunk."""

  name = "SB3"

  def __init__(self, cfg, options, config, hparams, steps_per_chunk):
    import numpy as np  # pylint: disable=import-outside-toplevel
    import stable_baselines3  # pylint: disable=import-outside-toplevel

    from mjx_envs.interop import sb3  # pylint: disable=import-outside-toplevel

    self.steps_per_chunk = steps_per_chunk
    episode_length = mjx_envs.default_config(cfg.task, **options).episode_length
    self.venv = sb3.make_vec_env(cfg.task, config, **options)
    self.venv.seed(cfg.seed)
    self.venv.reset()
    self.venv.step(np.zeros((config.num_envs, self.venv.action_space.shape[0]), np.float32))  # jit
    self.model = stable_baselines3.PPO("MlpPolicy", self.venv, seed=cfg.seed, device="cpu",
                                       **sb3.ppo_kwargs(config, hparams, episode_length))
    self.env_steps = 0

  def chunk(self) -> int:
    before = self.model.num_timesteps
    self.model.learn(self.steps_per_chunk, reset_num_timesteps=False)
    self.env_steps = self.model.num_timesteps
    return self.model.num_timesteps - before

  def act(self):
    return lambda obs: self.model.predict(self.venv.normalize_obs(obs), deterministic=True)[0]

  def describe(self) -> dict:
    import numpy as np  # pylint: disable=import-outside-toplevel
    import stable_baselines3  # pylint: disable=import-outside-toplevel
    import torch  # pylint: disable=import-outside-toplevel

    return {"trainer": f"Stable-Baselines3 {stable_baselines3.__version__} PPO (torch "
                       f"{torch.__version__}, {torch.get_num_threads()} threads)",
            "train_success_last_100_episodes": float(np.mean(self.model.ep_success_buffer))}


def build(kind, *args) -> tuple[object, float]:
  tic = time.perf_counter()
  trainer = kind(*args)
  return trainer, time.perf_counter() - tic


def main() -> None:
  cfg = tyro.cli(BenchConfig)
  if cfg.quick:
    cfg = dataclasses.replace(cfg, total_steps=38_400, chunks=2, eval_envs=64)
  mjx_envs.configure_cpu()  # before the first JAX computation
  import jax  # pylint: disable=import-outside-toplevel

  import ppo  # pylint: disable=import-outside-toplevel
  from ppo import checkpoint  # pylint: disable=import-outside-toplevel

  options = task_options(cfg)
  config = cfg.ppo
  episode_length = mjx_envs.default_config(cfg.task, **options).episode_length
  n_steps = config.rollout_length(episode_length)
  hparams = ppo.HParams()
  print(f"task {cfg.task} {cfg.task_options}, {cfg.total_steps:,} env steps, {config.num_envs} envs x "
        f"{n_steps} steps, {config.num_minibatches} minibatches x {config.n_epochs} epochs; "
        f"{os.cpu_count()} CPU cores, load {load():.1f}", flush=True)
  rollout = config.num_envs * n_steps
  updates = -(-cfg.total_steps // rollout)
  if updates % cfg.chunks:
    raise ValueError(f"chunks={cfg.chunks} must divide the {updates} updates of {cfg.total_steps} steps")
  per_chunk = updates // cfg.chunks
  ours, ours_compile = build(Ours, cfg, options, config, hparams, per_chunk)
  sb3, sb3_compile = build(SB3, cfg, options, config, hparams, per_chunk * rollout)
  trainers = {"ours": (ours, ours_compile), "SB3": (sb3, sb3_compile)}
  times = {"ours": [], "SB3": []}
  loads = []
  for chunk in range(cfg.chunks):  # alternate, so that both meet the machine's load alike
    loads.append(load())
    for name, (trainer, _) in trainers.items():
      tic = time.perf_counter()
      steps = trainer.chunk()
      times[name].append((steps, time.perf_counter() - tic))
    print(f"chunk {chunk + 1}/{cfg.chunks}: " + ", ".join(
        f"{n} {s / t:,.0f} steps/s" for n, ((s, t),) in ((n, v[-1:]) for n, v in times.items())),
        flush=True)
  loads.append(load())

  from mjx_envs.interop import gym_env  # pylint: disable=import-outside-toplevel

  rows = []
  for name, (trainer, compile_s) in trainers.items():
    evaluation = gym_env.first_episode_success(
        gym_env.GymVectorEnv(cfg.task, cfg.eval_envs, **options), trainer.act())
    steps = sum(s for s, _ in times[name])
    run_s = sum(t for _, t in times[name])
    rows.append({**trainer.describe(), "name": name, "env_steps": steps, "compile_s": compile_s,
                 "run_s": run_s, "env_steps_per_s": steps / run_s,
                 "chunk_steps_per_s": [s / t for s, t in times[name]],
                 "eval_success_rate": evaluation["success_rate"],
                 "eval_mean_return": evaluation["mean_return"], "eval_episodes": evaluation["episodes"]})
  ratio = rows[0]["env_steps_per_s"] / rows[1]["env_steps_per_s"]
  chunk_ratios = [a / b for a, b in zip(rows[0]["chunk_steps_per_s"], rows[1]["chunk_steps_per_s"])]

  print(f"{'trainer':<8} {'compile s':>9} {'run s':>8} {'env steps':>10} {'steps/s':>9} {'eval success':>12}")
  for row in rows:
    print(f"{row['name']:<8} {row['compile_s']:>9.1f} {row['run_s']:>8.1f} {row['env_steps']:>10,} "
          f"{row['env_steps_per_s']:>9,.0f} {row['eval_success_rate']:>12.2f}")
  print(f"ratio (ours / SB3 env steps/s, training incl. learning): {ratio:.1f} "
        f"(per chunk {min(chunk_ratios):.1f}-{max(chunk_ratios):.1f}); load average "
        f"{min(loads):.1f}-{max(loads):.1f}")
  if cfg.json is not None:
    checkpoint.write_json(cfg.json, {
        "benchmark": "sb3_comparison",
        "command": " ".join(["python", *sys.argv]),
        "config": json.loads(json.dumps(dataclasses.asdict(cfg), default=str)),
        "task_options": options,
        "device": {"platform": jax.devices()[0].platform, "cpu_count": os.cpu_count(),
                   "machine": platform.machine(), "python": platform.python_version(),
                   "jax": jax.__version__},
        "rows": rows,
        "ratio_env_steps_per_s": ratio,
        "chunk_ratios": chunk_ratios,
        "load_average_between_chunks": loads,
    })


if __name__ == "__main__":
  main()
