"""How much a scene of the §8 experiment needs pushes: every candidate grasp of each repetition's
first scene, every candidate push followed by every candidate grasp, and every failed grasp
followed by every candidate grasp (`clutter.experiment.push_need`). Prints per repetition and
writes `<out>` (JSON) with the summary.

    python scripts/push_need.py --scene pile --repetitions 10 --out results/clutter/push_need_pile.json

A push can pay only in a start where no grasp succeeds and a push makes one succeed: with the
paper's discount 0.5, a push followed by a sure grasp earns 0.5 and a sure grasp 1. And only if a
failed grasp does not free a grasp as well: grasps are terminal, so a grasp route through a failed
grasp that jostled the objects is one no learner can credit, and it favours the learner that does
not credit pushes. A failed grasp should move nothing: `moved_5mm` counts those that moved an
object by more than 5 mm. Scenes where a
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


MOVED = 0.005  # [m] a failed grasp that moves an object farther than this jostled it


def summarize(runs: list[dict]) -> dict:
  """Per start: whether some grasp succeeds, the fraction that do, whether some push (one that
  leaves no object out) makes a grasp succeed, the best fraction after one push, and how the
  pushes that free a grasp ("freeing") split by whether their guarded descent reached the pushing
  height (`descended`) or was blocked, the push abandoned after the fingers moved what they landed
  on. `freed_by_a_descent`: starts that need a push and are freed by one that descended, the only
  pushes a filter of unreachable push starts (a motion planner) would keep. After the failed
  grasps of a start (`after_failed`): how many there were, were blocked, moved an object by more
  than `MOVED` (all and blocked ones), and the grasps tried and succeeded after them;
  `grasp_after_failed`: starts where a grasp after a failed one succeeds."""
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
        best_after_push=max((float(np.mean(p["grasps"])) for p in kept if p["grasps"]), default=0.0),
        **_after_failed(r.get("after_failed", []))))
  need = [not x["some_grasp"] and x["some_push_then_grasp"] for x in rows]
  total = lambda name: int(sum(x[name] for x in rows))
  return dict(starts=len(rows), some_grasp=total("some_grasp"), need_a_push=int(sum(need)),
              freed_by_a_descent=int(sum(n and x["freeing_descended"] > 0 for n, x in zip(need, rows))),
              pushes=total("pushes"), pushes_descended=total("pushes_descended"),
              freeing=total("freeing"), freeing_descended=total("freeing_descended"),
              grasp_success=float(np.mean([x["grasp_success"] for x in rows])),
              **{name: total(name) for name in _AFTER_FAILED},
              grasp_after_failed=int(sum(x["after_failed_successes"] > 0 for x in rows)),
              after_failed_success=(total("after_failed_successes") / total("after_failed_tries")
                                    if total("after_failed_tries") else 0.0),
              best_after_push=float(np.mean([x["best_after_push"] for x in rows])), per_start=rows)


_AFTER_FAILED = ("failed_grasps", "failed_blocked", "failed_moved", "blocked_moved",
                 "after_failed_tries", "after_failed_successes")


def _after_failed(failed: list[dict]) -> dict:
  """The counts of `_AFTER_FAILED` of one start's failed grasps."""
  kept = [f for f in failed if not f["left"]]
  return dict(zip(_AFTER_FAILED, (
      len(failed), sum(f["blocked"] for f in failed), sum(f["moved"] > MOVED for f in failed),
      sum(f["blocked"] and f["moved"] > MOVED for f in failed),
      sum(len(f["grasps"]) for f in kept), int(sum(np.sum(f["grasps"]) for f in kept)))))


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
          f"grasp success after one {row['best_after_push']:.2f}; {row['failed_grasps']} failed "
          f"grasps ({row['failed_blocked']} blocked), {row['failed_moved']} moved an object "
          f"> 5 mm; {row['after_failed_successes']} of {row['after_failed_tries']} grasps after "
          f"them succeed", flush=True)
  summary = summarize(runs)
  print(f"{cfg.scene}: a grasp succeeds from the start in {summary['some_grasp']} of "
        f"{summary['starts']}; a push is needed (and enough) in {summary['need_a_push']}, a push "
        f"that descended frees one in {summary['freed_by_a_descent']}; {summary['freeing']} of "
        f"{summary['pushes']} pushes free a grasp, {summary['freeing_descended']} of them descended; "
        f"{summary['failed_moved']} of {summary['failed_grasps']} failed grasps moved an object "
        f"> 5 mm ({summary['blocked_moved']} of {summary['failed_blocked']} blocked ones); a grasp "
        f"after a failed one succeeds {summary['after_failed_success']:.3f} of the time "
        f"({summary['after_failed_successes']} of {summary['after_failed_tries']}, in "
        f"{summary['grasp_after_failed']} starts)")
  if args.out:
    write_json(args.out, dict(command=" ".join(["python", "scripts/push_need.py"] + list(argv or sys.argv[1:])),
                              **summary, runs=runs))


if __name__ == "__main__":
  main()
