"""Videos of an episode: the README's render command on a scripted grasp_extraction (in a fresh
process, since MuJoCo fixes its OpenGL platform on import), and the GIF / MP4 writers."""

import ctypes.util
import json
import os
import pathlib
import subprocess
import sys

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
