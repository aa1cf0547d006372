"""Env throughput on CPU: our physics backends beside native MuJoCo (and Playground, if installed).

    python benchmarks/env_throughput.py --json out.json --quick
    python benchmarks/env_throughput.py --json full.json                 # 1..1024 envs, 1/3/5 cubes
    python benchmarks/env_throughput.py --json opts.json --mjx-options   # MJX solver/model options

Every row is measured in this run, on this machine:

* ``mjx`` / ``native``: a jitted ``lax.scan`` of ``BatchedEnv.step`` (random actions, auto-reset)
  of one of our tasks, or, for scenes without a task ("scene_<k>cubes"), of ``vmap(physics.step)``
  alone under random controls.
* ``mujoco.rollout[<n>t]``: the reference: ``mujoco.rollout`` of the same model on ``n`` threads
  (all cores, and 1), random controls in the actuators' ranges, the same number of physics steps as
  the row it stands beside, in one call (the most favourable way to call it).
* ``mjx`` / ``warp`` / ``native`` with ``--modes physics``: the same task's bare physics, a scan of
  ``vmap(physics.step)`` from the task's reset states under random controls (no task logic, no
  auto-reset), beside the full env step of ``--modes env`` (the default): the cost of the task code.
* ``playground-jax`` / ``playground-warp``: MuJoCo Playground's PandaPickCube (``impl`` of
  ``--playground-impls``) under ``jit(vmap(step))``, when ``mujoco_playground`` can be imported (see
  benchmarks/README.md); ``pg_ratio`` of our rows is physics steps/s over Playground's of the same
  implementation (mjx = jax) and env count, measured in the same run.

``compile_s`` is the lowering and compilation of the timed program, measured apart; throughput is
the best of ``--repeats`` timed runs, each run interleaved with the reference's, because a shared
machine's load changes from second to second. ``ratio`` is physics steps/s over the all-core
reference's for the same model and number of envs. The table is printed and the rows written
atomically as JSON (with every sample, the versions, the XLA flags and the load average).
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib.util
import math
import os
import platform
import sys
import time

FULL_ENVS = (1, 16, 64, 256, 1024)
QUICK_ENVS = (1, 64)
TASK = "reach_random_cube"


def parse_args(argv=None):
  p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
  p.add_argument("--json", metavar="PATH", help="write the rows to PATH (atomically)")
  p.add_argument("--quick", action="store_true",
                 help="1 and 64 envs, one task, fewer steps (a few minutes)")
  p.add_argument("--envs", type=str, default=None,
                 help="comma-separated env counts (default: 1,16,64,256,1024; quick: 1,64)")
  p.add_argument("--backends", type=str, default="mjx,native", help="comma-separated backends")
  p.add_argument("--tasks", type=str, default=None,
                 help="comma-separated task names (instead of --cubes); 'none': Playground rows only")
  p.add_argument("--modes", type=str, default="env",
                 help="comma-separated: 'env' (BatchedEnv.step) and/or 'physics' (vmap(physics.step) alone)")
  p.add_argument("--playground-impls", type=str, default="jax",
                 help="comma-separated MJX implementations of the Playground rows: jax, warp")
  p.add_argument("--cubes", type=str, default=None,
                 help="comma-separated cube counts (default: 1,3,5; quick: 1). 1 is the task "
                 f"{TASK}; others a registered task with that many cubes, else the bare scene")
  p.add_argument("--repeats", type=int, default=None, help="timed runs per row (default 3; quick 2)")
  p.add_argument("--physics-budget", type=int, default=None,
                 help="physics steps per timed run and row (default 50000; quick 20000)")
  p.add_argument("--no-playground", action="store_true", help="skip the Playground row")
  p.add_argument("--playground-envs", type=str, default=None,
                 help="comma-separated env counts of the Playground rows (default: 64 and 1024 among "
                 "--envs; quick: 64)")
  p.add_argument("--ref-threads", type=str, default="all,1",
                 help="threads of the mujoco.rollout references: 'all' (every core) and/or numbers")
  p.add_argument("--mjx-options", action="store_true",
                 help="instead: MJX throughput of solver/model option variants (64 envs)")
  p.add_argument("--variants", type=str, default="",
                 help="with --mjx-options: only the variants whose name contains this text")
  return p.parse_args(argv)


@dataclasses.dataclass
class Row:
  backend: str
  task: str
  num_envs: int
  n_cubes: int
  physics_steps_per_s: float
  env_steps_per_s: float
  compile_s: float
  n_substeps: int
  control_steps: int
  samples_s: list
  ratio: float | None = None
  variant: str = ""
  note: str = ""
  mode: str = "env"
  pg_ratio: float | None = None


# ---- measurements ---------------------------------------------------------------------------------
def _home_state(model, panda):
  """MuJoCo FULLPHYSICS state of `model` with the arm at home, fingers open, cubes at qpos0."""
  import mujoco  # pylint: disable=import-outside-toplevel
  import numpy as np  # pylint: disable=import-outside-toplevel

  d = mujoco.MjData(model)
  if model.nu >= 9 and model.nq >= 9:
    d.qpos[:7] = panda.HOME_QPOS
    d.qpos[7:9] = panda.FINGER_OPEN
    d.act[:7] = panda.HOME_QPOS
  spec = mujoco.mjtState.mjSTATE_FULLPHYSICS.value
  state = np.zeros(mujoco.mj_stateSize(model, spec))
  mujoco.mj_getState(model, d, state, spec)
  return state


class Reference:
  """`mujoco.rollout` of one model, `nthread` threads, timed over `nstep` steps of `num_envs`."""

  def __init__(self, model, nthread, initial_state):
    import mujoco  # pylint: disable=import-outside-toplevel
    from mujoco import rollout  # pylint: disable=import-outside-toplevel

    self.model = model
    self.nthread = nthread
    self.pool = rollout.Rollout(nthread=nthread if nthread > 1 else 0)
    self.datas = [mujoco.MjData(model) for _ in range(max(1, nthread))]
    self.initial_state = initial_state

  def run(self, num_envs, nstep, seed=0):
    import numpy as np  # pylint: disable=import-outside-toplevel

    rng = np.random.default_rng(seed)
    lo, hi = self.model.actuator_ctrlrange.T
    control = rng.uniform(lo, hi, (num_envs, nstep, self.model.nu))
    state0 = np.tile(self.initial_state, (num_envs, 1))
    start = time.perf_counter()
    self.pool.rollout(self.model, self.datas, state0, control)
    return time.perf_counter() - start

  def close(self):
    self.pool.close()


def interleaved_references(refs, num_envs, nstep):
  """({threads: [seconds]}, run): each call of `run()` times every reference once more, a new seed each."""
  samples = {nt: [] for nt in refs}

  def run():
    for nt, ref in refs.items():
      samples[nt].append(ref.run(num_envs, nstep, seed=len(samples[nt])))

  return samples, run


def _compile(fn, *args):
  import jax  # pylint: disable=import-outside-toplevel

  start = time.perf_counter()
  compiled = jax.jit(fn).lower(*args).compile()
  return compiled, time.perf_counter() - start


def env_program(env, num_envs, steps):
  """(reset, rollout) of a BatchedEnv: `steps` control steps under uniform random actions."""
  import jax  # pylint: disable=import-outside-toplevel
  import mjx_envs  # pylint: disable=import-outside-toplevel

  batched = mjx_envs.BatchedEnv(env, num_envs)

  def rollout(state, key):
    def body(state, k):
      action = jax.random.uniform(k, (num_envs, batched.action_size), minval=-1.0, maxval=1.0)
      state = batched.step(state, action)
      return state, state.reward

    state, rewards = jax.lax.scan(body, state, jax.random.split(key, steps))
    return state, rewards.sum()

  return batched.reset, rollout


def physics_program(physics, model, initial_qpos, num_envs, steps):
  """(init, rollout) of `vmap(physics.step)` alone under random controls in the ctrl ranges."""
  import jax  # pylint: disable=import-outside-toplevel
  import jax.numpy as jnp  # pylint: disable=import-outside-toplevel
  import numpy as np  # pylint: disable=import-outside-toplevel

  lo = jnp.asarray(model.actuator_ctrlrange[:, 0], jnp.float32)
  hi = jnp.asarray(model.actuator_ctrlrange[:, 1], jnp.float32)
  qpos = jnp.asarray(initial_qpos, jnp.float32)
  act = jnp.asarray(np.asarray(initial_qpos)[: model.na], jnp.float32)

  def init(key):
    del key
    tile = lambda x: jnp.tile(x, (num_envs, 1))
    return jax.vmap(physics.init)(tile(qpos), jnp.zeros((num_envs, model.nv)), tile(act),
                                  jnp.zeros((num_envs, model.nu)))

  def rollout(data, key):
    def body(data, k):
      ctrl = jax.random.uniform(k, (num_envs, model.nu), minval=lo, maxval=hi)
      return jax.vmap(physics.step)(data, ctrl), ()

    data, _ = jax.lax.scan(body, data, jax.random.split(key, steps))
    return data, data.qpos.sum()

  return init, rollout


def task_physics_program(env, num_envs, steps):
  """(init, rollout) of `vmap(env.physics.step)` alone, from `num_envs` of the task's reset states,
  under uniform random controls in the actuators' ranges: the task's physics without its code."""
  import jax  # pylint: disable=import-outside-toplevel
  import jax.numpy as jnp  # pylint: disable=import-outside-toplevel

  model, physics = env.model, env.physics
  lo = jnp.asarray(model.actuator_ctrlrange[:, 0], jnp.float32)
  hi = jnp.asarray(model.actuator_ctrlrange[:, 1], jnp.float32)

  def init(key):
    return jax.vmap(env.reset)(jax.random.split(key, num_envs)).data

  def rollout(data, key):
    def body(data, k):
      ctrl = jax.random.uniform(k, (num_envs, model.nu), minval=lo, maxval=hi)
      return jax.vmap(physics.step)(data, ctrl), ()

    data, _ = jax.lax.scan(body, data, jax.random.split(key, steps))
    return data, data.qpos.sum()

  return init, rollout


def physics_lib_budget(n_cubes):
  from mjx_envs.tasks.base import contact_budget  # pylint: disable=import-outside-toplevel

  return contact_budget(n_cubes)


def time_program(init, rollout, repeats, between=None):
  """compile_s, [run seconds]; `between()` (the reference) runs before each timed run."""
  import jax  # pylint: disable=import-outside-toplevel

  key = jax.random.key(0)
  state = jax.block_until_ready(jax.jit(init)(key))
  compiled, compile_s = _compile(rollout, state, key)
  state, _ = jax.block_until_ready(compiled(state, jax.random.fold_in(key, 1)))  # warm-up
  samples = []
  for r in range(repeats):
    if between is not None:
      between()
    start = time.perf_counter()
    state, _ = jax.block_until_ready(compiled(state, jax.random.fold_in(key, 2 + r)))
    samples.append(time.perf_counter() - start)
  return compile_s, samples


def steps_for(num_envs, n_substeps, budget):
  return int(min(200, max(5, budget // (num_envs * n_substeps))))


# ---- scenes ---------------------------------------------------------------------------------------
def find_task_with_cubes(n_cubes):
  """A registered task whose scene holds `n_cubes` cubes (built on the native backend: cheap)."""
  import mjx_envs  # pylint: disable=import-outside-toplevel

  if n_cubes == 1:
    return TASK
  for name in mjx_envs.registered():
    try:
      env = mjx_envs.make(name, backend="native")
    except Exception:  # pylint: disable=broad-except
      continue
    if len(getattr(env, "cubes", ())) == n_cubes:
      return name
  return None


def scene_model(n_cubes):
  from mjx_envs import panda  # pylint: disable=import-outside-toplevel

  cubes = tuple(panda.Cube(f"cube{i}") for i in range(n_cubes))
  return panda.build_scene(cubes)


# ---- the benchmark --------------------------------------------------------------------------------
def run_rows(args, envs, backends, cubes, repeats, budget, log):
  import mjx_envs  # pylint: disable=import-outside-toplevel
  from mjx_envs import panda, physics as physics_lib  # pylint: disable=import-outside-toplevel

  rows = []
  modes = [m for m in args.modes.split(",") if m]
  if args.tasks == "none":  # Playground rows only
    targets = []
  elif args.tasks:
    targets = [(None, t) for t in args.tasks.split(",") if t]
  else:
    targets = [(c, None) for c in cubes]
  for n_cubes, task in targets:
    task = task or find_task_with_cubes(n_cubes)
    if n_cubes is None:
      n_cubes = len(mjx_envs.make(task, backend="native").cubes)
    if task is not None:
      proto = mjx_envs.make(task, backend="native")
      model, n_substeps, label = proto.model, proto.config.n_substeps, task
    else:
      model, n_substeps, label = scene_model(n_cubes), 10, f"scene_{n_cubes}cubes"
    refs = {nt: Reference(model, nt, _home_state(model, panda)) for nt in ref_threads(args)}
    for num_envs in envs:
      steps = steps_for(num_envs, n_substeps, budget)
      nstep = steps * n_substeps
      ref_samples, reference = interleaved_references(refs, num_envs, nstep)

      for backend, mode in [(b, m) for b in backends for m in (modes if task else ["physics"])]:
        log(f"  {backend:7s} {mode:7s} {label} {num_envs:5d} envs x {steps} steps ...")
        if task is not None:
          env = mjx_envs.make(task, backend=backend, max_worlds=num_envs)
          if mode == "env":
            init, rollout = env_program(env, num_envs, steps)
            note = "BatchedEnv.step, auto-reset"
          else:
            init, rollout = task_physics_program(env, num_envs, steps)
            note = "vmap(physics.step) from the task's reset states"
        else:
          phys = physics_lib.make_physics(backend, model, n_substeps, *physics_lib_budget(n_cubes),
                                          max_worlds=num_envs)
          qpos0 = model.qpos0.copy()
          qpos0[:7], qpos0[7:9] = panda.HOME_QPOS, panda.FINGER_OPEN
          init, rollout = physics_program(phys, model, qpos0, num_envs, steps)
          note = "physics only (no task with this many cubes)"
        compile_s, samples = time_program(init, rollout, repeats, between=reference)
        best = min(samples)
        rows.append(Row(backend, label, num_envs, n_cubes, num_envs * nstep / best,
                        num_envs * steps / best, compile_s, n_substeps, steps,
                        [round(s, 5) for s in samples], note=note, mode=mode))
        log(f"    {rows[-1].physics_steps_per_s:10,.0f} physics steps/s, compile {compile_s:.1f} s")
      if not backends:
        for _ in range(repeats):
          reference()
      for nt, samples in ref_samples.items():
        best = min(samples)
        rows.append(Row(f"mujoco.rollout[{nt}t]", label, num_envs, n_cubes,
                        num_envs * nstep / best, num_envs * steps / best, 0.0, n_substeps, steps,
                        [round(s, 5) for s in samples],
                        note=f"native reference, {nt} thread(s), one call"))
    for ref in refs.values():
      ref.close()
  return rows


def ref_threads(args):
  ncpu = os.cpu_count() or 1
  return sorted({ncpu if t == "all" else int(t) for t in args.ref_threads.split(",") if t and t != "none"})


def playground_rows(args, envs, repeats, budget, log):
  """PandaPickCube of MuJoCo Playground for each of `--playground-impls`, with its own rollout reference."""
  if importlib.util.find_spec("mujoco_playground") is None:
    log("  playground: mujoco_playground not importable, skipped")
    return []
  rows = []
  for impl in [i for i in args.playground_impls.split(",") if i]:
    rows += _playground_impl_rows(args, impl, envs, repeats, budget, log)
  return rows


# Playground's PandaPickCube warp config budgets 24 contacts per world (naconmax = 24 * 2048 for 2048 envs).
PLAYGROUND_CONTACTS_PER_WORLD = 24


def _playground_impl_rows(args, impl, envs, repeats, budget, log):
  from mujoco_playground import registry  # pylint: disable=import-outside-toplevel

  rows = []
  for num_envs in envs:
    overrides = {"impl": impl}
    if impl == "warp":
      overrides.update(naconmax=PLAYGROUND_CONTACTS_PER_WORLD * num_envs,
                       naccdmax=PLAYGROUND_CONTACTS_PER_WORLD * num_envs)
    env = registry.load("PandaPickCube", config_overrides=overrides)
    n_substeps = int(round(env.dt / env.sim_dt))
    model = env.mj_model
    refs = {nt: Reference(model, nt, _pg_state(model)) for nt in ref_threads(args)}
    rows += _playground_env_rows(env, impl, model, n_substeps, refs, num_envs, repeats, budget, log)
    for ref in refs.values():
      ref.close()
  return rows


def _playground_env_rows(env, impl, model, n_substeps, refs, num_envs, repeats, budget, log):
  import jax  # pylint: disable=import-outside-toplevel

  rows = []
  steps = steps_for(num_envs, n_substeps, budget)
  nstep = steps * n_substeps
  ref_samples, reference = interleaved_references(refs, num_envs, nstep)

  def init(key):
    return jax.vmap(env.reset)(jax.random.split(key, num_envs))

  def rollout(state, key):
    def body(state, k):
      action = jax.random.uniform(k, (num_envs, env.action_size), minval=-1.0, maxval=1.0)
      state = jax.vmap(env.step)(state, action)
      return state, state.reward

    state, rewards = jax.lax.scan(body, state, jax.random.split(key, steps))
    return state, rewards.sum()

  log(f"  playground PandaPickCube impl={impl} {num_envs:5d} envs x {steps} steps ...")
  compile_s, samples = time_program(init, rollout, repeats, between=reference)
  best = min(samples)
  rows.append(Row(f"playground-{impl}", "PandaPickCube", num_envs, 1, num_envs * nstep / best,
                  num_envs * steps / best, compile_s, n_substeps, steps,
                  [round(s, 5) for s in samples], note="jit(vmap(step)), no auto-reset"))
  for nt, s in ref_samples.items():
    rows.append(Row(f"mujoco.rollout[{nt}t]", "PandaPickCube", num_envs, 1,
                    num_envs * nstep / min(s), num_envs * steps / min(s), 0.0, n_substeps,
                    steps, [round(x, 5) for x in s], note="native reference on Playground's model"))
  return rows


def _pg_state(model):
  import mujoco  # pylint: disable=import-outside-toplevel
  import numpy as np  # pylint: disable=import-outside-toplevel

  d = mujoco.MjData(model)
  if model.nkey:
    mujoco.mj_resetDataKeyframe(model, d, 0)
  spec = mujoco.mjtState.mjSTATE_FULLPHYSICS.value
  state = np.zeros(mujoco.mj_stateSize(model, spec))
  mujoco.mj_getState(model, d, state, spec)
  return state


# ---- MJX option variants --------------------------------------------------------------------------
def _edit(model, **changes):
  import copy  # pylint: disable=import-outside-toplevel

  model = copy.copy(model)
  for name, fn in changes.items():
    fn(model)
  return model


def mjx_option_variants():
  """(name, task config overrides, model edit or None, note)."""
  import mujoco  # pylint: disable=import-outside-toplevel

  def integrator(value):
    return lambda m: setattr(m.opt, "integrator", value)

  def cone(value):
    return lambda m: setattr(m.opt, "cone", value)

  def condim1_but_cube(m):
    # Frictionless robot-table contacts; the cube keeps condim 3 (a contact takes the larger).
    for g in range(m.ngeom):
      name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) or ""
      if not name.startswith("cube"):
        m.geom_condim[g] = 1

  def pads_only(m):
    # Only the finger pads touch anything: arm links and hand no longer collide.
    for g in range(m.ngeom):
      name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) or ""
      if name.endswith("_collision"):
        m.geom_contype[g] = 0
        m.geom_conaffinity[g] = 0

  return [
      ("default (iterations 6, ls 8, implicitfast, pyramidal)", {}, None),
      ("iterations 2, ls 4", {"solver_iterations": 2, "ls_iterations": 4}, None),
      ("iterations 4, ls 4", {"solver_iterations": 4, "ls_iterations": 4}, None),
      ("iterations 10, ls 10", {"solver_iterations": 10, "ls_iterations": 10}, None),
      ("integrator euler", {}, {"integrator": integrator(mujoco.mjtIntegrator.mjINT_EULER)}),
      ("cone elliptic", {}, {"cone": cone(mujoco.mjtCone.mjCONE_ELLIPTIC)}),
      ("condim 1 except cube", {}, {"condim": condim1_but_cube}),
      ("contacts: finger pads only", {}, {"pads": pads_only}),
      ("timestep 0.01, 5 substeps", {"timestep": 0.01, "n_substeps": 5}, None),
      ("iterations 4, ls 4, condim 1 except cube", {"solver_iterations": 4, "ls_iterations": 4},
       {"condim": condim1_but_cube}),
  ]


def grasp_check(env):
  """Whether the scripted pick-and-carry still grasps and lifts the cube (on `env`, unbatched)."""
  import jax  # pylint: disable=import-outside-toplevel
  import jax.numpy as jnp  # pylint: disable=import-outside-toplevel
  import numpy as np  # pylint: disable=import-outside-toplevel
  from mjx_envs import scripted  # pylint: disable=import-outside-toplevel

  reset, step = jax.jit(env.reset), jax.jit(env.step)
  state = reset(jax.random.key(2))
  cube0 = np.asarray(env.cube_pos(state.data, 0))
  quat = np.asarray(env.cube_quat(state.data, 0))
  policy = scripted.PickAndCarry(env.model, carry_to=cube0[:2], lift=0.15)
  control_dt = env.config.timestep * env.config.n_substeps
  for _ in range(int(round(50 * 0.05 / control_dt))):
    action = policy(np.asarray(state.data.qpos), np.asarray(env.cube_pos(state.data, 0)),
                    2 * np.arctan2(quat[3], quat[0]))
    state = step(state, jnp.asarray(action, jnp.float32))
  cube = np.asarray(env.cube_pos(state.data, 0))
  return bool(cube[2] > cube0[2] + 0.1 and float(state.metrics["grasped"]) == 1.0)


def run_mjx_options(args, repeats, budget, log):
  import mjx_envs  # pylint: disable=import-outside-toplevel
  from mjx_envs import panda  # pylint: disable=import-outside-toplevel
  from mjx_envs.physics import MjxPhysics, NativePhysics  # pylint: disable=import-outside-toplevel

  num_envs = 64
  ncpu = os.cpu_count() or 1
  rows = []
  for name, overrides, edits in mjx_option_variants():
    if args.variants and args.variants not in name:
      continue
    env = mjx_envs.make(TASK, backend="mjx", **overrides)
    check = mjx_envs.make(TASK, backend="native", **overrides)
    if edits:
      model = _edit(env.model, **edits)
      env.model, env.physics = model, MjxPhysics(model, env.config.n_substeps)
      check.model, check.physics = model, NativePhysics(model, env.config.n_substeps)
    n_substeps = env.config.n_substeps
    steps = steps_for(num_envs, 10, budget)  # same control steps for every variant
    ref = Reference(env.model, ncpu, _home_state(env.model, panda))
    ref_samples = []
    log(f"  mjx {name} ...")
    init, rollout = env_program(env, num_envs, steps)
    compile_s, samples = time_program(
        init, rollout, repeats,
        between=lambda: ref_samples.append(ref.run(num_envs, steps * n_substeps)))
    ref.close()
    best = min(samples)
    grasp = grasp_check(check)
    row = Row("mjx", TASK, num_envs, 1, num_envs * steps * n_substeps / best,
              num_envs * steps / best, compile_s, n_substeps, steps, [round(s, 5) for s in samples],
              ratio=(num_envs * steps * n_substeps / best) /
              (num_envs * steps * n_substeps / min(ref_samples)),
              variant=name, note=f"scripted grasp (native, same options): {'ok' if grasp else 'FAILS'}")
    rows.append(row)
    log(f"    {row.env_steps_per_s:8,.0f} env steps/s, compile {compile_s:.1f} s, grasp "
        f"{'ok' if grasp else 'FAILS'}")
  return rows


# ---- output ---------------------------------------------------------------------------------------
def add_ratios(rows):
  ncpu = os.cpu_count() or 1
  refs = {(r.task, r.num_envs): r.physics_steps_per_s for r in rows
          if r.backend == f"mujoco.rollout[{ncpu}t]"}
  for r in rows:
    ref = refs.get((r.task, r.num_envs))
    if r.ratio is None and ref:
      r.ratio = r.physics_steps_per_s / ref
  # Per physics step against Playground's PandaPickCube of the same implementation and env count.
  pg = {(r.backend.split("-", 1)[1], r.num_envs): r.physics_steps_per_s for r in rows
        if r.backend.startswith("playground-")}
  for r in rows:
    ref = pg.get(({"mjx": "jax"}.get(r.backend, r.backend), r.num_envs))
    if ref and not r.backend.startswith("playground-"):
      r.pg_ratio = r.physics_steps_per_s / ref
  return rows


def print_table(rows, out=sys.stdout):
  head = (f"{'backend':20s} {'mode':7s} {'task':29s} {'cubes':>5s} {'envs':>5s} {'physics/s':>11s} "
          f"{'env steps/s':>11s} {'compile_s':>9s} {'ratio':>6s} {'pg_ratio':>8s}  variant")
  print(head, file=out)
  print("-" * len(head), file=out)
  for r in rows:
    ratio = f"{r.ratio:6.2f}" if r.ratio is not None else "     -"
    pg_ratio = f"{r.pg_ratio:8.2f}" if r.pg_ratio is not None else "       -"
    print(f"{r.backend:20s} {r.mode:7s} {r.task:29s} {r.n_cubes:5d} {r.num_envs:5d} "
          f"{r.physics_steps_per_s:11,.0f} {r.env_steps_per_s:11,.0f} {r.compile_s:9.1f} {ratio} "
          f"{pg_ratio}  {r.variant}", file=out)


def main(argv=None):
  args = parse_args(argv)
  # Run from a checkout, benchmark that checkout's package (not another installed copy).
  root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
  if os.path.isdir(os.path.join(root, "mjx_envs")) and root not in sys.path:
    sys.path.insert(0, root)
  import atomicio  # pylint: disable=import-outside-toplevel
  import mjx_envs  # pylint: disable=import-outside-toplevel

  mjx_envs.configure_cpu()  # XLA reads its flags once: before the first JAX computation
  import jax  # pylint: disable=import-outside-toplevel
  import mujoco  # pylint: disable=import-outside-toplevel

  envs = tuple(int(x) for x in args.envs.split(",")) if args.envs else (
      QUICK_ENVS if args.quick else FULL_ENVS)
  cubes = tuple(int(x) for x in args.cubes.split(",")) if args.cubes else (
      (1,) if args.quick else (1, 3, 5))
  backends = tuple(b for b in args.backends.split(",") if b)
  repeats = args.repeats or (2 if args.quick else 3)
  budget = args.physics_budget or (20_000 if args.quick else 50_000)
  log = lambda msg: print(msg, file=sys.stderr, flush=True)
  started = time.time()
  load_before = os.getloadavg()
  log(f"jax {jax.__version__}, mujoco {mujoco.__version__}, {os.cpu_count()} CPUs, "
      f"XLA_FLAGS={os.environ.get('XLA_FLAGS', '')!r}, load {load_before[0]:.2f}")

  if args.mjx_options:
    rows = run_mjx_options(args, repeats, budget, log)
  else:
    rows = run_rows(args, envs, backends, cubes, repeats, budget, log)
    if not args.no_playground:
      # Playground's MJX compiles for minutes on a small CPU: 64 envs (and 1024 in a full run).
      pg_envs = (64,) if args.quick else tuple(n for n in envs if n in (64, 1024)) or envs[-1:]
      if args.playground_envs:
        pg_envs = tuple(int(x) for x in args.playground_envs.split(","))
      rows += playground_rows(args, pg_envs, repeats, budget, log)
    rows = add_ratios(rows)
  print_table(rows)
  payload = {
      "meta": {
          "argv": sys.argv[1:] if argv is None else list(argv),
          "jax": jax.__version__, "mujoco": mujoco.__version__,
          "python": platform.python_version(), "machine": platform.machine(),
          "cpu_count": os.cpu_count(), "xla_flags": os.environ.get("XLA_FLAGS", ""),
          "jax_devices": [str(d) for d in jax.devices()],
          "loadavg_before": load_before, "loadavg_after": os.getloadavg(),
          "wall_s": round(time.time() - started, 1), "repeats": repeats,
          "physics_budget": budget,
          "throughput": "best of repeats; reference interleaved with each timed run",
      },
      "rows": [dataclasses.asdict(r) for r in rows],
  }
  if args.json:
    atomicio.write_json(args.json, payload, indent=1, allow_nan=True)
    log(f"wrote {len(rows)} rows to {args.json}")
  return payload


if __name__ == "__main__":
  main()
