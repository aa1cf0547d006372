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

import jax
import numpy as np
import tyro

import mjx_envs


@dataclasses.dataclass(frozen=True)
class Args:
  scene: str = "pile"
  """"paper", "corridor" or "pile", as `clear_clutter.py --scene`."""
  repetitions: int = 10
  """Repetitions 0 .. n-1: the first scene of each, as the experiment draws it."""
  out: str = ""
  """JSON file for the per-repetition results and the summary (none if empty)."""


def summarize(runs: list[dict]) -> dict:
  """Per start: whether some grasp succeeds, the fraction that do, whether some push (one that
  leaves no object out) makes a grasp succeed, and the best fraction after one push."""
  rows = []
  for r in runs:
    kept = [p["grasps"] for p in r["pushes"] if not p["left"]]
    rows.append(dict(
        grasps=len(r["grasps"]), grasp_success=float(np.mean(r["grasps"])) if r["grasps"] else 0.0,
        some_grasp=bool(np.any(r["grasps"])), pushes=len(r["pushes"]),
        pushes_left=sum(p["left"] for p in r["pushes"]),
        some_push_then_grasp=any(np.any(g) for g in kept),
        best_after_push=max((float(np.mean(g)) for g in kept if g), default=0.0)))
  need = [not x["some_grasp"] and x["some_push_then_grasp"] for x in rows]
  return dict(starts=len(rows), some_grasp=int(sum(x["some_grasp"] for x in rows)),
              need_a_push=int(sum(need)), grasp_success=float(np.mean([x["grasp_success"] for x in rows])),
              best_after_push=float(np.mean([x["best_after_push"] for x in rows])), per_start=rows)


def main(argv=None) -> None:
  args = tyro.cli(Args, args=argv, description=__doc__.splitlines()[0])
  mjx_envs.configure_cpu()  # before the first JAX computation
  import clutter  # pylint: disable=import-outside-toplevel
  from atomicio import write_json  # pylint: disable=import-outside-toplevel
  try:
    cfg = clutter.Config(scene=args.scene, repetitions=args.repetitions)
  except ValueError as e:
    sys.exit(str(e))
  runs = []
  for rep in range(args.repetitions):
    runs.append(clutter.experiment.push_need(cfg, rep, jax.random.key(rep)))
    row = summarize(runs[-1:])["per_start"][0]
    print(f"{args.scene} rep {rep}: grasps {row['grasp_success']:.2f} of {row['grasps']} succeed; "
          f"{row['pushes']} pushes ({row['pushes_left']} leave), best grasp success after one "
          f"{row['best_after_push']:.2f}", flush=True)
  summary = summarize(runs)
  print(f"{args.scene}: a grasp succeeds from the start in {summary['some_grasp']} of "
        f"{summary['starts']}; a push is needed (and enough) in {summary['need_a_push']}")
  if args.out:
    write_json(args.out, dict(command=" ".join(["python", "scripts/push_need.py"] + list(argv or sys.argv[1:])),
                              **summary, runs=runs))


if __name__ == "__main__":
  main()
