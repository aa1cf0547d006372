"""Looking at a policy: an episode of a task, rendered offscreen, written as MP4 or GIF.

    frames = render_episode(env, policy, jax.random.PRNGKey(0), width=640, height=480)
    write_video("videos/grasp_extraction.mp4", frames, fps=round(1 / env.control_dt))

MuJoCo chooses its OpenGL platform from ``MUJOCO_GL`` when ``mujoco`` is first imported (so before
``import mjx_envs``). On a machine without a display use ``MUJOCO_GL=egl`` (libEGL with Mesa's
software renderer where there is no GPU; Debian/Ubuntu packages ``libegl1 libgl1-mesa-dri``) or
``MUJOCO_GL=osmesa`` (``libosmesa6``); ``scripts/render.py`` picks one itself. GIF needs only
Pillow; MP4 needs the ``[video]`` extra (imageio-ffmpeg, which ships its own ffmpeg binary).
"""

from __future__ import annotations

import os
import pathlib
from typing import Callable

import jax
import mujoco
import numpy as np

import mjx_envs

NO_GL_HELP = (
    "no OpenGL platform for offscreen rendering: install EGL with Mesa (Debian/Ubuntu: apt-get "
    "install libegl1 libgl1-mesa-dri) or OSMesa (libosmesa6), and set MUJOCO_GL=egl or osmesa "
    "before mujoco is imported"
)


def run_episode(env: mjx_envs.Env, policy: Callable[[mjx_envs.State], np.ndarray],
                key: jax.Array) -> tuple[list[np.ndarray], dict[str, np.ndarray]]:
  """One episode of `env` under `policy` (unbatched state -> action), to its first end.

  Returns:
    (qpos of the first state and after every step, [steps+1] arrays; per-step metrics [steps],
     with the scaled `reward` beside the task's terms).
  """
  step = jax.jit(env.step)
  state = jax.jit(env.reset)(key)
  qpos, metrics = [np.asarray(state.data.qpos)], []
  for _ in range(env.episode_length):
    state = step(state, np.asarray(policy(state), np.float32))
    qpos.append(np.asarray(state.data.qpos))
    metrics.append(jax.device_get(dict(state.metrics, reward=state.reward)))
    if float(state.done):
      break
  return qpos, {k: np.array([m[k] for m in metrics]) for k in metrics[0]}


def render_frames(model: mujoco.MjModel, qpos: list[np.ndarray], width: int = 640,
                  height: int = 480, camera: str | int = "front") -> np.ndarray:
  """[T, height, width, 3] uint8 frames of the model at each configuration `qpos[t]`.

  Raises:
    RuntimeError: with what to install, where no OpenGL context can be made.
  """
  model.vis.global_.offwidth = max(int(model.vis.global_.offwidth), width)
  model.vis.global_.offheight = max(int(model.vis.global_.offheight), height)
  try:
    renderer = mujoco.Renderer(model, height, width)
  except (mujoco.FatalError, AttributeError, ImportError, RuntimeError) as e:
    raise RuntimeError(f"{NO_GL_HELP} (MUJOCO_GL={os.environ.get('MUJOCO_GL')!r}: {e})") from e
  data = mujoco.MjData(model)
  frames = []
  with renderer:
    for q in qpos:
      data.qpos[:] = q
      mujoco.mj_forward(model, data)
      renderer.update_scene(data, camera)
      frames.append(renderer.render().copy())
  return np.stack(frames)


def render_episode(env, policy, key, width=640, height=480, camera="front"):
  """`run_episode` then `render_frames` -> (frames [T, H, W, 3] uint8, per-step metrics)."""
  qpos, metrics = run_episode(env, policy, key)
  return render_frames(env.model, qpos, width, height, camera), metrics


def write_video(path: str | os.PathLike, frames: np.ndarray, fps: int = 20) -> pathlib.Path:
  """Writes [T, H, W, 3] uint8 `frames` as a GIF (Pillow) or an MP4 (H.264, imageio-ffmpeg).

  Raises:
    ValueError: for another suffix. ImportError: an MP4 without the `[video]` extra.
  """
  path = pathlib.Path(path)
  frames = np.asarray(frames, np.uint8)
  if frames.ndim != 4 or frames.shape[-1] != 3:
    raise ValueError(f"frames must be [T, H, W, 3] uint8, got shape {frames.shape}")
  path.parent.mkdir(parents=True, exist_ok=True)
  suffix = path.suffix.lower()
  if suffix == ".gif":
    from PIL import Image  # pylint: disable=import-outside-toplevel

    images = [Image.fromarray(f) for f in frames]
    images[0].save(path, save_all=True, append_images=images[1:], duration=round(1000 / fps), loop=0)
  elif suffix == ".mp4":
    try:
      import imageio_ffmpeg  # pylint: disable=import-outside-toplevel
    except ImportError as e:
      raise ImportError("MP4 needs imageio-ffmpeg: pip install -e '.[video]' (or write a .gif)") from e
    height, width = frames.shape[1:3]
    writer = imageio_ffmpeg.write_frames(str(path), (width, height), fps=fps, codec="libx264",
                                         pix_fmt_out="yuv420p", macro_block_size=2)
    writer.send(None)
    for frame in frames:
      writer.send(np.ascontiguousarray(frame))
    writer.close()
  else:
    raise ValueError(f"write a .mp4 or a .gif, got {path.name!r}")
  return path
