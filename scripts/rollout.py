"""Batched random rollout of a task: prints env and physics steps per second, compile time apart.

    python scripts/rollout.py --task reach_random_cube --num-envs 64 --steps 100
"""

from __future__ import annotations

import dataclasses
import time

import tyro


@dataclasses.dataclass
class Args:
  task: str = "reach_random_cube"
  """Registered task name (see mjx_envs.registered())."""
  num_envs: int = 64
  """Environments stepped in parallel."""
  steps: int = 100
  """Control steps per timed rollout."""
  seed: int = 0
  """PRNG seed."""
  backend: str = "mjx"
  """Physics backend: 'mjx' (MJX in the jitted program) or 'native' (MuJoCo's C engine, CPU)."""


def check_args(args: Args) -> None:
  """Raises ValueError naming the flag for a count that is not >= 1 (before anything compiles)."""
  for flag, value in (("--steps", args.steps), ("--num-envs", args.num_envs)):
    if value < 1:
      raise ValueError(f"{flag} must be >= 1, got {value}")


def main(args: Args) -> None:
  check_args(args)
  import mjx_envs  # pylint: disable=import-outside-toplevel

  mjx_envs.configure_cpu()
  import jax  # pylint: disable=import-outside-toplevel

  env = mjx_envs.BatchedEnv(mjx_envs.make(args.task, backend=args.backend), args.num_envs)

  @jax.jit
  def rollout(state, key):
    def body(state, k):
      action = jax.random.uniform(k, (args.num_envs, env.action_size), minval=-1.0, maxval=1.0)
      state = env.step(state, action)
      return state, state.reward

    return jax.lax.scan(body, state, jax.random.split(key, args.steps))

  key = jax.random.key(args.seed)
  start = time.perf_counter()
  state = jax.block_until_ready(jax.jit(env.reset)(key))
  state, rewards = jax.block_until_ready(rollout(state, key))
  compile_s = time.perf_counter() - start
  start = time.perf_counter()
  state, rewards = jax.block_until_ready(rollout(state, jax.random.fold_in(key, 1)))
  run_s = time.perf_counter() - start
  env_sps = args.num_envs * args.steps / run_s
  substeps = env.env.config.n_substeps
  print(f"task={args.task} backend={env.env.config.backend} num_envs={args.num_envs} "
        f"device={jax.devices()[0].platform}")
  print(f"compile (reset + first rollout): {compile_s:.1f} s")
  print(f"env steps/s: {env_sps:,.0f}   physics steps/s: {env_sps * substeps:,.0f}   "
        f"(mean reward {float(rewards.mean()):.3f})")


if __name__ == "__main__":
  main(tyro.cli(Args))
