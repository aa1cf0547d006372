"""Replays a recorded clutter run and re-tunes its bandwidths with both LOSO Bellman targets
(kernel_rl.TARGETS), at every `--every`-th step: which eps_push each picks, and how many of the
step's push candidates the decision would then see as completely new (§6: executed first).

    python scripts/cv_target_replay.py --agent results/clutter/diagnosis/model_empirical_cv.agent.npz

The run in results/clutter/diagnosis/ is scripts/clear_clutter.py --steps 100 --repetitions 1
--learners model at the commit before the 'optimal' target (the paper's 'empirical' one).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import tyro

import mjx_envs


@dataclasses.dataclass(frozen=True)
class Args:
  agent: str = "results/clutter/diagnosis/model_empirical_cv.agent.npz"
  """A KernelRLAgent file of the run."""
  start: int = 20
  every: int = 3


def main(argv=None) -> None:
  args = tyro.cli(Args, args=argv, description=__doc__.splitlines()[0])
  mjx_envs.configure_cpu()
  import jax  # pylint: disable=import-outside-toplevel

  import kernel_rl as kr  # pylint: disable=import-outside-toplevel

  with np.load(args.agent) as f:
    h = {k: f[k] for k in ("features", "types", "candidate_mask", "executed", "rewards",
                           "terminal", "sequence")}
  total = len(h["executed"])
  print(f"{'t':>3} | {'empirical eps':>16} {'new pushes':>10} | {'optimal eps':>16} "
        f"{'new pushes':>10} | best grasp Q")
  pad = lambda v: np.concatenate([v, np.zeros((1,) + v.shape[1:], v.dtype)])
  for t in range(args.start, total, args.every):
    # row t holds the state's candidates, its transition not yet recorded; one capacity for all t
    # (one compile): rows past t are padding
    cut = {k: np.where(np.arange(total + 1).reshape((-1,) + (1,) * (v.ndim - 1)) <= t, pad(v), 0)
           for k, v in h.items()}
    data = kr.make_dataset(cut["features"], cut["types"], cut["executed"], cut["rewards"],
                           cut["terminal"], cut["sequence"], cut["candidate_mask"], t=t)
    row = []
    for target in ("empirical", "optimal"):
      eps = np.asarray(kr.loso_bandwidth_search(data, target=target).eps)
      d = kr.decide(data, eps, jax.random.key(t))
      push = (cut["types"][t] == kr.PUSH) & cut["candidate_mask"][t]
      grasp = (cut["types"][t] == kr.GRASP) & cut["candidate_mask"][t]
      row.append((eps, int(np.sum(push & (np.asarray(d.counts) == 0))),
                  float(np.max(np.asarray(d.q)[grasp], initial=0.0))))
    (ee, en, _), (oe, on, og) = row
    print(f"{t:>3} | {ee[0]:7.3f} {ee[1]:8.4f} {en:>10} | {oe[0]:7.3f} {oe[1]:8.4f} {on:>10} | "
          f"{og:.2f}", flush=True)


if __name__ == "__main__":
  main()
