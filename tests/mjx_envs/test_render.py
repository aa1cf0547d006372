"""Videos of an episode: the README's render command on a scripted grasp_extraction (in a fresh
process, since MuJoCo fixes its OpenGL platform on import), and the GIF / MP4 writers."""

import ctypes.util
import importlib.util
import json
import os
import pathlib
import subprocess
import sys

import mujoco
import numpy as np
import pytest
from PIL import Image, ImageSequence

from mjx_envs import render

ROOT = pathlib.Path(__file__).resolve().parents[2]
HAS_HEADLESS_GL = bool(os.environ.get("MUJOCO_GL") or ctypes.util.find_library("EGL")
                       or ctypes.util.find_library("OSMesa"))


def gif_frames(path):
  with Image.open(path) as im:
    return np.stack([np.asarray(f.convert("RGB")) for f in ImageSequence.Iterator(im)])


@pytest.mark.skipif(not HAS_HEADLESS_GL, reason=render.NO_GL_HELP)
def test_render_script_writes_a_scripted_grasp_extraction(tmp_path):
  out = tmp_path / "grasp_extraction.gif"
  width, height = 96, 64
  env = {k: v for k, v in os.environ.items() if k != "MUJOCO_GL"}
  result = subprocess.run(
      [sys.executable, "scripts/render.py", "--task", "grasp_extraction", "--policy", "scripted",
       "--out", str(out), "--width", str(width), "--height", str(height)],
      cwd=ROOT, env=dict(env, PYTHONPATH=str(ROOT)), capture_output=True, text=True, timeout=300)
  assert result.returncode == 0, result.stderr[-3000:]
  report = json.loads(result.stdout.strip().splitlines()[-1])
  assert report["success"] and report["return"] > 1000  # the script extracts the cube (eq. 3.16)
  frames = gif_frames(out)
  assert frames.shape == (report["steps"] + 1, height, width, 3)
  changed = np.abs(np.diff(frames.astype(int), axis=0)).sum(axis=(1, 2, 3))
  assert (changed > 0).mean() > 0.5  # the arm moves in most frames
  assert frames.std() > 10  # not a blank image


def _moving_square(n, height, width):
  frames = np.zeros((n, height, width, 3), np.uint8)
  for t in range(n):
    frames[t, 8:24, 4 * t:4 * t + 16] = (255, 40, 40)
  return frames


def test_gif_writer_round_trip(tmp_path):
  frames = _moving_square(6, 32, 48)
  frames_read = gif_frames(render.write_video(tmp_path / "a.gif", frames, fps=20))
  assert frames_read.shape == frames.shape
  np.testing.assert_allclose(frames_read, frames, atol=8)  # GIF palette quantisation
  with pytest.raises(ValueError, match="mp4 or a .gif"):
    render.write_video(tmp_path / "a.avi", frames)
  with pytest.raises(ValueError, match="uint8"):
    render.write_video(tmp_path / "b.gif", frames[0])


def test_mp4_writer_round_trip(tmp_path):
  import imageio_ffmpeg  # in [test] and [video]
  frames = _moving_square(6, 32, 48)
  path = render.write_video(tmp_path / "a.mp4", frames, fps=20)
  reader = imageio_ffmpeg.read_frames(str(path))
  meta = next(reader)
  assert meta["size"] == (48, 32)
  read = np.stack([np.frombuffer(f, np.uint8).reshape(32, 48, 3) for f in reader])
  assert read.shape == frames.shape
  assert np.abs(read.astype(int) - frames).mean() < 10  # lossy H.264


def _model_with_cameras(names):
  cameras = "".join(f'<camera name="{n}" pos="0 -1 0.5" xyaxes="1 0 0 0 0.5 1"/>' for n in names)
  return mujoco.MjModel.from_xml_string(f'<mujoco><worldbody><geom size=".1"/>{cameras}</worldbody></mujoco>')


def test_check_frame_names_the_bad_size_or_camera_and_lists_the_cameras(rng):
  names = [f"cam_{i}_{rng.integers(1e6)}" for i in range(int(rng.integers(1, 5)))]
  model = _model_with_cameras(names)
  assert render.camera_names(model) == names
  bad = -int(rng.integers(0, 100))
  with pytest.raises(ValueError, match=f"width must be >= 1 px, got {bad}"):
    render.check_frame(model, bad, 48, names[0])
  with pytest.raises(ValueError, match=f"height must be >= 1 px, got {bad}"):
    render.check_frame(model, 64, bad, names[0])
  with pytest.raises(ValueError, match="camera='side' is not a camera of the model") as e:
    render.check_frame(model, 64, 48, "side")
  assert str(names) in str(e.value)
  with pytest.raises(ValueError, match=f"-1 \\(free camera\\) .. {len(names) - 1}"):
    render.check_frame(model, 64, 48, len(names))


def _render_script():
  spec = importlib.util.spec_from_file_location("render_script", ROOT / "scripts/render.py")
  module = importlib.util.module_from_spec(spec)
  sys.modules[spec.name] = module  # dataclasses look their module up
  spec.loader.exec_module(module)
  return module


@pytest.mark.parametrize("change, error, match", [
    ({"width": 0}, ValueError, "--width must be >= 1 px, got 0"),
    ({"height": -5}, ValueError, "--height must be >= 1 px, got -5"),
    ({"camera": "side"}, ValueError, r"camera='side' is not a camera of the model; its cameras: \['front', 'top'\]"),
    ({"out": "episode.mp4"}, ImportError, r"MP4 needs imageio-ffmpeg: pip install -e '.\[video\]'"),
])
def test_render_script_refuses_bad_settings_before_the_episode(change, error, match, tmp_path, monkeypatch):
  """--width 0 / --height -5 failed in PIL or numpy, --camera side did not list the cameras, and an .mp4
  without imageio-ffmpeg failed only after the episode was run and rendered."""
  script = _render_script()
  monkeypatch.setenv("MUJOCO_GL", os.environ.get("MUJOCO_GL", "egl"))  # the script sets it where unset
  monkeypatch.setitem(sys.modules, "imageio_ffmpeg", None)  # as without the [video] extra
  monkeypatch.setattr(render, "run_episode", lambda *a, **k: pytest.fail("the episode ran before the check"))
  settings = {"task": "grasp_extraction", "policy": "random", "width": 64, "height": 48, **change}
  settings["out"] = tmp_path / settings.get("out", "episode.gif")
  with pytest.raises(error, match=match):
    script.main(script.RenderConfig(**settings))


@pytest.mark.skipif(not HAS_HEADLESS_GL, reason=render.NO_GL_HELP)
def test_render_script_names_a_width_beyond_the_offscreen_buffer(tmp_path):
  """--width 100000 said 'no OpenGL platform, install EGL' where EGL works: the size is beyond the
  platform's offscreen buffer. Named now, before the episode runs."""
  env = {k: v for k, v in os.environ.items() if k != "MUJOCO_GL"}
  result = subprocess.run(
      [sys.executable, "scripts/render.py", "--policy", "random", "--out", str(tmp_path / "a.gif"),
       "--width", "100000", "--height", "48"],
      cwd=ROOT, env=dict(env, PYTHONPATH=str(ROOT)), capture_output=True, text=True, timeout=300)
  assert result.returncode != 0
  assert "width=100000 x height=48 px is larger than the OpenGL platform's offscreen buffer" in result.stderr
  assert "no OpenGL platform" not in result.stderr
  assert not (tmp_path / "a.gif").exists()
