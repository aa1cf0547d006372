"""Physics backends: how a task's physics state is initialised and advanced by one control step.

Task code (rewards, observations, resets) reads only `qpos`, `qvel`, `act`, `ctrl` and `sensordata`
of the physics state, so it is shared by every backend. A backend provides
`init(qpos, qvel, act, ctrl) -> data` (sensors computed at that state), `step(data, ctrl) -> data`
(`n_substeps` physics steps; sensordata as MuJoCo leaves it after the last mj_step) and
`overflow(data) -> [] bool` (a contact or constraint buffer overflowed during the last step), where
`data` is a pytree with those fields, and all must batch under (nested) vmap.

  "mjx":    `MjxPhysics`, MJX's JAX implementation inside the jitted program (GPU, also CPU). It
            computes a fixed number of contacts for every candidate geom pair on every step.
  "warp":   `WarpPhysics`, MJX's MuJoCo Warp implementation (`impl="warp"`, package `warp-lang`)
            inside the jitted program: contacts and constraint rows are generated for the pairs that
            touch, into buffers sized by the task's contact budget (the fast GPU path).
  "native": `native.NativePhysics`, MuJoCo's C engine on all CPU cores through one batched
            `jax.pure_callback` per control step (the fast CPU path).
  "auto":   `resolve_backend`: "warp" where a GPU is present and warp-lang is installed, else "mjx".
"""

from __future__ import annotations

import importlib.util

import jax
import jax.numpy as jnp
import mujoco
from flax import struct

from mujoco import mjx  # first imported, silently, by mjx_envs/__init__.py

from mjx_envs.native import NativePhysics

BACKEND_NAMES = ("auto", "mjx", "warp", "native")

# mujoco_warp's OverflowType bits that mean "a buffer was too small, something was dropped": nefc >
# njmax (1), njmax_nnz (2), broadphase (4), narrowphase / contacts > naconmax (8), CCD (16), islands'
# nvmax (128), EPA horizon (256). Solver iteration limits (512, 1024) are not overflows; a bad qacc
# (1 << 12) shows as NaN, which tasks flag as physics_unstable.
WARP_OVERFLOW_BITS = 1 | 2 | 4 | 8 | 16 | 128 | 256


def warp_available() -> bool:
  """Whether MJX's Warp implementation can be used (the `warp-lang` package is installed)."""
  return importlib.util.find_spec("warp") is not None


def resolve_backend(name: str) -> str:
  """The concrete backend for `name`; "auto" picks the fastest one measured for this machine: "warp"
  on a GPU with warp-lang installed (benchmarks/README.md), else "mjx"."""
  if name not in BACKEND_NAMES:
    raise ValueError(f"backend must be one of {BACKEND_NAMES}, got {name!r}")
  if name != "auto":
    return name
  return "warp" if jax.default_backend() == "gpu" and warp_available() else "mjx"


def _local_device() -> jax.Device:
  """This process's first device: MJX's default, `jax.devices()[0]`, is process 0's under jax.distributed,
  and a program of another process cannot close over the model placed there."""
  return jax.local_devices()[0]


class MjxPhysics:
  """MuJoCo MJX (JAX implementation). The MJX model is held by closure, never passed to jit."""

  name = "mjx"

  def __init__(self, model: mujoco.MjModel, n_substeps: int):
    if n_substeps < 1:
      raise ValueError(f"n_substeps must be >= 1, got {n_substeps}")
    self.model = model
    self.n_substeps = int(n_substeps)
    self.mjx_model = self._put_model(model)
    self._template = self._make_data(model)

  def _put_model(self, model):
    return mjx.put_model(model, device=_local_device())

  def _make_data(self, model):
    return mjx.make_data(self.mjx_model, device=_local_device())

  def init(self, qpos: jax.Array, qvel: jax.Array, act: jax.Array, ctrl: jax.Array) -> mjx.Data:
    """A physics state at (qpos, qvel, act) with `ctrl` applied, its sensors computed."""
    data = self._template.replace(qpos=qpos, qvel=qvel, act=act, ctrl=ctrl)
    return mjx.forward(self.mjx_model, data)

  def step(self, data: mjx.Data, ctrl: jax.Array) -> mjx.Data:
    """`n_substeps` physics steps under a constant `ctrl`."""
    data = data.replace(ctrl=ctrl)
    return jax.lax.fori_loop(
        0, self.n_substeps, lambda _, d: mjx.step(self.mjx_model, d), data
    )

  def overflow(self, data: mjx.Data) -> jax.Array:
    """MJX-JAX has a slot for every candidate contact: nothing can overflow."""
    return jnp.zeros((), bool)


@struct.dataclass
class WarpState:
  """The warp backend's physics state of one world (leading batch axes under vmap): what MuJoCo
  carries from one step to the next, and the sensors the tasks read.

  MuJoCo Warp's `mjx.Data` also holds buffers shared by every world of a call (contacts, their count)
  and derived per-world arrays that each step recomputes; those live only inside `step`, rebuilt from
  a template, so that every leaf here is per world and the state batches, merges (`jnp.where`),
  shards and checkpoints like the other backends'.

  Attributes:
    time: [] simulation time [s].
    qpos: [nq]; qvel: [nv]; act: [na]; ctrl: [nu] (of the last step).
    qacc_warmstart: [nv] the constraint solver's warm start.
    sensordata: [nsensordata], as MuJoCo leaves it after the last mj_step.
    overflow: [] int32, MuJoCo Warp's overflow bits of the last control step (0 after `init`).
  """

  time: jax.Array
  qpos: jax.Array
  qvel: jax.Array
  act: jax.Array
  ctrl: jax.Array
  qacc_warmstart: jax.Array
  sensordata: jax.Array
  overflow: jax.Array


class WarpPhysics(MjxPhysics):
  """MJX's MuJoCo Warp implementation (`impl="warp"`).

  MuJoCo Warp keeps one contact buffer for all the worlds stepped in one call (every vmapped env of
  every vmapped run), of `contacts_per_world * max_worlds` contacts, and `constraints_per_world`
  constraint rows per world. A step that needs more sets a per-world overflow flag (the contacts
  beyond the buffer are dropped); `overflow` reads it, and tasks end such an episode with
  `metrics["physics_overflow"] = 1`, so a budget that is too small is reported, never silent.
  """

  name = "warp"

  def __init__(self, model: mujoco.MjModel, n_substeps: int, contacts_per_world: int,
               constraints_per_world: int, max_worlds: int):
    if not warp_available():
      raise ValueError(
          "backend 'warp' needs the warp-lang package (pip install 'clutter-rl[warp]' or pip install "
          "warp-lang); without it use backend 'mjx' (GPU) or 'native' (CPU)")
    for field, value in (("contacts_per_world", contacts_per_world),
                         ("constraints_per_world", constraints_per_world), ("max_worlds", max_worlds)):
      if value < 1:
        raise ValueError(f"{field} must be >= 1 for the warp backend, got {value}")
    self.contacts_per_world = int(contacts_per_world)
    self.constraints_per_world = int(constraints_per_world)
    self.max_worlds = int(max_worlds)
    super().__init__(model, n_substeps)

  @property
  def naconmax(self) -> int:
    """Contacts of the shared buffer, for all worlds of one call."""
    return self.contacts_per_world * self.max_worlds

  def _put_model(self, model):
    return mjx.put_model(model, impl="warp", device=_local_device())

  def _make_data(self, model):
    return mjx.make_data(model, impl="warp", naconmax=self.naconmax, njmax=self.constraints_per_world,
                         device=_local_device())

  def _state(self, data: mjx.Data) -> WarpState:
    overflow = data._impl.overflow  # pylint: disable=protected-access  (MJX's access to Warp fields)
    return WarpState(data.time, data.qpos, data.qvel, data.act, data.ctrl, data.qacc_warmstart,
                     data.sensordata, overflow.astype(jnp.int32))

  def init(self, qpos: jax.Array, qvel: jax.Array, act: jax.Array, ctrl: jax.Array) -> WarpState:
    """A physics state at (qpos, qvel, act) with `ctrl` applied, its sensors computed."""
    return self._state(super().init(qpos, qvel, act, ctrl))

  def step(self, state: WarpState, ctrl: jax.Array) -> WarpState:
    """`n_substeps` physics steps under a constant `ctrl`, from a `mjx.Data` rebuilt on the template
    (its overflow flags, sticky in MuJoCo Warp, cleared: `overflow` reports this control step's)."""
    data = self._template.replace(time=state.time, qpos=state.qpos, qvel=state.qvel, act=state.act,
                                  qacc_warmstart=state.qacc_warmstart)
    return self._state(super().step(data, ctrl))

  def overflow(self, state: WarpState) -> jax.Array:
    return (state.overflow & WARP_OVERFLOW_BITS) != 0


def make_physics(backend: str, model: mujoco.MjModel, n_substeps: int, contacts_per_world: int = 0,
                 constraints_per_world: int = 0, max_worlds: int = 1):
  """The physics backend `backend` ("auto" resolved) for `model`; the budgets apply to "warp" only."""
  backend = resolve_backend(backend)
  if backend == "warp":
    return WarpPhysics(model, n_substeps, contacts_per_world, constraints_per_world, max_worlds)
  return {"mjx": MjxPhysics, "native": NativePhysics}[backend](model, n_substeps)
