"""Contact budget of every Panda task: candidate pairs, MJX-JAX's contact slots, and what is really used.

For each registered Panda task (state observation) this prints

* ``pairs``: candidate geom pairs after MuJoCo's filters (contype/conaffinity bits, parent/child and
  same-body exclusion, `<exclude>`), the pairs whose collision every MJX-JAX step computes;
* ``mjx slots``: MJX-JAX's contact rows per world (a fixed number per candidate pair, touching or not);
* the contacts (``ncon``) and constraint rows (``nefc``) per world actually seen in MuJoCo's C engine
  over random rollouts (uniform actions), a scripted rollout where the task has one
  (`mjx_envs.scripted.task_policy`), and a sweep (the closed gripper lowered to the cubes' height and
  dragged through the scene along y, ploughing every cube into its neighbours: the most contacts a
  world of the scene is likely to see), as the maximum over all steps and the mean;
* ``budget``: the task's default `contacts_per_world` / `constraints_per_world` for the warp backend
  (`mjx_envs.tasks.base.contact_budget`) and the headroom over the maximum seen.

    python benchmarks/contact_budget.py [--episodes 16] [--json out.json]

The table is in docs/tasks.md ("Contact budget").
"""

from __future__ import annotations

import argparse
import itertools
import sys

import numpy as np


def parse_args(argv=None):
  p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
  p.add_argument("--tasks", nargs="*", default=None, help="task names (default: every Panda task)")
  p.add_argument("--episodes", type=int, default=16, help="random episodes per task")
  p.add_argument("--seed", type=int, default=0)
  p.add_argument("--json", default=None, help="write the rows here")
  return p.parse_args(argv)


def candidate_pairs(model) -> list[tuple[int, int]]:
  """Geom pairs that pass MuJoCo's collision filters (mj_collision's broadphase rules)."""
  import mujoco  # pylint: disable=import-outside-toplevel

  excluded = {(int(model.exclude_signature[i]) >> 16, int(model.exclude_signature[i]) & 0xFFFF)
              for i in range(model.nexclude)}
  pairs = []
  for g1, g2 in itertools.combinations(range(model.ngeom), 2):
    b1, b2 = int(model.geom_bodyid[g1]), int(model.geom_bodyid[g2])
    if b1 == b2:
      continue
    w1, w2 = int(model.body_weldid[b1]), int(model.body_weldid[b2])
    if w1 == w2:
      continue
    p1, p2 = int(model.body_weldid[model.body_parentid[w1]]), int(model.body_weldid[model.body_parentid[w2]])
    filter_parent = not (model.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_FILTERPARENT)
    if filter_parent and w1 != 0 and w2 != 0 and (p1 == w2 or p2 == w1):
      continue
    if not ((model.geom_contype[g1] & model.geom_conaffinity[g2])
            or (model.geom_contype[g2] & model.geom_conaffinity[g1])):
      continue
    if (min(w1, w2), max(w1, w2)) in excluded or (min(b1, b2), max(b1, b2)) in excluded:
      continue
    pairs.append((g1, g2))
  return pairs


def mjx_slots(model) -> int:
  """Contact rows MJX-JAX allocates per world (its `Data.contact` length)."""
  from mujoco import mjx  # pylint: disable=import-outside-toplevel

  data = mjx.make_data(mjx.put_model(model))
  return int(data._impl.contact.dist.shape[0])  # pylint: disable=protected-access


def rollout_usage(env, episodes: int, seed: int, policy_factory=None):
  """(max ncon, mean ncon, max nefc, mean nefc) per world over `episodes` episodes in MuJoCo C."""
  import jax  # pylint: disable=import-outside-toplevel
  import jax.numpy as jnp  # pylint: disable=import-outside-toplevel
  import mujoco  # pylint: disable=import-outside-toplevel

  model = env.model
  data = mujoco.MjData(model)
  reset, step = jax.jit(env.reset), jax.jit(env.step)
  rng = np.random.default_rng(seed)
  ncon, nefc = [], []
  for episode in range(episodes):
    state = reset(jax.random.key(seed * 1000 + episode))
    policy = policy_factory() if policy_factory else None
    for _ in range(env.episode_length):
      action = policy(state) if policy else rng.uniform(-1, 1, env.action_size)
      state = step(state, jnp.asarray(action, jnp.float32))
      data.qpos[:], data.qvel[:] = np.asarray(state.data.qpos), np.asarray(state.data.qvel)
      data.act[:], data.ctrl[:] = np.asarray(state.data.act), np.asarray(state.data.ctrl)
      mujoco.mj_forward(model, data)
      ncon.append(data.ncon)
      nefc.append(data.nefc)
      if float(state.done):
        break
  return max(ncon), float(np.mean(ncon)), max(nefc), float(np.mean(nefc))


def sweep_policy(env):
  """A script that lowers the closed gripper beside the cubes and drags it through them along +y."""
  from mjx_envs import scripted  # pylint: disable=import-outside-toplevel

  controller = scripted.CartesianController(env.model, max_speed=0.5)
  path = None
  phase = 0

  def act(state):
    nonlocal path, phase
    qpos = np.asarray(state.data.qpos)
    if path is None:
      cubes = np.stack([np.asarray(env.cube_pos(state.data, i)) for i in range(len(env.cubes))])
      lo, hi = cubes[:, 1].min() - 0.08, cubes[:, 1].max() + 0.08
      x = float(cubes[0, 0])  # through the first cube's row (between rows the closed gripper may pass untouched)
      path = [np.array(p) for p in ((x, lo, 0.2), (x, lo, 0.03), (x, hi, 0.03))]
    if phase < 2 and np.linalg.norm(controller.tcp(qpos) - path[phase]) < 0.015:
      phase += 1
    return scripted.waypoint_action(controller, qpos, path[phase], True)

  return act


def main(argv=None):
  args = parse_args(argv)
  import mjx_envs  # pylint: disable=import-outside-toplevel
  from mjx_envs import scripted  # pylint: disable=import-outside-toplevel
  from mjx_envs.tasks.base import PandaTask  # pylint: disable=import-outside-toplevel

  mjx_envs.configure_cpu()
  names = args.tasks or [n for n in mjx_envs.registered()  # the Panda tasks (with a physics backend)
                         if not n.startswith("vision") and hasattr(mjx_envs.default_config(n), "backend")]
  rows = []
  for name in names:
    env = mjx_envs.make(name, backend="native")
    if not isinstance(env, PandaTask):
      continue
    row = {"task": name, "cubes": len(env.cubes), "pairs": len(candidate_pairs(env.model)),
           "mjx_slots": mjx_slots(env.model),
           "budget_contacts": env.config.contacts_per_world,
           "budget_rows": env.config.constraints_per_world}
    row["random"] = rollout_usage(env, args.episodes, args.seed)
    try:
      row["scripted"] = rollout_usage(env, 2, args.seed, lambda: scripted.task_policy(env))
    except (ValueError, AttributeError):  # no script for this task (or its config lacks the zone)
      row["scripted"] = None
    row["sweep"] = rollout_usage(env, 1, args.seed, lambda: sweep_policy(env))
    rows.append(row)
    print(f"{name}: {row}", file=sys.stderr, flush=True)

  print("\n| task | cubes | candidate pairs | MJX-JAX contact rows | contacts max / mean: random | scripted "
        "| sweep | constraint rows max: random / scripted / sweep | budget: contacts / rows |")
  print("|---|---|---|---|---|---|---|---|---|")
  cell = lambda u: f"{u[0]} / {u[1]:.1f}" if u else "-"
  for r in rows:
    rnd, scr, swp = r["random"], r["scripted"], r["sweep"]
    print(f"| `{r['task']}` | {r['cubes']} | {r['pairs']} | {r['mjx_slots']} | {cell(rnd)} | {cell(scr)} | "
          f"{cell(swp)} | {rnd[2]} / {scr[2] if scr else '-'} / {swp[2]} | "
          f"{r['budget_contacts']} / {r['budget_rows']} |")
  if args.json:
    import atomicio  # pylint: disable=import-outside-toplevel
    atomicio.write_json(args.json, rows, indent=1, allow_nan=True)


if __name__ == "__main__":
  main()
