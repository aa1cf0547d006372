"""The online agent of Boularias §2: sample, decide, act, learn, re-tune, and persist every step."""

from __future__ import annotations

import functools
import json
import os

import jax
import jax.numpy as jnp
import numpy as np

import atomicio
from kernel_rl._src import bandwidth as bw
from kernel_rl._src import checks
from kernel_rl._src import dataset as ds
from kernel_rl._src import neighbours as nbr
from kernel_rl._src import sparse
from kernel_rl._src.bandwidth import RULES, TARGETS, BandwidthSearch, default_target
from kernel_rl._src.dataset import Dataset
from kernel_rl._src.decision import (LEARNERS, Decision, decide_impl, decide_on_lists_impl,
                                     decide_on_sums_impl)

_FORMAT = "kernel_rl.agent/1"
_CONFIG_KEYS = ("feature_dim", "num_candidates", "learner", "gamma", "alpha", "seed",
                "initial_capacity", "num_folds", "num_halvings", "grid_size", "max_iterations",
                "solve_method", "retune_every", "cv_target", "engine", "max_neighbours",
                "retune_growth", "search_window", "cv_rule", "max_column", "projection_dim")
ENGINES = ("lists", "dense", "sparse")
# Columns flushed per round of the sparse engine's lazy value iteration.
_FLUSH_BATCH = 512
# Bound on ||V - V*|| of the lists engine's sweeps and of the sparse engine's lazy value iteration.
_VALUE_TOL = 1e-6
_FIELDS = ("features", "types", "candidate_mask", "executed", "rewards", "terminal", "sequence")
# An agent file is written atomically after every step, so a damaged one was damaged afterwards.
_DAMAGED_ADVICE = ("Restore it from a copy, or move it aside to start afresh (KernelRLAgent.resume starts "
                   "a new agent where there is no file): the steps it recorded are lost.")


def _capacity_for(rows: int, initial: int) -> int:
  """Smallest initial * 2^m >= rows: capacity grows by doubling, so a run that outgrows its initial
  capacity compiles O(log T) times, and a resumed run lands on the same capacity as an
  uninterrupted one (same compiled programs, same numbers). Give `initial_capacity` >= the run's
  steps + 1 and the run compiles once."""
  capacity = initial
  while capacity < rows:
    capacity *= 2
  return capacity


# -- the step programs (compiled once per capacity, ahead of the first decision) ------------------

_build = jax.jit(nbr.build_impl, static_argnames=("width",))


def _record_state(data: Dataset, features, types, mask) -> Dataset:
  row = data.t
  return data._replace(features=data.features.at[row].set(features),
                       types=data.types.at[row].set(types),
                       candidate_mask=data.candidate_mask.at[row].set(mask))


def _choose_program(data, lists, features, types, mask, eps, key, gamma, alpha, values, *,
                    learner, engine, max_iterations, solve_method):
  """Records s_t's candidates in row t, adds them to the neighbour lists, decides."""
  data = _record_state(data, features, types, mask)
  if engine == "lists":
    lists = nbr.add_state_impl(lists, data, data.t)
    decision = decide_on_lists_impl(data, lists, eps, key, gamma, alpha, values, learner=learner,
                                    tol=_VALUE_TOL, max_sweeps=1000)
  elif engine == "sparse":
    lists, decision = decide_on_sums_impl(data, lists, key, gamma, alpha, learner=learner,
                                          tol=_VALUE_TOL, batch=_FLUSH_BATCH,
                                          max_flushes=1000 * data.capacity)
  else:
    decision = decide_impl(data, eps, key, gamma, alpha, learner=learner,
                           max_iterations=max_iterations, solve_method=solve_method)
  return data, lists, decision


def latest_window(data: Dataset, width: int) -> Dataset:
  """The latest whole sequences of `data` that fit `width` - 1 transitions, as a Dataset of
  capacity `width` (its row t = the current state), sequence ids from 0 (jit-friendly)."""
  n = data.capacity
  rows = jnp.arange(n)
  starts = (rows == 0) | jnp.concatenate([jnp.zeros((1,), bool), data.terminal[:-1]])
  inside = starts & (rows >= data.t - (width - 1)) & (rows <= data.t)
  # no sequence starts inside (one running sequence longer than the window): cut it
  start = jnp.where(jnp.any(inside), jnp.argmax(inside), jnp.maximum(data.t - (width - 1), 0))
  take = jnp.minimum(start + jnp.arange(width), n - 1)
  t = data.t - start
  keep = jnp.arange(width) <= t
  pick = lambda x: x[take]
  return Dataset(pick(data.features), pick(data.types), pick(data.candidate_mask) & keep[:, None],
                 pick(data.executed), pick(data.rewards), pick(data.terminal),
                 jnp.where(keep, pick(data.sequence) - data.sequence[start], 0), t)


def _search_program(data, gamma, starts, *, width, **search):
  """The bandwidth search (§7) on the latest `width` - 1 transitions (all of them if they fit),
  its value iterations warm-started from `starts` (the previous search's values; "optimal")."""
  if width < data.capacity:
    data = latest_window(data, width)
  optimal = search["target"] == "optimal"
  result, values = bw.search_impl(data, gamma, starts=starts if optimal else None, **search)
  return result, values if optimal else starts


def _observe_program(data, lists, executed, reward, terminal, *, engine):
  """Records transition t (a_t, r_t, s_{t+1} = s_F?), t <- t + 1, adds a_t to the lists."""
  row = data.t
  sequence = jnp.sum(data.terminal & ds.transition_mask(data), dtype=jnp.int32)
  data = data._replace(executed=data.executed.at[row].set(executed),
                       rewards=data.rewards.at[row].set(reward),
                       terminal=data.terminal.at[row].set(terminal),
                       sequence=data.sequence.at[row].set(sequence), t=row + 1)
  if engine == "lists":
    lists = nbr.add_transition_impl(lists, data, row)
  elif engine == "sparse":
    lists = sparse.add_transition_impl(lists, data, row)
  return data, lists


class KernelRLAgent:
  """Holds D_t in device buffers and runs the loop of Boularias §2 one step at a time.

      agent = KernelRLAgent(feature_dim=256, num_candidates=20, path="run.npz")
      k = agent.choose(features, types)        # [K, F], [K] of the actions sampled in s_t
      agent.observe(reward, terminal)          # terminal: the action was a grasp (s_{t+1} = s_F)

  `observe` re-tunes the bandwidths (§7) and, if `path` is set, writes the dataset atomically, so
  a killed run restarts with `KernelRLAgent.load(path)` from the last completed step. With the
  default keys (folded from `seed` and t) the resumed run makes the same choices as an
  uninterrupted one.

  The first `choose` compiles the decision, the recording of a transition and the bandwidth
  search for the capacity ahead of time; nothing compiles again until the data outgrow it.

  Args:
    feature_dim: F, width of phi (grasp and push features zero-padded to a common width).
    num_candidates: K, candidate slots per state (fewer candidates are masked).
    learner: "model" (the paper) or "value_regression" (the §8 baseline).
    gamma, alpha: discount and UCB constant (0.5 and 0.1 in the paper).
    seed: seeds the default per-step keys.
    initial_capacity: rows before the first doubling; steps + 1 for a run that compiles once.
    num_folds, num_halvings, grid_size: bandwidth search, see `loso_bandwidth_search`.
    max_iterations, solve_method: policy iteration of the "dense" engine, see `decide`.
    retune_every: re-tune the bandwidths after every this many steps (0: never).
    retune_growth: and only once the data have grown by this fraction since the last re-tuning
      (0: at every `retune_every`; 0.1: O(log T) re-tunings in a run of T steps).
    search_window: the bandwidth search runs on the latest whole sequences within this many
      transitions (the paper's runs never exceed it; it bounds the search's cost in long runs).
    cv_target: the Bellman target of the bandwidth search, see `loso_bellman_error` (None: the
      default, "empirical" for every learner, §7 as printed; "optimal" is the project's variant).
    cv_rule: how the bandwidth search picks among its candidates: "min" (the paper) or "one_se"
      (the largest within one standard error of the least), see `loso_bandwidth_search`.
    engine: "lists" (sorted neighbour lists kept up to date one state and one transition at a
      time, value iteration warm-started from the previous decision; `neighbour_lists`),
      "sparse" (per slot its kernel count and sum under the current eps, reverse lists, lazy
      value iteration that flushes only the backed-up values that changed; `kernel_sums`;
      rebuilt when a re-tuning changes eps) or "dense" (the kernel and policy iteration
      recomputed at every decision, `decide`).
    max_neighbours: M, the length of each neighbour list ("lists"; at most the capacity). A
      decision whose lists are full within eps is not exact: `last_decision.saturated` > 0.
    max_column: W, the slots each reverse list ("sparse") holds, and the prefilter's buffer; a
      decision after one overflowed is not exact: `last_decision.saturated` > 0.
    projection_dim: D, dimensions of the sparse engine's lower-bound prefilter (at most F).
    eps: initial (eps_grasp, eps_push), used until the first re-tuning.
    path: where to save after every step (None: not saved).
  """

  def __init__(self, feature_dim: int, num_candidates: int, *, learner: str = "model",
               gamma: float = 0.5, alpha: float = 0.1, seed: int = 0, initial_capacity: int = 64,
               num_folds: int = 16, num_halvings: int = 10, grid_size: int = 8,
               max_iterations: int = 32, solve_method: str = "lu", retune_every: int = 1,
               cv_target: str | None = None, engine: str = "lists", max_neighbours: int = 512,
               retune_growth: float = 0.0, search_window: int = 512, cv_rule: str = "min",
               max_column: int = 8192, projection_dim: int = 32, eps=(0.0, 0.0),
               path: str | os.PathLike | None = None):
    checks.check_positive_int("feature_dim", feature_dim)
    checks.check_positive_int("num_candidates", num_candidates)
    checks.check_positive_int("initial_capacity", initial_capacity, minimum=2)
    checks.check_positive_int("retune_every", retune_every, minimum=0)
    checks.check_positive_int("max_neighbours", max_neighbours)
    checks.check_positive_int("search_window", search_window, minimum=2)
    checks.check_positive_int("max_column", max_column)
    checks.check_positive_int("projection_dim", projection_dim)
    if not retune_growth >= 0:
      raise ValueError(f"retune_growth must be >= 0, got {retune_growth}.")
    checks.check_choice("learner", learner, LEARNERS)
    checks.check_choice("engine", engine, ENGINES)
    cv_target = default_target(learner) if cv_target is None else cv_target
    checks.check_choice("cv_target", cv_target, TARGETS)
    checks.check_choice("cv_rule", cv_rule, RULES)
    if cv_target == "optimal" and learner != "model":
      raise ValueError(f"cv_target 'optimal' needs learner 'model', got {learner!r}.")
    checks.check_gamma(gamma)
    checks.check_eps("eps", np.asarray(eps, np.float32))
    if alpha < 0:
      raise ValueError(f"alpha must be >= 0, got {alpha}.")
    self.config = dict(feature_dim=int(feature_dim), num_candidates=int(num_candidates),
                       learner=learner, gamma=float(gamma), alpha=float(alpha), seed=int(seed),
                       initial_capacity=int(initial_capacity), num_folds=int(num_folds),
                       num_halvings=int(num_halvings), grid_size=int(grid_size),
                       max_iterations=int(max_iterations), solve_method=solve_method,
                       retune_every=int(retune_every), cv_target=cv_target, engine=engine,
                       max_neighbours=int(max_neighbours), retune_growth=float(retune_growth),
                       search_window=int(search_window), cv_rule=cv_rule,
                       max_column=int(max_column), projection_dim=int(projection_dim))
    self.path = None if path is None else os.fspath(path)
    self.eps = np.asarray(eps, np.float32)
    self.last_decision: Decision | None = None
    self.last_search: BandwidthSearch | None = None
    self._pending = False
    self._programs = None
    self.last_retune = 0  # t of the last re-tuning
    self._search_values = None  # the last search's values, its successor's warm start
    self._stale = False  # the sparse engine's sums need a rebuild (new eps or capacity)
    self._allocate(int(initial_capacity))

  # -- buffers ------------------------------------------------------------------------------------

  def _allocate(self, capacity: int, history: dict | None = None, t: int = 0,
                values=None) -> None:
    """Device buffers of `capacity` rows, holding `history` (trimmed to t rows) if given."""
    k, f = self.config["num_candidates"], self.config["feature_dim"]
    shapes = dict(features=((k, f), np.float32), types=((k,), np.int32),
                  candidate_mask=((k,), bool), executed=((), np.int32),
                  rewards=((), np.float32), terminal=((), bool), sequence=((), np.int32))
    arrays = {}
    for name, (shape, dtype) in shapes.items():
      buffer = np.zeros((capacity,) + shape, dtype)
      if history is not None:
        buffer[:t] = history[name][:t]
      arrays[name] = jnp.asarray(buffer)
    self._data = Dataset(*(arrays[name] for name in _FIELDS), jnp.asarray(t, jnp.int32))
    engine = self.config["engine"]
    if engine == "sparse":  # rebuilt from the history before the next decision
      self._lists = sparse.empty(capacity, k, f, *self._sparse_shape(capacity), self.eps)
      self._stale = t > 0
    else:
      # the dense engine never reads the lists: one entry each keeps them out of the way
      width = min(capacity, self.config["max_neighbours"]) if engine == "lists" else 1
      self._lists = (_build(self._data, width) if t and engine == "lists"
                     else nbr.empty(capacity, k, width))
    v = np.zeros((capacity,), np.float32)
    if values is not None:
      v[: len(values)] = values[:capacity]
    self._values = jnp.asarray(v)
    self._programs = None

  def _sparse_shape(self, capacity: int) -> tuple[int, int]:
    """(D, W) of the sparse engine at this capacity."""
    c = self.config
    return (min(c["projection_dim"], c["feature_dim"]),
            min(capacity * c["num_candidates"], c["max_column"]))

  @property
  def t(self) -> int:
    """Recorded transitions."""
    return self._t

  @property
  def _t(self) -> int:
    return int(self._data.t)

  @property
  def capacity(self) -> int:
    return self._data.features.shape[0]

  def _ensure_capacity(self, rows: int) -> None:
    capacity = _capacity_for(rows, self.config["initial_capacity"])
    if capacity != self.capacity:
      self._allocate(capacity, self.history(), self.t, np.array(self._values)[: self.t + 1])

  @property
  def _search_capacity(self) -> int:
    return min(self.capacity, self.config["search_window"] + 1)

  def _search_values_shape(self) -> tuple[int, int, int]:
    c = self.config
    return (2 * (c["num_halvings"] + 1 + c["grid_size"]), self._search_capacity, c["num_folds"])

  @property
  def dataset(self) -> Dataset:
    """The padded Dataset (capacity rows; row t holds the pending state's candidates, if any).

    Its device buffers are donated to (updated in place by) the next `choose` / `observe`: copy
    what must outlive the step (`history()` does)."""
    return self._data

  @property
  def neighbours(self) -> nbr.Neighbours:
    """The sorted neighbour lists ("lists" engine), equal to `neighbour_lists(dataset, M)`."""
    return self._lists

  @property
  def kernel_sums(self) -> sparse.KernelSums:
    """The kernel counts, sums and reverse lists of the "sparse" engine (rows 0 .. t-1 after
    `observe`, 0 .. t after `choose`), equal to `kernel_sums(dataset, eps)`'s."""
    return self._lists

  @property
  def num_sequences(self) -> int:
    """Episodes started so far; the id of the running one."""
    return int(np.sum(np.asarray(self._data.terminal)[: self.t]))

  # -- compiled programs --------------------------------------------------------------------------

  def _compile(self) -> None:
    """Compiles the decision, the observation and the bandwidth search for this capacity."""
    c = self.config
    k, f = c["num_candidates"], c["feature_dim"]
    spec = lambda shape, dtype: jax.ShapeDtypeStruct(shape, dtype)
    f32 = spec((), jnp.float32)
    key = jax.eval_shape(lambda: jax.random.key(0))
    choose = jax.jit(functools.partial(
        _choose_program, learner=c["learner"], engine=c["engine"],
        max_iterations=c["max_iterations"], solve_method=c["solve_method"]),
        donate_argnums=(0, 1))
    observe = jax.jit(functools.partial(_observe_program, engine=c["engine"]),
                      donate_argnums=(0, 1))
    search = jax.jit(functools.partial(
        _search_program, width=c["search_window"] + 1, learner=c["learner"],
        target=c["cv_target"], rule=c["cv_rule"], num_folds=c["num_folds"],
        num_halvings=c["num_halvings"], grid_size=c["grid_size"]))
    data, lists = jax.eval_shape(lambda: self._data), jax.eval_shape(lambda: self._lists)
    values = jax.eval_shape(lambda: self._values)
    if self._search_values is None or self._search_values.shape[1] != self._search_capacity:
      self._search_values = jnp.zeros(self._search_values_shape(), jnp.float32)
    self._programs = dict(
        choose=choose.lower(data, lists, spec((k, f), jnp.float32), spec((k,), jnp.int32),
                            spec((k,), bool), spec((2,), jnp.float32), key, f32, f32,
                            values).compile(),
        observe=observe.lower(data, lists, spec((), jnp.int32), f32, spec((), bool)).compile(),
        search=search.lower(data, f32, jax.eval_shape(lambda: self._search_values)).compile())
    if c["engine"] == "sparse":
      dim, width = self._sparse_shape(self.capacity)
      rebuild = jax.jit(functools.partial(sparse.rebuild_impl, dim=dim, width=width))
      self._programs["rebuild"] = rebuild.lower(data, spec((2,), jnp.float32), values,
                                                f32).compile()

  # -- the loop -----------------------------------------------------------------------------------

  def choose(self, features, types, candidate_mask=None, key=None) -> int:
    """Chooses among the actions sampled in the current state s_t (Boularias §5-6).

    Args:
      features: [K', F] phi(s_t, a) of K' <= K candidates.
      types: [K'] int, 0 grasp, 1 push.
      candidate_mask: optional [K'] bool.
      key: optional PRNG key; default `fold_in(key(seed), t)`.

    Returns:
      The index (into the K' candidates) of the action to execute.
    """
    with np.errstate(over="ignore"):  # a float64 beyond float32's range: inf, refused below
      features = np.asarray(features, np.float32)
    k, f = self.config["num_candidates"], self.config["feature_dim"]
    if features.ndim != 2 or features.shape[1] != f or not 1 <= features.shape[0] <= k:
      raise ValueError(f"features must have shape [K', {f}] with 1 <= K' <= {k}, "
                       f"got {list(features.shape)}.")
    checks.check_finite("features", features, row="candidate")  # masked ones too: they are recorded
    kk = features.shape[0]
    checks.check_shape("types", types, (kk,))
    types = np.asarray(types)
    checks.check_types("types", types)
    mask = np.ones((kk,), bool) if candidate_mask is None else np.asarray(candidate_mask, bool)
    checks.check_shape("candidate_mask", mask, (kk,))
    if not mask.any():
      raise ValueError("at least one candidate action must be valid.")
    if self._pending:
      raise RuntimeError("choose() was called twice without observe() in between.")
    self._ensure_capacity(self.t + 1)
    if self._programs is None:
      self._compile()
    row = self.t
    padded_features = np.zeros((k, f), np.float32)
    padded_features[:kk] = features
    padded_types = np.zeros((k,), np.int32)
    padded_types[:kk] = types
    padded_mask = np.zeros((k,), bool)
    padded_mask[:kk] = mask
    if key is None:
      key = jax.random.fold_in(jax.random.key(self.config["seed"]), row)
    c = self.config
    if self._stale:
      self.rebuild()
    self._data, self._lists, decision = self._programs["choose"](
        self._data, self._lists, padded_features, padded_types, padded_mask,
        np.asarray(self.eps, np.float32), key, np.float32(c["gamma"]), np.float32(c["alpha"]),
        self._values)
    if c["engine"] in ("lists", "sparse"):
      self._values = decision.values
    action = int(decision.action)
    self._action = action
    self.last_decision = decision
    self._pending = True
    return action

  def observe(self, reward: float, terminal: bool) -> None:
    """Records r_t and whether s_{t+1} = s_F (a grasp, or the end of the run) for the chosen
    action, re-tunes the bandwidths (§7) and saves."""
    if not self._pending:
      raise RuntimeError("observe() needs a preceding choose() for the same step.")
    checks.check_shape("reward", reward, ())
    with np.errstate(over="ignore"):
      r = np.float32(reward)
    if not np.isfinite(r):  # refused before it is recorded: the step can be observed again
      raise ValueError(f"reward must be a finite float32 (a NaN or inf would reach every Q through "
                       f"the Bellman backups), got {reward!r}.")
    self._data, self._lists = self._programs["observe"](
        self._data, self._lists, np.int32(self._action), r, np.bool_(terminal))
    self._pending = False
    every, growth = self.config["retune_every"], self.config["retune_growth"]
    if every and self.t % every == 0 and self.t >= self.last_retune * (1.0 + growth):
      self.retune()
    if self.path is not None:
      self.save(self.path)

  def retune(self) -> BandwidthSearch:
    """Re-learns (eps_grasp, eps_push) on the recorded data (§7)."""
    self._ensure_capacity(self.t + 1)
    if self._programs is None:
      self._compile()
    search, self._search_values = self._programs["search"](
        self._data, np.float32(self.config["gamma"]), self._search_values)
    eps = np.asarray(search.eps, np.float32)
    if self.config["engine"] == "sparse" and not np.array_equal(eps, self.eps):
      self._stale = True  # the sums hold the old bandwidths: rebuilt before the next decision
    self.eps = eps
    self.last_search = search
    self.last_retune = self.t
    return search

  def rebuild(self) -> None:
    """Rebuilds the "sparse" engine's sums from the recorded transitions under the current eps
    (done before the next decision whenever a re-tuning changed eps or the capacity grew)."""
    if self.config["engine"] != "sparse":
      return
    if self._pending:
      raise RuntimeError("rebuild() between choose() and observe(): the sums hold s_t.")
    if self._programs is None:
      self._compile()
    self._lists = self._programs["rebuild"](self._data, np.asarray(self.eps, np.float32),
                                            self._values, np.float32(self.config["gamma"]))
    self._stale = False

  # -- persistence --------------------------------------------------------------------------------

  def history(self) -> dict[str, np.ndarray]:
    """The recorded transitions 0 .. t-1 (trimmed copies)."""
    t = self.t
    # host copies sliced on the host: a device slice per t would compile a program per t
    return {name: np.array(getattr(self._data, name))[:t] for name in _FIELDS}

  def save(self, path: str | os.PathLike) -> None:
    """Writes the recorded transitions, bandwidths, the decision's warm start and configuration to
    an .npz, atomically: a temporary file in the same directory, fsync, then os.replace, so a kill
    at any moment leaves either the previous or the new file, never a torn one (`atomicio`). A pending (chosen
    but not observed) action is not saved: on resume that step is simply chosen again."""
    meta = dict(format=_FORMAT, t=self.t, config=self.config, last_retune=self.last_retune)
    extra = {} if self._search_values is None else dict(search_values=np.array(self._search_values))
    atomicio.atomic_write(path, lambda f: np.savez(
        f, meta=np.asarray(json.dumps(meta)), eps=self.eps, values=np.array(self._values)[: self.t + 1],
        **extra, **self.history()))

  @classmethod
  def load(cls, path: str | os.PathLike, *, keep_saving: bool = True) -> "KernelRLAgent":
    """Restores an agent saved by `save`; it saves back to `path` unless keep_saving is False.

    Raises:
      atomicio.CorruptFileError: naming `path`, if it is damaged or not an agent file.
    """
    with atomicio.reading(path, "a kernel_rl agent", _DAMAGED_ADVICE):
      with np.load(os.fspath(path), allow_pickle=False) as data:
        arrays = {name: data[name] for name in data.files}  # every member read: its CRC-32 checked
      meta = json.loads(str(arrays["meta"]))
      form = meta.get("format") if isinstance(meta, dict) else None
      if form != _FORMAT:
        raise atomicio.CorruptFileError(f"{path} is not a kernel_rl agent file (format {form!r}).")
      # files written before these settings existed searched with the paper's "empirical" target
      # and decided on the dense kernel
      config = dict(dict(cv_target="empirical", engine="dense", max_neighbours=512,
                         retune_growth=0.0, search_window=1 << 30, cv_rule="min",
                         max_column=8192, projection_dim=32),
                    **meta["config"])
      agent = cls(**{key: config[key] for key in _CONFIG_KEYS},
                  eps=arrays["eps"], path=path if keep_saving else None)
      t = int(meta["t"])
      history = {name: arrays[name] for name in _FIELDS}
      agent._allocate(_capacity_for(t + 1, agent.config["initial_capacity"]), history, t,
                      arrays.get("values"))
      agent.last_retune = int(meta.get("last_retune", t))
      search_values = arrays.get("search_values")
      if search_values is not None and search_values.shape == agent._search_values_shape():
        agent._search_values = jnp.asarray(search_values)
    return agent

  @classmethod
  def from_history(cls, history: dict, *, eps=(0.0, 0.0), **kwargs) -> "KernelRLAgent":
    """An agent that has recorded `history` (as `history()` returns it: features [t, K, F], types,
    candidate_mask [t, K], executed, rewards, terminal, sequence [t]); `kwargs` as the constructor.
    The neighbour lists are built from scratch."""
    t = len(history["executed"])
    agent = cls(eps=eps, **kwargs)
    for name in _FIELDS:
      if len(history[name]) != t:
        raise ValueError(f"history[{name!r}] must have {t} rows, got {len(history[name])}.")
    for name in ("features", "rewards"):
      with np.errstate(over="ignore"):
        checks.check_finite(f"history[{name!r}]", np.asarray(history[name], np.float32))
    ds.make_dataset(*(np.asarray(history[name]) for name in ("features", "types", "executed",
                                                             "rewards", "terminal", "sequence",
                                                             "candidate_mask")), t=t)  # validates
    agent._allocate(_capacity_for(t + 1, agent.config["initial_capacity"]), history, t)
    agent.last_retune = t
    return agent

  @classmethod
  def resume(cls, path: str | os.PathLike, **kwargs) -> "KernelRLAgent":
    """`load(path)` if it exists, else a new agent (with `kwargs`) that saves to `path`."""
    if os.path.exists(path):
      return cls.load(path)
    return cls(path=path, **kwargs)
