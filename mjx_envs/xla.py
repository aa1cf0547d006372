"""XLA settings for running MJX on CPU.

jaxlib 0.10's XLA:CPU fusion emitters generated code for MJX's kinematics whose run time grew
exponentially with the depth of the body tree (jax-ml/jax#33761, google-deepmind/mujoco#2957); the
workaround flag `--xla_cpu_use_fusion_emitters=false` no longer exists in jaxlib 0.11.2 and later (an
unknown flag aborts XLA), where the Panda steps at ~3 k physics steps/s for one env without it. So the
flag is added only for jaxlib < 0.11 (what Python 3.11 installs: jax 0.11+ needs Python 3.12). Eigen's multi-threading is off (the
batch is the parallelism), and the concurrency-optimised scheduler was seen to deadlock inside the
batched Cholesky of the implicitfast integrator at >= 256 envs.

jaxlib 0.10's LAPACK kernels (QR, Cholesky, ...) split a batch into tasks on XLA:CPU's intra-op thread
pool and block their own pool thread until those tasks finish, so a pool no larger than the calls blocked
at once deadlocks. Seen: the orthogonal initialisation inside a sharded sweep (2-4 host devices on 2
cores, most runs, every device's computation holding a pool thread too), and with one host device on 2
cores (a pool of 2): the third task of a `scripts/curriculum.py` run stopped in the initialisation of its
3 seeds, two pool threads in `lapack_sgeqrf_ffi` -> `ParallelBatchMap` waiting for each other's tasks, no
CPU used for 40 min. jaxlib 0.11.1+ builds leave that path out. So for jaxlib < 0.11 the pool is sized
(``PJRT_NPROC``, read when the CPU client starts) well above what can block at once, one device included.

XLA reads ``XLA_FLAGS`` when its backend first initialises, so call :func:`configure_cpu` before the
first JAX computation (importing jax is fine). Scripts, benchmarks and the test configuration do this;
library code never mutates the environment on import. It also turns on JAX's persistent compilation cache
(`mjx_envs.compile_cache`: on every platform, so that GPU launches of the same scripts get it too).
"""

from __future__ import annotations

import os

from mjx_envs import compile_cache

CPU_XLA_FLAGS = (
    "--xla_cpu_multi_thread_eigen=false",
    "--xla_cpu_enable_concurrency_optimized_scheduler=false",
)


FUSION_EMITTERS_OFF = "--xla_cpu_use_fusion_emitters=false"
DEVICE_COUNT_FLAG = "--xla_force_host_platform_device_count"
POOL_THREADS_PER_DEVICE = 8  # > the LAPACK calls one device's computation may block at once (6 QRs in init)


def _jaxlib_version() -> tuple[int, ...]:
  from importlib.metadata import version  # pylint: disable=import-outside-toplevel

  return tuple(int(p) for p in version("jaxlib").split(".")[:3] if p.isdigit())


def cpu_xla_flags() -> tuple[str, ...]:
  """The CPU flags for the installed jaxlib."""
  if _jaxlib_version() < (0, 11):
    return (FUSION_EMITTERS_OFF,) + CPU_XLA_FLAGS
  return CPU_XLA_FLAGS


def _backends_initialised() -> bool:
  try:
    from jax._src import xla_bridge  # pylint: disable=import-outside-toplevel

    return bool(xla_bridge._backends)  # pylint: disable=protected-access
  except (ImportError, AttributeError):
    return False


def configure_cpu(num_devices: int | None = None) -> str:
  """Appends the CPU XLA flags (and optionally a host device count) to ``XLA_FLAGS``; with jaxlib < 0.11
  also sets ``PJRT_NPROC`` (unless set) to avoid its LAPACK deadlock.

  Also turns on the persistent compilation cache (`mjx_envs.compile_cache.configure`).

  Args:
    num_devices: if given, expose this many CPU devices (for sharded sweeps on one host).

  Returns:
    The resulting ``XLA_FLAGS`` string.

  Raises:
    RuntimeError: if a JAX backend is already initialised and the flags would change (they would be
      silently ignored); a repeated call that changes nothing is allowed.
  """
  flags = os.environ.get("XLA_FLAGS", "").split()
  wanted = list(cpu_xla_flags())
  if num_devices is not None:
    flags = [f for f in flags if not f.startswith(DEVICE_COUNT_FLAG)]
    wanted.append(f"{DEVICE_COUNT_FLAG}={int(num_devices)}")
  for flag in wanted:
    name = flag.split("=")[0]
    if not any(f.split("=")[0] == name for f in flags):
      flags.append(flag)
  if " ".join(flags) != os.environ.get("XLA_FLAGS", "") and _backends_initialised():
    raise RuntimeError(
        "configure_cpu() must run before the first JAX computation: XLA reads XLA_FLAGS once, "
        "when its backend initialises."
    )
  os.environ["XLA_FLAGS"] = " ".join(flags)
  host_devices = max([int(f.split("=")[1]) for f in flags if f.startswith(DEVICE_COUNT_FLAG + "=")] or [1])
  if _jaxlib_version() < (0, 11) and "PJRT_NPROC" not in os.environ:
    os.environ["PJRT_NPROC"] = str(max(os.cpu_count() or 1, POOL_THREADS_PER_DEVICE * host_devices))
  compile_cache.configure()
  return os.environ["XLA_FLAGS"]
