"""Time of one decision of kernel_rl (Boularias §5-7) against the dataset size t, on CPU.

    python benchmarks/kernel_rl_decision.py [--quick] [--json PATH] [--sizes 100 500 5000]

For t in {100, 500, 1000, 2000, 5000} (quick: {100, 500}) recorded transitions with 20 candidate
actions per state and 256 features per action, it measures, compile time apart from run time:
  * the agent's step (`KernelRLAgent`, engine "lists"): record s_t's candidates, add them to the
    sorted neighbour lists, value iteration warm-started from the previous step, UCB, then record
    the transition and merge a_t into the lists; compiled once for the run's capacity;
  * the same step on the agent's engine "sparse" (kernel counts and sums per candidate slot,
    reverse lists, lazy value iteration), its rebuild (after a re-tuning changes eps), the float32
    drift of its sums over the timed steps, and the pairs its buffers dropped (overflow);
  * the agent's bandwidth search (§7, "optimal" target, on the latest whole sequences within
    `search_window` transitions), alone, and the step including it: every step (the paper) and
    amortised over the re-tunings of `retune_growth` = 0.1;
  * today's dense decision, a reference measured in the same run: box kernel of every candidate
    against every executed action + models + policy iteration with LU solves + UCB (`decide`), at
    the capacity the agent used to hold (64 doubled until it exceeds t), and today's dense
    bandwidth search on all the data (`loso_bandwidth_search`, "empirical" target);
and prints each against the paper's 0.89 s per decision (one CPU; the paper's figure also
includes perception, and its t stayed in the hundreds) and the new against the dense.

Synthetic data, sized like the paper's features: a grasp feature is a 16 x 16 elevation grid of
the hand's collision surface (256 values); a push feature is two 128-value half-surfaces (256).
Candidates are drawn around a few object "shapes" per type with noise, so that the kernel at the
chosen bandwidth links each candidate to about 4 % of the data (200 neighbours at t = 5000).
Reported times are the best of `repeats` runs (all runs are in the JSON, with the load average):
on a shared machine the slower runs measure the neighbours.
"""

from __future__ import annotations

import dataclasses
import os
import platform
import time

PAPER_SECONDS_PER_DECISION = 0.89


@dataclasses.dataclass
class Config:
  """Benchmark of one kernel_rl decision against the dataset size."""

  json: str | None = None
  """Write the results to this JSON file."""
  quick: bool = False
  """Only t in {100, 500}."""
  sizes: tuple[int, ...] = (100, 500, 1000, 2000, 5000)
  """Dataset sizes t (recorded transitions)."""
  candidates: int = 20
  """Candidate actions sampled per state."""
  shapes: int = 12
  """Object shapes per action type around which the synthetic features are drawn."""
  repeats: int = 3
  """Timed runs per measurement (the best is reported)."""
  steps: int = 5
  """Agent steps timed per size (after one that compiles and one warm-up)."""
  max_neighbours: int = 512
  """Length of the agent's neighbour lists."""
  max_column: int = 8192
  """Width of the sparse engine's reverse lists and prefilter buffers."""
  projection_dim: int = 32
  """Dimensions of the sparse engine's prefilter projection."""
  search_window: int = 512
  """Transitions of the agent's bandwidth search."""
  num_folds: int = 16
  """Held-out sequences in the bandwidth search."""
  engines: tuple[str, ...] = ("lists", "sparse")
  """Agent engines whose step is timed."""
  dense_max_t: int = 1 << 30
  """Skip the dense reference decision and search above this t (they take minutes at 5000)."""
  dense_search_max_t: int = 1 << 30
  """Skip the dense reference search (all data, "empirical" target) above this t."""
  tight: bool = False
  """Dense reference at capacity t + 1 (no padding) instead of the doubling from 64."""
  seed: int = 0


def _capacity(t: int, initial: int = 64) -> int:
  capacity = initial
  while capacity < t + 1:
    capacity *= 2
  return capacity


def synthetic_dataset(t: int, capacity: int, k: int, shapes: int, seed: int):
  """A padded Dataset with t transitions; roughly 40 % of candidates and of executed actions are
  grasps, a grasp succeeds with a shape-dependent probability."""
  import numpy as np  # pylint: disable=import-outside-toplevel

  import kernel_rl as kr  # pylint: disable=import-outside-toplevel

  rng = np.random.default_rng(seed)
  f = 256
  grasp_shapes = rng.normal(size=(shapes, 16, 16)).cumsum(0).cumsum(1).reshape(shapes, f)
  push_shapes = rng.normal(size=(shapes, 2, 128)).cumsum(-1).reshape(shapes, f)
  success = rng.uniform(0.1, 0.9, shapes)
  types = (rng.random((capacity, k)) < 0.6).astype(np.int32)
  shape = rng.integers(0, shapes, (capacity, k))
  noise = rng.normal(size=(capacity, k, f)).astype(np.float32)
  features = np.where(types[..., None] == kr.GRASP, grasp_shapes[shape], push_shapes[shape])
  features = (features + noise).astype(np.float32)
  executed = rng.integers(0, k, capacity).astype(np.int32)
  rows = np.arange(capacity)
  terminal = types[rows, executed] == kr.GRASP
  rewards = (terminal & (rng.random(capacity) < success[shape[rows, executed]])).astype(np.float32)
  data = kr.make_dataset(features, types, executed, rewards, terminal, t=t)
  # Within a shape, distances concentrate near sqrt(2 f) = 22.6; between shapes they are larger.
  eps = np.array([24.0, 24.0], np.float32)
  return data, eps


def _timed(fn, repeats):
  """(best, all) wall-clock seconds of `repeats` runs, and the last output. The best run is the
  reported figure: on a shared machine the slower runs measure the neighbours."""
  import jax  # pylint: disable=import-outside-toplevel

  times = []
  out = None
  for _ in range(repeats):
    start = time.perf_counter()
    out = jax.block_until_ready(fn())
    times.append(time.perf_counter() - start)
  return (min(times), times), out


def _first_call(fn):
  """Wall-clock seconds of the first call (compilation + one run) and its output."""
  import jax  # pylint: disable=import-outside-toplevel

  start = time.perf_counter()
  out = jax.block_until_ready(fn())
  return time.perf_counter() - start, out


def measure(t: int, cfg: Config) -> dict:
  import jax  # pylint: disable=import-outside-toplevel
  import jax.numpy as jnp  # pylint: disable=import-outside-toplevel
  import numpy as np  # pylint: disable=import-outside-toplevel

  import kernel_rl as kr  # pylint: disable=import-outside-toplevel

  row = dict(t=t, candidates=cfg.candidates, features=256, load_average_start=os.getloadavg()[0])
  repeats = cfg.repeats if t <= 2000 else max(1, cfg.repeats - 1)

  # -- the agent: one capacity for the whole (synthetic) run, steps t, t + 1, ...
  steps = cfg.steps + 2
  run, eps = synthetic_dataset(t + steps, t + steps + 2, cfg.candidates, cfg.shapes, cfg.seed + t)
  run = kr.Dataset(*(np.asarray(x) for x in run))
  row["eps"] = [float(x) for x in eps]
  for engine in cfg.engines:
    prefix = "step" if engine == "lists" else f"{engine}_step"
    agent = _agent_steps(run, eps, t, steps, engine, prefix, row, cfg)
    if engine == "sparse":
      start = time.perf_counter()
      agent.rebuild()
      jax.block_until_ready(agent.kernel_sums)
      row["sparse_rebuild_s"] = time.perf_counter() - start
      # the step after a rebuild also activates the slots whose dominance it cannot yet prove
      row_i = t + steps
      start = time.perf_counter()
      agent.choose(run.features[row_i], run.types[row_i], run.candidate_mask[row_i])
      agent.observe(float(run.rewards[row_i]), bool(run.terminal[row_i]))
      jax.block_until_ready(agent.dataset.t)
      row["sparse_step_after_rebuild_s"] = time.perf_counter() - start
    if engine == cfg.engines[0]:
      first_s, _ = _first_call(agent.retune)
      (search_s, search_all), out = _timed(agent.retune, repeats)
      row.update(search_first_s=first_s, search_run_s=search_s, search_run_s_all=search_all,
                 searched_eps=[float(x) for x in np.asarray(out.eps)])
    del agent
  for engine in cfg.engines:
    prefix = "step" if engine == "lists" else f"{engine}_step"
    rebuild = 0.0
    if engine == "sparse":  # the rebuild and what it adds to the step after it
      rebuild = (row["sparse_rebuild_s"] + row["sparse_step_after_rebuild_s"]
                 - row["sparse_step_run_s"])
    row[f"{prefix}_with_search_s"] = row[f"{prefix}_run_s"] + row["search_run_s"] + rebuild
    row[f"{prefix}_amortised_s"] = (row[f"{prefix}_run_s"]
                                    + (row["search_run_s"] + rebuild) / max(1.0, 0.1 * t))

  # -- today's dense decision and search, same data
  row["load_average"] = os.getloadavg()[0]
  if t > cfg.dense_max_t:
    return row
  capacity = t + 1 if cfg.tight else _capacity(t)
  data, eps = synthetic_dataset(t, capacity, cfg.candidates, cfg.shapes, cfg.seed + t)
  data = kr.Dataset(*(jnp.asarray(x) for x in data))  # on the device once
  eps = jnp.asarray(eps)
  key = jax.random.key(cfg.seed)
  row["dense_capacity"] = capacity
  variants = (("model", "dense"), ("value_regression", "baseline"))
  for learner, prefix in variants:
    decide = lambda learner=learner: kr.decide(data, eps, key, learner=learner, gamma=0.5,
                                               alpha=0.1, max_iterations=32, solve_method="lu")
    first_s, _ = _first_call(decide)
    run_s, out = _timed(decide, repeats)
    row[f"{prefix}_compile_s"] = max(0.0, first_s - run_s[0])
    row[f"{prefix}_run_s"], row[f"{prefix}_run_s_all"] = run_s
    if prefix == "dense":
      row["policy_iterations"] = int(out.iterations)
  if t > cfg.dense_search_max_t:
    return row
  search = lambda: kr.loso_bandwidth_search(data, learner="model", gamma=0.5, target="empirical",
                                            num_folds=cfg.num_folds, num_halvings=10, grid_size=8)
  first_s, _ = _first_call(search)
  (run_s, all_s), _ = _timed(search, repeats)
  row.update(dense_search_compile_s=max(0.0, first_s - run_s), dense_search_run_s=run_s,
             dense_search_run_s_all=all_s, load_average=os.getloadavg()[0])
  return row


def _ratios(row: dict) -> None:
  """Each time against the paper's 0.89 s, and the steps against the dense decision of the run."""
  for name in ("step", "step_with_search", "step_amortised", "sparse_step",
               "sparse_step_with_search", "sparse_step_amortised", "dense", "search",
               "dense_search"):
    key_s = f"{name}_run_s" if f"{name}_run_s" in row else f"{name}_s"
    if key_s in row:
      row[f"{name}_vs_paper"] = row[key_s] / PAPER_SECONDS_PER_DECISION
  for prefix in ("step", "sparse_step"):
    if f"{prefix}_run_s" in row and "dense_run_s" in row:
      row[f"{prefix}_vs_dense"] = row[f"{prefix}_run_s"] / row["dense_run_s"]
    if f"{prefix}_run_s" in row and "dense_search_run_s" in row:
      row[f"{prefix}_with_search_vs_dense"] = row[f"{prefix}_with_search_s"] / (
          row["dense_run_s"] + row["dense_search_run_s"])


def _drift(sums) -> float:
  """Largest |S - sum of the b_j its columns hold| (float64 on the host) over the active slots
  whose neighbours all have columns (non-terminal; passive slots are stale by design, terminal
  transitions keep no column): the float32 drift of the sparse engine's incremental sums."""
  import numpy as np  # pylint: disable=import-outside-toplevel

  column = np.asarray(sums.column).reshape(-1)
  n, k = np.shape(sums.count)
  width = sums.column.shape[1]
  exact = np.bincount(column, np.repeat(np.asarray(sums.applied, np.float64), width),
                      minlength=n * k + 1)[: n * k]
  held = np.bincount(column, minlength=n * k + 1)[: n * k]
  total = (np.asarray(sums.total, np.float64) + np.asarray(sums.total_lo, np.float64)).reshape(-1)
  check = (np.asarray(sums.active).reshape(-1) & (held == np.asarray(sums.count).reshape(-1))
           & (held > 0))
  return float(np.max(np.abs(total - exact)[check], initial=0.0))


def _agent_steps(run, eps, t, steps, engine, prefix, row, cfg):
  """Times `steps` agent steps from t recorded transitions of `run` (the first compiles, the
  second warms up), the decision at the second step checked against the dense `decide`."""
  import jax  # pylint: disable=import-outside-toplevel
  import numpy as np  # pylint: disable=import-outside-toplevel

  import kernel_rl as kr  # pylint: disable=import-outside-toplevel

  history = {name: getattr(run, name)[:t] for name in ("features", "types", "candidate_mask",
                                                       "executed", "rewards", "terminal",
                                                       "sequence")}
  agent = kr.KernelRLAgent.from_history(
      history, feature_dim=256, num_candidates=cfg.candidates, initial_capacity=t + steps + 2,
      retune_every=0, eps=eps, max_neighbours=cfg.max_neighbours, engine=engine,
      search_window=cfg.search_window, seed=cfg.seed, max_column=cfg.max_column,
      projection_dim=cfg.projection_dim)
  step_s = []
  for i in range(steps):
    row_i = t + i
    start = time.perf_counter()
    k = agent.choose(run.features[row_i], run.types[row_i], run.candidate_mask[row_i])
    choose_s = time.perf_counter() - start
    if i == 1 and t <= cfg.dense_max_t:  # the agent's decision against the dense one, same data
      data = jax.tree.map(np.array, agent.dataset)  # a copy: the agent donates its buffers
      dense = kr.decide(data, eps, jax.random.fold_in(jax.random.key(cfg.seed), row_i))
      row[f"{prefix}_max_q_difference"] = float(np.max(np.abs(
          np.asarray(dense.q) - np.asarray(agent.last_decision.q))))
      row[f"{prefix}_same_action"] = int(dense.action) == k
      del data, dense
    if engine == "sparse":
      row["sparse_drift"] = max(row.get("sparse_drift", 0.0), _drift(agent.kernel_sums))
      row.setdefault("sparse_flushes", []).append(int(agent.last_decision.iterations))
    start = time.perf_counter()
    agent.observe(float(run.rewards[row_i]), bool(run.terminal[row_i]))
    jax.block_until_ready(agent.dataset.t)
    step_s.append(choose_s + time.perf_counter() - start)
  row.update({f"{prefix}_first_s": step_s[0], f"{prefix}_run_s": min(step_s[2:]),
              f"{prefix}_run_s_all": step_s[2:],
              f"{prefix}_sweeps": int(agent.last_decision.iterations),
              f"{prefix}_saturated": int(agent.last_decision.saturated),
              f"{prefix}_mean_neighbours": float(np.mean(np.asarray(agent.last_decision.counts)))})
  row[f"{prefix}_compile_s"] = max(0.0, step_s[0] - row[f"{prefix}_run_s"])
  if engine == "sparse":
    sums = agent.kernel_sums
    lengths = np.asarray(sums.column_len)[: agent.t]
    row.update(sparse_column_mean=float(lengths.mean()), sparse_column_max=int(lengths.max()),
               sparse_width=sums.width)
  return agent


def main(cfg: Config) -> list[dict]:
  # One CPU thread, like the paper's "one CPU": XLA's own kernels are single-threaded by
  # mjx_envs.configure_cpu(), and the LAPACK behind jnp.linalg.solve (scipy's OpenBLAS, read when
  # first loaded) follows here. On a shared 2-core machine two OpenBLAS threads made a 512 x 512
  # LU 10-60x slower than one.
  os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
  # XLA reads its flags once, when the backend first initialises: set them before any JAX work.
  import mjx_envs  # pylint: disable=import-outside-toplevel

  mjx_envs.configure_cpu()
  import jax  # pylint: disable=import-outside-toplevel

  sizes = (100, 500) if cfg.quick else cfg.sizes
  print(f"kernel_rl decision benchmark on {platform.processor() or platform.machine()}, "
        f"jax {jax.__version__}, {jax.devices()[0].platform}; paper: "
        f"{PAPER_SECONDS_PER_DECISION} s per decision")
  header = (f"{'t':>5} {'engine':>7} | {'compile s':>9} {'step s':>8} {'/0.89':>6} {'/dense':>6} "
            f"{'sweeps':>6} | {'rebuild s':>9} {'search s':>8} {'+search s':>9} {'amort. s':>8} | "
            f"{'dense s':>8} {'/0.89':>6} | {'dq':>7} {'load':>4}")
  print(header)
  print("-" * len(header))
  rows = []
  nan = float("nan")
  for t in sizes:
    r = measure(t, cfg)
    _ratios(r)
    rows.append(r)
    for engine in cfg.engines:
      p = "step" if engine == "lists" else f"{engine}_step"
      rebuild = r.get("sparse_rebuild_s", 0.0) if engine == "sparse" else 0.0
      print(f"{r['t']:>5} {engine:>7} | {r[p + '_compile_s']:>9.2f} {r[p + '_run_s']:>8.4f} "
            f"{r[p + '_vs_paper']:>6.3f} {r.get(p + '_vs_dense', nan):>6.3f} "
            f"{r[p + '_sweeps']:>6} | {rebuild:>9.3f} "
            f"{r['search_run_s']:>8.3f} {r[p + '_with_search_s']:>9.3f} "
            f"{r[p + '_amortised_s']:>8.4f} | {r.get('dense_run_s', nan):>8.3f} "
            f"{r.get('dense_vs_paper', nan):>6.2f} | {r.get(p + '_max_q_difference', nan):>7.1e} "
            f"{r['load_average']:>4.1f}", flush=True)
    if "sparse_step_run_s" in r:
      print(f"      sparse: flushes per step {r['sparse_flushes']}, drift {r['sparse_drift']:.1e}, "
            f"columns mean {r['sparse_column_mean']:.0f} max {r['sparse_column_max']} of "
            f"{r['sparse_width']}, overflow {r['sparse_step_saturated']}"
            + ("" if "dense_run_s" in r else f"; dense reference skipped (t > {cfg.dense_max_t})"),
            flush=True)
  if cfg.json:
    import atomicio  # pylint: disable=import-outside-toplevel
    atomicio.write_json(cfg.json, dict(paper_seconds_per_decision=PAPER_SECONDS_PER_DECISION,
                                       jax=jax.__version__,
                                       xla_flags=os.environ.get("XLA_FLAGS", ""),
                                       openblas_threads=os.environ.get("OPENBLAS_NUM_THREADS"),
                                       config=dataclasses.asdict(cfg), results=rows),
                        allow_nan=True)
  return rows


if __name__ == "__main__":
  import tyro

  main(tyro.cli(Config))
