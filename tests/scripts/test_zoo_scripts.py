"""The zoo from the command line, as a user runs it on a fresh install (evaluate.py and render.py with
--policy zoo/<task>), and scripts/zoo_pictures.py's two pictures: sizes, frames, the files behind the
curves."""

import importlib.util
import json
import pathlib
import subprocess
import sys

import numpy as np
import pytest

import mjx_envs

ROOT = pathlib.Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "scripts"))  # zoo_pictures imports render.py beside it, as its own run does
SPEC = importlib.util.spec_from_file_location("zoo_pictures", ROOT / "scripts" / "zoo_pictures.py")
zoo_pictures = importlib.util.module_from_spec(SPEC)
sys.modules["zoo_pictures"] = zoo_pictures  # dataclasses look their module up
SPEC.loader.exec_module(zoo_pictures)


def _run(*args):
  return subprocess.run([sys.executable, *args], cwd=ROOT, capture_output=True, text=True, timeout=900)


def test_curves_name_registered_tasks_and_shipped_files():
  assert set(zoo_pictures.CURVES) <= set(mjx_envs.registered())
  for files, (low, high), _ in zoo_pictures.CURVES.values():
    assert 0.0 <= low <= high <= 1.0
    for name in files:
      path = zoo_pictures.RUNS / (f"{name}metrics.npz" if name.endswith("/") else f"{name}_metrics.npz")
      with np.load(path) as data:
        assert data["charts/success_rate"].shape == data["charts/env_steps"].shape


def test_curriculum_curves_is_a_small_png():
  from PIL import Image  # pylint: disable=import-outside-toplevel
  import io  # pylint: disable=import-outside-toplevel

  png = zoo_pictures.curriculum_curves()
  assert len(png) < 150_000
  image = Image.open(io.BytesIO(png))
  assert image.format == "PNG" and image.size == (800, 480)


@pytest.mark.slow
def test_filmstrip_of_a_zoo_policy(tmp_path, rng):
  from PIL import Image  # pylint: disable=import-outside-toplevel

  frames, width, height = int(rng.integers(2, 6)), int(rng.integers(40, 120)), int(rng.integers(30, 90))
  result = _run("scripts/zoo_pictures.py", "--tasks", "grasp_extraction", "--no-curves", "--out", str(tmp_path),
                "--frames", str(frames), "--width", str(width), "--height", str(height))
  assert result.returncode == 0, result.stderr
  info = json.loads(result.stdout.strip().splitlines()[-1])
  assert info["success"] and len(info["frames_at_steps"]) == frames
  assert info["frames_at_steps"][0] == 0 and info["frames_at_steps"][-1] == info["steps"]
  image = Image.open(tmp_path / "filmstrip_grasp_extraction.png")
  assert image.size == (frames * (width + 2) - 2, height)
  assert info["bytes"] == (tmp_path / "filmstrip_grasp_extraction.png").stat().st_size < 60_000


def test_unknown_task_is_refused_naming_the_zoo(tmp_path):
  result = _run("scripts/zoo_pictures.py", "--tasks", "no_such_task", "--no-curves", "--out", str(tmp_path))
  assert result.returncode != 0
  assert "['no_such_task'] have no zoo entry" in result.stderr and "grasp_extraction" in result.stderr


@pytest.mark.slow
def test_evaluate_and_render_take_a_zoo_folder(tmp_path):
  result = _run("scripts/evaluate.py", "--policy", "zoo/grasp_extraction", "--episodes", "10")
  assert result.returncode == 0, result.stderr
  out = json.loads(result.stdout.strip().splitlines()[-1])
  assert out["task"] == "grasp_extraction" and out["episodes"] == 10
  result = _run("scripts/render.py", "--policy", "zoo/grasp_extraction", "--out", str(tmp_path / "e.gif"),
                "--width", "64", "--height", "48")
  assert result.returncode == 0, result.stderr
  out = json.loads(result.stdout.strip().splitlines()[-1])
  assert out["frames"] == out["steps"] + 1 and (tmp_path / "e.gif").stat().st_size > 0
