"""Peer reference: Brax PPO training MuJoCo Playground's PandaPickCube with Playground's tuned config.

    python benchmarks/brax_ppo_peer.py --num-timesteps 5000000 --json brax_ppo.json

Needs `playground` (and its Menagerie Panda file, see benchmarks/README.md) in the same environment; it
is never a dependency of this package. Reports Brax's own steady-state `training/sps` (env steps/s of
training, evaluation excluded) per evaluation interval, and the time to the first progress call apart
(compilation plus the first evaluation). Compare with `benchmarks/ppo_throughput.py` run on the same
machine in the same call.

Brax 0.14.2's trainer calls `jax.device_put_replicated`, which newer JAX removed: the training then
runs under `mjx_envs.interop.brax_env.brax_trainer_compat()` (a stacked copy per device, only while
the trainer runs), and the output and JSON say so.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time


def parse_args(argv=None):
  p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
  p.add_argument("--env", default="PandaPickCube")
  p.add_argument("--num-timesteps", type=int, default=5_000_000)
  p.add_argument("--num-evals", type=int, default=5)
  p.add_argument("--num-envs", type=int, default=None, help="default: Playground's tuned value")
  p.add_argument("--quick", action="store_true", help="a tiny budget (a smoke run on CPU)")
  p.add_argument("--json", metavar="PATH")
  return p.parse_args(argv)


def main(argv=None):
  args = parse_args(argv)
  import jax  # pylint: disable=import-outside-toplevel

  root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
  if root not in sys.path:
    sys.path.insert(0, root)
  from mjx_envs.interop.brax_env import brax_trainer_compat  # pylint: disable=import-outside-toplevel

  shimmed = not hasattr(jax, "device_put_replicated")
  from brax.training.agents.ppo import networks as ppo_networks  # pylint: disable=import-outside-toplevel
  from brax.training.agents.ppo import train as ppo_train  # pylint: disable=import-outside-toplevel
  from mujoco_playground import registry, wrapper  # pylint: disable=import-outside-toplevel
  from mujoco_playground.config import manipulation_params  # pylint: disable=import-outside-toplevel

  log = lambda msg: print(msg, file=sys.stderr, flush=True)
  if shimmed:
    log(f"jax {jax.__version__} lacks device_put_replicated: training under brax_trainer_compat()")
  env = registry.load(args.env, config_overrides={"impl": "jax"})
  params = manipulation_params.brax_ppo_config(args.env).to_dict()
  params["num_timesteps"] = args.num_timesteps
  params["num_evals"] = args.num_evals
  if args.num_envs:
    params["num_envs"] = args.num_envs
  if args.quick:
    params.update(num_timesteps=20_000, num_evals=2, num_envs=64, batch_size=64, num_minibatches=4,
                  num_updates_per_batch=2, num_eval_envs=16)
  net = params.pop("network_factory")
  network_factory = lambda *a, **k: ppo_networks.make_ppo_networks(*a, **k, **net)
  params.pop("num_resets_per_eval", None)

  start = time.perf_counter()
  progress = []

  def on_progress(step, metrics):
    progress.append({"step": int(step), "t": time.perf_counter() - start,
                     "sps": float(metrics.get("training/sps", float("nan"))),
                     "eval_reward": float(metrics.get("eval/episode_reward", float("nan")))})
    log(f"  step {int(step):>10,}  t {progress[-1]['t']:7.1f} s  training/sps "
        f"{progress[-1]['sps']:10,.0f}  eval reward {progress[-1]['eval_reward']:.2f}")

  log(f"Brax PPO on Playground {args.env} (impl=jax), {params['num_envs']} envs, "
      f"{params['num_timesteps']:,} steps, devices {jax.devices()}")
  with brax_trainer_compat():
    ppo_train.train(environment=env, wrap_env_fn=wrapper.wrap_for_brax_training,
                    network_factory=network_factory, progress_fn=on_progress, **params)
  wall = time.perf_counter() - start
  sps = [p["sps"] for p in progress[1:] if p["sps"] == p["sps"]]
  result = {
      "meta": {"jax": jax.__version__, "python": platform.python_version(),
               "devices": [str(d) for d in jax.devices()], "shimmed_device_put_replicated": shimmed,
               "argv": sys.argv[1:] if argv is None else list(argv)},
      "env": args.env, "num_envs": params["num_envs"], "num_timesteps": params["num_timesteps"],
      "first_progress_s": progress[0]["t"] if progress else None,
      "wall_s": wall, "training_sps": sps, "training_sps_best": max(sps) if sps else None,
      "progress": progress,
  }
  print(json.dumps({k: v for k, v in result.items() if k != "progress"}, indent=1))
  if args.json:
    import atomicio  # pylint: disable=import-outside-toplevel

    atomicio.write_json(args.json, result, indent=1, allow_nan=True)
  return result


if __name__ == "__main__":
  main()
