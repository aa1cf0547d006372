"""A sweep's runs spread over every device, of one host or several: a 1-D mesh, padding, host copies.

The runs of a sweep (configurations x seeds, flattened) are independent, so they are split into equal
blocks along a 1-D device mesh with axis `runs`, and `shard_map` gives every device its own block to
train with the same vmapped program: no data moves between devices while training. A number of runs
that the device count does not divide is padded with repeats of the first runs, whose outputs are
dropped, so any grid runs on any number of devices (the padded runs cost compute, not correctness).
A given device count is deterministic; another count vmaps other block sizes, which XLA may compile
into other instruction sequences, so runs agree within float rounding (which training can amplify).

After `jax.distributed.initialize()`, `jax.devices()` lists the devices of every process: the mesh spans
all of them, every process holds the blocks of its own devices, and `RunLayout.gather` copies the
whole (unpadded) arrays to every process's host.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Callable

import jax
import numpy as np
from jax.experimental import multihost_utils
from jax.sharding import Mesh, NamedSharding, PartitionSpec

AXIS = "runs"


@dataclasses.dataclass(frozen=True)
class RunLayout:
  """`num_runs` runs in equal blocks over the devices of `mesh`, padded to `padded_runs`.

  Attributes:
    mesh: the 1-D device mesh, axis `runs`.
    num_runs: R, the runs of the sweep.
  """

  mesh: Mesh
  num_runs: int

  @property
  def num_devices(self) -> int:
    return self.mesh.size

  @property
  def padded_runs(self) -> int:
    """R rounded up to a multiple of the device count."""
    return math.ceil(self.num_runs / self.num_devices) * self.num_devices

  @property
  def sharding(self) -> NamedSharding:
    return NamedSharding(self.mesh, PartitionSpec(AXIS))

  def shard(self, tree: Any) -> Any:
    """Host leaves [R, ...] (the same on every process) -> global arrays [padded_runs, ...], split over
    the mesh; padded run i repeats run i % R."""
    index = np.arange(self.padded_runs) % self.num_runs

    def put(leaf):
      padded = np.asarray(leaf)[index]
      return jax.make_array_from_callback(padded.shape, self.sharding, lambda block: padded[block])

    return jax.tree.map(put, tree)

  def abstract(self, tree: Any) -> Any:
    """Leaves [R or padded_runs, ...] -> `jax.ShapeDtypeStruct`s [padded_runs, ...] split over the mesh:
    what `shard` makes of them, for compiling a program ahead of its inputs."""
    return jax.tree.map(
        lambda x: jax.ShapeDtypeStruct((self.padded_runs,) + tuple(x.shape[1:]), x.dtype, sharding=self.sharding,
                                       weak_type=getattr(x, "weak_type", False)), tree)

  def gather(self, tree: Any) -> Any:
    """Global leaves [padded_runs, ...] -> NumPy [R, ...] on every process, the padding dropped."""
    return jax.tree.map(lambda x: x[: self.num_runs], multihost_utils.process_allgather(tree, tiled=True))


def check_device_count(num_devices: int) -> None:
  """Raises ValueError naming `devices` unless it is 0 (every visible device) or a count >= 1; needs no
  JAX backend, so that a script checks it before it sets XLA's host device count from it."""
  if isinstance(num_devices, bool) or not isinstance(num_devices, int) or num_devices < 0:
    raise ValueError(f"devices={num_devices!r}: must be 0 (every visible device) or a device count >= 1 "
                     "(the first N devices; on CPU, scripts/sweep.py --devices N makes N host devices)")


def run_mesh(num_devices: int = 0) -> Mesh:
  """A 1-D mesh over the first `num_devices` of `jax.devices()` (0 = all of them, of every process).

  Raises:
    ValueError: if `num_devices` is negative, more devices are asked for than there are, or a subset in a
      multi-process run.
  """
  check_device_count(num_devices)
  devices = jax.devices()
  if num_devices > len(devices):
    raise ValueError(
        f"devices={num_devices}, but {len(devices)} {devices[0].platform} device(s) are visible "
        "(0 uses all; on CPU, scripts/sweep.py --devices N makes N host devices)"
    )
  if num_devices and num_devices != len(devices) and jax.process_count() > 1:
    raise ValueError(
        f"devices={num_devices}: a multi-process run uses every device of every process "
        f"({len(devices)}); restrict each process's devices at launch instead (CUDA_VISIBLE_DEVICES)"
    )
  return Mesh(np.array(devices[: num_devices or len(devices)]), (AXIS,))


def parallel(fn: Callable, mesh: Mesh, donate_argnums: int | tuple[int, ...] = ()) -> Callable:
  """`fn` of one run, vmapped over each device's block of runs and jitted: every argument and output leaf
  is [padded_runs, ...], split over `mesh` (no cross-device communication)."""
  spec = PartitionSpec(AXIS)
  # check_vma=False: `fn` is one run's code, unaware of the mesh (its scan carries start as constants
  # that the check would ask to be marked device-varying), and it has no collectives to check.
  blocks = jax.shard_map(jax.vmap(fn), mesh=mesh, in_specs=spec, out_specs=spec, check_vma=False)
  # out_shardings stated: without it, jit gives a zero-size output leaf (MJX's Data has several, e.g.
  # `history` [R, B, 0]) a replicated sharding, which a program compiled for P('runs') inputs rejects.
  return jax.jit(blocks, out_shardings=NamedSharding(mesh, spec), donate_argnums=donate_argnums)


def is_writer() -> bool:
  """Whether this process writes the sweep's files (process 0; every process computes)."""
  return jax.process_index() == 0
