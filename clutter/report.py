"""The experiment's curves and summary (Boularias §8, Figs. 6-8) from the per-step logs."""

from __future__ import annotations

import os

import numpy as np

import atomicio
import kernel_rl as kr

# Fig. 8's "grasps the robot could have succeeded so far": in the paper's scene the best cycle is
# push the box, grasp the pipe, grasp the box (in the random corridors, one push and two grasps
# likewise); in a pile, at most one grasp per step (an upper
# bound: it takes every object to be graspable as it lies); in a packed row, one push then a grasp
# of each of its three objects (no start is graspable, `push_need`; an upper bound: it takes one
# push to free all three, and the rows of two objects have 2 of 3 steps).
OPTIMAL_CYCLE = {"paper": (0.0, 1.0, 1.0), "corridor": (0.0, 1.0, 1.0), "pile": (1.0,),
                 "packed": (0.0, 1.0, 1.0, 1.0)}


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


def curves(rewards, scene: str):
  """Fig. 7 and Fig. 8 of one repetition's rewards [T]: the average reward per time-step over the
  last 20 steps (fewer at the start) and the average regret, (optimal - sum of rewards) / t."""
  steps = len(rewards)
  t = np.arange(1, steps + 1)
  window = np.convolve(rewards, np.ones(20), "full")[:steps] / np.minimum(t, 20)
  optimal = np.cumsum(np.resize(OPTIMAL_CYCLE[scene], steps))
  return window, (optimal - np.cumsum(rewards)) / t


NULL_PUSH = 0.005  # [m] a push that moved no object farther moved nothing (`push_breakdown`)


def push_breakdown(run) -> dict | None:
  """Why one repetition pushed: its pushes, those that were completely new (UCB bonus inf, so
  chosen at random among the new candidates, §6), those new ones taken while a grasp had Q >= 0.9,
  and the rest (chosen by Q + bonus) with the count whose push Q beat the best grasp's; with the
  `moved` log, `null`: the pushes that moved no object more than NULL_PUSH. None for logs without
  the per-decision diagnostics."""
  if "bonus" not in run:
    return None
  push = np.asarray(run["type"]) == kr.PUSH
  new = ~np.isfinite(np.asarray(run["bonus"], float))
  q_grasp = np.nan_to_num(np.asarray(run["q_best_grasp"], float), nan=-np.inf)
  q_push = np.nan_to_num(np.asarray(run["q_best_push"], float), nan=-np.inf)
  out = dict(pushes=int(push.sum()), new=int((push & new).sum()),
             new_beside_sure_grasp=int((push & new & (q_grasp >= 0.9)).sum()),
             by_value=int((push & ~new).sum()),
             by_value_above_grasp=int((push & ~new & (q_push > q_grasp)).sum()))
  moved = np.asarray(run.get("moved", np.nan), float)
  if moved.ndim and np.all(np.isfinite(moved)):
    out["null"] = int((push & (moved <= NULL_PUSH)).sum())
  return out


def _mean_std(x) -> dict:
  x = np.asarray(x, float)
  return dict(mean=float(x.mean()), std=float(x.std()))


def figures(logs, steps, out, gamma, scene="paper"):
  """Plots Figs. 7, 8 and 6 (mean +- std over repetitions) to `<out>/figures.png`, writes the
  per-repetition curves to `<out>/curves.npz` and returns the summary: per learner, the
  repetitions that cleared within 100 steps, rewards, clearing and reset steps, Figs. 7 and 8 at
  the last step and averaged over the run (mean and std over repetitions), decision time, ARI and
  each repetition's `push_breakdown`."""
  import matplotlib  # pylint: disable=import-outside-toplevel
  matplotlib.use("Agg")
  import matplotlib.pyplot as plt  # pylint: disable=import-outside-toplevel
  fig, axes = plt.subplots(1, 3, figsize=(15, 4))
  summary, saved = {}, {}
  for learner, runs in logs.items():
    r = np.stack([run["reward"] for run in runs])
    avg, regret = (np.stack(c) for c in zip(*(curves(x, scene) for x in r)))
    saved[f"{learner}/avg_reward"], saved[f"{learner}/regret"] = avg, regret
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
                            mean_learn_s=_mean_of_means(
                                [run["learn_s"][~run["cold"].astype(bool)] for run in runs
                                 if "learn_s" in run]),
                            mean_ari=_mean_of_means([run["ari"] for run in runs]),
                            pushes=[push_breakdown(run) for run in runs],
                            total_reward_stats=_mean_std(r.sum(1)),
                            fig7_last=_mean_std(avg[:, -1]), fig7_mean=_mean_std(avg.mean(1)),
                            fig8_last=_mean_std(regret[:, -1]),
                            fig8_mean=_mean_std(regret.mean(1)))
  axes[0].legend()
  fig.tight_layout()
  fig.savefig(os.path.join(out, "figures.png"), dpi=100)
  plt.close(fig)
  atomicio.write_npz(os.path.join(out, "curves.npz"), saved, compress=True)
  return summary


def load_logs(folder: str) -> dict[str, list[dict[str, np.ndarray]]]:
  """The per-step logs of every `<learner>_<rep>.npz` in `folder` (runs of `experiment.run`),
  per learner in repetition order, without the world states. `folder` may instead be a
  `logs_<scene>.npz` that `scripts/clutter_figures.py` wrote (keys `<learner>/<rep>/<key>`)."""
  import re  # pylint: disable=import-outside-toplevel

  logs: dict[str, dict[int, dict]] = {}
  if os.path.isfile(folder):
    with np.load(folder) as saved:
      for name in saved.files:
        learner, rep, key = name.split("/")
        logs.setdefault(learner, {}).setdefault(int(rep), {})[key] = saved[name]
    return {learner: [runs[r] for r in sorted(runs)] for learner, runs in logs.items()}
  for name in sorted(os.listdir(folder)):
    match = re.fullmatch(r"(model|value_regression)_(\d+)\.npz", name)
    if match:
      with np.load(os.path.join(folder, name)) as saved:
        logs.setdefault(match[1], {})[int(match[2])] = {k: saved[k] for k in saved.files
                                                         if k != "states"}
  return {learner: [runs[r] for r in sorted(runs)] for learner, runs in logs.items()}


LABELS = {"model": "model (Boularias et al.)", "value_regression": "value regression (§8)"}


def paper_figures(scenes: dict[str, dict[str, list[dict]]], path: str, steps: int) -> None:
  """Figs. 7 and 8 of the paper, one row per scene: mean +- std over repetitions of the average
  reward per time-step over the last 20 steps, and of the average regret."""
  import matplotlib  # pylint: disable=import-outside-toplevel
  matplotlib.use("Agg")
  import matplotlib.pyplot as plt  # pylint: disable=import-outside-toplevel
  fig, axes = plt.subplots(len(scenes), 2, figsize=(11, 3.6 * len(scenes)), squeeze=False)
  t = np.arange(1, steps + 1)
  for row, (scene, logs) in enumerate(scenes.items()):
    for learner, runs in logs.items():
      window, regret = (np.stack(c) for c in zip(*(curves(run["reward"][:steps], scene)
                                                    for run in runs)))
      for ax, y in zip(axes[row], (window, regret)):
        mean, std = y.mean(0), y.std(0)
        ax.plot(t, mean, label=f"{LABELS[learner]}, {len(runs)} reps")
        ax.fill_between(t, mean - std, mean + std, alpha=0.2)
    axes[row, 0].set_title(f"{scene} scene: average reward per time-step (last 20 steps, Fig. 7)")
    axes[row, 1].set_title(f"{scene} scene: average regret (Fig. 8)")
    for ax in axes[row]:
      ax.set_xlabel("time-step")
      ax.grid(alpha=0.3)
    axes[row, 0].legend(loc="upper left", fontsize=8)
  fig.tight_layout()
  fig.savefig(path, dpi=110)
  plt.close(fig)
