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


def camera_names(model: mujoco.MjModel) -> list[str]:
  """The model's named cameras, in id order."""
  return [model.camera(i).name for i in range(model.ncam) if model.camera(i).name]


def check_frame(model: mujoco.MjModel, width: int, height: int, camera: str | int) -> None:
  """Raises ValueError naming `width` / `height` / `camera` for a frame `render_frames` cannot make of
  `model` (a size < 1, one larger than the OpenGL platform's offscreen buffer, a camera the model lacks),
  and RuntimeError where no OpenGL context can be made at all; checks by making (and closing) a renderer."""
  for name, size in (("width", width), ("height", height)):
    if size < 1:
      raise ValueError(f"{name} must be >= 1 px, got {size}")
  if isinstance(camera, str) and camera not in camera_names(model):
    raise ValueError(f"camera={camera!r} is not a camera of the model; its cameras: {camera_names(model)}")
  if not isinstance(camera, str) and not -1 <= camera < model.ncam:
    raise ValueError(f"camera={camera} is not a camera id of the model: -1 (free camera) .. {model.ncam - 1}")
  _renderer(model, width, height).close()


def _renderer(model: mujoco.MjModel, width: int, height: int) -> mujoco.Renderer:
  """A renderer of `width` x `height`, the model's offscreen buffer grown to it where smaller."""
  offscreen = int(model.vis.global_.offwidth), int(model.vis.global_.offheight)
  model.vis.global_.offwidth, model.vis.global_.offheight = max(offscreen[0], width), max(offscreen[1], height)
  try:
    return mujoco.Renderer(model, height, width)
  except (mujoco.FatalError, AttributeError, ImportError, RuntimeError) as e:
    model.vis.global_.offwidth, model.vis.global_.offheight = offscreen
    if width <= offscreen[0] and height <= offscreen[1] or not _renders(model, *offscreen):
      raise RuntimeError(f"{NO_GL_HELP} (MUJOCO_GL={os.environ.get('MUJOCO_GL')!r}: {e})") from e
    # The platform works at the model's own size: this size is beyond its offscreen buffer limit.
    raise ValueError(
        f"width={width} x height={height} px is larger than the OpenGL platform's offscreen buffer "
        f"(MUJOCO_GL={os.environ.get('MUJOCO_GL')!r}: {e}); it renders the model's "
        f"{offscreen[0]} x {offscreen[1]}: lower width / height (OpenGL's largest buffer is commonly "
        "16384 or 32768 px a side)") from e


def _renders(model: mujoco.MjModel, width: int, height: int) -> bool:
  try:
    mujoco.Renderer(model, height, width).close()
    return True
  except (mujoco.FatalError, AttributeError, ImportError, RuntimeError):
    return False


def render_frames(model: mujoco.MjModel, qpos: list[np.ndarray], width: int = 640,
                  height: int = 480, camera: str | int = "front") -> np.ndarray:
  """[T, height, width, 3] uint8 frames of the model at each configuration `qpos[t]`.

  Raises:
    ValueError: naming width, height or camera, for a frame that cannot be made (`check_frame`).
    RuntimeError: with what to install, where no OpenGL context can be made.
  """
  check_frame(model, width, height, camera)
  renderer = _renderer(model, width, height)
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
  """`check_frame`, `run_episode` then `render_frames` -> (frames [T, H, W, 3] uint8, per-step metrics)."""
  check_frame(env.model, width, height, camera)  # before the episode, not after it
  qpos, metrics = run_episode(env, policy, key)
  return render_frames(env.model, qpos, width, height, camera), metrics


def check_video_path(path: str | os.PathLike) -> None:
  """Raises what `write_video` would for `path` before any frame is made: ValueError for a suffix other
  than .mp4 / .gif, ImportError for an MP4 without the `[video]` extra."""
  suffix = pathlib.Path(path).suffix.lower()
  if suffix not in (".gif", ".mp4"):
    raise ValueError(f"write a .mp4 or a .gif, got {pathlib.Path(path).name!r}")
  if suffix == ".mp4":
    try:
      import imageio_ffmpeg  # pylint: disable=import-outside-toplevel,unused-import
    except ImportError as e:
      raise ImportError("MP4 needs imageio-ffmpeg: pip install -e '.[video]' (or write a .gif)") from e


def write_video(path: str | os.PathLike, frames: np.ndarray, fps: int = 20) -> pathlib.Path:
  """Writes [T, H, W, 3] uint8 `frames` as a GIF (Pillow) or an MP4 (H.264, imageio-ffmpeg).

  Raises:
    ValueError: for another suffix. ImportError: an MP4 without the `[video]` extra.
  """
  path = pathlib.Path(path)
  check_video_path(path)
  frames = np.asarray(frames, np.uint8)
  if frames.ndim != 4 or frames.shape[-1] != 3:
    raise ValueError(f"frames must be [T, H, W, 3] uint8, got shape {frames.shape}")
  path.parent.mkdir(parents=True, exist_ok=True)
  if path.suffix.lower() == ".gif":
    from PIL import Image  # pylint: disable=import-outside-toplevel

    images = [Image.fromarray(f) for f in frames]
    images[0].save(path, save_all=True, append_images=images[1:], duration=round(1000 / fps), loop=0)
  else:
    import imageio_ffmpeg  # pylint: disable=import-outside-toplevel

    height, width = frames.shape[1:3]
    writer = imageio_ffmpeg.write_frames(str(path), (width, height), fps=fps, codec="libx264",
                                         pix_fmt_out="yuv420p", macro_block_size=2)
    writer.send(None)
    for frame in frames:
      writer.send(np.ascontiguousarray(frame))
    writer.close()
  return path
