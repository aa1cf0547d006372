"""Render an episode of a task to MP4 or GIF on a machine without a display.

    python scripts/render.py --task grasp_extraction --policy scripted --out videos/grasp_extraction.mp4
    python scripts/render.py --policy runs/quickstart --out videos/reach.gif    # saved PPO parameters
    python scripts/render.py --task reach_random_cube --policy random --out videos/random.gif

`--policy` is `scripted` (`mjx_envs.scripted.task_policy`), `random`, or a `best_policy.msgpack`
written by scripts/sweep.py (or its run directory; its task and options are used). Prints one JSON
line: the file, its frames and size, the episode's steps, return and whether it succeeded.
MP4 needs the `[video]` extra; GIF needs nothing more.
"""

from __future__ import annotations

import ctypes.util
import dataclasses
import json
import os
import pathlib

import tyro


@dataclasses.dataclass(frozen=True)
class RenderConfig:
  """Render one episode of a policy offscreen to a video file."""

  out: pathlib.Path = pathlib.Path("videos/episode.mp4")
  """Output file, .mp4 or .gif."""
  policy: str = "scripted"
  """'scripted', 'random', or the path of a best_policy.msgpack (or of a run directory)."""
  task: str = "grasp_extraction"
  """Registered task (ignored for a saved policy, which names its own)."""
  backend: str = "native"
  """Physics backend: 'native' (fast compile on CPU) or 'mjx'."""
  seed: int = 0
  """Seed of the episode's initial state (and of random actions)."""
  width: int = 640
  """Frame width [px]."""
  height: int = 480
  """Frame height [px]."""
  camera: str = "front"
  """A named camera of the task's model (the Panda scene's: 'front', 'top'; a wrong name lists them)."""


def headless_gl_platform() -> str | None:
  """MUJOCO_GL for a machine without a display: the user's, else EGL or OSMesa, whichever library
  the system has (None: neither). Must run before mujoco is imported."""
  if os.environ.get("MUJOCO_GL"):
    return os.environ["MUJOCO_GL"]
  for platform, library in (("egl", "EGL"), ("osmesa", "OSMesa")):
    if ctypes.util.find_library(library):
      return platform
  return None


def check_size(cfg: RenderConfig) -> None:
  """Raises ValueError naming --width / --height below 1 px (the larger limit, the OpenGL platform's
  offscreen buffer, is `mjx_envs.render.check_frame`'s, once the model is made)."""
  for flag, size in (("--width", cfg.width), ("--height", cfg.height)):
    if size < 1:
      raise ValueError(f"{flag} must be >= 1 px, got {size}")


def main(cfg: RenderConfig) -> None:
  platform = headless_gl_platform()
  if platform:
    os.environ["MUJOCO_GL"] = platform  # before the first import of mujoco (below)
  import mjx_envs  # pylint: disable=import-outside-toplevel

  mjx_envs.configure_cpu()
  import jax  # pylint: disable=import-outside-toplevel
  import numpy as np  # pylint: disable=import-outside-toplevel

  import ppo  # pylint: disable=import-outside-toplevel
  from mjx_envs import render, scripted  # pylint: disable=import-outside-toplevel

  check_size(cfg)
  render.check_video_path(cfg.out)  # before the episode: a missing extra is not found after it
  if cfg.policy in ("scripted", "random"):
    env = mjx_envs.make(cfg.task, backend=cfg.backend)
    if cfg.policy == "scripted":
      policy = scripted.task_policy(env)
    else:
      rng = np.random.default_rng(cfg.seed)
      policy = lambda state: rng.uniform(-1.0, 1.0, env.action_size)
  else:
    path = pathlib.Path(cfg.policy)
    trained = ppo.load_policy(path / "best_policy.msgpack" if path.is_dir() else path)
    options = dict(trained.meta.get("task_options", {}), backend=cfg.backend)
    env = mjx_envs.make(trained.meta["task"], **options)
    act = jax.jit(trained.act)
    policy = lambda state: act(state.obs)

  frames, metrics = render.render_episode(env, policy, jax.random.PRNGKey(cfg.seed), cfg.width,
                                          cfg.height, cfg.camera)
  render.write_video(cfg.out, frames, fps=round(1 / env.control_dt))
  success = metrics["success"]
  print(json.dumps({
      "out": str(cfg.out), "frames": int(frames.shape[0]), "width": cfg.width, "height": cfg.height,
      "mujoco_gl": os.environ.get("MUJOCO_GL"), "steps": int(success.shape[0]),
      "return": float(metrics["reward"].sum()), "success": bool(success.max() > 0),
      "first_success_step": int(np.argmax(success)) + 1 if success.max() > 0 else None,
  }))


if __name__ == "__main__":
  main(tyro.cli(RenderConfig))
