"""The experiment's curves and summary (Boularias §8, Figs. 6-8) from the per-step logs."""

from __future__ import annotations

import os

import numpy as np

import kernel_rl as kr

OPTIMAL_CYCLE = (0.0, 1.0, 1.0)  # the paper's scene: push the box, grasp the pipe, grasp the box


def empirical_values(rewards, types, left, gamma):
  """Discounted return of each step within its episode (pushes until a grasp or until an object
  leaves the corridor)."""
  out = np.zeros(len(rewards))
  acc = 0.0
  for i in range(len(rewards) - 1, -1, -1):
    acc = rewards[i] + (0.0 if types[i] == kr.GRASP or left[i] else gamma * acc)
    out[i] = acc
  return out


def _finite_or_none(x) -> float | None:
  """JSON has no NaN: an undefined mean is null."""
  return float(x) if np.isfinite(x) else None


def _mean_of_means(arrays) -> float | None:
  """Mean over repetitions of each repetition's mean, skipping empty or all-NaN ones."""
  means = [np.nanmean(a) for a in arrays if np.any(np.isfinite(a))]
  return _finite_or_none(np.mean(means)) if means else None


def figures(logs, steps, out, gamma):
  """Plots Figs. 7, 8 and 6 (mean +- std over repetitions) to `<out>/figures.png` and returns the
  summary: per learner, the repetitions that cleared within 100 steps, rewards, clearing and reset
  steps, decision time and ARI."""
  import matplotlib  # pylint: disable=import-outside-toplevel
  matplotlib.use("Agg")
  import matplotlib.pyplot as plt  # pylint: disable=import-outside-toplevel
  fig, axes = plt.subplots(1, 3, figsize=(15, 4))
  optimal = np.cumsum(np.resize(OPTIMAL_CYCLE, steps))
  summary = {}
  for learner, runs in logs.items():
    r = np.stack([run["reward"] for run in runs])
    avg = np.stack([np.convolve(x, np.ones(20), "full")[:steps] / np.minimum(np.arange(1, steps + 1), 20) for x in r])
    regret = (optimal[None] - np.cumsum(r, 1)) / np.arange(1, steps + 1)
    err = np.stack([np.abs(run["predicted"] - empirical_values(run["reward"], run["type"],
                                                               run["left_corridor"], gamma))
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
                            # decisions that compiled (the first of each process) are left out
                            mean_decision_s=_mean_of_means(
                                [run["decision_s"][~run["cold"].astype(bool)] for run in runs]),
                            mean_ari=_mean_of_means([run["ari"] for run in runs]))
  axes[0].legend()
  fig.tight_layout()
  fig.savefig(os.path.join(out, "figures.png"), dpi=100)
  return summary
