"""Physics per control step: does a longer timestep with fewer substeps keep every task's behaviour?

The control period stays the thesis's 0.05 s; each configuration `timestep x n_substeps` of
`--configs` (default 2.5 ms x 20, 5 ms x 10 = today, 10 ms x 5, 12.5 ms x 4, 25 ms x 2) runs, with
`attach` off and on, on one physics backend (default native, MuJoCo's C engine):

* ``scripted``: the scripted policies (`mjx_envs.scripted`) that reach each success criterion:
  `task_policy` for grasp_extraction, the two grasp-area tasks and slide_cube_to_target;
  `GraspAndExtract` through the open side of distractor formations A (-x) and B (-y);
  `PickAndCarry` (grasp, then lift 0.1 m straight up) for reach/grasp_random_cube on random layouts.
  A full episode each (stepping on after success): ``success`` rate, mean first success step,
  ``held`` = the cube still grasped at the episode's last step (grasp tasks), and for A/B whether a
  distractor left the zone.
* ``rest``: every task's initial layout (state observation; the vision tasks share grasp
  extraction's) under zero actions (joint velocities 0, gripper open) for a full episode: the
  largest cube displacement from its start [mm], the deepest penetration of a cube into the table
  (cube centre height below its half-size) [mm], the largest cube speed over the last 10 steps
  [mm/s] (jitter) and the TCP's drift [mm]. Attach plays no part (nothing is grasped), so rest runs
  once per configuration.
* ``push``: the closed gripper pushes the green target through the distractors (`SlideToTarget`):
  into formation A's far wall (+x), into B's wall (+y), 0.2 m (+x) through the random formation and
  0.15 m (+x) through object isolation's layout, plus the two scripted extractions above. Reported:
  how far the distractors moved in the 5 ms reference (the largest final displacement [mm]), and
  each configuration's final distractor positions against the 5 ms reference's (largest and mean
  difference [mm]). Two scales for these: the 2.5 ms row (today's own discretisation error) and the
  5 ms reference rerun with every cube starting 0.1 mm off (how chaotic the case is).
* ``sensors``: in every rollout above, the physics' `sensordata` (computed by MuJoCo before the last
  substep's integration) against forward kinematics (MuJoCo's `mj_kinematics`, float64) of the
  final qpos: the TCP site, the two pad sites and every cube body [mm, largest and mean]; and the
  same for what the task reads after the step (`env.tcp_pos`, `env.cube_pos`).
* ``cost``: a jitted scan of `vmap(env.step)` (random actions) on `--cost-envs` envs of a 6-cube and
  a 1-cube task: ms per control step and the speed-up over the 5 ms row, measured in this run.

    python benchmarks/timestep_study.py --json results/cpu/timestep_study.json

prints the tables (in docs/tasks.md, "Physics per control step") and writes every number as JSON
(atomically). Another backend, spot-checked on one case (warp on CPU: ~50 physics steps/s):

    python benchmarks/timestep_study.py --backend warp --sections scripted --cases grasp_extraction \
        --configs 0.005x10,0.01x5
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
import types

import numpy as np

DEFAULT_CONFIGS = "0.0025x20,0.005x10,0.01x5,0.0125x4,0.025x2"
REFERENCE = (0.005, 10)
SECTIONS = ("scripted", "rest", "push", "cost")
PERTURB = 1e-4  # [m]
PERTURBED = "5 ms x 10, starts 0.1 mm off"


def parse_args(argv=None):
  p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
  p.add_argument("--configs", default=DEFAULT_CONFIGS,
                 help="comma-separated timestep x n_substeps (must include the 0.005x10 reference)")
  p.add_argument("--backend", default="native", help="physics backend: native, mjx or warp")
  p.add_argument("--sections", default=",".join(SECTIONS), help=f"comma-separated of {SECTIONS}")
  p.add_argument("--tasks", default=None, help="comma-separated task names to keep (default: all)")
  p.add_argument("--cases", default=None,
                 help="comma-separated scripted/push case names to keep (default: all)")
  p.add_argument("--attach", default="off,on", help="comma-separated attach settings: off, on")
  p.add_argument("--random-envs", type=int, default=8, help="random layouts per randomised case")
  p.add_argument("--cost-envs", type=int, default=64, help="envs of the cost measurement")
  p.add_argument("--cost-steps", type=int, default=20, help="control steps per timed run")
  p.add_argument("--json", metavar="PATH", help="write every number to PATH (atomically)")
  args = p.parse_args(argv)
  args.configs = [parse_config(c) for c in args.configs.split(",")]
  if REFERENCE not in args.configs:
    p.error(f"--configs must include the reference {REFERENCE[0]}x{REFERENCE[1]}")
  args.sections = args.sections.split(",")
  unknown = sorted(set(args.sections) - set(SECTIONS))
  if unknown:
    p.error(f"unknown sections {unknown}; choose from {SECTIONS}")
  args.attach = [{"off": False, "on": True}[a] for a in args.attach.split(",")]
  args.tasks = None if args.tasks is None else set(args.tasks.split(","))
  args.cases = None if args.cases is None else set(args.cases.split(","))
  return args


def parse_config(text: str) -> tuple[float, int]:
  timestep, substeps = text.split("x")
  return float(timestep), int(substeps)


def label(config) -> str:
  return f"{config[0] * 1000:g} ms x {config[1]}"


# ---- rollouts -----------------------------------------------------------------------------------
class Envs:
  """Task envs by (name, config, attach), each with its jitted vmapped reset and step, built once."""

  def __init__(self, backend: str):
    self.backend = backend
    self._cache = {}

  def get(self, name, config, attach, num_envs):
    import jax  # pylint: disable=import-outside-toplevel
    import jax.numpy as jnp  # pylint: disable=import-outside-toplevel
    import mjx_envs  # pylint: disable=import-outside-toplevel

    key = (name, config, attach)
    if key not in self._cache:
      env = mjx_envs.make(name, backend=self.backend, timestep=config[0], n_substeps=config[1],
                          attach=attach, max_worlds=max(num_envs, 8))
      # The physics alone from the same state and controls: what MuJoCo leaves in sensordata.
      physics = jax.jit(jax.vmap(
          lambda data, action: env.physics.step(data, env.controls(jnp.clip(action, -1.0, 1.0)))))
      self._cache[key] = (env, jax.jit(jax.vmap(env.reset)), jax.jit(jax.vmap(env.step)), physics)
    return self._cache[key]


def host(state, e):
  """Env `e` of a batched state as numpy: what scripted policies read (data, info)."""
  import jax  # pylint: disable=import-outside-toplevel

  data = jax.tree.map(lambda x: np.asarray(x[e]), state.data)
  info = {k: np.asarray(v[e]) for k, v in state.info.items() if k != "rng"}
  return types.SimpleNamespace(data=data, info=info)


class Kinematics:
  """MuJoCo's forward kinematics (float64) of the sites and cube bodies the tasks read."""

  def __init__(self, env):
    import mujoco  # pylint: disable=import-outside-toplevel

    self.model, self.data = env.model, mujoco.MjData(env.model)
    site = lambda n: mujoco.mj_name2id(env.model, mujoco.mjtObj.mjOBJ_SITE, n)
    body = lambda n: mujoco.mj_name2id(env.model, mujoco.mjtObj.mjOBJ_BODY, n)
    self.sites = {"tcp": site("tcp"), "left_pad": site("left_pad_site"),
                  "right_pad": site("right_pad_site")}
    self.bodies = [body(c.name) for c in env.cubes]

  def __call__(self, qpos):
    import mujoco  # pylint: disable=import-outside-toplevel

    self.data.qpos[:] = qpos
    mujoco.mj_kinematics(self.model, self.data)
    sites = {k: self.data.site_xpos[i].copy() for k, i in self.sites.items()}
    return sites, self.data.xpos[self.bodies].copy()


def rollout(envs, name, config, attach, keys, policies, steps, perturb=0.0):
  """`steps` control steps of len(keys) envs of task `name`, env e acting by `policies[e](host)`;
  `perturb` [m] shifts every cube's start by that distance in a random horizontal direction.

  Returns a dict: `env`, `first` (the reset state's host copies), `cubes` [T + 1, B, n, 3] (free
  joint positions), `tcp` [T + 1, B, 3] (forward kinematics), `metrics` {name: [T, B]}, and the
  sensor discrepancies [mm] `lag_raw` / `lag_task` {reader: [T, B]}.
  """
  import jax  # pylint: disable=import-outside-toplevel
  import jax.numpy as jnp  # pylint: disable=import-outside-toplevel

  env, reset, step, physics = envs.get(name, config, attach, len(keys))
  kin = Kinematics(env)
  n = len(env.cubes)
  state = reset(jnp.stack(keys))
  B = len(keys)
  if perturb:
    angle = np.random.default_rng(0).uniform(-np.pi, np.pi, (B, n))
    shift = np.zeros(state.data.qpos.shape, np.float32)
    for i in range(n):
      shift[:, 9 + 7 * i:11 + 7 * i] = perturb * np.stack([np.cos(angle[:, i]), np.sin(angle[:, i])], -1)
    state = state.replace(data=state.data.replace(qpos=state.data.qpos + shift))
  cubes, tcp, metrics = [], [], []
  lag_raw = {k: [] for k in ("tcp", "pads", "cubes")}
  lag_task = {k: [] for k in ("tcp", "cubes")}

  def record(state):
    qpos = np.asarray(state.data.qpos, np.float64)
    cubes.append(np.stack([qpos[:, 9 + 7 * i:12 + 7 * i] for i in range(n)], 1))
    tcp.append(np.stack([kin(q)[0]["tcp"] for q in qpos]))

  record(state)
  for _ in range(steps):
    hosts = [host(state, e) for e in range(B)]
    actions = jnp.asarray(np.stack([policies[e](hosts[e]) for e in range(B)]), jnp.float32)
    raw = physics(state.data, actions)
    state = step(state, actions)
    record(state)
    metrics.append({k: np.asarray(v) for k, v in state.metrics.items()})
    sens, qpos = np.asarray(raw.sensordata), np.asarray(raw.qpos, np.float64)
    task_tcp = np.asarray(jax.vmap(env.tcp_pos)(state.data))
    task_cubes = np.stack([np.asarray(jax.vmap(lambda d, i=i: env.cube_pos(d, i))(state.data))
                           for i in range(n)], 1) if n else np.zeros((B, 0, 3))
    rows = {k: [] for k in ("tcp", "pads", "cubes", "task_tcp", "task_cubes")}
    for e in range(B):
      sites, bodies = kin(qpos[e])
      read = lambda s: sens[e, env.sensor.slice(s)]
      rows["tcp"].append(np.linalg.norm(read("tcp_pos") - sites["tcp"]))
      rows["pads"].append(max(np.linalg.norm(read(f"{side}_pad_pos") - sites[f"{side}_pad"])
                              for side in ("left", "right")))
      rows["cubes"].append(max([np.linalg.norm(read(f"{c.name}_pos") - bodies[i])
                                for i, c in enumerate(env.cubes)], default=0.0))
      final_sites, _ = kin(np.asarray(state.data.qpos[e], np.float64))
      final_cubes = cubes[-1][e]
      rows["task_tcp"].append(np.linalg.norm(task_tcp[e] - final_sites["tcp"]))
      rows["task_cubes"].append(np.max(np.linalg.norm(task_cubes[e] - final_cubes, axis=-1),
                                       initial=0.0))
    for k in lag_raw:
      lag_raw[k].append(1000 * np.asarray(rows[k]))
    lag_task["tcp"].append(1000 * np.asarray(rows["task_tcp"]))
    lag_task["cubes"].append(1000 * np.asarray(rows["task_cubes"]))
  stack = lambda d: {k: np.stack(v) for k, v in d.items()}
  return {"env": env, "cubes": np.stack(cubes), "tcp": np.stack(tcp),
          "metrics": {k: np.stack([m[k] for m in metrics]) for k in metrics[0]},
          "lag_raw": stack(lag_raw), "lag_task": stack(lag_task)}


def is_randomised(env) -> bool:
  """Whether the task draws a new layout every episode."""
  import jax  # pylint: disable=import-outside-toplevel

  a, b = (np.asarray(env.initial_objects(jax.random.key(k))[0]) for k in (0, 1))
  return not np.allclose(a, b)


def layout_keys(count, seed=0):
  import jax  # pylint: disable=import-outside-toplevel

  return list(jax.random.split(jax.random.key(seed), count))


# ---- policies -----------------------------------------------------------------------------------
def _cube_of(env, h, i=0):
  from mjx_envs import scripted  # pylint: disable=import-outside-toplevel

  return (h.data.qpos, np.asarray(env.cube_pos(h.data, i)),
          scripted.cube_yaw(np.asarray(env.cube_quat(h.data, i))))


def task_script(env, e):
  from mjx_envs import scripted  # pylint: disable=import-outside-toplevel

  return scripted.task_policy(env)


def extract_toward(direction, gain=8.0, max_speed=None):
  """`GraspAndExtract` out of the zone in `direction`, its controller's `gain` and `max_speed`."""

  def factory(env, e):
    from mjx_envs import scripted  # pylint: disable=import-outside-toplevel

    script = None

    def act(h):
      nonlocal script
      if script is None:
        script = scripted.GraspAndExtract(env.model, h.info["zone_center"], env.config.zone_radius,
                                          direction=direction)
        script.controller.gain, script.controller.max_speed = gain, max_speed
      return script(*_cube_of(env, h))

    return act

  return factory


# Grasp extraction by script variants, one per env: 3 controller gains x 3 speed caps [m/s] x 2
# carry directions (+y along the fingers' closing axis, +x across it): the friction grasp's margin.
EXTRACT_VARIANTS = [extract_toward(d, g, v) for d in ((0.0, 1.0), (1.0, 0.0)) for g in (8.0, 12.0, 16.0)
                    for v in (None, 1.0, 0.5)]


def variants(env, e):
  """Env e runs script variant e."""
  return EXTRACT_VARIANTS[e](env, e)


def pick_and_lift(env, e):
  from mjx_envs import scripted  # pylint: disable=import-outside-toplevel

  script = None

  def act(h):
    nonlocal script
    qpos, cube, yaw = _cube_of(env, h)
    if script is None:
      script = scripted.PickAndCarry(env.model, carry_to=cube[:2], lift=0.1)
    return script(qpos, cube, yaw)

  return act


def push_to(goal=None, by=None):
  """`SlideToTarget` of the target cube (cube 0) to `goal` (x, y), or `by` (dx, dy) from its start."""

  def factory(env, e):
    from mjx_envs import scripted  # pylint: disable=import-outside-toplevel

    script = None

    def act(h):
      nonlocal script
      cube = np.asarray(env.cube_pos(h.data, 0))
      if script is None:
        target = np.asarray(goal) if goal is not None else cube[:2] + np.asarray(by)
        script = scripted.SlideToTarget(env.model, target=target)
      return script(h.data.qpos, cube)

    return act

  return factory


def zero_action(env, e):
  return lambda h: np.zeros(env.action_size)


# (case, task, envs ("random": --random-envs layouts), policy factory (env, e) -> policy of env e,
# steps or None: the episode length)
SCRIPTED = (
    ("grasp_extraction", "grasp_extraction", 1, task_script, None),
    ("grasp_extraction, 18 script variants", "grasp_extraction", len(EXTRACT_VARIANTS),
     variants, None),
    ("grasp_areas_1pair", "extraction_grasp_areas_1pair", 1, task_script, None),
    ("grasp_areas_2pairs", "extraction_grasp_areas_2pairs", 1, task_script, None),
    ("slide", "slide_cube_to_target", 1, task_script, None),
    ("distractors_a extract -x", "extraction_distractors_a", 1, extract_toward((-1.0, 0.0)), None),
    ("distractors_b extract -y", "extraction_distractors_b", 1, extract_toward((0.0, -1.0)), None),
    ("reach_random_cube", "reach_random_cube", "random", pick_and_lift, None),
    ("grasp_random_cube", "grasp_random_cube", "random", pick_and_lift, None),
)
GRASP_CASES = {"grasp_extraction", "grasp_extraction, 18 script variants", "grasp_areas_1pair", "grasp_areas_2pairs",
               "distractors_a extract -x", "distractors_b extract -y", "grasp_random_cube"}
PUSH = (
    ("distractors_a push +x", "extraction_distractors_a", 1, push_to(goal=(0.75, 0.0)), 50),
    ("distractors_b push +y", "extraction_distractors_b", 1, push_to(goal=(0.5, 0.25)), 50),
    ("distractors_random push +x", "extraction_distractors_random", "random", push_to(by=(0.2, 0.0)),
     50),
    ("isolation push +x", "object_isolation", "random", push_to(by=(0.15, 0.0)), 50),
)


def run_case(envs, case, config, attach, random_envs, perturb=0.0):
  name, task, count, factory, steps = case
  count = random_envs if count == "random" else count
  from mjx_envs import default_config  # pylint: disable=import-outside-toplevel

  steps = steps or default_config(task).episode_length
  env = envs.get(task, config, attach, count)[0]
  policies = [factory(env, e) for e in range(count)]
  return rollout(envs, task, config, attach, layout_keys(count), policies, steps, perturb)


# ---- the sections -------------------------------------------------------------------------------
def summarise_scripted(name, r):
  m = r["metrics"]
  success = m["success"].max(axis=0)  # [B]
  first = [int(np.argmax(m["success"][:, e])) + 1 for e in range(success.size) if success[e]]
  row = {"success": float(success.mean()), "first_step": float(np.mean(first)) if first else None}
  if name in GRASP_CASES:
    row["held"] = float(m["grasped"][-1].mean())
  if "success_good_grasp" in m:
    row["good_grasp"] = float(m["success_good_grasp"].max(axis=0).mean())
  if "distractor_left" in m:
    row["distractor_left"] = float(m["distractor_left"].max(axis=0).mean())
  return row


def summarise_rest(r):
  cubes, tcp = r["cubes"], r["tcp"]  # [T + 1, B, n, 3], [T + 1, B, 3]
  h = r["env"].cubes[0].half_size if r["env"].cubes else 0.0
  drift = np.linalg.norm(cubes[..., :2] - cubes[:1, ..., :2], axis=-1)
  speed = np.linalg.norm(np.diff(cubes[-11:], axis=0), axis=-1) / r["env"].control_dt
  return {"drift_xy_mm": 1000 * float(drift.max(initial=0.0)),
          "penetration_mm": 1000 * float(max(0.0, (h - cubes[..., 2]).max(initial=0.0))),
          "end_speed_mm_s": 1000 * float(speed.max(initial=0.0)),
          "tcp_drift_mm": 1000 * float(np.linalg.norm(tcp - tcp[:1], axis=-1).max()),
          "unstable": float(r["metrics"]["physics_unstable"].max())}


def compare_final(r, ref):
  """Final distractor (cubes 1..) and target positions against the reference rollout's [mm]."""
  d = np.linalg.norm(r["cubes"][-1] - ref["cubes"][-1], axis=-1)  # [B, n]
  moved = np.linalg.norm(ref["cubes"][-1] - ref["cubes"][0], axis=-1)
  return {"distractor_moved_ref_mm": 1000 * float(moved[:, 1:].max()),
          "distractor_diff_max_mm": 1000 * float(d[:, 1:].max()),
          "distractor_diff_mean_mm": 1000 * float(d[:, 1:].mean()),
          "target_diff_mm": 1000 * float(d[:, 0].max()),
          "distractor_left": float(r["metrics"]["distractor_left"].max(axis=0).mean())
          if "distractor_left" in r["metrics"] else None}


def lag_summary(rollouts):
  out = {}
  for kind in ("lag_raw", "lag_task"):
    for k in rollouts[0][kind]:
      values = np.concatenate([r[kind][k].ravel() for r in rollouts])
      out[f"{kind}_{k}_max_mm"] = float(values.max())
      out[f"{kind}_{k}_mean_mm"] = float(values.mean())
  return out


def measure_cost(envs, tasks, configs, num_envs, steps, repeats=3):
  """{config label: {task: ms per control step, ...}}: a jitted scan of `steps` vmapped env steps
  under random actions, every program compiled first, then timed in `repeats` interleaved rounds
  (the best kept), so that a shared machine's changing load hits every configuration alike."""
  import jax  # pylint: disable=import-outside-toplevel
  import jax.numpy as jnp  # pylint: disable=import-outside-toplevel

  programs = {}
  for config in configs:
    for task in tasks:
      env, reset, step, _ = envs.get(task, config, False, num_envs)

      def run(state, key, env=env, step=step):
        def body(state, k):
          action = jax.random.uniform(k, (num_envs, env.action_size), minval=-1.0, maxval=1.0)
          return step(state, action), None

        return jax.lax.scan(body, state, jax.random.split(key, steps))[0]

      state = reset(jnp.stack(layout_keys(num_envs)))
      t0 = time.perf_counter()
      program = jax.jit(run).lower(state, jax.random.key(1)).compile()
      programs[config, task] = (program, state, time.perf_counter() - t0, [])
  for repeat in range(repeats):
    for (config, task), (program, state, _, times) in programs.items():
      t0 = time.perf_counter()
      jax.block_until_ready(program(state, jax.random.key(2 + repeat)))
      times.append(time.perf_counter() - t0)
  out = {}
  for (config, task), (_, _, compile_s, times) in programs.items():
    out.setdefault(label(config), {})[task] = {
        "ms_per_control_step": 1000 * min(times) / steps, "compile_s": compile_s, "samples_s": times}
  return out


# ---- tables -----------------------------------------------------------------------------------
def fmt(x, digits=1):
  return "–" if x is None else f"{x:.{digits}f}"


def _grid(title, rows, cols, cell, first="case") -> list[str]:
  """A markdown table: one line per (name, row) of `rows`, a cell per column (`cell(row[col])`,
  "–" where the row lacks it), the columns that no row has left out."""
  cols = [c for c in cols if any(c in row for row in rows.values())]
  lines = [title, "", f"| {first} | " + " | ".join(cols) + " |", "|---" * (len(cols) + 1) + "|"]
  for name, row in rows.items():
    cells = ["–" if row.get(col) is None else cell(row[col]) for col in cols]
    lines.append(f"| {name} | " + " | ".join(cells) + " |")
  return lines + [""]


def _scripted_cell(v) -> str:
  cell = f"{v['success']:.2f} @{fmt(v['first_step'], 0)}"
  if "held" in v:
    cell += f", held {v['held']:.2f}"
  if v.get("good_grasp") is not None:
    cell += f", good {v['good_grasp']:.2f}"
  if v.get("distractor_left"):
    cell += f", distractor out {v['distractor_left']:.2f}"
  return cell


def _rest_cell(v) -> str:
  return (f"{v['drift_xy_mm']:.2f} / {v['penetration_mm']:.2f} / {v['end_speed_mm_s']:.1f} / "
          f"{v['tcp_drift_mm']:.2f}" + (" UNSTABLE" if v["unstable"] else ""))


def _push_cell(v) -> str:
  return (f"{v['distractor_diff_max_mm']:.1f} / {v['distractor_diff_mean_mm']:.1f} "
          f"({v['distractor_moved_ref_mm']:.0f})"
          + (f", out {v['distractor_left']:.2f}" if v.get("distractor_left") else ""))


def tables(result, configs) -> str:
  lines = []
  heads = [label(c) for c in configs]
  both = lambda heads: [f"{h}, attach {a}" for h in heads for a in ("off", "on")]
  if result.get("scripted"):
    lines += _grid("Scripted success (success rate, mean first success step; held = still grasped "
                   "at the last step)", result["scripted"], both(heads), _scripted_cell)
  if result.get("rest"):
    lines += _grid("Rest under zero actions, a full episode: largest horizontal cube drift [mm] / "
                   "deepest penetration into the table [mm] / largest cube speed over the last 10 "
                   "steps [mm/s] / TCP drift [mm]", result["rest"], heads, _rest_cell, "task")
  if result.get("push"):
    lines += _grid("Distractor reaction: final distractor positions against the 5 ms reference, "
                   "largest / mean difference [mm] (the reference's largest distractor "
                   "displacement in brackets)", result["push"], both(heads + [PERTURBED]),
                   _push_cell)
  if result.get("sensors"):
    lines += ["Sensors against forward kinematics of the final qpos [mm], largest / mean over every "
              "step of the rollouts above: `sensordata` as the physics leaves it (TCP, pads, cubes), "
              "and what the task reads after the step (`tcp_pos`, `cube_pos`)", ""]
    lines += ["| config | raw TCP | raw pads | raw cubes | task TCP | task cubes |",
              "|---|---|---|---|---|---|"]
    for h in heads:
      v = result["sensors"].get(h)
      if v is None:
        continue
      cell = lambda k: f"{v[k + '_max_mm']:.2f} / {v[k + '_mean_mm']:.2f}"
      lines.append(f"| {h} | {cell('lag_raw_tcp')} | {cell('lag_raw_pads')} | "
                   f"{cell('lag_raw_cubes')} | {cell('lag_task_tcp')} | {cell('lag_task_cubes')} |")
    lines.append("")
  if result.get("cost"):
    lines += [f"Cost: ms per control step of {result['cost_envs']} envs (best of 3; speed-up over "
              "5 ms x 10 in this run)", ""]
    tasks = sorted({t for row in result["cost"].values() for t in row})
    lines += ["| config | substeps | " + " | ".join(tasks) + " |", "|---" * (len(tasks) + 2) + "|"]
    ref = result["cost"][label(REFERENCE)]
    for c, h in zip(configs, heads):
      row = result["cost"].get(h)
      if row is None:
        continue
      cells = [f"{row[t]['ms_per_control_step']:.1f} ms "
               f"({ref[t]['ms_per_control_step'] / row[t]['ms_per_control_step']:.2f}x)"
               for t in tasks]
      lines.append(f"| {h} | {c[1]} | " + " | ".join(cells) + " |")
    lines.append("")
  return "\n".join(lines)


def main(argv=None):
  args = parse_args(argv)
  root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
  if os.path.isdir(os.path.join(root, "mjx_envs")) and root not in sys.path:
    sys.path.insert(0, root)
  import atomicio  # pylint: disable=import-outside-toplevel
  import mjx_envs  # pylint: disable=import-outside-toplevel

  mjx_envs.configure_cpu()
  keep = lambda task: args.tasks is None or task in args.tasks
  envs = Envs(args.backend)
  result = {"command": " ".join(["python benchmarks/timestep_study.py"] + sys.argv[1:]),
            "backend": args.backend, "configs": [list(c) for c in args.configs],
            "random_envs": args.random_envs, "cost_envs": args.cost_envs,
            "machine": {"platform": platform.platform(), "cpus": os.cpu_count(),
                        "load": os.getloadavg()},
            "scripted": {}, "rest": {}, "push": {}, "sensors": {}, "cost": {}}
  lag_rollouts = {label(c): [] for c in args.configs}
  t_start = time.perf_counter()

  def log(msg):
    print(f"[{time.perf_counter() - t_start:6.0f} s] {msg}", file=sys.stderr, flush=True)

  if "scripted" in args.sections or "push" in args.sections:
    keep_case = lambda c: keep(c[1]) and (args.cases is None or c[0] in args.cases)
    cases = [c for c in SCRIPTED if keep_case(c)] if "scripted" in args.sections else []
    pushes = [c for c in PUSH + tuple(c for c in SCRIPTED if c[1].startswith("extraction_distractors"))
              if keep_case(c)] if "push" in args.sections else []
    for attach in args.attach:
      refs = {}
      for config in [REFERENCE] + [c for c in args.configs if c != REFERENCE]:
        col = f"{label(config)}, attach {'on' if attach else 'off'}"
        done = {}
        for case in cases + [c for c in pushes if c not in cases]:
          r = done[case[0]] = run_case(envs, case, config, attach, args.random_envs)
          lag_rollouts[label(config)].append(r)
          if case in cases:
            result["scripted"].setdefault(case[0], {})[col] = summarise_scripted(case[0], r)
          log(f"{col}: {case[0]}")
        if config == REFERENCE:
          refs = done
          # The reference again from starts 0.1 mm off: how sensitive the case itself is.
          for case in pushes:
            r = run_case(envs, case, config, attach, args.random_envs, perturb=PERTURB)
            result["push"].setdefault(case[0], {})[f"{PERTURBED}, attach {'on' if attach else 'off'}"] = (
                compare_final(r, refs[case[0]]))
            log(f"{col}: {case[0]} perturbed")
        for case in pushes:
          result["push"].setdefault(case[0], {})[col] = compare_final(done[case[0]], refs[case[0]])
  if "rest" in args.sections:
    tasks = [n for n in mjx_envs.registered() if hasattr(mjx_envs.default_config(n), "backend")
             and not n.startswith("vision") and keep(n)]
    for task in tasks:
      count = "random" if is_randomised(envs.get(task, REFERENCE, False, 1)[0]) else 1
      for config in args.configs:
        case = (task, task, count, zero_action, None)
        r = run_case(envs, case, config, False, args.random_envs)
        lag_rollouts[label(config)].append(r)
        result["rest"].setdefault(task, {})[label(config)] = summarise_rest(r)
        log(f"rest {label(config)}: {task}")
  for config in args.configs:
    if lag_rollouts[label(config)]:
      result["sensors"][label(config)] = lag_summary(lag_rollouts[label(config)])
  if "cost" in args.sections:
    tasks = [t for t in ("extraction_distractors_a", "reach_random_cube") if keep(t)]
    result["cost"] = measure_cost(envs, tasks, args.configs, args.cost_envs, args.cost_steps)
    log("cost")
  print(tables(result, args.configs))
  if args.json:
    atomicio.write_json(args.json, result, indent=1, allow_nan=True)


if __name__ == "__main__":
  main()
