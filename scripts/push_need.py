"""How much a scene of the §8 experiment needs pushes: every candidate grasp of each repetition's
first scene, and every candidate push followed by every candidate grasp (`clutter.experiment.
push_need`). Prints per repetition and writes `<out>` (JSON) with the summary.

    python scripts/push_need.py --scene pile --repetitions 10 --out results/clutter/push_need_pile.json

A push can pay only in a start where no grasp succeeds and a push makes one succeed: with the
paper's discount 0.5, a push followed by a sure grasp earns 0.5 and a sure grasp 1. Scenes where a
grasp succeeds from the start cannot separate a learner that credits pushes with the grasps after
them from one that does not (docs/kernel_rl.md, "Diagnosis").
"""

from __future__ import annotations

import dataclasses
import sys
from typing import Annotated

import jax
import numpy as np
import tyro

import clutter
import mjx_envs


@dataclasses.dataclass(frozen=True)
class Args:
  experiment: Annotated[clutter.Config, tyro.conf.OmitArgPrefixes] = clutter.Config(scene="pile")
  """The experiment's settings, as `clear_clutter.py`'s (--scene, --repetitions: the first scene of
  repetitions 0 .. n-1, as the experiment draws it; --pile-objects, ...)."""
  out: str = ""
  """JSON file for the per-repetition results and the summary (none if empty)."""


def summarize(runs: list[dict]) -> dict:
  """Per start: whether some grasp succeeds, the fraction that do, whether some push (one that
  leaves no object out) makes a grasp succeed, the best fraction after one push, and how the
  pushes that free a grasp ("freeing") split by whether their guarded descent reached the pushing
  height (`descended`) or was blocked, the push abandoned after the fingers moved what they landed
  on. `freed_by_a_descent`: starts that need a push and are freed by one that descended, the only
  pushes a filter of unreachable push starts (a motion planner) would keep."""
  rows = []
  for r in runs:
    kept = [p for p in r["pushes"] if not p["left"]]
    freeing = [p for p in kept if np.any(p["grasps"])]
    rows.append(dict(
        grasps=len(r["grasps"]), grasp_success=float(np.mean(r["grasps"])) if r["grasps"] else 0.0,
        some_grasp=bool(np.any(r["grasps"])), pushes=len(r["pushes"]),
        pushes_left=sum(p["left"] for p in r["pushes"]),
        pushes_descended=sum(p["descended"] for p in r["pushes"]),
        some_push_then_grasp=bool(freeing), freeing=len(freeing),
        freeing_descended=sum(p["descended"] for p in freeing),
        best_after_push=max((float(np.mean(p["grasps"])) for p in kept if p["grasps"]), default=0.0)))
  need = [not x["some_grasp"] and x["some_push_then_grasp"] for x in rows]
  total = lambda name: int(sum(x[name] for x in rows))
  return dict(starts=len(rows), some_grasp=total("some_grasp"), need_a_push=int(sum(need)),
              freed_by_a_descent=int(sum(n and x["freeing_descended"] > 0 for n, x in zip(need, rows))),
              pushes=total("pushes"), pushes_descended=total("pushes_descended"),
              freeing=total("freeing"), freeing_descended=total("freeing_descended"),
              grasp_success=float(np.mean([x["grasp_success"] for x in rows])),
              best_after_push=float(np.mean([x["best_after_push"] for x in rows])), per_start=rows)


def main(argv=None) -> None:
  args = tyro.cli(Args, args=argv, description=__doc__.splitlines()[0])
  mjx_envs.configure_cpu()  # before the first JAX computation
  from atomicio import write_json  # pylint: disable=import-outside-toplevel
  cfg = args.experiment
  runs = []
  for rep in range(cfg.repetitions):
    try:  # a scene the settings cannot build (a pile with no room left for its objects) says why
      runs.append(clutter.experiment.push_need(cfg, rep, jax.random.key(rep)))
    except ValueError as e:
      sys.exit(f"repetition {rep}: {e}")
    row = summarize(runs[-1:])["per_start"][0]
    print(f"{cfg.scene} rep {rep}: grasps {row['grasp_success']:.2f} of {row['grasps']} succeed; "
          f"{row['pushes']} pushes ({row['pushes_left']} leave, {row['pushes_descended']} descend), "
          f"{row['freeing']} free a grasp ({row['freeing_descended']} of them descended), best "
          f"grasp success after one {row['best_after_push']:.2f}", flush=True)
  summary = summarize(runs)
  print(f"{cfg.scene}: a grasp succeeds from the start in {summary['some_grasp']} of "
        f"{summary['starts']}; a push is needed (and enough) in {summary['need_a_push']}, a push "
        f"that descended frees one in {summary['freed_by_a_descent']}; {summary['freeing']} of "
        f"{summary['pushes']} pushes free a grasp, {summary['freeing_descended']} of them descended")
  if args.out:
    write_json(args.out, dict(command=" ".join(["python", "scripts/push_need.py"] + list(argv or sys.argv[1:])),
                              **summary, runs=runs))


if __name__ == "__main__":
  main()
