"""The README's pictures: a filmstrip of each zoo policy solving its task, and the curriculum's curves.

    python scripts/zoo_pictures.py                      # every zoo entry, and the curves
    python scripts/zoo_pictures.py --tasks reach_random_cube --no-curves

Filmstrips: for each entry of zoo/index.json, the first episode (seeds `seed`, `seed` + 1, ...) in which
the deterministic policy succeeds, `frames` frames evenly spaced from the first state to the last,
rendered offscreen (mjx_envs.render) and set side by side in one palette PNG,
`<out>/filmstrip_<task>.png`. Curves: training success against env steps of the CPU runs behind the
README's curriculum table (`CURVES`: one panel per task, one line per seed), the thesis's training
success at 2 M steps as a dashed line, `<out>/curriculum_curves.png`. Every file is written atomically.
"""

from __future__ import annotations

import copy
import dataclasses
import io
import json
import os
import pathlib

import tyro

from render import headless_gl_platform  # scripts/render.py, beside this script

REPO = pathlib.Path(__file__).resolve().parents[1]
RUNS = REPO / "results" / "cpu" / "issue19"

# The runs behind the README's CPU curriculum table (docs/results.md names each), per task: metrics files
# (one per set of seeds) under results/cpu/issue19/, and the thesis's training success at 2 M steps
# (a range as (low, high); vision's at 1 M).
CURVES: dict[str, tuple[tuple[str, ...], tuple[float, float], str]] = {
    "reach_random_cube": (("reach_alpha10_1m/reach_random_cube",), (0.65, 0.65), ""),
    "grasp_random_cube": (("easy_1m/grasp_random_cube",), (0.30, 0.30), ""),
    "grasp_extraction": (("easy_1m/grasp_extraction",), (0.85, 0.85), ""),
    "remove_from_zone": (("easy_1m/remove_from_zone",), (0.20, 0.20), ""),
    "slide_cube_to_target": (("thesis_2m/slide_cube_to_target",), (0.80, 0.90), ""),
    "extraction_grasp_areas_1pair": (("pairs_ent001_2m/extraction_grasp_areas_1pair",), (0.90, 0.90), "ent 0.01"),
    "extraction_grasp_areas_2pairs": (("pairs2_from_grasp_extraction_2m/extraction_grasp_areas_2pairs",),
                                      (0.90, 0.90), "from grasp_extraction"),
    "extraction_distractors_a": (("warm_1m/extraction_distractors_a", "a_warm_seeds12/extraction_distractors_a"),
                                 (0.60, 0.70), "from grasp_extraction"),
    "extraction_distractors_b": (("b_scratch/extraction_distractors_b", "b_scratch_seeds12/extraction_distractors_b"),
                                 (0.90, 0.90), ""),
    "extraction_distractors_random": (("random_std1_2m/extraction_distractors_random_seed0",
                                       "random_std1_2m/extraction_distractors_random_seeds12"), (0.0, 0.0),
                                      "log std -1"),
    "object_isolation": (("isolation_std1_2m/object_isolation_seed0", "isolation_std1_2m/object_isolation_seeds12"),
                         (0.0, 0.0), "log std -1"),
    "vision_extraction_any": (("vision_3seeds_208k/",), (0.30, 0.30), "36 x 36 images, CNN; thesis at 1 M"),
}


@dataclasses.dataclass(frozen=True)
class PicturesConfig:
  """Filmstrips of the zoo's policies and the curriculum's learning curves."""

  out: pathlib.Path = REPO / "docs" / "img"
  """Folder of the PNGs."""
  tasks: tuple[str, ...] = ()
  """Zoo entries to film (none given: every entry)."""
  frames: int = 6
  """Frames per filmstrip."""
  width: int = 160
  """Frame width [px]."""
  height: int = 120
  """Frame height [px]."""
  supersample: int = 2
  """Render at this multiple of the size and downscale (smooth edges)."""
  colors: int = 96
  """Palette colours of a filmstrip PNG (smaller files)."""
  camera: str = "free"
  """'free': MuJoCo's free camera at `view` (closer than the scene's cameras), or a camera of the scene,
  'front' or 'top'."""
  view: tuple[float, float, float, float, float, float] = (0.45, 0.0, 0.22, 0.62, 200.0, -30.0)
  """The free camera: the point it looks at (x, y, z) [m], the scene extent it frames [m] (distance 1.5 x
  that), azimuth and elevation [deg]."""
  seed: int = 0
  """First episode seed tried."""
  tries: int = 20
  """Episode seeds tried for a successful episode before filming the last one tried."""
  curves: bool = True
  """Also draw curriculum_curves.png."""
  filmstrips: bool = True
  """Draw the filmstrips."""


def _png_bytes(image) -> bytes:
  buffer = io.BytesIO()
  image.save(buffer, format="PNG", optimize=True)
  return buffer.getvalue()


def filmstrip(entry, cfg: PicturesConfig) -> tuple[bytes, dict]:
  """The PNG of one zoo entry's successful episode and what it shows (seed, steps, success)."""
  import jax  # pylint: disable=import-outside-toplevel
  import numpy as np  # pylint: disable=import-outside-toplevel
  from PIL import Image  # pylint: disable=import-outside-toplevel

  import mjx_envs  # pylint: disable=import-outside-toplevel
  import ppo  # pylint: disable=import-outside-toplevel
  from mjx_envs import render  # pylint: disable=import-outside-toplevel
  from ppo import zoo  # pylint: disable=import-outside-toplevel

  policy = ppo.load_policy(zoo.ROOT / entry.policy)
  env = mjx_envs.make(entry.task, **entry.task_options)
  act = jax.jit(policy.act)
  for seed in range(cfg.seed, cfg.seed + cfg.tries):
    qpos, metrics = render.run_episode(env, lambda state: act(state.obs), jax.random.PRNGKey(seed))
    if metrics["success"][-1] > 0:
      break
  picks = np.unique(np.linspace(0, len(qpos) - 1, cfg.frames).round().astype(int))
  s = cfg.supersample
  model, camera = env.model, cfg.camera
  if camera == "free":  # MuJoCo's free camera (id -1) starts from the model's stat and visual settings
    model, camera = copy.copy(env.model), -1
    model.stat.center[:], model.stat.extent = cfg.view[:3], cfg.view[3]
    model.vis.global_.azimuth, model.vis.global_.elevation = cfg.view[4], cfg.view[5]
  frames = render.render_frames(model, [qpos[i] for i in picks], cfg.width * s, cfg.height * s, camera)
  gap = 2
  strip = np.full((cfg.height, len(picks) * (cfg.width + gap) - gap, 3), 255, np.uint8)
  for j, frame in enumerate(frames):
    small = Image.fromarray(frame).resize((cfg.width, cfg.height), Image.LANCZOS)
    strip[:, j * (cfg.width + gap):j * (cfg.width + gap) + cfg.width] = np.asarray(small)
  image = Image.fromarray(strip).quantize(colors=cfg.colors, method=Image.Quantize.MEDIANCUT)
  info = {"task": entry.task, "seed": seed, "steps": len(qpos) - 1, "frames_at_steps": picks.tolist(),
          "success": bool(metrics["success"][-1] > 0)}
  return _png_bytes(image), info


def curriculum_curves() -> bytes:
  """The PNG of every task's training success against env steps, the thesis's as a dashed line."""
  import numpy as np  # pylint: disable=import-outside-toplevel
  from matplotlib.figure import Figure  # pylint: disable=import-outside-toplevel

  columns = 4
  rows = -(-len(CURVES) // columns)
  fig = Figure(figsize=(10, 2.0 * rows), layout="constrained")
  axes = fig.subplots(rows, columns, sharey=True).ravel()
  for ax, (task, (files, (low, high), note)) in zip(axes, CURVES.items()):
    for name in files:
      path = RUNS / (f"{name}metrics.npz" if name.endswith("/") else f"{name}_metrics.npz")
      with np.load(path) as data:
        success = data["charts/success_rate"].reshape(-1, data["charts/success_rate"].shape[-1])
        steps = data["charts/env_steps"].reshape(-1, data["charts/env_steps"].shape[-1])
      for seed_steps, seed_success in zip(steps, success):
        ax.plot(seed_steps / 1e6, seed_success, color="C0", linewidth=0.9, alpha=0.8)
    x_thesis = 1.0 if task == "vision_extraction_any" else 2.0
    ax.axhspan(low - 0.01, high + 0.01, xmax=1.0, color="C3", alpha=0.25, linewidth=0)
    ax.axhline((low + high) / 2, color="C3", linestyle="--", linewidth=1.0)
    ax.plot([x_thesis], [(low + high) / 2], marker="o", color="C3", markersize=4)
    ax.set_title(task.replace("extraction_", "extr._"), fontsize=8.5)
    if note:
      ax.text(0.97, 0.05, note, transform=ax.transAxes, fontsize=7, ha="right", color="0.3")
    ax.set_ylim(-0.03, 1.03)
    ax.set_xlim(0, max(x_thesis, ax.get_xlim()[1]) * 1.02)
    ax.tick_params(labelsize=7)
    ax.grid(alpha=0.3)
  for ax in axes[len(CURVES):]:
    ax.set_visible(False)
  for ax in axes[::columns]:
    ax.set_ylabel("training success", fontsize=8)
  for ax in axes[-columns:]:
    ax.set_xlabel("env steps [M]", fontsize=8)
  fig.suptitle("Training success per seed (blue; CPU, native backend, 128 envs) and the thesis's "
               "(red dashed, at its 2 M steps)", fontsize=9)
  buffer = io.BytesIO()
  fig.savefig(buffer, format="png", dpi=80)
  from PIL import Image  # pylint: disable=import-outside-toplevel

  return _png_bytes(Image.open(io.BytesIO(buffer.getvalue())).convert("RGB").quantize(colors=64))


def main(cfg: PicturesConfig) -> None:
  platform = headless_gl_platform()
  if platform:
    os.environ["MUJOCO_GL"] = platform  # before the first import of mujoco (below)
  import mjx_envs  # pylint: disable=import-outside-toplevel

  mjx_envs.configure_cpu()
  import atomicio  # pylint: disable=import-outside-toplevel
  from ppo import zoo  # pylint: disable=import-outside-toplevel

  if cfg.filmstrips:
    entries = zoo.read_index()
    known = [e.task for e in entries]
    unknown = sorted(set(cfg.tasks) - set(known))
    if unknown:
      raise SystemExit(f"--tasks {unknown} have no zoo entry; the zoo holds {known}")
    for entry in entries:
      if cfg.tasks and entry.task not in cfg.tasks:
        continue
      png, info = filmstrip(entry, cfg)
      path = cfg.out / f"filmstrip_{entry.task}.png"
      atomicio.atomic_write(path, lambda f, b=png: f.write(b))
      print(json.dumps({"out": str(path), "bytes": len(png), **info}))
  if cfg.curves:
    png = curriculum_curves()
    path = cfg.out / "curriculum_curves.png"
    atomicio.atomic_write(path, lambda f: f.write(png))
    print(json.dumps({"out": str(path), "bytes": len(png)}))


if __name__ == "__main__":
  main(tyro.cli(PicturesConfig))
