"""The clutter-clearing experiment of Boularias §8: one learner, one repetition, step by step.

Per time-step: depth image and segmentation (`perception`, §3) -> sampled grasps and pushes with
their features (`actions`, §4) -> `kernel_rl.KernelRLAgent.choose` (§5-7) -> the primitive in native
MuJoCo (`primitives`). When every object is removed, or an object has left the scene's area, the
experimenter resets it; a reset of the second kind ends the episode without reward, like a grasp
that fails. Every step is saved (agent .npz + world .npz, both atomic), so a killed run resumes
bit-identically.

Scenes (`Config.scene`):
  "paper"  the box and pipe among fixed walls (`scene.paper_scene`); reset to the same layout; an
           object has left when it is out of the corridor (`scene.left_corridor`); actions only on
           objects taller than the walls (`scene.MIN_OBJECT_HEIGHT`), and a scene with no such
           object left (the box tipped onto its lowest side) is reset too.
  "corridor"  the paper scene's family (`scene.random_corridor`): two objects, each a box or a pipe
           of random size and mass, in random order, drawn per repetition, in the paper's corridor;
           otherwise as "paper" (reset to the repetition's layout, `scene.left_corridor`,
           `scene.MIN_OBJECT_HEIGHT`). Every candidate grasp fails until a push frees one
           (`push_need`), as in the paper's scene; random piles do not need pushes.
  "packed"  a pile that needs pushes (`scene.random_packed`): 2 or 3 boxes and pipes of the
           corridor's sizes in a touching row on the open table, at a random yaw, drawn per
           repetition; reset to the repetition's layout; an object has left when it is out of the
           camera's view (`scene.left_workspace`); actions on objects of `actions.MIN_HEIGHT`.
  "pile"   `pile_objects` random objects (`scene.random_pile`, drawn per repetition), re-piled at
           new random poses at every reset (`scene.redrop`; objects that keep rolling out of view
           are put back by hand, `scene.place_back`); an object has left when it is out of
           the camera's view (`scene.left_workspace`), and a pile with no eligible object left
           (all lower than `actions.MIN_HEIGHT`, say) is re-piled too.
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
from clutter import scene as sc
from clutter.perception import World, object_ari
from clutter.primitives import Grasp
from atomicio import write_json, write_npz

SCENES = ("paper", "corridor", "pile", "packed")
CORRIDORS = ("paper", "corridor")  # scenes in the paper's corridor of walls
FIXED = CORRIDORS + ("packed",)  # scenes reset to their repetition's layout
# Piles are dropped (and packed rows laid) under the camera (perception.CAMERA looks at x = 0.56 m),
# a pile within +-6 cm.
PILE_CENTER, PILE_SPREAD = (0.56, 0.0), 0.06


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
  scene: str = "paper"
  """"paper" (the box and pipe of §8), "corridor" (random boxes and pipes in its corridor, one
  layout per repetition), "pile" (random objects, re-piled at every reset) or "packed" (a touching
  row of boxes and pipes on the open table, one layout per repetition)."""
  pile_objects: int = 4
  """Objects of a "pile" scene."""
  pile_sizes: tuple[float, float] = (0.018, 0.035)
  """Half sizes [m] of the pile's objects: at least 3.6 cm across, taller than the 3 cm of §8's
  height threshold however they lie, at most 7 cm, narrower than the hand opens (8 cm)."""
  cv_rule: str = "min"
  """How the bandwidth search picks: "min" (the paper) or "one_se" (the largest bandwidth within
  one standard error of the least; `kernel_rl.loso_bandwidth_search`)."""

  def __post_init__(self):
    for name in ("steps", "repetitions", "pile_objects"):
      value = getattr(self, name)
      if not isinstance(value, int) or isinstance(value, bool) or value < 1:
        raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
    if self.scene not in SCENES:
      raise ValueError(f"scene must be one of {list(SCENES)}, got {self.scene!r}")
    lo, hi = self.pile_sizes
    if not 0.0 < lo <= hi:
      raise ValueError(f"pile_sizes must be 0 < low <= high, got {self.pile_sizes}")
    if not self.learners or any(x not in kr.LEARNERS for x in self.learners):
      raise ValueError(f"learners must be one or more of {list(kr.LEARNERS)}, "
                       f"got {list(self.learners)}")
    if not 0.0 <= self.gamma < 1.0:
      raise ValueError(f"gamma must lie in [0, 1), got {self.gamma}")
    if self.cv_rule not in kr.RULES:
      raise ValueError(f"cv_rule must be one of {list(kr.RULES)}, got {self.cv_rule!r}")


# cold: the step was the first of its process, so its decision_s includes the compilations.
# decision_s: perception + candidates + decision; learn_s: the agent's decision + re-tuning alone.
# left_corridor: an object left the scene's area (the corridor, or the pile's view).
# moved: how far [m] the action moved the object it moved most (of those on the table before it;
# a push that moves nothing had its pusher's descent blocked).
LOG_KEYS = ("reward", "predicted", "type", "decision_s", "ari", "cleared", "left_corridor",
            "num_candidates", "cold", "learn_s", "moved")
# What the decision was made from (Boularias §5-7), for the diagnosis in docs/kernel_rl.md:
# eps [2] in use; q_best_grasp / q_best_push: the largest Q of a candidate of that type (NaN if
# none); bonus: the UCB bonus of the chosen action (inf: completely new); new_grasps / new_pushes:
# completely new candidates of each type; search_error [2 (L + G)]: the average LOSO Bellman
# error of every candidate bandwidth of the search that set eps (grasp ladder, grasp grid, push
# ladder, push grid; NaN before the first search of the process), search_eps: those candidates.
DIAGNOSTIC_KEYS = ("eps", "q_best_grasp", "q_best_push", "bonus", "new_grasps", "new_pushes",
                   "search_error", "search_eps")


class _Setting:
  """The scene of one repetition and the experimenter's rules for it (see the module docstring)."""

  def __init__(self, cfg: Config, rep: int):
    self.cfg, self.rep = cfg, rep
    self.min_height = sc.MIN_OBJECT_HEIGHT if cfg.scene in CORRIDORS else act.MIN_HEIGHT
    if cfg.scene == "paper":
      self.world = World()
    elif cfg.scene == "corridor":
      self.world = World(sc.random_corridor(np.random.default_rng([7, rep])))
    elif cfg.scene == "packed":
      self.world = World(sc.random_packed(np.random.default_rng([7, rep]), PILE_CENTER))
    else:
      rng = np.random.default_rng([7, rep])
      scene, qpos = sc.random_pile(rng, cfg.pile_objects, center=PILE_CENTER, spread=PILE_SPREAD,
                                   size_range=cfg.pile_sizes)
      self.world = World(scene)
      self._pile_up(qpos, rng)

  def _left_objects(self) -> np.ndarray:
    """[n] bool: the objects on the table that have left the scene's area."""
    positions = self.world.exec.object_positions()
    out = (sc.left_corridor(positions) if self.cfg.scene in CORRIDORS
           else sc.left_workspace(positions, PILE_CENTER))
    return out & ~self.world.exec.removed

  def left(self) -> bool:
    """An object on the table has left the scene's area."""
    return bool(np.any(self._left_objects()))

  def _pile_up(self, qpos, rng, tries: int = 20) -> None:
    """Resets the executor to the pile at `qpos`, dropping it again (with `rng`) while an object
    has rolled out of view (after the executor's own settling); after `tries` drops, the objects
    out of view are put back by hand (`scene.place_back`), and if another was still rolling and
    left too, every object is."""
    for _ in range(tries):
      self.world.exec.reset(qpos)
      if not self.left():
        return
      qpos = sc.redrop(self.world.scene, rng, PILE_CENTER, PILE_SPREAD)
    self.world.exec.reset(qpos)
    for objects in (np.where(self._left_objects())[0], np.arange(len(self.world.scene.objects))):
      self.world.exec.reset(sc.place_back(self.world.scene, self.world.exec.data.qpos, objects,
                                          rng, PILE_CENTER, 2 * PILE_SPREAD))
      if not self.left():
        return
    raise RuntimeError(f"repetition {self.rep}: the pile leaves the camera's view after {tries} "
                       "drops and putting every object back")

  def after_action(self, t: int, stuck: bool) -> tuple[bool, bool]:
    """(cleared, left) after the action of step t; the experimenter sets the scene up again if
    either. `stuck`: nothing eligible was detected before it, which counts as left: the scene
    holds nothing to act on (in the paper's scene the box tipped onto its 5 cm side, no taller
    than `scene.MIN_OBJECT_HEIGHT`, stalled a run for 58 steps)."""
    cleared = bool(self.world.exec.removed.all())
    left = self.left() or stuck
    if cleared or left:
      self.reset(t)
    return cleared, left

  def reset(self, t: int) -> None:
    """The experimenter sets the scene up again after step t."""
    if self.cfg.scene in FIXED:
      self.world.exec.reset()
    else:
      rng = np.random.default_rng([8, self.rep, t])
      self._pile_up(sc.redrop(self.world.scene, rng, PILE_CENTER, PILE_SPREAD), rng)


def _moved(executor, before, on_table) -> float:
  """How far [m] the last action moved the object it moved most, of those `on_table` before it
  (at `before`); 0 if none was."""
  return float(np.max(np.linalg.norm(executor.object_positions() - before, axis=1)[on_table],
                      initial=0.0))


def _diagnostics(agent: kr.KernelRLAgent, eps, types, k: int, width: int) -> tuple:
  d = agent.last_decision
  q, scores, counts = (np.asarray(x)[: len(types)] for x in (d.q, d.scores, d.counts))
  best = lambda kind: float(q[types == kind].max()) if np.any(types == kind) else np.nan
  new = counts == 0
  s = agent.last_search
  if s is None:
    error = values = np.full(width, np.nan)
  else:
    error = np.concatenate([np.asarray(x) for x in (s.grasp_ladder_error, s.grasp_grid_error,
                                                    s.push_ladder_error, s.push_grid_error)])
    values = np.concatenate([np.asarray(x) for x in (s.grasp_ladder, s.grasp_grid, s.push_ladder,
                                                     s.push_grid)])
  return (np.asarray(eps, np.float32), best(kr.GRASP), best(kr.PUSH), float(scores[k] - q[k]),
          int(np.sum(new & (types == kr.GRASP))), int(np.sum(new & (types == kr.PUSH))),
          error.astype(np.float32), values.astype(np.float32))


def run_repetition(learner: str, rep: int, cfg: Config, out: str) -> dict[str, np.ndarray]:
  """Runs (or resumes from `out`) repetition `rep` of `learner` to `cfg.steps` steps.

  Writes `<out>/<learner>_<rep>.agent.npz` (the agent) and `<out>/<learner>_<rep>.npz` (the world's
  states and the per-step log of `LOG_KEYS`) after every step; returns the log.
  """
  agent_path = os.path.join(out, f"{learner}_{rep}.agent.npz")
  world_path = os.path.join(out, f"{learner}_{rep}.npz")
  # Capacity for the whole run: its programs compile once, before the first decision.
  agent = kr.KernelRLAgent.resume(agent_path, feature_dim=ft.FEATURE_DIM,
                                  num_candidates=act.NUM_CANDIDATES, learner=learner,
                                  gamma=cfg.gamma, seed=rep, initial_capacity=cfg.steps + 1,
                                  cv_rule=cfg.cv_rule)
  for name, want in (("gamma", cfg.gamma), ("cv_rule", cfg.cv_rule)):
    if agent.config[name] != want:
      raise ValueError(f"{agent_path} was run with {name} = {agent.config[name]!r}, not {want!r}: "
                       f"resume it with the same setting or choose another --out")
  setting = _Setting(cfg, rep)
  world = setting.world
  c = agent.config
  width = 2 * (c["num_halvings"] + 1 + c["grid_size"])  # candidates of one bandwidth search
  keys = LOG_KEYS + DIAGNOSTIC_KEYS
  log = {k: [] for k in keys}
  if os.path.exists(world_path) and agent.t:
    with np.load(world_path) as saved:
      world.exec.set_state(saved["states"][agent.t])
      missing = lambda k: {"cold": False, "eps": np.full(2, np.nan), "search_error":
                           np.full(width, np.nan), "search_eps": np.full(width, np.nan)}.get(k, np.nan)
      log = {k: list(saved[k][: agent.t]) if k in saved else [missing(k)] * agent.t for k in keys}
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
    actions, feats, types = act.candidates(grid, seg, rng, min_height=setting.min_height)
    stuck = not actions
    if stuck:  # nothing eligible detected: a null push (reward 0), recorded as such
      actions, feats, types = [None], np.zeros((1, ft.FEATURE_DIM), np.float32), np.array([kr.PUSH])
    eps = agent.eps.copy()
    tic_learn = time.perf_counter()
    k = agent.choose(feats, types)
    choose_s = time.perf_counter() - tic_learn
    decision_s = time.perf_counter() - tic
    a = actions[k]
    before, on_table = world.exec.object_positions(), world.exec.on_table()
    reward = 0.0 if a is None else (world.exec.grasp(a) if isinstance(a, Grasp)
                                    else world.exec.push(a))
    moved = _moved(world.exec, before, on_table)
    cleared, left = setting.after_action(t, stuck)
    for name, value in zip(keys, (reward, float(agent.last_decision.q[k]), int(types[k]),
                                  decision_s, object_ari(seg_ids, seg.labels, world.scene),
                                  cleared, left, len(actions), t == first, np.nan, moved)
                           + _diagnostics(agent, eps, types, k, width)):
      log[name].append(value)
    states.append(world.exec.state())
    write_npz(world_path, dict(states=np.asarray(states),
                               **{k2: np.asarray(v) for k2, v in log.items()}))
    tic_learn = time.perf_counter()
    agent.observe(reward, terminal=int(types[k]) == kr.GRASP or left)
    log["learn_s"][-1] = choose_s + time.perf_counter() - tic_learn  # decide + re-tune
    write_npz(world_path, dict(states=np.asarray(states),
                               **{k2: np.asarray(v) for k2, v in log.items()}))
    print(f"{learner} rep {rep} t {t:3d} {'grasp' if types[k] == kr.GRASP else 'push '} "
          f"r {reward:.0f} q {log['predicted'][-1]:.2f} {decision_s:.2f}s ari {log['ari'][-1]:.2f} "
          f"eps {np.round(eps, 3)} new g/p {log['new_grasps'][-1]}/{log['new_pushes'][-1]} "
          f"qg {log['q_best_grasp'][-1]:.2f} qp {log['q_best_push'][-1]:.2f} "
          f"bonus {log['bonus'][-1]:.2f}", flush=True)
  return {k2: np.asarray(v) for k2, v in log.items()}


def push_need(cfg: Config, rep: int, key) -> dict:
  """What pushes can do in repetition `rep`'s first scene: every candidate grasp of it executed
  from the same state, and every candidate push followed by every candidate grasp of the state it
  leaves (all of a state's candidates, not `NUM_CANDIDATES` drawn). A push is worth its grasp
  under the discount only where no grasp succeeds without it (with gamma 0.5, a push then a sure
  grasp earns 0.5, a sure grasp 1).

  Returns dict(grasps=[n_g] 0/1 successes, pushes=[n_p] dicts (point, angle: the push's; left: an
  object left the scene's area; descended: its guarded descent reached the pushing height
  (`Executor.push_descended`; if not, the push was abandoned, after what the fingers landed on may
  have moved); moved: how far [m] it moved the object it moved most; grasps: the successes after
  it, empty if it left)).
  """
  setting = _Setting(cfg, rep)
  ex = setting.world.exec
  rng = np.random.default_rng([9, rep])

  def all_grasps(k):
    grid, _, _, seg = setting.world.observe(jax.random.fold_in(key, k))
    actions, _, _ = act.candidates(grid, seg, rng, num_candidates=1 << 20,
                                   min_height=setting.min_height)
    start, successes = ex.state(), []
    for a in actions:
      if isinstance(a, Grasp):
        ex.set_state(start)
        successes.append(float(ex.grasp(a)))
    ex.set_state(start)
    return successes, [a for a in actions if not isinstance(a, Grasp)]

  start = ex.state()
  grasps, pushes = all_grasps(0)
  after = []
  for i, a in enumerate(pushes):
    ex.set_state(start)
    before, on_table = ex.object_positions(), ex.on_table()
    ex.push(a)
    moved = _moved(ex, before, on_table)
    left = setting.left()
    after.append(dict(point=[float(v) for v in a.point], angle=float(a.angle), left=left,
                      descended=bool(ex.push_descended), moved=moved,
                      grasps=[] if left else all_grasps(i + 1)[0]))
  ex.set_state(start)
  return dict(grasps=grasps, pushes=after)


def run(cfg: Config, out: str, *, resume: bool = False) -> dict:
  """Every repetition of every learner into `out`, then `figures.png` and `summary.json` there.

  Raises ValueError if `out` holds a run and `resume` is False.
  """
  os.makedirs(out, exist_ok=True)
  if not resume and any(f.endswith(".npz") for f in os.listdir(out)):
    raise ValueError(f"{out} holds a run; pass --resume to continue it or choose another --out")
  logs = {learner: [run_repetition(learner, rep, cfg, out) for rep in range(cfg.repetitions)]
          for learner in cfg.learners}
  summary = report.figures(logs, cfg.steps, out, cfg.gamma, cfg.scene)
  write_json(os.path.join(out, "summary.json"), summary)
  return summary
