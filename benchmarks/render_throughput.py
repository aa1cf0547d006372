"""Camera rendering throughput: images/s of `mjx_envs.camera` for a batch of environments, beside
references measured in the same run, on the same scene and states.

    python benchmarks/render_throughput.py --json out.json              # batch 1024 and 8192, 64 and 128 px
    python benchmarks/render_throughput.py --json out.json --quick      # batch 16, 64 px (CPU)
    python benchmarks/render_throughput.py --batch 256 --sizes 64 --methods ours,warp --channels depth

Methods (rows), each on the same random arm and cube poses of `vision_extraction_any`'s scene, one row
per channel (depth, rgb, segmentation) where the method can render them apart:

* ``ours``: ``jit(vmap(render o geom_poses))``: MJX kinematics from qpos, then the channel of every
  pixel (what the vision observation computes; XLA drops what the channel does not need), on the
  default device.
* ``ours-poses-given``: the same with the geom poses precomputed (the ray casting alone), all three
  channels in one call.
* ``mjx.ray``: MJX's own ray caster, ``mjx.ray`` vmapped over pixels and envs: depth and geom id
  only, and no cylinders (MJX skips them), so a lower bound on what it would cost.
* ``warp``: MuJoCo Warp's batch renderer (``mjx.create_render_context``, ``mjx.refit_bvh``,
  ``mjx.render``; MJX's ``impl='warp'``) from the same poses: a copy of the model with its first
  camera moved to ours, one render context of ``batch`` worlds per channel, no textures or shadows;
  each call refits the BVH and renders (poses given, as ``ours-poses-given``). ``match`` is the share
  of pixels where its segmentation equals ours (the same scene seen the same way). Needs warp-lang;
  it runs on the CPU too (slowly), so ``--quick`` checks it.
* ``mjx-step``: one control step (10 physics steps) of MJX for the same batch, no rendering
  (measured once per batch, at the first size); its ratio below 1 means one image costs less than one
  control step of physics.
* ``mj_multiRay``: MuJoCo's C ray caster, one call per image (all pixels from the camera), one
  CPU thread, depth and geom id (the native reference; a subset of the batch).
* ``mujoco.Renderer``: MuJoCo's OpenGL renderer (EGL), RGB and depth, one image at a time (skipped
  where no EGL context can be made; a subset of the batch).

The JAX methods render ``--chunk`` images at a time (``lax.map`` over chunks), which bounds memory at
batch 8192 and 128 x 128. A row that fails (out of memory, a missing package) is printed as skipped
with its reason and the others go on. Compile time is measured apart (lowering + XLA compile); run
time is the best of ``--repeats`` timed calls after a warm-up. ``ratio`` is images/s over ``ours``'s
at the same size, batch and channel (``ours`` depth for the methods that render depth and ids).
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import pathlib
import platform
import subprocess
import sys
import time

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))  # this checkout first

METHODS = ("ours", "ours-poses-given", "mjx.ray", "warp", "mjx-step", "mj_multiRay", "mujoco.Renderer")
CHANNELS = ("depth", "rgb", "segmentation", "all")
"""Per-channel rows; 'all' renders the three in one call (what the vision observation computes)."""
TASK = "vision_extraction_any"


def _ints(text):
  return [int(s) for s in text.split(",") if s]


def parse_args(argv=None):
  p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
  p.add_argument("--json", metavar="PATH", help="write the rows to PATH (atomically)")
  p.add_argument("--quick", action="store_true", help="batch 16, 64 px, 2 repeats (CPU-sized)")
  p.add_argument("--batch", type=str, default=None,
                 help="environments per call, comma-separated (default 1024,8192; quick 16)")
  p.add_argument("--sizes", type=str, default=None, help="square image sizes (default 64,128; quick 64)")
  p.add_argument("--methods", type=str, default=",".join(METHODS), help="comma-separated methods")
  p.add_argument("--channels", type=str, default=",".join(CHANNELS),
                 help=f"comma-separated channels of the per-channel rows, from {CHANNELS}")
  p.add_argument("--chunk", type=int, default=1024, help="images rendered at once by the JAX methods")
  p.add_argument("--repeats", type=int, default=None, help="timed calls per row (default 5; quick 2)")
  p.add_argument("--host-images", type=int, default=64,
                 help="images per timed run of the host references (mj_multiRay, mujoco.Renderer)")
  args = p.parse_args(argv)
  try:
    args.batch = _ints(args.batch or ("16" if args.quick else "1024,8192"))
    args.sizes = _ints(args.sizes or ("64" if args.quick else "64,128"))
  except ValueError as e:
    p.error(f"--batch and --sizes take comma-separated integers: {e}")
  if not args.batch or not args.sizes or min(args.batch + args.sizes) < 1 or args.chunk < 1:
    p.error("--batch, --sizes and --chunk must be integers >= 1")
  args.repeats = args.repeats or (2 if args.quick else 5)
  args.methods = [m for m in args.methods.split(",") if m]
  args.channels = [c for c in args.channels.split(",") if c]
  for flag, given, allowed in (("--methods", args.methods, METHODS), ("--channels", args.channels, CHANNELS)):
    unknown = sorted(set(given) - set(allowed))
    if unknown:
      p.error(f"unknown {flag} {unknown}; choose from {allowed}")
  return args


def random_qpos(model, batch, seed=0):
  """[batch, nq] arm poses around home, fingers anywhere, the cube anywhere near the zone."""
  import numpy as np

  from mjx_envs import panda

  rng = np.random.default_rng(seed)
  qpos = np.tile(model.qpos0, (batch, 1))
  qpos[:, :7] = panda.HOME_QPOS + rng.uniform(-0.5, 0.5, (batch, 7))
  qpos[:, 7:9] = rng.uniform(0, panda.FINGER_OPEN, (batch, 2))
  qpos[:, 9:12] = rng.uniform([0.35, -0.15, 0.025], [0.65, 0.15, 0.2], (batch, 3))
  yaw = rng.uniform(-np.pi, np.pi, batch)
  qpos[:, 12:16] = np.stack([np.cos(yaw / 2), 0 * yaw, 0 * yaw, np.sin(yaw / 2)], 1)
  return qpos.astype(np.float32)


def time_jitted(fn, args, repeats):
  """(compile_s, best run_s, all run samples, output of the last call) of jit(fn)(*args)."""
  import jax

  tic = time.perf_counter()
  compiled = jax.jit(fn).lower(*args).compile()
  compile_s = time.perf_counter() - tic
  out = jax.block_until_ready(compiled(*args))  # warm-up
  samples = []
  for _ in range(repeats):
    tic = time.perf_counter()
    out = jax.block_until_ready(compiled(*args))
    samples.append(time.perf_counter() - tic)
  return compile_s, min(samples), samples, out


def warp_available() -> bool:
  """Whether the warp rows can run (warp-lang installed)."""
  from mjx_envs import physics

  return physics.warp_available()


def warp_camera_model(model, cam):
  """A copy of `model` whose camera 0 is `cam` (world-fixed: pose, fovy), for MuJoCo Warp's renderer,
  which renders the model's cameras."""
  import mujoco
  import numpy as np

  if model.ncam < 1:
    raise ValueError("the warp renderer row needs a model with a camera to move")
  m = copy.deepcopy(model)
  quat = np.zeros(4)
  mujoco.mju_mat2Quat(quat, np.asarray(cam.xmat, np.float64))
  m.cam_pos[0] = m.cam_pos0[0] = cam.pos
  m.cam_quat[0], m.cam_mat0[0], m.cam_fovy[0] = quat, cam.xmat, cam.fovy
  m.cam_bodyid[0], m.cam_mode[0] = 0, int(mujoco.mjtCamLight.mjCAMLIGHT_FIXED)
  return m


def device_rows(args, env, size, batch):
  import jax
  import jax.numpy as jnp
  import numpy as np
  from mujoco import mjx

  from mjx_envs import camera

  cam = camera.Camera.look_at(env.config.camera_pos, env.config.camera_target,
                              fovy=env.config.camera_fovy, width=size, height=size)
  model = env.model
  mjx_model = mjx.put_model(model)
  qpos = jax.device_put(jnp.asarray(random_qpos(model, batch)))
  chunk = min(args.chunk, batch)
  rows, reference = [], {}

  def chunked(fn):  # [batch, ...] -> [batch, ...], `chunk` images at a time
    return lambda x: jax.lax.map(fn, x, batch_size=chunk)

  def row(method, channel, fn, inputs, note=""):
    try:
      compile_s, run_s, samples, out = time_jitted(fn, inputs, args.repeats)
    except Exception as e:  # pylint: disable=broad-except  (out of memory, a missing package: go on)
      print(f"{method:>18} {channel:>12} {size:>4} px  batch {batch:>5}: skipped ({type(e).__name__}: "
            f"{str(e).strip().splitlines()[0][:200] if str(e).strip() else ''})", flush=True)
      return None
    rows.append(dict(method=method, channel=channel, size=size, batch=batch, images_per_s=batch / run_s,
                     compile_s=compile_s, run_s=run_s, samples_s=samples, note=note))
    print(f"{method:>18} {channel:>12} {size:>4} px  batch {batch:>5}: {batch / run_s:>12,.0f} images/s  "
          f"(compile {compile_s:.1f} s) {note}", flush=True)
    return out

  if "ours" in args.methods:
    for channel in args.channels:
      fn = chunked(lambda q, c=channel: (lambda images: images if c == "all" else images[c])(
          camera.render(cam, model, camera.geom_poses(mjx_model, q))))
      out = row("ours", channel, fn, (qpos,), "kinematics + ray casting")
      if out is not None and channel == "segmentation":
        reference["segmentation"] = np.asarray(out).reshape(batch, -1)
  needs_poses = {"ours-poses-given", "mjx.ray", "warp"} & set(args.methods)
  if needs_poses:
    poses = jax.jit(jax.vmap(lambda q: camera.geom_poses(mjx_model, q)))(qpos)
  if "ours-poses-given" in args.methods:
    row("ours-poses-given", "all", chunked(lambda p: camera.render(cam, model, p)), (poses,),
        "ray casting alone: depth, segmentation and rgb")
  if "mjx.ray" in args.methods:
    dirs = camera.ray_directions(cam).reshape(-1, 3)
    dirs = jnp.asarray(dirs / (dirs ** 2).sum(-1, keepdims=True) ** 0.5, jnp.float32)
    origin = jnp.asarray(cam.pos, jnp.float32)
    data = mjx.make_data(mjx_model)
    # mjx.ray indexes mat_rgba by geom_matid (-1: none) even when the model has no material, which
    # fails for an empty mat_rgba: give it one unused row.
    ray_model = mjx_model if model.nmat else mjx_model.replace(mat_rgba=jnp.ones((1, 4), jnp.float32))

    def rays(p):
      d = data.replace(geom_xpos=p.geom_xpos, geom_xmat=p.geom_xmat)
      return jax.vmap(lambda v: mjx.ray(ray_model, d, origin, v))(dirs)

    row("mjx.ray", "depth+id", chunked(rays), (poses,), "distance + geom id, no cylinders")
  if "warp" in args.methods:
    rows_before = len(rows)
    warp_rows(args, model, cam, qpos, batch, row, rows, reference.get("segmentation"))
    for r in rows[rows_before:]:
      if "match" in r:
        print(f"{'':>18} {'':>12} share of pixels whose geom id matches ours: {r['match']:.4f}", flush=True)
  if "mjx-step" in args.methods and size == args.sizes[0]:  # independent of the image size
    physics = env.physics

    def step_only(d):
      return physics.step(d, jnp.zeros(model.nu)).qpos

    init = jax.jit(jax.vmap(lambda q: physics.init(q, jnp.zeros(model.nv), q[:7],
                                                   jnp.zeros(model.nu))))(qpos)
    row("mjx-step", "none", jax.vmap(step_only), (init,),
        f"one control step ({physics.n_substeps} physics steps), images/s = envs stepped/s")
  return rows


def warp_rows(args, model, cam, qpos, batch, row, rows, our_segmentation):
  """MuJoCo Warp's batch renderer, one render context (of `batch` worlds) per channel."""
  import jax
  import numpy as np
  from mujoco import mjx

  if not warp_available():
    print(f"{'warp':>18}: skipped (warp-lang is not installed)", flush=True)
    return
  try:
    m = warp_camera_model(model, cam)
    mx = mjx.put_model(m, impl="warp")
    template = mjx.make_data(m, impl="warp", naconmax=batch, njmax=1)
    # mjx.forward, not mjx.kinematics: Warp's kinematics leaves cam_xpos at 0 (measured, MuJoCo 4.1.0)
    data = jax.jit(jax.vmap(lambda q: mjx.forward(mx, template.replace(qpos=q))))(qpos)
  except Exception as e:  # pylint: disable=broad-except
    print(f"{'warp':>18}: skipped ({type(e).__name__}: {str(e).strip()[:200]})", flush=True)
    return
  for channel in args.channels:
    try:
      ctx = mjx.create_render_context(
          m, nworld=batch, cam_res=(cam.width, cam.height), cam_active=[0],
          render_rgb=channel in ("rgb", "all"), render_depth=channel in ("depth", "all"),
          render_seg=channel in ("segmentation", "all"),
          use_textures=False, use_shadows=False, enabled_geom_groups=[0, 1, 2])
    except Exception as e:  # pylint: disable=broad-except
      print(f"{'warp':>18} {channel:>12}: skipped ({type(e).__name__}: {str(e).strip()[:200]})", flush=True)
      continue
    if channel in ("segmentation", "all"):  # (rgb, depth, segmentation [P, 2]: geom id, type; data)
      index = 2 if channel == "segmentation" else slice(0, 3)
      call = lambda d, rc, i=index: jax.vmap(mjx.render_with_segmentation, in_axes=(None, 0, None))(mx, d, rc)[i]
    else:  # (rgb, depth, data): rgb packed as one uint32 a pixel
      index = {"rgb": 0, "depth": 1}[channel]
      call = lambda d, rc, i=index: jax.vmap(mjx.render, in_axes=(None, 0, None))(mx, d, rc)[i]

    def render(d, rc, call=call):
      return call(jax.vmap(mjx.refit_bvh, in_axes=(None, 0, None))(mx, d, rc), rc)

    out = row("warp", channel, render, (data, ctx.pytree()),
              "MuJoCo Warp's batch renderer: BVH refit + render, poses given")
    if out is not None and channel == "segmentation" and our_segmentation is not None:
      rows[-1]["match"] = float(np.mean(np.asarray(out)[..., 0].reshape(batch, -1) == our_segmentation))


def host_rows(args, env, size):
  """The native references, on the host, one thread."""
  import numpy as np
  import mujoco

  from mjx_envs import camera

  model = env.model
  cam = camera.Camera.look_at(env.config.camera_pos, env.config.camera_target,
                              fovy=env.config.camera_fovy, width=size, height=size)
  n = min(args.host_images, max(args.batch))
  qpos = random_qpos(model, n)
  rows = []
  if "mj_multiRay" in args.methods:
    d = mujoco.MjData(model)
    dirs = camera.ray_directions(cam).reshape(-1, 3)
    vec = (dirs / np.linalg.norm(dirs, axis=1, keepdims=True)).ravel()
    nray = len(dirs)
    gid, dist = np.zeros(nray, np.int32), np.zeros(nray)
    group = np.array(camera.VISIBLE_GROUPS, np.uint8)
    samples = []
    for _ in range(args.repeats):
      tic = time.perf_counter()
      for q in qpos:
        d.qpos[:] = q
        mujoco.mj_kinematics(model, d)
        mujoco.mj_multiRay(model, d, np.array(cam.pos), vec, group, True, -1, gid, dist, None, nray, 1e9)
      samples.append(time.perf_counter() - tic)
    run_s = min(samples)
    rows.append(dict(method="mj_multiRay", channel="depth+id", size=size, batch=n, images_per_s=n / run_s, compile_s=0.0,
                     run_s=run_s, samples_s=samples, note="C ray caster, 1 thread, depth + geom id"))
  if "mujoco.Renderer" in args.methods:
    rows.extend(renderer_rows(args, size, n))
  for r in rows:
    print(f"{r['method']:>18} {r['channel']:>12} {size:>4} px  batch {r['batch']:>5}: {r['images_per_s']:>12,.0f} images/s  "
          f"{r['note']}", flush=True)
  return rows


_RENDERER = r"""
import json, sys, time
import numpy as np, mujoco
sys.path.insert(0, sys.argv[1])
import mjx_envs
from benchmarks.render_throughput import random_qpos, TASK
size, n, repeats = int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4])
env = mjx_envs.make(TASK, backend="native")
model = env.model
cam = mujoco.MjvCamera()
cam.type = mujoco.mjtCamera.mjCAMERA_FREE
pos, target = np.array(env.config.camera_pos), np.array(env.config.camera_target)
offset = pos - target
cam.lookat[:] = target
cam.distance = float(np.linalg.norm(offset))
# A free camera sits at lookat - distance * (cos el cos az, cos el sin az, sin el).
cam.azimuth = float(np.degrees(np.arctan2(-offset[1], -offset[0])))
cam.elevation = float(np.degrees(np.arcsin(-offset[2] / np.linalg.norm(offset))))
model.vis.global_.fovy = env.config.camera_fovy
r = mujoco.Renderer(model, size, size)
d = mujoco.MjData(model)
samples = []
for _ in range(repeats):
  tic = time.perf_counter()
  for q in random_qpos(model, n):
    d.qpos[:] = q
    mujoco.mj_kinematics(model, d)
    r.update_scene(d, camera=cam)
    r.disable_depth_rendering(); r.render()
    r.enable_depth_rendering(); r.render()
  samples.append(time.perf_counter() - tic)
print(json.dumps(samples))
"""


def renderer_rows(args, size, n):
  """mujoco.Renderer in a subprocess (the GL platform is fixed when mujoco is first imported)."""
  repo = str(pathlib.Path(__file__).resolve().parents[1])
  env = dict(os.environ, MUJOCO_GL="egl", PYOPENGL_PLATFORM="egl")
  run = subprocess.run([sys.executable, "-c", _RENDERER, repo, str(size), str(n), str(args.repeats)],
                       env=env, capture_output=True, text=True, timeout=600)
  if run.returncode:
    print(f"   mujoco.Renderer skipped: {run.stderr.strip().splitlines()[-1:]}", flush=True)
    return []
  samples = json.loads(run.stdout.strip().splitlines()[-1])
  run_s = min(samples)
  return [dict(method="mujoco.Renderer", channel="rgb+depth", size=size, batch=n, images_per_s=n / run_s, compile_s=0.0,
               run_s=run_s, samples_s=samples, note="OpenGL (EGL), rgb + depth, one image at a time")]


def _reference(rows, r):
  """images/s of `ours` at r's size and batch, for r's channel (depth for the depth + id methods)."""
  channel = r["channel"] if r["channel"] in CHANNELS else "depth"
  return next((o["images_per_s"] for o in rows if o["method"] == "ours" and o["channel"] == channel
               and o["size"] == r["size"] and o["batch"] == r["batch"]), None)


def main(argv=None):
  args = parse_args(argv)
  import mjx_envs

  mjx_envs.configure_cpu()  # before the first JAX computation (ignored by XLA off the CPU)
  import jax

  env = mjx_envs.make(TASK, backend="mjx")  # the MJX backend: its physics is the mjx-step reference
  device = jax.devices()[0]
  print(f"{TASK}: {env.model.ngeom} geoms; device {device.device_kind} ({device.platform}); "
        f"{os.cpu_count()} CPU cores", flush=True)
  rows = []
  for batch in args.batch:
    for size in args.sizes:
      rows.extend(device_rows(args, env, size, batch))
      write(args, device, rows)  # after every group: a run cut short keeps the rows it measured
  for size in args.sizes:
    rows.extend(host_rows(args, env, size))
  write(args, device, rows)
  print(f"\n{'method':>18} {'channel':>12} {'size':>5} {'batch':>6} {'images/s':>12} {'compile s':>9} {'ratio':>7}")
  for r in rows:
    ratio = "" if r["ratio"] is None else f"{r['ratio']:.3f}"
    print(f"{r['method']:>18} {r['channel']:>12} {r['size']:>5} {r['batch']:>6} {r['images_per_s']:>12,.0f} "
          f"{r['compile_s']:>9.1f} {ratio:>7}")


def write(args, device, rows):
  """Sets each row's ratios, then writes every row so far to --json (atomically)."""
  import jax
  import mujoco

  for r in rows:
    ours = _reference(rows, r)
    r["ratio"] = None if ours is None else r["images_per_s"] / ours
  for step in (r for r in rows if r["method"] == "mjx-step"):  # the physics step against the images
    step["ratio_by_size"] = {o["size"]: step["images_per_s"] / o["images_per_s"] for o in rows
                             if o["method"] == "ours" and o["channel"] == "depth" and o["batch"] == step["batch"]}
  if args.json:
    record = {
        "benchmark": "render_throughput",
        "argv": sys.argv,
        "meta": {"device": device.device_kind, "platform": device.platform, "cpu_count": os.cpu_count(),
                 "load_average": os.getloadavg(), "jax": jax.__version__, "mujoco": mujoco.__version__,
                 "python": platform.python_version(), "xla_flags": os.environ.get("XLA_FLAGS", ""),
                 "chunk": args.chunk},
        "rows": rows,
    }
    import atomicio  # pylint: disable=import-outside-toplevel

    atomicio.write_json(args.json, record, allow_nan=True)


if __name__ == "__main__":
  main()
