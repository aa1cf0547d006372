"""clutter.report: the summary of the §8 experiment is valid JSON for any run length, and its
decision time leaves out the decisions that paid for a compilation."""

import json

import numpy as np

import kernel_rl as kr
from clutter import experiment as ex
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


def test_push_breakdown_counts_why_each_push_was_chosen(rng, tmp_path):
  steps = int(rng.integers(20, 60))
  run = _log(rng, steps)
  run.update(bonus=np.where(rng.random(steps) < 0.4, np.inf, rng.random(steps)),
             q_best_grasp=np.where(rng.random(steps) < 0.2, np.nan, rng.random(steps)),
             q_best_push=rng.random(steps))
  want = dict(pushes=0, new=0, new_beside_sure_grasp=0, by_value=0, by_value_above_grasp=0)
  for t, b, qg, qp in zip(run["type"], run["bonus"], run["q_best_grasp"], run["q_best_push"]):
    if t != kr.PUSH:
      continue
    want["pushes"] += 1
    if b == np.inf:
      want["new"] += 1
      want["new_beside_sure_grasp"] += int(qg >= 0.9)  # NaN (no grasp) compares False
    else:
      want["by_value"] += 1
      want["by_value_above_grasp"] += int(np.isnan(qg) or qp > qg)
  assert report.push_breakdown(run) == want
  assert report.push_breakdown(_log(rng, steps)) is None  # a log without the diagnostics
  # The summary carries it, and a saved logs file reads back as the folders it came from.
  summary = report.figures({"model": [run]}, steps, str(tmp_path), 0.5)
  assert summary["model"]["pushes"] == [want]
  path = tmp_path / "logs_pile.npz"
  np.savez(path, **{f"model/0/{k}": v for k, v in run.items()})
  (back,) = report.load_logs(str(path))["model"]
  assert set(back) == set(run)
  for key, value in run.items():
    np.testing.assert_array_equal(back[key], value)  # NaNs compare equal here


def test_push_breakdown_counts_the_null_pushes(rng):
  """With the per-step `moved` log, the pushes that moved no object more than 5 mm."""
  steps = int(rng.integers(20, 60))
  run = _log(rng, steps)
  run.update(bonus=rng.random(steps), q_best_grasp=rng.random(steps), q_best_push=rng.random(steps),
             moved=np.where(rng.random(steps) < 0.5, rng.uniform(0, 0.004, steps),
                            rng.uniform(0.006, 0.2, steps)))
  want = sum(1 for t, m in zip(run["type"], run["moved"]) if t == kr.PUSH and m < 0.005)
  assert report.push_breakdown(run)["null"] == want
  run["moved"][0] = np.nan  # a log resumed from before `moved` existed: not counted
  assert "null" not in report.push_breakdown(run)


def test_every_scene_has_its_optimal_cycle():
  """Fig. 8's regret needs each scene's best cycle: a scene added without one raises KeyError only
  in the summary, after its run's last repetition."""
  assert set(report.OPTIMAL_CYCLE) == set(ex.SCENES)
