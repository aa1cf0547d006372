"""The clutter-clearing experiment of Boularias §8: one learner, one repetition, step by step.

Per time-step: depth image and segmentation (`perception`, §3) -> sampled grasps and pushes with
their features (`actions`, §4) -> `kernel_rl.KernelRLAgent.choose` (§5-7) -> the primitive in native
MuJoCo (`primitives`). When every object is removed, or an object has left the scene's area, the
experimenter resets it; a reset of the second kind ends the episode without reward, like a grasp
that fails.

The run folder (`run`): `config.json` (every setting of `Config`, written atomically before the
first step; a resume with another value of any is refused, naming it), per learner and repetition
`<learner>_<rep>.npz` (the world's states and the per-step log) and `<learner>_<rep>.agent.npz`
(the agent), both rewritten atomically after every step, the world's first: the agent's file is
the commit point, so a run killed at any moment (kill -9 included) resumes from its last saved
step and ends bit-identical to an uninterrupted run (but for the timings `TIMING_KEYS`); then
`summary.json` (with the scene) and `figures.png`. One process at a time holds the folder
(`atomicio.lock`).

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
import json
import os
import time
import zipfile

import jax
import numpy as np

import kernel_rl as kr
from clutter import actions as act
from clutter import report
from clutter import features as ft
from clutter import scene as sc
from clutter.perception import KINECT_V1, World, object_ari
from clutter.primitives import Grasp
import atomicio
from atomicio import lock, write_json, write_npz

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
  cv_target: str = "empirical"
  """The model learner's bandwidth-search target: "empirical" (§7 as printed: the Bellman error
  under the executed policy) or "optimal" (the project's variant: the Bellman optimality error;
  `kernel_rl.loso_bellman_error`). Value regression has no model and always uses "empirical"."""
  retune_every: int = 1
  """Re-tune the bandwidths (§7's search) after every this many steps; 0: never (the bandwidths
  stay `eps`)."""
  eps: tuple[float, float] | None = None
  """Fixed bandwidths (eps_grasp, eps_push) shared by both learners, with the search turned off;
  None: start at (0, 0) and learn them by §7's search every `retune_every` steps."""
  depth_noise: bool = True
  """The depth camera is a Kinect v1 (`perception.KINECT_V1`: axial noise 1.7 mm and disparity
  quantisation 2.3 mm at the table, then a bilateral filter); False: the noise-free ray cast."""
  reset_jitter: tuple[float, float] = sc.RESET_JITTER
  """[m], [deg]: at every reset of the fixed scenes (paper, corridor, packed) each object's pose is
  moved by uniform +-this much in x and y and turned by +-this much about the vertical, drawn from
  (repetition, step) (`scene.jitter`); (0, 0): the same layout at every reset."""
  abandon_blocked: bool = True
  """A grasp whose guarded descent meets an obstacle stops there and lifts away without moving it
  (`primitives.Executor`); False: the grasp before issue #36, whose fast descent kicked what it
  landed on."""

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
    if self.cv_target not in kr.TARGETS:
      raise ValueError(f"cv_target must be one of {list(kr.TARGETS)}, got {self.cv_target!r}")
    if not isinstance(self.retune_every, int) or isinstance(self.retune_every, bool) \
        or self.retune_every < 0:
      raise ValueError(f"retune_every must be an integer >= 0, got {self.retune_every!r}")
    if self.eps is not None and (len(self.eps) != 2 or not all(
        np.isfinite(e) and e >= 0 for e in self.eps)):
      raise ValueError(f"eps must be two finite bandwidths >= 0 (eps_grasp, eps_push) or None, "
                       f"got {self.eps!r}")
    if len(self.reset_jitter) != 2 or not all(np.isfinite(v) and v >= 0 for v in self.reset_jitter):
      raise ValueError(f"reset_jitter must be two finite values >= 0 ([m], [deg]), got "
                       f"{self.reset_jitter!r}")

  def learner_settings(self, learner: str) -> dict:
    """The `kernel_rl.KernelRLAgent` settings of `learner` in this experiment."""
    fixed = self.eps is not None
    return dict(cv_rule=self.cv_rule,
                cv_target=self.cv_target if learner == "model" else "empirical",
                retune_every=0 if fixed else self.retune_every,
                eps=tuple(self.eps) if fixed else (0.0, 0.0))


# The world and learner of the runs before issue #36; a run's record that lacks these settings was
# run with them.
BEFORE_36 = dict(cv_target="optimal", depth_noise=False, reset_jitter=(0.0, 0.0),
                 abandon_blocked=False)


# cold: the step was the first of its process, so its decision_s includes the compilations.
# decision_s: perception + candidates + decision; learn_s: the agent's decision + re-tuning alone.
# left_corridor: an object left the scene's area (the corridor, or the pile's view).
# moved: how far [m] the action moved the object it moved most (of those on the table before it;
# a push that moves nothing had its pusher's descent blocked).
LOG_KEYS = ("reward", "predicted", "type", "decision_s", "ari", "cleared", "left_corridor",
            "num_candidates", "cold", "learn_s", "moved")
TIMING_KEYS = ("decision_s", "learn_s", "cold")  # of the process, not of the run: not reproduced
# What the decision was made from (Boularias §5-7), for the diagnosis in docs/kernel_rl.md:
# eps [2] in use; q_best_grasp / q_best_push: the largest Q of a candidate of that type (NaN if
# none); bonus: the UCB bonus of the chosen action (inf: completely new); new_grasps / new_pushes:
# completely new candidates of each type; search_error [2 (L + G)]: the average LOSO Bellman
# error of every candidate bandwidth of the search that set eps (grasp ladder, grasp grid, push
# ladder, push grid; NaN before the first search of the run), search_eps: those candidates.
DIAGNOSTIC_KEYS = ("eps", "q_best_grasp", "q_best_push", "bonus", "new_grasps", "new_pushes",
                   "search_error", "search_eps")


class _Setting:
  """The scene of one repetition and the experimenter's rules for it (see the module docstring)."""

  def __init__(self, cfg: Config, rep: int):
    self.cfg, self.rep = cfg, rep
    self.min_height = sc.MIN_OBJECT_HEIGHT if cfg.scene in CORRIDORS else act.MIN_HEIGHT
    world = lambda scene: World(scene, noise=KINECT_V1 if cfg.depth_noise else None,
                                abandon_blocked=cfg.abandon_blocked)
    if cfg.scene == "paper":
      self.world = world(sc.paper_scene())
    elif cfg.scene == "corridor":
      self.world = world(sc.random_corridor(np.random.default_rng([7, rep])))
    elif cfg.scene == "packed":
      self.world = world(sc.random_packed(np.random.default_rng([7, rep]), PILE_CENTER))
    else:
      rng = np.random.default_rng([7, rep])
      scene, qpos = sc.random_pile(rng, cfg.pile_objects, center=PILE_CENTER, spread=PILE_SPREAD,
                                   size_range=cfg.pile_sizes)
      self.world = world(scene)
      self._pile_up(qpos, rng)
    if cfg.scene in FIXED:
      self._lay_out(-1)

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

  def _lay_out(self, t: int) -> None:
    """The fixed scene's layout after step t (-1: the first), jittered by the experimenter's hand
    (`Config.reset_jitter`) with a generator of (repetition, t)."""
    position, yaw = self.cfg.reset_jitter
    if position == 0 and yaw == 0:
      self.world.exec.reset()
      return
    scene = self.world.scene
    self.world.exec.reset(sc.jitter(scene, scene.initial_qpos(),
                                    np.random.default_rng([10, self.rep, t + 1]), position, yaw))

  def reset(self, t: int) -> None:
    """The experimenter sets the scene up again after step t."""
    if self.cfg.scene in FIXED:
      self._lay_out(t)
    else:
      rng = np.random.default_rng([8, self.rep, t])
      self._pile_up(sc.redrop(self.world.scene, rng, PILE_CENTER, PILE_SPREAD), rng)


def _moved(executor, before, on_table) -> float:
  """How far [m] the last action moved the object it moved most, of those `on_table` before it
  (at `before`); 0 if none was."""
  return float(np.max(np.linalg.norm(executor.object_positions() - before, axis=1)[on_table],
                      initial=0.0))


def _search_arrays(search: kr.BandwidthSearch | None, width: int) -> tuple[np.ndarray, np.ndarray]:
  """[width] float32 errors and bandwidths of every candidate of a search (NaN: none yet)."""
  if search is None:
    return np.full(width, np.nan, np.float32), np.full(width, np.nan, np.float32)
  error = np.concatenate([np.asarray(x) for x in (search.grasp_ladder_error, search.grasp_grid_error,
                                                  search.push_ladder_error, search.push_grid_error)])
  values = np.concatenate([np.asarray(x) for x in (search.grasp_ladder, search.grasp_grid,
                                                   search.push_ladder, search.push_grid)])
  return error.astype(np.float32), values.astype(np.float32)


def _diagnostics(agent: kr.KernelRLAgent, eps, types, k: int, search) -> tuple:
  d = agent.last_decision
  q, scores, counts = (np.asarray(x)[: len(types)] for x in (d.q, d.scores, d.counts))
  best = lambda kind: float(q[types == kind].max()) if np.any(types == kind) else np.nan
  new = counts == 0
  return (np.asarray(eps, np.float32), best(kr.GRASP), best(kr.PUSH), float(scores[k] - q[k]),
          int(np.sum(new & (types == kr.GRASP))), int(np.sum(new & (types == kr.PUSH))), *search)


def run_repetition(learner: str, rep: int, cfg: Config, out: str) -> dict[str, np.ndarray]:
  """Runs (or resumes from `out`) repetition `rep` of `learner` to `cfg.steps` steps, holding `out`
  (`atomicio.lock`) meanwhile.

  Writes `<out>/<learner>_<rep>.npz` (the world's states and the per-step log of `LOG_KEYS` and
  `DIAGNOSTIC_KEYS`), then `<out>/<learner>_<rep>.agent.npz` (the agent), after every step;
  returns the log.

  Raises:
    atomicio.lock.FolderInUseError: if another process holds `out`.
    atomicio.CorruptFileError: if either file cannot be read, naming it and what to do.
  """
  with lock.hold(out):
    return _repetition(learner, rep, cfg, out)


def _repetition(learner: str, rep: int, cfg: Config, out: str) -> dict[str, np.ndarray]:
  agent_path = os.path.join(out, f"{learner}_{rep}.agent.npz")
  world_path = os.path.join(out, f"{learner}_{rep}.npz")
  advice = (f"Delete {world_path} and {agent_path} to run repetition {rep} of {learner} again from "
            f"its start (with --resume), or choose another --out.")
  agent = _load_agent(agent_path, advice, learner, rep, cfg)
  setting = _Setting(cfg, rep)
  world = setting.world
  c = agent.config
  width = 2 * (c["num_halvings"] + 1 + c["grid_size"])  # candidates of one bandwidth search
  keys = LOG_KEYS + DIAGNOSTIC_KEYS
  if agent.t:
    log, states, search = _load_world(world_path, advice, agent.t, keys, width,
                                      len(world.exec.state()))
    world.exec.set_state(states[-1])
  else:
    log, states, search = {k: [] for k in keys}, [world.exec.state()], _search_arrays(None, width)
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
                           + _diagnostics(agent, eps, types, k, search)):
      log[name].append(value)
    states.append(world.exec.state())
    tic_learn = time.perf_counter()
    agent.observe(reward, terminal=int(types[k]) == kr.GRASP or left)
    log["learn_s"][-1] = choose_s + time.perf_counter() - tic_learn  # decide + re-tune
    if agent.last_search is not None:
      search = _search_arrays(agent.last_search, width)
    # the world first: a kill between the two writes leaves the agent a step behind, and the
    # resume runs that step again from its saved state
    write_npz(world_path, dict(states=np.asarray(states), next_search_error=search[0],
                               next_search_eps=search[1],
                               **{k2: np.asarray(v) for k2, v in log.items()}))
    agent.save(agent_path)
    print(f"{learner} rep {rep} t {t:3d} {'grasp' if types[k] == kr.GRASP else 'push '} "
          f"r {reward:.0f} q {log['predicted'][-1]:.2f} {decision_s:.2f}s ari {log['ari'][-1]:.2f} "
          f"eps {np.round(eps, 3)} new g/p {log['new_grasps'][-1]}/{log['new_pushes'][-1]} "
          f"qg {log['q_best_grasp'][-1]:.2f} qp {log['q_best_push'][-1]:.2f} "
          f"bonus {log['bonus'][-1]:.2f}", flush=True)
  return {k2: np.asarray(v) for k2, v in log.items()}


def _load_agent(path: str, advice: str, learner: str, rep: int, cfg: Config) -> kr.KernelRLAgent:
  """The agent saved at `path`, else a new one (saved by the caller after every step)."""
  if not os.path.exists(path):
    # Capacity for the whole run: its programs compile once, before the first decision.
    return kr.KernelRLAgent(feature_dim=ft.FEATURE_DIM, num_candidates=act.NUM_CANDIDATES,
                            learner=learner, gamma=cfg.gamma, seed=rep,
                            initial_capacity=cfg.steps + 1, **cfg.learner_settings(learner))
  try:
    with atomicio.reading(path, "a kernel_rl agent", advice):
      agent = kr.KernelRLAgent.load(path, keep_saving=False)
  except atomicio.CorruptFileError as e:  # kernel_rl's own advice does not know the experiment
    raise atomicio.CorruptFileError(str(e) if advice in str(e) else f"{e} {advice}") from None
  settings = cfg.learner_settings(learner)
  for name, want in (("learner", learner), ("seed", rep), ("initial_capacity", cfg.steps + 1),
                     ("gamma", cfg.gamma), ("cv_rule", settings["cv_rule"]),
                     ("cv_target", settings["cv_target"]),
                     ("retune_every", settings["retune_every"])):
    if agent.config[name] != want:
      raise ValueError(f"{path} was run with {name} = {agent.config[name]!r}, not {want!r}: "
                       f"resume it with the same setting or choose another --out")
  return agent


def _load_world(path: str, advice: str, t: int, keys, width: int, state_size: int):
  """(log of steps 0 .. t-1, states 0 .. t, the search that set the bandwidths of step t) from the
  world file of a repetition whose agent has recorded t steps. The file may be a step ahead (a
  kill between the two files' writes): that step is cut, and run again."""
  if not os.path.exists(path):
    raise atomicio.CorruptFileError(f"{path} is missing, but its agent has recorded {t} steps: the "
                                    f"repetition cannot continue. {advice}")
  with atomicio.reading(path, "a clutter repetition's states and log", advice), \
       np.load(path) as saved:
    damaged = saved.zip.testzip()  # every array's CRC-32, before anything runs
    if damaged is not None:
      raise zipfile.BadZipFile(f"the CRC-32 of {damaged} does not match its data")
    rows = len(saved["reward"])
    if not t <= rows <= t + 1 or saved["states"].shape != (rows + 1, state_size):
      raise atomicio.CorruptFileError(
          f"{path} holds {rows} steps and states of shape {list(saved['states'].shape)}, but its "
          f"agent has recorded {t} steps and this scene's states have {state_size} values: it is "
          f"another run's, or was written by an older version of this code. {advice}")
    log = {k: list(saved[k][:t]) for k in keys}
    states = list(saved["states"][: t + 1])
    if rows > t:  # the step to run again recorded the search that set its bandwidths
      search = (saved["search_error"][t], saved["search_eps"][t])
    else:
      search = (saved["next_search_error"], saved["next_search_eps"])
    if search[0].shape != (width,):
      raise KeyError(f"search_error has {search[0].shape} values, not {width}")
  return log, states, search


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
  it, empty if it left), after_failed=[one per failed grasp of the start] dicts (blocked: its
  descent was blocked and it was abandoned, `Executor.grasp_blocked`; moved, left as a push's;
  grasps: the successes of every candidate grasp of the state it leaves, empty if it left): a
  scene built to need a push needs one only if a failed grasp frees no grasp either (grasps are
  terminal: no learner can credit a failed grasp for the grasp after it)).
  """
  setting = _Setting(cfg, rep)
  ex = setting.world.exec
  rng = np.random.default_rng([9, rep])

  def all_grasps(k, record=None):
    """Successes of every candidate grasp from the current state, and its pushes; `record` gets
    (grasp, state after it) of each failed grasp."""
    grid, _, _, seg = setting.world.observe(jax.random.fold_in(key, k))
    actions, _, _ = act.candidates(grid, seg, rng, num_candidates=1 << 20,
                                   min_height=setting.min_height)
    start, successes = ex.state(), []
    for a in actions:
      if isinstance(a, Grasp):
        ex.set_state(start)
        before, on_table = ex.object_positions(), ex.on_table()
        successes.append(float(ex.grasp(a)))
        if record is not None and not successes[-1]:
          record.append(dict(blocked=bool(ex.grasp_blocked), moved=_moved(ex, before, on_table),
                             left=setting.left(), state=ex.state()))
    ex.set_state(start)
    return successes, [a for a in actions if not isinstance(a, Grasp)]

  start = ex.state()
  failed = []
  grasps, pushes = all_grasps(0, failed)
  after_failed = []
  for i, f in enumerate(failed):
    ex.set_state(f.pop("state"))
    after_failed.append(dict(f, grasps=[] if f["left"] else all_grasps(1000 + i)[0]))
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
  return dict(grasps=grasps, pushes=after, after_failed=after_failed)


CONFIG_NAME = "config.json"


def run(cfg: Config, out: str, *, resume: bool = False) -> dict:
  """Every repetition of every learner into `out`, then `figures.png` and `summary.json` (the
  scene, then per learner `report.figures`'s summary) there; `out` is held (`atomicio.lock`)
  throughout and its `config.json` records `cfg`.

  Raises:
    ValueError: if `out` holds a run and `resume` is False, or holds another run (`config.json`
      records another value of a setting, named with both values, or is missing).
    atomicio.lock.FolderInUseError: if another process holds `out`.
    atomicio.CorruptFileError: if a file of the run cannot be read, naming it and what to do.
  """
  if os.path.exists(out) and not os.path.isdir(out):
    raise ValueError(f"--out {out} is a file, not a folder: choose another --out")
  os.makedirs(out, exist_ok=True)
  with lock.hold(out):
    _check_config(cfg, out, resume)
    logs = {learner: [_repetition(learner, rep, cfg, out) for rep in range(cfg.repetitions)]
            for learner in cfg.learners}
    summary = dict(scene=cfg.scene, **report.figures(logs, cfg.steps, out, cfg.gamma, cfg.scene))
    write_json(os.path.join(out, "summary.json"), summary)
  return summary


def config_record(cfg: Config) -> dict:
  """`cfg` as JSON: every setting that shapes a run."""
  return json.loads(json.dumps(dataclasses.asdict(cfg)))


def _check_config(cfg: Config, out: str, resume: bool) -> None:
  """Writes `out/config.json`, or checks that the run it records is `cfg`'s (a setting the record
  lacks, added to `Config` since, counts as its default, or as `BEFORE_36`'s value for the world
  and learner settings of issue #36)."""
  path = os.path.join(out, CONFIG_NAME)
  held = os.path.exists(path) or any(f.endswith(".npz") for f in os.listdir(out))
  if held and not resume:
    raise ValueError(f"{out} holds a run; pass --resume to continue it or choose another --out")
  record = config_record(cfg)
  if not os.path.exists(path):
    if held:
      raise ValueError(f"{out} holds a run but no {CONFIG_NAME} (it predates the record of a run's "
                       f"settings), so it cannot be checked to be this run: resume it with the "
                       f"version of this code that wrote it, or choose another --out")
    write_json(path, record)
    return
  with atomicio.reading(path, "a clutter run's settings",
                        f"Restore it from a copy, or choose another --out."), open(path) as f:
    stored = json.load(f)
    if not isinstance(stored, dict):
      raise TypeError(f"it holds a {type(stored).__name__}, not a record of settings")
  defaults = config_record(Config(**BEFORE_36))
  changed = [f"{name} = {stored.get(name, defaults.get(name))!r}, not {record.get(name)!r}"
             for name in sorted(set(stored) | set(record))
             if stored.get(name, defaults.get(name)) != record.get(name)]
  if changed:
    raise ValueError(f"--resume of another run: {out} was run with {'; '.join(changed)} "
                     f"({path}): resume it with the settings it was run with, or choose another "
                     f"--out")
