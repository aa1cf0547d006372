"""A sweep's memory, estimated from its static shapes before anything compiles, against the device's.

A sweep of R runs of `num_envs` environments and `n_steps` rollout steps holds, on each device, its
block of runs' train state and, within every update, their rollout and the learner's copies of it:

    state        the train state (env state, networks, Adam, statistics), from its abstract shapes
    rollout      n_steps x num_envs transitions: obs [D], action [A] and six scalars (`ppo.train.Rollout`)
    learner      the shuffled batch (obs, action, log-prob, value, advantage, return) and GAE's four
                 scalars per transition (`ppo.train.make_train`'s `learn`)
    minibatch    what backpropagation keeps of one minibatch: every dense and convolution layer's
                 output, per sample from the jaxpr of the actor's and critic's forward pass

Network parameters count once in `state`. What `estimate` leaves out (XLA's scratch and fusion
choices, the native backend's host buffers) is what tests/ppo/test_ppo_memory.py measures against the
compiled program's own buffer sizes (`Compiled.memory_analysis()`), within the factor stated there.
`check_fits` refuses, before the compile, a sweep whose estimate exceeds the memory available: on CPU
the host's (MemAvailable, or a cgroup's limit where lower; every host device shares it), on GPU each
device's `memory_stats()['bytes_limit']`.
"""

from __future__ import annotations

import dataclasses
import math
import os
import pathlib
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

FLOAT = 4  # bytes of float32, the dtype of every rollout and learner array
ROLLOUT_SCALARS = 6  # log_prob, reward, done, truncated, value, next_value
LEARNER_SCALARS = 4  # log_prob, value, advantage, returns in the flat batch
GAE_SCALARS = 4  # terminations, deltas, advantages, returns
# the fields of ppo.train.TrainState with a num_envs axis
PER_ENV_FIELDS = ("env_state", "episode_return", "episode_length", "episode_metrics", "discounted_return")


@dataclasses.dataclass(frozen=True)
class Estimate:
  """Bytes `runs` runs hold, by part (see the module docstring)."""

  runs: int
  state: int
  per_env: int  # rollout + learner + minibatch bytes of one env of one run: linear in num_envs
  num_envs: int
  n_steps: int
  state_per_env: int  # bytes of the state's per-env fields, per env of one run

  @property
  def total(self) -> int:
    return self.state + self.runs * self.num_envs * self.per_env

  def largest_num_envs(self, limit: int, multiple_of: int = 1) -> int:
    """The most envs (a multiple of `multiple_of`) whose estimate fits in `limit`, the env part of the
    state scaled along (0: not even one)."""
    env_state = self.state_per_env
    fixed = self.state - env_state * self.num_envs * self.runs
    per_env = self.runs * (self.per_env + env_state)
    fits = max(0, (limit - fixed) // per_env) if per_env else 0
    return int(fits // multiple_of * multiple_of)


def tree_bytes(tree: Any) -> int:
  """Bytes of every leaf of a tree of arrays or `jax.ShapeDtypeStruct`s."""
  return int(sum(math.prod(x.shape) * np.dtype(x.dtype).itemsize for x in jax.tree.leaves(tree)))


def network_bytes_per_sample(networks: Any, observation_size: int, log_std_init: float = 0.0) -> int:
  """Bytes per sample of what backpropagation keeps from the actor's and critic's forward pass: the
  output of every dense layer and convolution (the jaxpr of the forward pass at batch 2 less at batch 1,
  so parameter-sized values cancel). Element-wise results XLA fuses into them are not counted."""
  params = jax.eval_shape(lambda: networks.init(jax.random.PRNGKey(0), observation_size, log_std_init))

  def forward(p, obs):
    mean, _ = networks.policy(p, obs)
    return mean, networks.value(p, obs)

  def layer_outputs(batch: int) -> int:
    obs = jax.ShapeDtypeStruct((batch, observation_size), jnp.float32)
    return _layer_output_bytes(jax.make_jaxpr(forward)(params, obs).jaxpr)

  return max(0, layer_outputs(2) - layer_outputs(1))


_LAYERS = ("dot_general", "conv_general_dilated")


def _layer_output_bytes(jaxpr) -> int:
  total = 0
  for eqn in jaxpr.eqns:
    if eqn.primitive.name in _LAYERS:
      total += sum(math.prod(v.aval.shape) * np.dtype(v.aval.dtype).itemsize for v in eqn.outvars)
    for param in eqn.params.values():  # the bodies of pjit, custom_jvp, ...
      inner = getattr(param, "jaxpr", param)
      if hasattr(inner, "eqns"):
        total += _layer_output_bytes(inner)
  return total


def estimate(state: Any, runs: int, num_envs: int, n_steps: int, num_minibatches: int, observation_size: int,
             action_size: int, net_bytes_per_sample: int) -> Estimate:
  """The bytes of `runs` runs (see the module docstring).

  Args:
    state: the `ppo.train.TrainState` of those runs (arrays or abstract shapes), leaves [runs, ...];
      its per-env fields (`PER_ENV_FIELDS`) leaves [runs, num_envs, ...].
    net_bytes_per_sample: `network_bytes_per_sample(...)`.
  """
  transition = FLOAT * ((observation_size + action_size + ROLLOUT_SCALARS)
                        + (observation_size + action_size + LEARNER_SCALARS) + GAE_SCALARS)
  per_env = n_steps * transition + math.ceil(n_steps * net_bytes_per_sample / num_minibatches)
  per_env_state = [getattr(state, f) for f in PER_ENV_FIELDS if hasattr(state, f)]
  state_per_env = tree_bytes(per_env_state) // max(1, runs * num_envs)
  return Estimate(runs=runs, state=tree_bytes(state), per_env=per_env, num_envs=num_envs, n_steps=n_steps,
                  state_per_env=state_per_env)


@dataclasses.dataclass(frozen=True)
class Limit:
  """Memory a sweep may use: `bytes` on each device (`shared`: one pool for every device, host RAM)."""

  bytes: int
  source: str  # where the figure came from, for the error message
  shared: bool


def available(device: jax.Device) -> Limit | None:
  """The memory a program on `device` may use: host RAM available on CPU, `bytes_limit` on a GPU
  (less what is in use) where the runtime reports it; None where nothing says."""
  if device.platform == "cpu":
    return host_available()
  stats = device.memory_stats() if hasattr(device, "memory_stats") else None
  if not stats or "bytes_limit" not in stats:
    return None
  free = int(stats["bytes_limit"]) - int(stats.get("bytes_in_use", 0))
  return Limit(free, f"{device.platform} memory_stats()['bytes_limit'] less bytes_in_use", shared=False)


def host_available(meminfo: str | os.PathLike = "/proc/meminfo",
                   cgroup: str | os.PathLike = "/sys/fs/cgroup") -> Limit | None:
  """Host RAM available: MemAvailable of `meminfo` (else os.sysconf's free pages), lowered to a cgroup
  v2 limit less its usage where one is set."""
  limits = []
  try:
    for line in pathlib.Path(meminfo).read_text().splitlines():
      if line.startswith("MemAvailable:"):
        limits.append((int(line.split()[1]) * 1024, f"{meminfo} MemAvailable"))
  except OSError:
    pass
  if not limits:
    try:
      limits.append((os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"), "os.sysconf free pages"))
    except (ValueError, OSError):
      pass
  try:
    cap = (pathlib.Path(cgroup) / "memory.max").read_text().strip()
    if cap != "max":
      used = int((pathlib.Path(cgroup) / "memory.current").read_text())
      limits.append((int(cap) - used, f"{cgroup}/memory.max less memory.current"))
  except (OSError, ValueError):
    pass
  if not limits:
    return None
  free, source = min(limits)
  return Limit(int(free), source, shared=True)


def check_sweep(env: Any, trainer: Any, mesh: jax.sharding.Mesh, state: Any) -> Estimate:
  """`check_fits` for a sweep about to compile: `state` the abstract train state of all its (padded)
  runs, leaves [padded_runs, ...], split over `mesh`; the memory of `mesh`'s first device. Returns the
  estimate of all runs."""
  runs = jax.tree.leaves(state)[0].shape[0]
  est = estimate(state, runs, trainer.config.num_envs, trainer.n_steps, trainer.config.num_minibatches,
                 env.observation_size, env.action_size,
                 network_bytes_per_sample(trainer.networks, env.observation_size))
  devices = list(mesh.devices.flat)
  local = sum(d.process_index == jax.process_index() for d in devices)
  check_fits(est, available(devices[0]), len(devices), local, trainer.config.num_minibatches)
  return est


def check_fits(est: Estimate, limit: Limit | None, num_devices: int, local_devices: int,
               num_minibatches: int) -> None:
  """Raises ValueError naming num_envs and n_steps, the estimate against `limit` and the largest num_envs
  that fits, if `est` (of all runs, split evenly over `num_devices`) cannot fit: on each device, or, where
  the memory is `shared` (host RAM), on this process's `local_devices` together."""
  if limit is None:
    return
  holders = local_devices if limit.shared else 1
  need = est.total * holders // num_devices
  if need <= limit.bytes:
    return
  # num_envs * n_steps must stay divisible by num_minibatches (ppo.config.validate_config)
  multiple = num_minibatches // math.gcd(num_minibatches, est.n_steps)
  largest = est.largest_num_envs(limit.bytes * num_devices // holders, multiple)
  where = "this host's" if limit.shared else "each device's"
  state = est.state * holders // num_devices
  raise ValueError(
      f"num_envs={est.num_envs} x n_steps={est.n_steps} x {est.runs} run(s) need about {_gb(need)} of "
      f"{where} memory (train state {_gb(state)}, rollout and learner {_gb(need - state)}), more than the "
      f"{_gb(limit.bytes)} available ({limit.source}): "
      + (f"the largest num_envs that fits is about {largest}; lower num_envs or n_steps, or split the grid "
         "over more devices or sweeps" if largest else
         "not even one env fits; lower n_steps, or split the grid over more devices or sweeps"))


def _gb(n: int) -> str:
  return f"{n / 1e9:.3g} GB"
