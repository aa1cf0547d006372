"""scripts/push_need.py: the summary of what pushes can do, against counts made start by start."""

import importlib.util
import pathlib
import sys

import numpy as np
import pytest
import tyro

import clutter

ROOT = pathlib.Path(__file__).resolve().parents[2]
SPEC = importlib.util.spec_from_file_location("push_need", ROOT / "scripts" / "push_need.py")
push_need = importlib.util.module_from_spec(SPEC)
sys.modules["push_need"] = push_need  # dataclasses look their module up
SPEC.loader.exec_module(push_need)


def _random_run(rng):
  grasps = list(rng.integers(0, 2, rng.integers(0, 5)) * (rng.random() < 0.5))
  pushes = []
  for _ in range(rng.integers(0, 6)):
    left = bool(rng.random() < 0.3)
    pushes.append(dict(point=[0.5, 0.0, 0.06], angle=0.0, left=left,
                       descended=bool(rng.random() < 0.4), moved=float(rng.random() * 0.1),
                       grasps=[] if left else list(rng.integers(0, 2, rng.integers(0, 5)))))
  failed = []
  for _ in range(rng.integers(0, 5)):
    left = bool(rng.random() < 0.2)
    failed.append(dict(blocked=bool(rng.random() < 0.7), moved=float(rng.random() * 0.01),
                       left=left, grasps=[] if left else [float(g) for g in
                                                           rng.integers(0, 2, rng.integers(0, 5))]))
  return dict(grasps=[float(g) for g in grasps], pushes=pushes, after_failed=failed)


def test_summary_counts_the_starts_that_need_a_push(rng):
  runs = [_random_run(rng) for _ in range(int(rng.integers(5, 30)))]
  summary = push_need.summarize(runs)
  some, need, by_descent, freeing, freeing_descended, best = 0, 0, 0, 0, 0, []
  for r in runs:
    direct = sum(r["grasps"]) > 0
    after = [sum(p["grasps"]) / len(p["grasps"]) for p in r["pushes"] if not p["left"] and p["grasps"]]
    frees = [p for p in r["pushes"] if not p["left"] and sum(p["grasps"]) > 0]
    some += direct
    need += (not direct) and any(a > 0 for a in after)
    by_descent += (not direct) and any(p["descended"] for p in frees)
    freeing += len(frees)
    freeing_descended += sum(1 for p in frees if p["descended"])
    best.append(max(after, default=0.0))
  assert summary["starts"] == len(runs)
  assert summary["some_grasp"] == some
  assert summary["need_a_push"] == need
  assert summary["freed_by_a_descent"] == by_descent
  assert (summary["freeing"], summary["freeing_descended"]) == (freeing, freeing_descended)
  assert summary["pushes_descended"] == sum(p["descended"] for r in runs for p in r["pushes"])
  np.testing.assert_allclose(summary["best_after_push"], np.mean(best))


def test_summary_counts_what_failed_grasps_move_and_free(rng):
  """Issue #36: per start, the failed grasps, those that moved an object by more than 5 mm, and
  the grasps after them that succeed, counted here by a loop over the runs."""
  runs = [_random_run(rng) for _ in range(int(rng.integers(5, 30)))]
  summary = push_need.summarize(runs)
  failed = [f for r in runs for f in r["after_failed"]]
  assert summary["failed_grasps"] == len(failed)
  assert summary["failed_blocked"] == sum(1 for f in failed if f["blocked"])
  assert summary["failed_moved"] == sum(1 for f in failed if f["moved"] > 0.005)
  assert summary["blocked_moved"] == sum(1 for f in failed if f["blocked"] and f["moved"] > 0.005)
  tries = [g for f in failed if not f["left"] for g in f["grasps"]]
  assert summary["after_failed_tries"] == len(tries)
  assert summary["after_failed_successes"] == sum(tries)
  np.testing.assert_allclose(summary["after_failed_success"],
                             sum(tries) / len(tries) if tries else 0.0)
  assert summary["grasp_after_failed"] == sum(
      1 for r in runs if any(sum(f["grasps"]) > 0 for f in r["after_failed"] if not f["left"]))


def test_the_experiment_settings_are_clear_clutters(rng):
  """push_need takes the experiment's settings as clear_clutter.py does (one declaration, in
  `clutter.Config`): a pile of any size, and a bad value named by its field."""
  n, reps = int(rng.integers(2, 9)), int(rng.integers(1, 20))
  args = tyro.cli(push_need.Args, args=["--pile-objects", str(n), "--repetitions", str(reps)])
  assert (args.experiment.scene, args.experiment.pile_objects, args.experiment.repetitions) == ("pile", n, reps)
  with pytest.raises(SystemExit):
    tyro.cli(push_need.Args, args=["--pile-objects", "0"])


def test_a_scene_that_cannot_be_built_exits_with_its_reason(monkeypatch, rng):
  """A pile too large for the workspace (`place_back` finds no room: 8 objects did) ends the script
  with the repetition and the reason, not a traceback."""
  bad = int(rng.integers(0, 3))
  def fake(cfg, rep, key):
    if rep == bad:
      raise ValueError("no spot clear of the other objects")
    return dict(grasps=[1.0], pushes=[])
  monkeypatch.setattr(clutter.experiment, "push_need", fake)
  with pytest.raises(SystemExit) as e:
    push_need.main(["--repetitions", "3"])
  assert str(e.value) == f"repetition {bad}: no spot clear of the other objects"
