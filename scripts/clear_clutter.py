"""Boularias et al. (2015) §8: the kernel learner clears the box-and-pipe scene from scratch.

    python scripts/clear_clutter.py --steps 100 --repetitions 4 --out runs/clutter [--resume]

The experiment is `clutter.experiment` (perception, candidate actions, the agent, the primitives).
Writes `config.json` (the settings), per learner and repetition `<learner>_<rep>.npz` logs,
`summary.json` and `figures.png`; every step is saved, so a killed run continues with --resume
(with the same settings: another value of one is refused, naming it), ending as it would have.
"""

from __future__ import annotations

import dataclasses
import json
import sys
from typing import Annotated

import tyro

import clutter
import mjx_envs
from atomicio import lock


@dataclasses.dataclass(frozen=True)
class Args:
  experiment: Annotated[clutter.Config, tyro.conf.OmitArgPrefixes] = clutter.Config()
  out: str = "runs/clutter"
  """Output folder."""
  resume: bool = False
  """Continue the saved runs in --out."""


def main(argv=None) -> None:
  args = tyro.cli(Args, args=argv, description=__doc__.splitlines()[0])
  mjx_envs.configure_cpu()  # before the first JAX computation
  try:
    summary = clutter.run_experiment(args.experiment, args.out, resume=args.resume)
  except (ValueError, lock.FolderInUseError) as e:  # bad settings, another run's folder or files
    sys.exit(str(e))
  print(json.dumps(summary, indent=2))


if __name__ == "__main__":
  main()
