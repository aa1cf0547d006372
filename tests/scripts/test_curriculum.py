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


def test_warp_tasks_compile_in_turn(tmp_path, monkeypatch):
  """On the warp backend the next task is not compiled while one trains: MuJoCo Warp captures CUDA
  graphs, and a background compile's module loads and allocations invalidate the capture (an H200 call
  failed so, docs/results.md). Nothing of the next task is prepared before the current one has trained."""
  import mjx_envs  # pylint: disable=import-outside-toplevel

  events = []
  prepare, run = ppo.prepare_sweep, ppo.run_sweep

  def logged_prepare(sweep):
    events.append(("prepare", sweep.task))
    return prepare(sweep)

  def logged_run(sweep, **kwargs):
    events.append(("run", sweep.task))
    result = run(sweep, **kwargs)
    events.append(("ran", sweep.task))
    return result

  monkeypatch.setattr(ppo, "prepare_sweep", logged_prepare)
  monkeypatch.setattr(ppo, "run_sweep", logged_run)
  # the curriculum asks which backend the tasks resolve to; the envs themselves stay native
  monkeypatch.setattr(mjx_envs, "resolve_backend", lambda name: "warp")
  curriculum.main(_config(tmp_path, "warp", pipeline=True))
  done = events.index(("ran", TASKS[0]))
  assert ("prepare", TASKS[1]) not in events[:done], events  # (run_sweep prepares the rest itself)
  rows = [json.loads((tmp_path / "warp" / "results" / f"{t}.json").read_text()) for t in TASKS]
  assert [r["compile_overlapped"] for r in rows] == [False, False]
