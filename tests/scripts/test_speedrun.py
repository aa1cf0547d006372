"""scripts/speedrun.py: a target it meets at once stops at the first check, one above 1 runs to the step
cap; speedrun.json holds what the table needs and the saved policy loads and evaluates."""

import importlib.util
import json
import pathlib
import subprocess
import sys

import numpy as np
import pytest

import ppo

ROOT = pathlib.Path(__file__).resolve().parents[2]
SPEC = importlib.util.spec_from_file_location("speedrun", ROOT / "scripts" / "speedrun.py")
speedrun = importlib.util.module_from_spec(SPEC)
sys.modules["speedrun"] = speedrun  # dataclasses look their module up
SPEC.loader.exec_module(speedrun)

NUM_ENVS, N_STEPS, CHUNKS = 8, 20, 3


def _args(out, target, check_every):
  return ["--task", "point_reach", "--task-options", '{"episode_length": 20}', "--num-envs", str(NUM_ENVS),
          "--n-steps", str(N_STEPS), "--n-epochs", "1", "--num-minibatches", "2", "--updates-per-chunk", "1",
          "--total-steps", str(CHUNKS * NUM_ENVS * N_STEPS), "--eval-episodes", "16",
          "--check-every", str(check_every), "--target-success", str(target), "--out", str(out)]


def test_target_zero_stops_at_the_first_check_and_above_one_runs_to_the_cap(tmp_path, rng):
  check_every = int(rng.integers(1, CHUNKS))  # 1 or 2: the first check is after that many chunks
  speedrun.main(_args(tmp_path / "zero", 0.0, check_every))
  record = json.loads((tmp_path / "zero" / speedrun.SUMMARY_NAME).read_text())
  assert record["reached"] and len(record["checks"]) == 1
  assert record["env_steps"] == record["checks"][0]["env_steps"] == check_every * NUM_ENVS * N_STEPS
  assert 0 < record["compile_seconds"] < record["seconds_to_target"] <= record["wall_seconds"]
  metrics = np.load(tmp_path / "zero" / "metrics.npz")
  assert metrics["charts/env_steps"].shape[-1] == check_every  # no update after the check that stopped it

  speedrun.main(_args(tmp_path / "never", 1.5, check_every))
  record = json.loads((tmp_path / "never" / speedrun.SUMMARY_NAME).read_text())
  checked = [c for c in range(1, CHUNKS + 1) if c % check_every == 0 or c == CHUNKS]
  assert not record["reached"] and record["seconds_to_target"] is None
  assert [c["env_steps"] for c in record["checks"]] == [c * NUM_ENVS * N_STEPS for c in checked]
  assert all(0.0 <= c["success_rate"] <= 1.0 for c in record["checks"])
  for field in ("task", "target_success", "wall_seconds", "train_seconds", "eval_success_rate", "device",
                "compile_cache", "num_envs"):
    assert field in record, field
  seconds = [c["seconds"] for c in record["checks"]]
  assert seconds == sorted(seconds) and seconds[-1] <= record["wall_seconds"]

  # the final policy, through the library and through scripts/evaluate.py
  policy = ppo.load_policy(record["policy"])
  assert policy.meta["task"] == "point_reach" and policy.meta["env_steps"] == CHUNKS * NUM_ENVS * N_STEPS
  done = subprocess.run([sys.executable, "scripts/evaluate.py", "--policy", str(tmp_path / "never"),
                         "--episodes", "4"], cwd=ROOT, capture_output=True, text=True, timeout=300)
  assert done.returncode == 0, done.stderr[-2000:]
  assert json.loads(done.stdout.splitlines()[-1])["task"] == "point_reach"


def test_a_grid_or_no_target_is_refused_before_compiling(tmp_path):
  with pytest.raises(ValueError, match="one run.*--seeds 1"):
    speedrun.main(_args(tmp_path / "grid", 0.5, 1) + ["--seeds", "2"])
  with pytest.raises(ValueError, match="eval_episodes >= 1"):
    speedrun.main(_args(tmp_path / "noeval", 0.5, 1) + ["--eval-episodes", "0"])
  with pytest.raises(ValueError, match="check_every must be >= 1"):
    speedrun.main(_args(tmp_path / "check", 0.5, 1)[:-4] + ["--check-every", "0", "--out", str(tmp_path / "c")])
  assert not (tmp_path / "grid").exists()
