"""Boularias et al. (2015) §8: the kernel learner clears the box-and-pipe scene from scratch.

    python scripts/clear_clutter.py --steps 100 --repetitions 4 --out runs/clutter [--resume]

Per time-step: depth image (mjx_envs.camera, ray cast in JAX) -> segmentation (kernel_rl
segmentation, §3) -> sampled grasps and pushes on the detected objects at least 3 cm tall and at
most 15 cm long (the walls are longer) -> features (§4) -> KernelRLAgent.choose (§5-7) -> the
primitive in native MuJoCo (mjx_envs.primitives). When both objects are removed, or an object has
left the corridor (clutter.left_corridor: the experimenter puts the objects back), the scene is
reset; a reset of the second kind ends the episode without reward, like a grasp that fails.
Every step is saved (agent .npz + world .npz, both atomic), so a killed run resumes with --resume.
Writes per learner and repetition `<learner>_<rep>.npz` logs, `summary.json` and `figures.png`.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import mjx_envs

mjx_envs.configure_cpu()

import jax  # noqa: E402
import numpy as np  # noqa: E402

import kernel_rl as kr  # noqa: E402
from kernel_rl._src import features as ft  # noqa: E402
from kernel_rl._src import segmentation as sg  # noqa: E402
from mjx_envs import camera, clutter, primitives as pr  # noqa: E402
from ppo.checkpoint import write_json, write_npz  # noqa: E402

GAMMA = 0.5
NUM_CANDIDATES = 16
MIN_HEIGHT, MAX_LENGTH = 0.03, 0.15
OPTIMAL_CYCLE = (0.0, 1.0, 1.0)  # push the box, grasp the pipe, grasp the box
CAMERA = camera.Camera.look_at((0.56, 0.0, 0.9), (0.56, 0.0001, 0.0), fovy=30.0, width=96,
                               height=96)


class World:
  """The scene, its executor, the camera and the perception of one state."""

  def __init__(self):
    self.scene = clutter.paper_scene()
    self.exec = pr.Executor(self.scene)
    self.exec.reset()
    model = self.scene.model
    robot = self.scene.robot_bodies

    @jax.jit
    def render(xpos, xmat):
      return camera.render(CAMERA, model, camera.GeomPoses(xpos, xmat), bodyexclude=robot)

    self._render = render

  def observe(self, key):
    d = self.exec.data
    img = self._render(np.asarray(d.geom_xpos, np.float32),
                       np.asarray(d.geom_xmat, np.float32).reshape(-1, 3, 3))
    depth = np.asarray(img["depth"])
    valid = np.isfinite(depth)
    grid = np.asarray(camera.unproject(CAMERA, np.where(valid, depth, 0.0)))
    seg = sg.segment(key, grid, valid, np.asarray(CAMERA.pos, np.float32))
    return grid, valid, np.asarray(img["segmentation"]), jax.tree.map(np.asarray, seg)


def candidates(grid, seg, rng):
  """Sampled grasps and pushes on the eligible detected objects, and their features."""
  pts = grid.reshape(-1, 3)[:, :2]
  heights = seg.height
  centers = seg.object_center
  actions, feats, types = [], [], []
  for m in np.where(seg.object_valid)[0]:
    mine = pts[seg.labels == m]
    axis = np.arctan2(seg.object_axis[m, 1], seg.object_axis[m, 0])
    frame = np.array([seg.object_axis[m], [-seg.object_axis[m, 1], seg.object_axis[m, 0]]])
    lo, hi = (mine @ frame.T).min(0), (mine @ frame.T).max(0)
    if seg.object_height[m] < MIN_HEIGHT or hi[0] - lo[0] > MAX_LENGTH:
      continue
    # The contact point (§4: the object's centre from segmentation) is the middle of the object's
    # extent in its principal frame, not the centroid of its visible points: the camera sees more
    # of a cylinder's near side, which pulls the centroid up to 5 mm toward it, more than a
    # centred grasp of the 6 cm pipe with the 8 cm opening tolerates (about 2 mm).
    top = float(seg.object_height[m])
    point = (*((lo + hi) / 2 @ frame).astype(float), top)
    for k in range(2):
      a = axis + k * np.pi / 2
      actions.append(pr.Grasp(point, a))
      feats.append(ft.pad(ft.grasp_features(pts, heights, point, a, actions[-1].opening)))
      types.append(kr.GRASP)
    for k in range(4):
      a = axis + k * np.pi / 2
      u = np.array([np.cos(a), np.sin(a)])
      reach = float(np.max(-(mine - np.asarray(point[:2])) @ u))
      actions.append(pr.Push(point, a, reach))
      feats.append(ft.pad(ft.push_features(pts, heights, centers[:, :2] * seg.object_valid[:, None]
                                           + 1e3 * ~seg.object_valid[:, None], m, a)))
      types.append(kr.PUSH)
  if len(actions) > NUM_CANDIDATES:
    keep = np.sort(rng.choice(len(actions), NUM_CANDIDATES, replace=False))
    actions, feats, types = [actions[i] for i in keep], [feats[i] for i in keep], [types[i] for i in keep]
  return actions, np.asarray(feats, np.float32).reshape(-1, ft.FEATURE_DIM), np.asarray(types)


def object_ari(segmentation_ids, labels, scene):
  """ARI of the segmentation on the pixels of objects and walls; touching walls are one object
  (clutter.wall_groups), as the depth image shows them."""
  gt = np.full(segmentation_ids.shape, -1)
  for i, g in enumerate(scene.object_geoms):
    gt[segmentation_ids == g] = i
  for j, group in enumerate(clutter.wall_groups(scene)):
    gt[segmentation_ids == scene.model.geom(f"wall{j}").id] = 100 + group
  on = gt.ravel() >= 0
  return sg.adjusted_rand_index(gt.ravel()[on], labels[on]) if on.any() else np.nan


LOG_KEYS = ("reward", "predicted", "type", "decision_s", "ari", "cleared", "left_corridor",
            "num_candidates")


def run_one(learner, rep, steps, out):
  agent_path = os.path.join(out, f"{learner}_{rep}.agent.npz")
  world_path = os.path.join(out, f"{learner}_{rep}.npz")
  agent = kr.KernelRLAgent.resume(agent_path, feature_dim=ft.FEATURE_DIM,
                                  num_candidates=NUM_CANDIDATES, learner=learner, gamma=GAMMA,
                                  seed=rep)
  world = World()
  log = {k: [] for k in LOG_KEYS}
  if os.path.exists(world_path) and agent.t:
    with np.load(world_path) as saved:
      world.exec.set_state(saved["states"][agent.t])
      log = {k: list(saved[k][: agent.t]) for k in LOG_KEYS}
      states = list(saved["states"][: agent.t + 1])
  else:
    states = [world.exec.state()]
  while agent.t < steps:
    t = agent.t
    key = jax.random.fold_in(jax.random.key(1000 + rep), t)
    rng = np.random.default_rng([rep, t])
    tic = time.perf_counter()
    grid, valid, seg_ids, seg = world.observe(key)
    actions, feats, types = candidates(grid, seg, rng)
    if not actions:  # nothing eligible detected: a null push (reward 0), recorded as such
      actions, feats, types = [None], np.zeros((1, ft.FEATURE_DIM), np.float32), np.array([kr.PUSH])
    k = agent.choose(feats, types)
    decision_s = time.perf_counter() - tic
    a = actions[k]
    reward = 0.0 if a is None else (world.exec.grasp(a) if isinstance(a, pr.Grasp)
                                    else world.exec.push(a))
    cleared = bool(world.exec.removed.all())
    left = bool(np.any(clutter.left_corridor(world.exec.object_positions()) & ~world.exec.removed))
    if cleared or left:
      world.exec.reset()
    for name, value in zip(LOG_KEYS, (reward, float(agent.last_decision.q[k]), int(types[k]),
                                      decision_s, object_ari(seg_ids, seg.labels, world.scene),
                                      cleared, left, len(actions))):
      log[name].append(value)
    states.append(world.exec.state())
    write_npz(world_path, dict(states=np.asarray(states), **{k2: np.asarray(v) for k2, v in log.items()}))
    agent.observe(reward, terminal=int(types[k]) == kr.GRASP or left)
    print(f"{learner} rep {rep} t {t:3d} {'grasp' if types[k] == kr.GRASP else 'push '} "
          f"r {reward:.0f} q {log['predicted'][-1]:.2f} {decision_s:.2f}s ari {log['ari'][-1]:.2f} "
          f"eps {np.round(agent.eps, 3)}", flush=True)
  return {k2: np.asarray(v) for k2, v in log.items()}


def empirical_values(rewards, types, left, gamma=GAMMA):
  """Discounted return of each step within its episode (pushes until a grasp or until an object
  leaves the corridor)."""
  out = np.zeros(len(rewards))
  acc = 0.0
  for i in range(len(rewards) - 1, -1, -1):
    acc = rewards[i] + (0.0 if types[i] == kr.GRASP or left[i] else gamma * acc)
    out[i] = acc
  return out


def figures(logs, steps, out):
  import matplotlib
  matplotlib.use("Agg")
  import matplotlib.pyplot as plt
  fig, axes = plt.subplots(1, 3, figsize=(15, 4))
  optimal = np.cumsum(np.resize(OPTIMAL_CYCLE, steps))
  summary = {}
  for learner, runs in logs.items():
    r = np.stack([run["reward"] for run in runs])
    avg = np.stack([np.convolve(x, np.ones(20), "full")[:steps] / np.minimum(np.arange(1, steps + 1), 20) for x in r])
    regret = (optimal[None] - np.cumsum(r, 1)) / np.arange(1, steps + 1)
    err = np.stack([np.abs(run["predicted"] - empirical_values(run["reward"], run["type"],
                                                               run["left_corridor"]))
                    for run in runs])
    t = np.arange(1, steps + 1)
    for ax, y, name in zip(axes, (avg, regret, err), ("avg reward (last 20)", "regret", "prediction error")):
      ax.plot(t, y.mean(0), label=learner)
      ax.fill_between(t, y.mean(0) - y.std(0), y.mean(0) + y.std(0), alpha=0.2)
      ax.set_title(name); ax.set_xlabel("time-step")
    cleared = [int(np.any(run["cleared"][:100])) for run in runs]
    summary[learner] = dict(cleared_within_100=int(sum(cleared)), repetitions=len(runs),
                            total_reward=[float(x.sum()) for x in r],
                            clearing_steps=[(np.where(run["cleared"])[0] + 1).tolist()
                                            for run in runs],
                            left_corridor_steps=[(np.where(run["left_corridor"])[0] + 1).tolist()
                                                 for run in runs],
                            mean_decision_s=float(np.mean([run["decision_s"][1:].mean() for run in runs])),
                            mean_ari=float(np.nanmean([run["ari"].mean() for run in runs])))
  axes[0].legend()
  fig.tight_layout()
  fig.savefig(os.path.join(out, "figures.png"), dpi=100)
  return summary


def main(argv=None):
  p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  p.add_argument("--steps", type=int, default=100)
  p.add_argument("--repetitions", type=int, default=4)
  p.add_argument("--learners", nargs="+", default=list(kr.LEARNERS))
  p.add_argument("--out", default="runs/clutter")
  p.add_argument("--resume", action="store_true", help="continue the saved runs in --out")
  args = p.parse_args(argv)
  os.makedirs(args.out, exist_ok=True)
  if not args.resume and any(f.endswith(".npz") for f in os.listdir(args.out)):
    sys.exit(f"{args.out} holds a run; pass --resume to continue it or choose another --out")
  logs = {learner: [run_one(learner, rep, args.steps, args.out) for rep in range(args.repetitions)]
          for learner in args.learners}
  summary = figures(logs, args.steps, args.out)
  write_json(os.path.join(args.out, "summary.json"), summary)
  print(json.dumps(summary, indent=2))


if __name__ == "__main__":
  main()
