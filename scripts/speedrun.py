"""Minutes to a working policy: one PPO run that stops once its deterministic success reaches a target.

    python scripts/speedrun.py --task reach_random_cube --task-options '{"backend": "native"}' \\
        --num-envs 64 --n-steps 60 --num-minibatches 4 --updates-per-chunk 5 --reward-scale 0.01 \\
        --ent-coefs 0.01 --total-steps 1000000 --target-success 0.95 --out runs/speedrun/reach_random_cube

Every flag is the sweep's (`ppo.SweepConfig`, scripts/sweep.py), with one run (one configuration, one
seed), `--target-success 0.95` (checked on `--eval-episodes 200` fresh episodes, new ones every
`--check-every` chunks) and no TensorBoard files by default; `--total-steps` caps the run. Besides the
sweep's files in `--out` (best_policy.msgpack is the final policy: `scripts/evaluate.py --policy <out>`),
it writes speedrun.json: the wall-clock from launch to the check that reached the target and to the saved
policy, the compile apart, the env steps, the success at each check, the card.
"""

from __future__ import annotations

import time

LAUNCHED = time.time()  # the clock starts before JAX is imported: "from launch" includes it

import dataclasses  # noqa: E402
import pathlib  # noqa: E402
import sys  # noqa: E402

import tyro  # noqa: E402

import atomicio  # noqa: E402
import mjx_envs  # noqa: E402
import ppo  # noqa: E402
from mjx_envs import compile_cache  # noqa: E402

DEFAULTS = ppo.SweepConfig(out=pathlib.Path("runs/speedrun"), target_success=0.95, eval_episodes=200,
                           tensorboard=False)
SUMMARY_NAME = "speedrun.json"


def summary(cfg: ppo.SweepConfig, result: ppo.SweepResult, launched: float, finished: float) -> dict:
  """speedrun.json's record of one finished speedrun (seconds from `launched`, a time.time())."""
  import jax  # pylint: disable=import-outside-toplevel

  checks = [{"env_steps": c["env_steps"], "success_rate": c["success_rate"][0],
             "seconds": c["time"] - launched} for c in result.checks]
  reached = next((c for c in checks if c["success_rate"] >= cfg.target_success), None)
  entry = result.summary[0]
  device = jax.devices()[0]
  return {
      "task": cfg.task,
      "target_success": cfg.target_success,
      "reached": reached is not None,
      "seconds_to_target": reached and reached["seconds"],  # launch -> the check that reached it
      "wall_seconds": finished - launched,  # launch -> final evaluation done and policy saved
      "compile_seconds": result.compile_seconds,
      "train_seconds": result.run_seconds,  # training chunks and checks
      "env_steps": checks[-1]["env_steps"] if checks else None,
      "checks": checks,
      "eval_success_rate": entry.get("eval_success_rate"),  # the saved policy on other fresh episodes
      "eval_episodes": cfg.eval_episodes,
      "final_success_rate": entry["final_success_rate"],  # training episodes, last 10 % of updates
      "policy": str(pathlib.Path(cfg.out) / "best_policy.msgpack"),
      "device": {"platform": device.platform, "kind": device.device_kind},
      "num_envs": cfg.ppo.num_envs,
      "compile_cache": compile_cache.current_dir(),
      "command": sys.argv,
  }


def run(cfg: ppo.SweepConfig, launched: float = LAUNCHED) -> dict:
  """Trains `cfg` until its target (or `total_steps`) and writes `cfg.out`/speedrun.json atomically.

  Raises:
    ValueError: if `cfg` is a grid of more than one run, or has no target; and what `ppo.run_sweep` raises.
  """
  runs = len(ppo.build_grid(cfg).configs) * cfg.seeds
  if runs != 1:
    raise ValueError(f"a speedrun is one run, but these settings make {runs} (one value per --ent-coefs, "
                     "--clip-ranges, --learning-rates and --seeds 1)")
  if cfg.target_success is None:
    raise ValueError("a speedrun needs --target-success (a success rate; above 1 runs to --total-steps)")
  print(f"{cfg.task}: compiling (compile cache: {compile_cache.current_dir() or 'off'}; a cached program "
        "loads in seconds, a new one takes up to a few minutes) ...", flush=True)
  result = ppo.run_sweep(cfg)
  record = summary(cfg, result, launched, time.time())
  atomicio.write_json(pathlib.Path(cfg.out) / SUMMARY_NAME, record)
  return record


def main(argv: list[str] | None = None) -> None:
  cfg = tyro.cli(ppo.SweepConfig, default=DEFAULTS, args=argv,
                 description="One PPO run until its deterministic success reaches --target-success.")
  mjx_envs.configure_cpu(cfg.devices or None)  # before the first JAX computation
  record = run(cfg)
  reached = (f"reached {record['target_success']:g} in {record['seconds_to_target']:.1f} s"
             if record["reached"] else f"did not reach {record['target_success']:g}")
  print(f"{cfg.task}: {reached} from launch (compile {record['compile_seconds']:.1f} s, "
        f"{record['env_steps']} env steps, saved policy eval {record['eval_success_rate']}) -> "
        f"{pathlib.Path(cfg.out) / SUMMARY_NAME}")


if __name__ == "__main__":
  main()
