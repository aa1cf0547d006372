"""Train a grid of PPO configurations x seeds in one compiled program, over every visible device.

    python scripts/sweep.py --task point_reach --ent-coefs 0 0.01 --clip-ranges 0.1 0.2 --seeds 2 \\
        --total-steps 200000 --num-envs 32 --out runs/point_reach

Writes config.json, metrics.npz, summary.json, best_policy.msgpack and curves.png to --out (see
`ppo.sweep`); --resume continues a killed run from its last chunk, on any number of devices. The runs
are split over every visible device (--devices N: the first N; on CPU, N host devices). On several
hosts, start the same command with --distributed on every host (README: multi-device and multi-host
sweeps); process 0 writes the files. Ctrl-C ends it at once (even mid-compile), keeping every chunk
finished so far, and prints the exact command that resumes it.
"""

from __future__ import annotations

import dataclasses
import json
import sys
from typing import Annotated

import tyro

import mjx_envs
import ppo
from ppo import interrupt, sharding


@dataclasses.dataclass(frozen=True)
class Launch:
  """How this process joins a multi-host sweep (leave unset on one host)."""

  distributed: bool = False
  """Call jax.distributed.initialize() first: every host runs the same command, the runs are split over
  the devices of all of them, and process 0 writes the files. On backend warp, start one process per GPU:
  each trains its share of the runs in --out/processes/<k>, and process 0 merges them (ppo.multiprocess).
  SLURM, Open MPI and Cloud TPU are detected; elsewhere give the three flags below (the address also from
  JAX_COORDINATOR_ADDRESS)."""
  coordinator_address: str | None = None
  """host:port of process 0, reachable from every host."""
  num_processes: int | None = None
  """Number of processes (hosts) in the run."""
  process_id: int | None = None
  """This process's index, 0 .. num_processes - 1."""


@dataclasses.dataclass(frozen=True)
class Args:
  sweep: Annotated[ppo.SweepConfig, tyro.conf.OmitArgPrefixes] = ppo.SweepConfig()
  launch: Annotated[Launch, tyro.conf.OmitArgPrefixes] = Launch()


def main() -> None:
  args = tyro.cli(Args)
  cfg, launch = args.sweep, args.launch
  sharding.check_device_count(cfg.devices)  # before XLA is told a host device count from it
  mjx_envs.configure_cpu(cfg.devices or None)  # before the first JAX computation
  import jax  # pylint: disable=import-outside-toplevel

  if launch.distributed:
    jax.distributed.initialize(launch.coordinator_address, launch.num_processes, launch.process_id)
  hosts = " (on every host)" if launch.distributed else ""
  result = interrupt.run_interruptibly(
      lambda: ppo.run_sweep(cfg),
      lambda: f"Interrupted: {cfg.out} keeps every chunk finished so far. Resume it with{hosts}:\n"
              f"  {interrupt.resume_command(sys.argv)}")
  if jax.process_index() == 0:
    print(f"compile {result.compile_seconds:.1f} s, train {result.run_seconds:.1f} s on "
          f"{cfg.devices or jax.device_count()} device(s) -> {cfg.out}")
    for entry in result.summary:
      print(json.dumps(entry))


if __name__ == "__main__":
  main()
