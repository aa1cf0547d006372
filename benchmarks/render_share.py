"""The share of a CNN PPO training step spent rendering: one PPO chunk of a vision task timed twice in one
process, as it trains and with the camera image replaced by zeros (no kinematics for the camera, no ray
casting; the same shapes, the same CNN and the same updates).

    python benchmarks/render_share.py                                   # vision_extraction_any, 64 x 64
    python benchmarks/render_share.py --quick                           # CPU-sized
    python benchmarks/render_share.py --task-options '{"backend": "warp", "image_size": [64, 64]}' \
        --runs 3 --num-envs 256 --num-minibatches 16 --json share.json  # the GPU training's program

``render_share`` = 1 - (steps/s with images) / (steps/s with zeros): the part of a training step's
wall-clock that rendering costs. Each program is the sweep's own (`ppo.sweep.run_functions` over
`--runs` runs on one device, one seed each); compile time apart, run time the best of `--repeats`
timed chunks after a warm-up chunk.
"""

from __future__ import annotations

import copy
import dataclasses
import json
import os
import pathlib
import platform
import sys
import time
from typing import Annotated

import jax
import jax.numpy as jnp
import tyro

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))  # this checkout first

import atomicio  # noqa: E402
import mjx_envs  # noqa: E402
import ppo  # noqa: E402
from ppo import sharding  # noqa: E402
from ppo.sweep import TaskOptions, make_env, physics_record, run_functions  # noqa: E402


@dataclasses.dataclass(frozen=True)
class ShareConfig:
  """The share of a CNN PPO step spent rendering (module docstring)."""

  task: str = "vision_extraction_any"
  """A registered task with image observations (obs_mode 'vision')."""
  task_options: TaskOptions = dataclasses.field(default_factory=lambda: {"image_size": [64, 64]})
  """Task options, on the command line a JSON object."""
  runs: int = 1
  """Runs in the one program (the training's seeds x configurations)."""
  ppo: Annotated[ppo.PPOConfig, tyro.conf.OmitArgPrefixes] = ppo.PPOConfig(num_envs=64, network="cnn")
  """Each run's PPO settings."""
  updates: int = 1
  """Updates per timed chunk."""
  repeats: int = 2
  """Timed chunks per program (the best is reported)."""
  quick: bool = False
  """Smoke-test size: 36 x 36 images (the smallest NatureCNN takes), 4 envs, n_steps 10, 1 epoch, 2 minibatches, 1 repeat."""
  json: pathlib.Path | None = None
  """Also write the results here (atomically)."""


def without_rendering(env: mjx_envs.Env) -> mjx_envs.Env:
  """A copy of `env` whose camera image is zeros of its shape: what is left of a step without rendering."""
  if env.image_shape is None:
    raise ValueError("render_share needs a task with image observations (task option obs_mode='vision')")
  blank = copy.copy(env)
  blank.image_observation = lambda data: jnp.zeros(env.image_shape, jnp.float32)
  return blank


def time_chunk(cfg: ShareConfig, env: mjx_envs.Env) -> dict:
  """compile_s, run_s and env steps/s of one PPO chunk of `cfg.runs` runs of `env`."""
  steps_per_update = cfg.ppo.num_envs * cfg.ppo.rollout_length(env.episode_length)
  trainer = ppo.make_train(env, cfg.ppo, cfg.updates * steps_per_update, updates_per_chunk=cfg.updates)
  hparams = ppo.stack_hparams([ppo.HParams()] * cfg.runs)
  keys = ppo.run_keys(list(range(cfg.runs)), 1)[0]  # [runs, 2]: seeds 0, 1, ...; one configuration
  init, run_chunk = run_functions(trainer, sharding.run_mesh(1))
  tic = time.perf_counter()
  state = jax.block_until_ready(init(keys, hparams))
  compiled = run_chunk.lower(state, hparams).compile()
  compile_s = time.perf_counter() - tic
  state, _ = jax.block_until_ready(compiled(state, hparams))  # warm-up
  times = []
  for _ in range(cfg.repeats):
    tic = time.perf_counter()
    state, _ = jax.block_until_ready(compiled(state, hparams))
    times.append(time.perf_counter() - tic)
  steps = cfg.runs * cfg.updates * trainer.steps_per_update
  return {"compile_s": compile_s, "run_s": min(times), "samples_s": times, "env_steps_per_chunk": steps,
          "steps_per_s": steps / min(times), "n_steps": trainer.n_steps}


def main(argv=None) -> dict:
  cfg = tyro.cli(ShareConfig, args=argv)
  if cfg.quick:
    cfg = dataclasses.replace(
        cfg, repeats=1, updates=1, task_options={**cfg.task_options, "image_size": [36, 36]},
        ppo=dataclasses.replace(cfg.ppo, num_envs=4, n_steps=10, n_epochs=1, num_minibatches=2))
  if cfg.ppo.network != "cnn":
    raise ValueError(f"render_share measures the CNN's step: network must be 'cnn', got {cfg.ppo.network!r}")
  mjx_envs.configure_cpu()  # before the first JAX computation
  options = {"obs_mode": "vision", **cfg.task_options}
  env = make_env(cfg.task, options, cfg.runs * cfg.ppo.num_envs)
  device = jax.devices()[0]
  print(f"{cfg.task} {env.image_shape}, {cfg.runs} runs x {cfg.ppo.num_envs} envs; device {device.device_kind} "
        f"({device.platform}), {os.cpu_count()} CPU cores", flush=True)
  rows = {}
  for name, variant in (("rendered", env), ("zeros", without_rendering(env))):
    rows[name] = time_chunk(cfg, variant)
    print(f"{name:>9}: {rows[name]['steps_per_s']:>10,.0f} env steps/s  (compile {rows[name]['compile_s']:.1f} s, "
          f"chunk {rows[name]['run_s']:.3f} s)", flush=True)
  share = 1.0 - rows["rendered"]["steps_per_s"] / rows["zeros"]["steps_per_s"]  # 1 - t_zeros / t_rendered
  print(f"render share of a training step: {share:.3f} (zeros run {rows['zeros']['steps_per_s'] / rows['rendered']['steps_per_s']:.2f} x "
        f"as fast)", flush=True)
  record = {
      "benchmark": "render_share",
      "command": " ".join(["python", *sys.argv]),
      "config": json.loads(json.dumps(dataclasses.asdict(cfg), default=str)),
      "image_shape": list(env.image_shape),
      "device": {"kind": device.device_kind, "platform": device.platform, "cpu_count": os.cpu_count(),
                 "load_average": os.getloadavg(), "machine": platform.machine(), "jax": jax.__version__},
      "physics": physics_record(env),
      "rows": rows,
      "render_share": share,
  }
  if cfg.json is not None:
    atomicio.write_json(cfg.json, record, allow_nan=True)
  return record


if __name__ == "__main__":
  main()
