"""Time of one decision of kernel_rl (Boularias §5-7) against the dataset size t, on CPU.

    python benchmarks/kernel_rl_decision.py [--quick] [--json PATH]

For t in {100, 500, 1000, 2000, 5000} (quick: {100, 500}) recorded transitions with 20 candidate
actions per state, it measures, compile time apart from the steady-state time:
  * one decision of the paper's learner: box kernel of every candidate against every executed
    action + Nadaraya-Watson models + policy iteration with LU Bellman solves + UCB (`decide`);
  * the same decision with the §8 value-regression baseline (regression + UCB), a reference
    measured in the same run;
  * the leave-one-sequence-out bandwidth search (§7, `loso_bandwidth_search`);
and prints each against the paper's 0.89 s per decision (one CPU; the paper's figure also
includes perception, and its t stayed in the hundreds).

Synthetic data, sized like the paper's features: a grasp feature is a 16 x 16 elevation grid of
the hand's collision surface (256 values); a push feature is two 128-value half-surfaces (256).
Candidates are drawn around a few object "shapes" per type with noise, so that the kernel at the
chosen bandwidth links each candidate to a realistic share of the data. The padded capacity is
what the agent would hold: 64 doubled until it exceeds t (`--tight`: exactly t + 1). Reported
times are the best of `repeats` runs (all runs are in the JSON, with the load average): on a
shared machine the slower runs measure the neighbours.
"""

from __future__ import annotations

import dataclasses
import json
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
  """Timed runs per measurement (the median is reported)."""
  num_folds: int = 16
  """Held-out sequences in the bandwidth search."""
  tight: bool = False
  """Capacity t + 1 (no padding) instead of the agent's doubling from 64: shows what the padding
  costs."""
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

  capacity = t + 1 if cfg.tight else _capacity(t)
  data, eps = synthetic_dataset(t, capacity, cfg.candidates, cfg.shapes, cfg.seed + t)
  data = kr.Dataset(*(jnp.asarray(x) for x in data))  # on the device once, as the agent holds it
  eps = jnp.asarray(eps)
  key = jax.random.key(cfg.seed)
  repeats = cfg.repeats if capacity <= 2048 else max(1, cfg.repeats - 1)
  row = dict(t=t, capacity=capacity, candidates=cfg.candidates, features=256)

  # Compile time = first call - best later call (the public functions compile on first use).
  variants = (("model", "lu", "decision"), ("model", "neumann", "decision_neumann"),
              ("value_regression", "lu", "baseline"))
  for learner, solve_method, prefix in variants:
    run = lambda learner=learner, solve_method=solve_method: kr.decide(
        data, eps, key, learner=learner, gamma=0.5, alpha=0.1, max_iterations=32,
        solve_method=solve_method)
    first_s, _ = _first_call(run)
    run_s, out = _timed(run, repeats)
    row[f"{prefix}_compile_s"] = max(0.0, first_s - run_s[0])
    row[f"{prefix}_run_s"], row[f"{prefix}_run_s_all"] = run_s
    if prefix == "decision":
      row["policy_iterations"] = int(out.iterations)
      row["mean_neighbours"] = float(np.mean(np.asarray(out.counts)))

  search = lambda: kr.loso_bandwidth_search(data, learner="model", gamma=0.5,
                                            num_folds=cfg.num_folds, num_halvings=10, grid_size=8)
  first_s, _ = _first_call(search)
  (run_s, all_s), out = _timed(search, repeats)
  row.update(search_compile_s=max(0.0, first_s - run_s), search_run_s=run_s,
             search_run_s_all=all_s, searched_eps=[float(x) for x in np.asarray(out.eps)],
             load_average=os.getloadavg()[0])
  for name in ("decision", "decision_neumann", "baseline", "search"):
    row[f"{name}_vs_paper"] = row[f"{name}_run_s"] / PAPER_SECONDS_PER_DECISION
  return row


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
  header = (f"{'t':>5} {'cap':>5} | {'decide compile':>14} {'run s':>8} {'/0.89':>6} {'PI it':>5} | "
            f"{'neumann run s':>13} {'/0.89':>6} | {'baseline run s':>14} | "
            f"{'search compile':>14} {'run s':>8} {'/0.89':>7} | {'load':>4}")
  print(header)
  print("-" * len(header))
  rows = []
  for t in sizes:
    r = measure(t, cfg)
    rows.append(r)
    print(f"{r['t']:>5} {r['capacity']:>5} | {r['decision_compile_s']:>14.2f} "
          f"{r['decision_run_s']:>8.3f} {r['decision_vs_paper']:>6.2f} {r['policy_iterations']:>5} | "
          f"{r['decision_neumann_run_s']:>13.3f} {r['decision_neumann_vs_paper']:>6.2f} | "
          f"{r['baseline_run_s']:>14.4f} | {r['search_compile_s']:>14.2f} "
          f"{r['search_run_s']:>8.3f} {r['search_vs_paper']:>7.2f} | {r['load_average']:>4.1f}",
          flush=True)
  if cfg.json:
    with open(cfg.json, "w", encoding="utf-8") as f:
      json.dump(dict(paper_seconds_per_decision=PAPER_SECONDS_PER_DECISION, jax=jax.__version__,
                     xla_flags=os.environ.get("XLA_FLAGS", ""),
                     openblas_threads=os.environ.get("OPENBLAS_NUM_THREADS"),
                     config=dataclasses.asdict(cfg), results=rows), f, indent=2)
  return rows


if __name__ == "__main__":
  import tyro

  main(tyro.cli(Config))
