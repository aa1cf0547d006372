"""The native physics backend: MuJoCo's C engine on every CPU core, called from the jitted program.

`NativePhysics` has the interface of `physics.MjxPhysics` (``init`` and ``step`` over a pytree with
``qpos``, ``qvel``, ``act``, ``ctrl``, ``sensordata`` and ``time``), so task code is shared. Each
``step`` is one ``jax.pure_callback(..., vmap_method='broadcast_all')``: under ``vmap`` (and nested
``vmap``, as in PPO sweeps) the host function receives the whole batch at once, flattens its leading
dimensions, and advances every environment by ``n_substeps`` calls to ``mj_step`` on a thread pool
(``mujoco.batch.Batch``: one row of MuJoCo's integration state per environment, bit-identical to a
loop over one ``MjData`` per environment at any thread count).

Precision. MuJoCo computes in float64, JAX (without x64) holds float32. The float32 fields of
`PhysicsState` are what task code reads; beside them, ``exact`` carries the float64 bits (as uint32
pairs) of everything ``mj_step`` advances: time, qpos, qvel, act, actuator history, plugin and
plastic state, and the solver's warm start ``qacc_warmstart``. A step continues from ``exact``,
so a trajectory of the native backend is bit-identical to a float64 ``mj_step`` loop under the same
(float32) controls, and nothing is rounded between control steps. A float32 field that no longer
equals the float32 rounding of its exact value (code replaced ``qpos``, say) takes precedence, as
its float64 value, for that element.

Instability. Where MuJoCo meets a NaN, Inf or huge value in qpos, qvel or qacc it resets the
simulation to the model's defaults and warns; where MJX would go on with NaN. The backend maps such a
reset (and a MuJoCo error in one environment) to NaN qpos, qvel and sensordata, so that tasks flag
``physics_unstable`` and end the episode on both backends alike.

Purity. The host function is a pure function of its inputs: every call writes each environment's
whole state row (the carried part from ``exact``, the controls, the rest from the model's defaults)
before stepping, and keeps only scratch buffers between calls (one ``Batch`` per batch size).
Results do not depend on the thread count or on how the batch is split across threads.

Limits. Programs holding a host callback run on CPU only, cannot be serialised (``jax.export``),
and are not differentiable. On GPU use the MJX backend.
"""

from __future__ import annotations

import collections
import math
import os
import threading
import warnings

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from flax import struct
from mujoco import batch as mj_batch

_S = mujoco.mjtState
# Everything mj_step advances: time, qpos, qvel, act, history, plugin, plastic, and the warm start.
CARRIED_SPEC = _S.mjSTATE_FULLPHYSICS.value | _S.mjSTATE_WARMSTART.value
_INTEGRATION = _S.mjSTATE_INTEGRATION.value
# MuJoCo's warnings that come with its reset of an unstable simulation.
_UNSTABLE = (
    mujoco.mjtWarning.mjWARN_BADQPOS.value,
    mujoco.mjtWarning.mjWARN_BADQVEL.value,
    mujoco.mjtWarning.mjWARN_BADQACC.value,
)


@struct.dataclass
class PhysicsState:
  """The native backend's physics state of one environment (leading batch axes under vmap).

  Attributes:
    time: [] float32 simulation time [s].
    qpos: [nq] float32.
    qvel: [nv] float32.
    act: [na] float32 actuator activations.
    ctrl: [nu] float32 controls of the last step.
    sensordata: [nsensordata] float32, as MuJoCo leaves it after the last mj_step (computed at the
      state before that step's integration, as with MJX) or, after `init`, at the state itself.
    exact: [2 * mj_stateSize(CARRIED_SPEC)] uint32: the float64 bits of the carried state row.
  """

  time: jax.Array
  qpos: jax.Array
  qvel: jax.Array
  act: jax.Array
  ctrl: jax.Array
  sensordata: jax.Array
  exact: jax.Array


def _component_offsets(model: mujoco.MjModel, spec: int) -> dict[int, tuple[int, int]]:
  """(offset, size) of each component of `spec` in its state vector (components in bit order)."""
  offsets, offset = {}, 0
  for bit in range(_S.mjNSTATE.value):
    component = 1 << bit
    if spec & component:
      size = mujoco.mj_stateSize(model, component)
      offsets[component] = (offset, size)
      offset += size
  return offsets


class NativeEngine:
  """Host side of the native backend: batched init and step on packed numpy arrays.

  One callback argument and one result each way (every further argument of a `pure_callback` costs
  ~25 us): uint32 words, float32 fields by their bits and the exact float64 row as word pairs.

    step input   [..., nx + nf + nu]:  exact | time, qpos, qvel, act | ctrl
    step output  [..., nx + nf + ns]:  exact | time, qpos, qvel, act | sensordata
    init input   [..., nq + nv + na + nu] float32:  qpos, qvel, act, ctrl
    init output  [..., nx + ns]:        exact | sensordata

  with nx = 2 * mj_stateSize(CARRIED_SPEC), nf = 1 + nq + nv + na, ns = nsensordata.
  """

  def __init__(self, model: mujoco.MjModel, n_substeps: int, nthread: int | None = None,
               max_cached_batches: int = 8):
    self.model = model
    self.n_substeps = int(n_substeps)
    self.nthread = int(nthread or os.cpu_count() or 1)
    self._max_cached = int(max_cached_batches)
    self._batches: collections.OrderedDict[int, tuple] = collections.OrderedDict()
    self._lock = threading.Lock()
    self._warned_error = False

    integration = _component_offsets(model, _INTEGRATION)
    carried = _component_offsets(model, CARRIED_SPEC)
    self.n_carried = mujoco.mj_stateSize(model, CARRIED_SPEC)
    self.n_integration = mujoco.mj_stateSize(model, _INTEGRATION)
    self.nx = 2 * self.n_carried
    self.nf = 1 + model.nq + model.nv + model.na
    self.nu, self.ns = model.nu, model.nsensordata
    self.nq, self.nv, self.na = model.nq, model.nv, model.na
    # mjtState orders components by bit: time, qpos, qvel, act lead both rows, so the float32
    # fields are the carried row's first nf columns.
    assert carried[_S.mjSTATE_ACT.value][0] + model.na == self.nf
    # Columns of the integration row that hold the carried state, in the carried row's order.
    self._carried_cols = np.concatenate(
        [np.arange(integration[c][0], integration[c][0] + integration[c][1]) for c in carried]
    ).astype(np.intp)
    # The carried columns are a prefix and a suffix of the integration row: copy them as slices.
    lead = int(np.argmax(np.diff(np.r_[self._carried_cols, -1]) != 1)) + 1
    self._prefix = (slice(0, lead), slice(int(self._carried_cols[0]), int(self._carried_cols[0]) + lead))
    tail = self._carried_cols[lead:]
    self._suffix = None
    if len(tail):
      if not np.array_equal(tail, np.arange(tail[0], tail[0] + len(tail))):
        self._suffix = "gather"
      else:
        self._suffix = (slice(lead, self.n_carried), slice(int(tail[0]), int(tail[0]) + len(tail)))
    ctrl_offset, ctrl_size = integration[_S.mjSTATE_CTRL.value]
    self._ctrl_cols = slice(ctrl_offset, ctrl_offset + ctrl_size)
    # The model's defaults for every other component (applied forces, mocap poses, eq_active, ...).
    data = mujoco.MjData(model)
    self._template = np.zeros(self.n_integration)
    mujoco.mj_getState(model, data, self._template, _INTEGRATION)

  # ---- scratch ----------------------------------------------------------------------------------
  def _batch(self, n: int):
    """A cached `mujoco.batch.Batch` of `n` simulations and its bound sensordata."""
    if n in self._batches:
      self._batches.move_to_end(n)
      return self._batches[n]
    b = mj_batch.Batch(self.model, n, nthread=max(1, min(self.nthread, n)))
    entry = (b, b.bind("sensordata"))  # bind before the first call, or it reads zero
    self._batches[n] = entry
    while len(self._batches) > self._max_cached:
      self._batches.popitem(last=False)
    return entry

  def _load(self, state: np.ndarray, rows: np.ndarray, ctrl: np.ndarray):
    state[:] = self._template
    if self._suffix == "gather":
      state[:, self._carried_cols] = rows
    else:
      state[:, self._prefix[1]] = rows[:, self._prefix[0]]
      if self._suffix is not None:
        state[:, self._suffix[1]] = rows[:, self._suffix[0]]
    state[:, self._ctrl_cols] = ctrl

  def _save(self, state: np.ndarray, rows: np.ndarray):
    if self._suffix == "gather":
      rows[:] = state[:, self._carried_cols]
    else:
      rows[:, self._prefix[0]] = state[:, self._prefix[1]]
      if self._suffix is not None:
        rows[:, self._suffix[0]] = state[:, self._suffix[1]]

  def _run(self, rows: np.ndarray, ctrl: np.ndarray, nstep: int, sens_out: np.ndarray):
    """Steps (nstep > 0) or forwards (nstep == 0) the [n, n_carried] float64 `rows` in place and
    writes float32 sensordata to `sens_out`; returns the [n] bool mask of failed simulations."""
    n = rows.shape[0]
    with self._lock:
      b, sensordata = self._batch(n)
      self._load(b.state, rows, ctrl)
      b.warning[...] = 0
      failed = np.zeros(n, bool)
      try:
        if nstep:
          b.step(nstep=nstep)
        else:
          b.forward()
      except mj_batch.SimulationError as e:  # those simulations kept their state; mark them
        failed[e.ids] = True
        if not self._warned_error:
          self._warned_error = True
          warnings.warn(f"native physics: {e} (reported as NaN state)", RuntimeWarning)
      failed |= b.warning[:, _UNSTABLE, 1].any(axis=1)
      self._save(b.state, rows)
      sens_out[:] = sensordata
    return failed

  # ---- the two host functions -----------------------------------------------------------------
  def init(self, packed) -> np.ndarray:
    """Batched init: float32 [..., nq+nv+na+nu] -> uint32 [..., nx + ns] (see the class doc):
    the state (time 0, qpos, qvel, act, zero warm start) with ctrl applied, after mj_forward."""
    packed = np.asarray(packed, np.float32)  # jax.Array -> numpy, no copy
    batch_shape = packed.shape[:-1]
    n = math.prod(batch_shape)
    packed = packed.reshape(n, -1)
    out = np.empty((n, self.nx + self.ns), np.uint32)
    rows = np.zeros((n, self.n_carried))
    rows[:, 1:self.nf] = packed[:, :self.nf - 1]
    failed = self._run(rows, packed[:, self.nf - 1:], 0, out[:, self.nx:].view(np.float32))
    self._finish(out, rows, failed, with_fields=False)
    return out.reshape(batch_shape + out.shape[1:])

  def step(self, packed) -> np.ndarray:
    """Batched step: uint32 [..., nx + nf + nu] -> uint32 [..., nx + nf + ns] (see the class doc):
    `n_substeps` mj_step from the exact state (its float32 fields where those were changed)."""
    packed = np.asarray(packed)
    batch_shape = packed.shape[:-1]
    n = math.prod(batch_shape)
    packed = np.ascontiguousarray(packed.reshape(n, -1))
    nx, nf = self.nx, self.nf
    rows = packed[:, :nx].view(np.float64).copy()
    fields = packed[:, nx:nx + nf].view(np.float32)
    exact_fields = rows[:, :nf]
    changed = exact_fields.astype(np.float32) != fields  # NaN counts as changed: stays NaN
    if changed.any():
      exact_fields[changed] = fields[changed]
    ctrl = packed[:, nx + nf:].view(np.float32)
    out = np.empty((n, nx + nf + self.ns), np.uint32)
    failed = self._run(rows, ctrl, self.n_substeps, out[:, nx + nf:].view(np.float32))
    self._finish(out, rows, failed, with_fields=True)
    return out.reshape(batch_shape + out.shape[1:])

  def _finish(self, out, rows, failed, with_fields):
    nx, nf = self.nx, self.nf
    if failed.any():  # as MJX would: NaN state, NaN sensors (the task flags physics_unstable)
      rows[failed, 1:nf - self.na] = np.nan
      out[failed, nx + (nf if with_fields else 0):] = np.float32(np.nan).view(np.uint32)
    out[:, :nx] = rows.view(np.uint32)
    if with_fields:
      out[:, nx:nx + nf].view(np.float32)[:] = rows[:, :nf]


def _bits(x: jax.Array) -> jax.Array:
  return jax.lax.bitcast_convert_type(x.astype(jnp.float32), jnp.uint32)


def _floats(x: jax.Array) -> jax.Array:
  return jax.lax.bitcast_convert_type(x, jnp.float32)


class NativePhysics:
  """MuJoCo's C engine on `nthread` threads (default: all cores), batched over vmapped envs."""

  name = "native"

  def __init__(self, model: mujoco.MjModel, n_substeps: int, nthread: int | None = None):
    if n_substeps < 1:
      raise ValueError(f"n_substeps must be >= 1, got {n_substeps}")
    self.model = model
    self.n_substeps = int(n_substeps)
    self.engine = e = NativeEngine(model, n_substeps, nthread)
    self._init_out = jax.ShapeDtypeStruct((e.nx + e.ns,), jnp.uint32)
    self._step_out = jax.ShapeDtypeStruct((e.nx + e.nf + e.ns,), jnp.uint32)

  def init(self, qpos: jax.Array, qvel: jax.Array, act: jax.Array, ctrl: jax.Array) -> PhysicsState:
    """A physics state at (qpos, qvel, act) with `ctrl` applied, its sensors computed."""
    f32 = lambda x: jnp.asarray(x, jnp.float32)
    qpos, qvel, act, ctrl = f32(qpos), f32(qvel), f32(act), f32(ctrl)
    packed = jnp.concatenate([qpos, qvel, act, ctrl], axis=-1)
    out = jax.pure_callback(self.engine.init, self._init_out, packed, vmap_method="broadcast_all")
    nx = self.engine.nx
    return PhysicsState(jnp.zeros((), jnp.float32), qpos, qvel, act, ctrl, _floats(out[nx:]),
                        out[:nx])

  def step(self, data: PhysicsState, ctrl: jax.Array) -> PhysicsState:
    """`n_substeps` physics steps under a constant `ctrl`."""
    e = self.engine
    ctrl = jnp.asarray(ctrl, jnp.float32)
    packed = jnp.concatenate([
        data.exact, _bits(data.time[None]), _bits(data.qpos), _bits(data.qvel), _bits(data.act),
        _bits(ctrl),
    ])
    out = jax.pure_callback(e.step, self._step_out, packed, vmap_method="broadcast_all")
    nx, nq, nv, na = e.nx, e.nq, e.nv, e.na
    fields = _floats(out[nx:])
    qpos = fields[1:1 + nq]
    qvel = fields[1 + nq:1 + nq + nv]
    act = fields[1 + nq + nv:1 + nq + nv + na]
    sensordata = fields[1 + nq + nv + na:]
    return PhysicsState(fields[0], qpos, qvel, act, ctrl, sensordata, out[:nx])

  def overflow(self, data: PhysicsState) -> jax.Array:
    """MuJoCo's C engine grows its contact and constraint arrays as needed: nothing overflows."""
    return jnp.zeros((), bool)
