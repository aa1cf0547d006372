"""scripts/curriculum.py: tasks compiled in a background thread while the previous one trains give the same
rows as tasks compiled one after another; a bad task list fails before anything compiles."""

import importlib.util
import json
import pathlib
import sys

import pytest

import ppo

ROOT = pathlib.Path(__file__).resolve().parents[2]
SPEC = importlib.util.spec_from_file_location("curriculum", ROOT / "scripts" / "curriculum.py")
curriculum = importlib.util.module_from_spec(SPEC)
sys.modules["curriculum"] = curriculum  # dataclasses look their module up
SPEC.loader.exec_module(curriculum)

TASKS = ("reach_random_cube", "grasp_random_cube")


def _config(tmp_path, name, **overrides):
  return curriculum.CurriculumConfig(
      tasks=TASKS, total_steps=480, ent_coefs=(0.0, 0.01), clip_ranges=(0.2,), seeds=1,
      ppo=ppo.PPOConfig(num_envs=4, num_minibatches=2, n_epochs=1), updates_per_chunk=1, eval_episodes=4,
      task_options={"backend": "native"},
      out=tmp_path / name / "runs", results=tmp_path / name / "results", **overrides,
  )


def test_pipelined_curriculum_equals_sequential(tmp_path):
  rows = {}
  for name, pipeline in (("pipelined", True), ("sequential", False)):
    curriculum.main(_config(tmp_path, name, pipeline=pipeline))
    rows[name] = [json.loads((tmp_path / name / "results" / f"{t}.json").read_text()) for t in TASKS]
  for pipelined, sequential in zip(rows["pipelined"], rows["sequential"]):
    assert pipelined["configs"] == sequential["configs"]
    assert pipelined["env_steps_per_run"] == sequential["env_steps_per_run"] == 480
  assert [r["seeds"] for r in rows["pipelined"]] == [[0], [0]]
  assert [r["compile_overlapped"] for r in rows["pipelined"]] == [False, True]
  assert [r["compile_overlapped"] for r in rows["sequential"]] == [False, False]


def test_unknown_task_fails_before_training(tmp_path):
  cfg = _config(tmp_path, "bad")
  with pytest.raises(ValueError, match="unknown task 'no_such_task'"):
    curriculum.main(curriculum.CurriculumConfig(**{**cfg.__dict__, "tasks": ("reach_random_cube", "no_such_task")}))
  assert not (tmp_path / "bad" / "runs").exists()


def test_first_seed_reaches_the_sweep(tmp_path, rng):
  """--first-seed s --seeds n runs seeds s .. s + n - 1 of every configuration."""
  import mjx_envs  # pylint: disable=import-outside-toplevel

  first, count = int(rng.integers(1, 100)), int(rng.integers(1, 4))
  cfg = _config(tmp_path, "seeds", first_seed=first)
  cfg = curriculum.CurriculumConfig(**{**cfg.__dict__, "seeds": count})
  sweep = curriculum._sweep_config(TASKS[0], cfg, mjx_envs, ppo)  # pylint: disable=protected-access
  assert ppo.sweep.build_grid(sweep).seeds == list(range(first, first + count))
