"""clutter.report: the summary of the §8 experiment is valid JSON for any run length, and its
decision time leaves out the decisions that paid for a compilation."""

import json

import numpy as np

import kernel_rl as kr
from clutter import report


def _log(rng, steps, cold_steps=()):
  types = rng.integers(0, 2, steps)
  cold = np.zeros(steps, bool)
  cold[list(cold_steps)] = True
  return dict(reward=(rng.random(steps) < 0.3) * (types == kr.GRASP) * 1.0,
              predicted=rng.random(steps), type=types,
              decision_s=np.where(cold, 30.0, rng.uniform(0.1, 0.3, steps)),
              ari=rng.uniform(0.5, 1.0, steps), cleared=rng.random(steps) < 0.1,
              left_corridor=np.zeros(steps, bool), num_candidates=np.full(steps, 6),
              cold=cold)


def test_one_step_run_has_a_json_summary(rng, tmp_path):
  logs = {learner: [_log(rng, 1, cold_steps=[0])] for learner in kr.LEARNERS}
  summary = report.figures(logs, 1, str(tmp_path), 0.5)
  json.dumps(summary, allow_nan=False)  # what write_json does
  assert summary["model"]["mean_decision_s"] is None  # no decision without a compilation


def test_decision_time_leaves_out_the_compiling_steps(rng, tmp_path):
  steps = int(rng.integers(5, 30))
  split = int(rng.integers(1, steps))  # a resume at `split`: its first decision compiles again
  runs = [_log(rng, steps, cold_steps=[0, split]), _log(rng, steps, cold_steps=[0])]
  summary = report.figures({"model": runs}, steps, str(tmp_path), 0.5)
  want = np.mean([run["decision_s"][~run["cold"]].mean() for run in runs])
  np.testing.assert_allclose(summary["model"]["mean_decision_s"], want)
