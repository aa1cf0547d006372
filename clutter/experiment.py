"""The clutter-clearing experiment of Boularias §8: one learner, one repetition, step by step.

Per time-step: depth image and segmentation (`perception`, §3) -> sampled grasps and pushes with
their features (`actions`, §4) -> `kernel_rl.KernelRLAgent.choose` (§5-7) -> the primitive in native
MuJoCo (`primitives`). When every object is removed, or an object has left the corridor
(`scene.left_corridor`: the experimenter puts the objects back), the scene is reset; a reset of the
second kind ends the episode without reward, like a grasp that fails. Every step is saved (agent
.npz + world .npz, both atomic), so a killed run resumes bit-identically.
"""

from __future__ import annotations

import dataclasses
import os
import time

import jax
import numpy as np

import kernel_rl as kr
from clutter import actions as act
from clutter import report
from clutter import features as ft
from clutter.perception import World, object_ari
from clutter.primitives import Grasp
from clutter.scene import left_corridor
from ppo.checkpoint import write_json, write_npz


@dataclasses.dataclass(frozen=True)
class Config:
  """The experiment of Boularias §8."""

  steps: int = 100
  """Time-steps per repetition."""
  repetitions: int = 4
  """Repetitions per learner (repetition r uses seeds derived from r)."""
  learners: tuple[str, ...] = kr.LEARNERS
  """Learners to run: "model" (the paper) and/or "value_regression" (the §8 baseline)."""
  gamma: float = 0.5
  """Discount (0.5 in the paper)."""

  def __post_init__(self):
    for name in ("steps", "repetitions"):
      value = getattr(self, name)
      if not isinstance(value, int) or isinstance(value, bool) or value < 1:
        raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
    if not self.learners or any(x not in kr.LEARNERS for x in self.learners):
      raise ValueError(f"learners must be one or more of {list(kr.LEARNERS)}, "
                       f"got {list(self.learners)}")
    if not 0.0 <= self.gamma < 1.0:
      raise ValueError(f"gamma must lie in [0, 1), got {self.gamma}")


# cold: the step was the first of its process, so its decision_s includes the compilations.
LOG_KEYS = ("reward", "predicted", "type", "decision_s", "ari", "cleared", "left_corridor",
            "num_candidates", "cold")


def run_repetition(learner: str, rep: int, cfg: Config, out: str) -> dict[str, np.ndarray]:
  """Runs (or resumes from `out`) repetition `rep` of `learner` to `cfg.steps` steps.

  Writes `<out>/<learner>_<rep>.agent.npz` (the agent) and `<out>/<learner>_<rep>.npz` (the world's
  states and the per-step log of `LOG_KEYS`) after every step; returns the log.
  """
  agent_path = os.path.join(out, f"{learner}_{rep}.agent.npz")
  world_path = os.path.join(out, f"{learner}_{rep}.npz")
  agent = kr.KernelRLAgent.resume(agent_path, feature_dim=ft.FEATURE_DIM,
                                  num_candidates=act.NUM_CANDIDATES, learner=learner,
                                  gamma=cfg.gamma, seed=rep)
  world = World()
  log = {k: [] for k in LOG_KEYS}
  if os.path.exists(world_path) and agent.t:
    with np.load(world_path) as saved:
      world.exec.set_state(saved["states"][agent.t])
      log = {k: list(saved[k][: agent.t]) if k in saved else [False] * agent.t for k in LOG_KEYS}
      states = list(saved["states"][: agent.t + 1])
  else:
    states = [world.exec.state()]
  first = agent.t
  while agent.t < cfg.steps:
    t = agent.t
    key = jax.random.fold_in(jax.random.key(1000 + rep), t)
    rng = np.random.default_rng([rep, t])
    tic = time.perf_counter()
    grid, _, seg_ids, seg = world.observe(key)
    actions, feats, types = act.candidates(grid, seg, rng)
    if not actions:  # nothing eligible detected: a null push (reward 0), recorded as such
      actions, feats, types = [None], np.zeros((1, ft.FEATURE_DIM), np.float32), np.array([kr.PUSH])
    k = agent.choose(feats, types)
    decision_s = time.perf_counter() - tic
    a = actions[k]
    reward = 0.0 if a is None else (world.exec.grasp(a) if isinstance(a, Grasp)
                                    else world.exec.push(a))
    cleared = bool(world.exec.removed.all())
    left = bool(np.any(left_corridor(world.exec.object_positions()) & ~world.exec.removed))
    if cleared or left:
      world.exec.reset()
    for name, value in zip(LOG_KEYS, (reward, float(agent.last_decision.q[k]), int(types[k]),
                                      decision_s, object_ari(seg_ids, seg.labels, world.scene),
                                      cleared, left, len(actions), t == first)):
      log[name].append(value)
    states.append(world.exec.state())
    write_npz(world_path, dict(states=np.asarray(states),
                               **{k2: np.asarray(v) for k2, v in log.items()}))
    agent.observe(reward, terminal=int(types[k]) == kr.GRASP or left)
    print(f"{learner} rep {rep} t {t:3d} {'grasp' if types[k] == kr.GRASP else 'push '} "
          f"r {reward:.0f} q {log['predicted'][-1]:.2f} {decision_s:.2f}s ari {log['ari'][-1]:.2f} "
          f"eps {np.round(agent.eps, 3)}", flush=True)
  return {k2: np.asarray(v) for k2, v in log.items()}


def run(cfg: Config, out: str, *, resume: bool = False) -> dict:
  """Every repetition of every learner into `out`, then `figures.png` and `summary.json` there.

  Raises ValueError if `out` holds a run and `resume` is False.
  """
  os.makedirs(out, exist_ok=True)
  if not resume and any(f.endswith(".npz") for f in os.listdir(out)):
    raise ValueError(f"{out} holds a run; pass --resume to continue it or choose another --out")
  logs = {learner: [run_repetition(learner, rep, cfg, out) for rep in range(cfg.repetitions)]
          for learner in cfg.learners}
  summary = report.figures(logs, cfg.steps, out, cfg.gamma)
  write_json(os.path.join(out, "summary.json"), summary)
  return summary
