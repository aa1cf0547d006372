"""Success rate of a saved policy's deterministic actions over fresh episodes.

    python scripts/evaluate.py --policy runs/point_reach/best_policy.msgpack --episodes 1000
"""

import dataclasses
import json
import pathlib

import jax
import tyro

import mjx_envs
import ppo


@dataclasses.dataclass(frozen=True)
class EvaluateConfig:
  """Evaluate a saved PPO policy (deterministic actions) on fresh episodes of its task."""

  policy: pathlib.Path
  """A best_policy.msgpack written by scripts/sweep.py (or a run directory holding one)."""
  episodes: int = 1000
  """Fresh episodes, run side by side."""
  seed: int = 12345
  """Seed of the episodes' initial states."""


def main() -> None:
  cfg = tyro.cli(EvaluateConfig)
  mjx_envs.configure_cpu()  # before the first JAX computation
  path = cfg.policy / "best_policy.msgpack" if cfg.policy.is_dir() else cfg.policy
  policy = ppo.load_policy(path)
  result = ppo.evaluate(policy.make_env(cfg.episodes), policy, jax.random.PRNGKey(cfg.seed), cfg.episodes)
  print(json.dumps({"policy": str(path), "task": policy.meta["task"], "episodes": cfg.episodes, **result}))


if __name__ == "__main__":
  main()
