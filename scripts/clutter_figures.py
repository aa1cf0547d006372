"""Figs. 7 and 8 of Boularias et al. (2015) with statistics, from runs of scripts/clear_clutter.py.

    python scripts/clutter_figures.py --paper runs/clutter_paper --pile runs/clutter_pile \\
        --figure docs/clutter_fig7_fig8.png --results results/clutter

Each folder holds the `<learner>_<rep>.npz` logs of one scene (several folders per scene are
merged, e.g. one per learner); a `logs_<scene>.npz` that this script wrote stands for its folders,
so the shipped summary is redone from `results/`. Writes the figure, `<results>/summary.json` (per scene and learner:
clearing, rewards, Figs. 7 and 8 at the last step and averaged over the run, mean and std over
repetitions, decision times, ARI, why each repetition pushed) and `<results>/logs_<scene>.npz` (every repetition's per-step log,
without the world states: what the figure is drawn from).
"""

from __future__ import annotations

import dataclasses
import os

import numpy as np
import tyro

from clutter import report
from atomicio import write_json, write_npz


@dataclasses.dataclass(frozen=True)
class Args:
  paper: tuple[str, ...] = ()
  """Run folders of the paper's scene (or a `logs_paper.npz` this script wrote)."""
  corridor: tuple[str, ...] = ()
  """Run folders of random corridors, --scene corridor (or a `logs_corridor.npz` this script wrote)."""
  pile: tuple[str, ...] = ()
  """Run folders of random piles, --scene pile (or a `logs_pile.npz` this script wrote)."""
  packed: tuple[str, ...] = ()
  """Run folders of packed rows, --scene packed (or a `logs_packed.npz` this script wrote)."""
  figure: str = "docs/clutter_fig7_fig8.png"
  results: str = "results/clutter"
  steps: int = 100
  gamma: float = 0.5


def main(argv=None) -> None:
  args = tyro.cli(Args, args=argv, description=__doc__.splitlines()[0])
  scenes = {}
  for scene, folders in (("paper", args.paper), ("corridor", args.corridor), ("pile", args.pile),
                         ("packed", args.packed)):
    logs: dict[str, list] = {}
    for folder in folders:
      for learner, runs in report.load_logs(folder).items():
        # finished repetitions only (a run in progress is shorter), cut to --steps
        logs.setdefault(learner, []).extend({k: v[: args.steps] for k, v in run.items()}
                                            for run in runs if len(run["reward"]) >= args.steps)
    logs = {learner: runs for learner, runs in logs.items() if runs}
    if logs:
      scenes[scene] = logs
  if not scenes:
    raise SystemExit("no runs: give --paper, --corridor, --pile and/or --packed folders")
  os.makedirs(args.results, exist_ok=True)
  summary = {}
  for scene, logs in scenes.items():
    summary[scene] = report.figures(logs, args.steps, args.results, args.gamma, scene)
    os.replace(os.path.join(args.results, "figures.png"),
               os.path.join(args.results, f"figures_{scene}.png"))
    os.replace(os.path.join(args.results, "curves.npz"),
               os.path.join(args.results, f"curves_{scene}.npz"))
    write_npz(os.path.join(args.results, f"logs_{scene}.npz"),
              {f"{learner}/{rep}/{key}": value for learner, runs in logs.items()
               for rep, run in enumerate(runs) for key, value in run.items()}, compress=True)
  report.paper_figures(scenes, args.figure, args.steps)
  write_json(os.path.join(args.results, "summary.json"), summary)
  for scene, per_learner in summary.items():
    for learner, s in per_learner.items():
      print(f"{scene:8} {learner:16} cleared {s['cleared_within_100']}/{s['repetitions']}  "
            f"reward {s['total_reward_stats']['mean']:.1f} +- {s['total_reward_stats']['std']:.1f}  "
            f"fig7 mean {s['fig7_mean']['mean']:.3f} +- {s['fig7_mean']['std']:.3f}  "
            f"fig8 last {s['fig8_last']['mean']:.3f} +- {s['fig8_last']['std']:.3f}")


if __name__ == "__main__":
  main()
