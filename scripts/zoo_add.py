"""Put a trained policy in the model zoo (zoo/<task>/best_policy.msgpack and its entry in zoo/index.json).

    python scripts/curriculum.py --tasks reach_random_cube --seeds 1 --ent-coefs 0 --clip-ranges 0.2 \\
        --total-steps 400000 --num-envs 128 --eval-episodes 100 --updates-per-chunk 5 \\
        --task-options '{"backend": "native", "attach": true}' --out runs/zoo --results runs/zoo_rows
    python scripts/zoo_add.py --row runs/zoo_rows/reach_random_cube.json \\
        --policy runs/zoo/reach_random_cube/best_policy.msgpack

The training numbers and the command come from the curriculum row; the deterministic success is
measured here on fresh episodes of the current code (`ppo.zoo.add_entry`). Prints the entry.
"""

import dataclasses
import json
import pathlib

import tyro

import mjx_envs


@dataclasses.dataclass(frozen=True)
class ZooAddConfig:
  """Add (or replace) one task's policy in the zoo."""

  row: pathlib.Path
  """The scripts/curriculum.py row (<results>/<task>.json) of the run that wrote the policy."""
  policy: pathlib.Path
  """Its best_policy.msgpack (or the run directory holding one)."""
  eval_episodes: int = 200
  """Fresh episodes for the deterministic success."""
  eval_seed: int = 2026
  """Seed of those episodes."""
  zoo: pathlib.Path | None = None
  """The zoo folder (default: the repository's zoo/)."""


def main() -> None:
  cfg = tyro.cli(ZooAddConfig)
  mjx_envs.configure_cpu()  # before the first JAX computation
  from ppo import zoo  # pylint: disable=import-outside-toplevel

  policy = cfg.policy / "best_policy.msgpack" if cfg.policy.is_dir() else cfg.policy
  entry = zoo.add_entry(cfg.row, policy, cfg.zoo or zoo.ROOT, cfg.eval_episodes, cfg.eval_seed)
  print(json.dumps(dataclasses.asdict(entry)))


if __name__ == "__main__":
  main()
