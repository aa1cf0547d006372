"""A fixed pinhole camera rendered by ray casting in JAX: depth, segmentation and RGB images.

    cam = camera.Camera.look_at(pos=(1.1, 0, 0.65), target=(0.45, 0, 0.05), width=64, height=64)
    poses = camera.geom_poses(mjx_model, qpos)          # any backend: kinematics from qpos
    images = camera.render(cam, mj_model, poses)       # {'depth', 'segmentation', 'rgb'}
    points = camera.unproject(cam, images['depth'])    # [H, W, 3] world-frame point cloud

`render` is a pure JAX function of the geoms' world poses, so it jits, vmaps over environments (and
nested sweep axes) and runs inside the training program on the GPU; on the native backend the same
code runs on the CPU after `geom_poses` (MJX kinematics from `qpos`). Each pixel casts one ray
through its centre and keeps the nearest hit among the visible geoms (planes, spheres, capsules,
ellipsoids, cylinders, boxes; meshes and height fields are rejected at trace time):

* ``depth``: [H, W] float32, metres **along the optical axis** (z-depth, as `mujoco.Renderer`'s
  depth), ``inf`` where the ray hits nothing. The distance along the ray is
  ``depth * norm(ray_directions(cam))``.
* ``segmentation``: [H, W] int32 geom id, -1 where nothing is hit.
* ``rgb``: [H, W, 3] uint8, the geom's ``rgba`` colour (alpha ignored) shaded by a headlight,
  ``rgb * (AMBIENT + (1 - AMBIENT) * max(0, cos))`` with the angle between the surface normal and
  the ray; black where nothing is hit. A simple flat-lit image, not MuJoCo's OpenGL renderer.

Which geoms are seen is `mj_ray`'s rule: geoms in an enabled `geomgroup` whose rgba (or material)
alpha is not 0 and whose body is not in `bodyexclude`. Tests compare every pixel against
`mujoco.mj_multiRay` on the same state.

Conventions. MuJoCo's camera frame (x right, y up, looking along -z; `cam_xmat` columns are those
axes in the world); `fovy` is the vertical field of view in degrees; square pixels; pixel (row i,
column j) is the ray through (j + 0.5, i + 0.5) with row 0 at the top, as in an image.
`intrinsics` is the OpenCV matrix K (u right, v down, focal length f = (H / 2) / tan(fovy / 2),
principal point (W / 2, H / 2)); `camera_points` gives points in the OpenCV optical frame (x right,
y down, z forward = depth) and `unproject` in the world frame.

Why our own ray caster: MJX's renderer (`mjx.render`, shipped with MuJoCo 4.1.0's MJX) is MuJoCo
Warp's, which needs the Warp implementation of the whole physics (`impl='warp'`), a camera in the
model and a render context made on the host for a fixed number of worlds, so it fits neither the
other backends nor a `BatchedEnv` whose size a sweep sets; benchmarks/render_throughput.py times it
beside this one on the same scene (its `warp` rows). `mjx.ray` casts one ray against every geom but has no
cylinders (the zone marker and the robot base are cylinders) and no normals. The scene's ~16
primitives make brute force (every ray against every geom) cheap: one fused elementwise program of
[pixels x geoms], with the shared camera origin moved into each geom's frame once.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Sequence

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from flax import struct
from mujoco import mjx

AMBIENT = 0.3
"""Share of a surface's colour lit regardless of its angle to the ray (see `render`)."""
VISIBLE_GROUPS = (1, 1, 1, 0, 0, 0)
"""MuJoCo's default visible geom groups (mjvOption.geomgroup): groups 0, 1 and 2."""

_T = mujoco.mjtGeom
_SUPPORTED = {
    int(_T.mjGEOM_PLANE), int(_T.mjGEOM_SPHERE), int(_T.mjGEOM_CAPSULE),
    int(_T.mjGEOM_ELLIPSOID), int(_T.mjGEOM_CYLINDER), int(_T.mjGEOM_BOX),
}


@dataclasses.dataclass(frozen=True)
class Camera:
  """A fixed pinhole camera (static: hashable, closed over by jitted code).

  Attributes:
    pos: (3,) world position of the optical centre [m].
    xmat: (9,) row-major world rotation of the camera frame (MuJoCo's `cam_xmat`: columns are the
      camera's x (right), y (up) and z (backwards) axes).
    fovy: vertical field of view [degrees].
    width, height: image size [pixels].
  """

  pos: tuple[float, float, float]
  xmat: tuple[float, ...]
  fovy: float = 45.0
  width: int = 64
  height: int = 64

  def __post_init__(self):
    if self.width < 1 or self.height < 1:
      raise ValueError(f"image size must be >= 1 x 1, got {self.width} x {self.height}")
    if not 0.0 < self.fovy < 180.0:
      raise ValueError(f"fovy must be in (0, 180) degrees, got {self.fovy}")
    rot = np.asarray(self.xmat, np.float64).reshape(3, 3)
    if len(self.pos) != 3 or not np.allclose(rot.T @ rot, np.eye(3), atol=1e-5):
      raise ValueError("Camera needs a 3-vector pos and a 9-element rotation matrix xmat")

  @classmethod
  def look_at(cls, pos, target, up=(0.0, 0.0, 1.0), fovy: float = 45.0, width: int = 64,
              height: int = 64) -> "Camera":
    """A camera at `pos` looking at `target`, its image's up as close to `up` as possible."""
    pos, target, up = (np.asarray(v, np.float64) for v in (pos, target, up))
    back = pos - target
    if np.linalg.norm(back) < 1e-9:
      raise ValueError("look_at: pos and target coincide")
    back /= np.linalg.norm(back)
    right = np.cross(up, back)
    if np.linalg.norm(right) < 1e-9:
      raise ValueError("look_at: the viewing direction is parallel to `up`")
    right /= np.linalg.norm(right)
    xmat = np.stack([right, np.cross(back, right), back], axis=1)
    return cls(tuple(map(float, pos)), tuple(map(float, xmat.ravel())), float(fovy), int(width),
               int(height))

  @classmethod
  def from_model(cls, model: mujoco.MjModel, name: str, width: int = 64,
                 height: int = 64) -> "Camera":
    """The model's camera `name`, which must be fixed in the world (on the world body)."""
    cid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, name)
    if cid < 0:
      names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_CAMERA, i) for i in range(model.ncam)]
      raise ValueError(f"no camera {name!r} in the model; cameras: {names}")
    if int(model.cam_bodyid[cid]) != 0 or int(model.cam_mode[cid]) != int(mujoco.mjtCamLight.mjCAMLIGHT_FIXED):
      raise ValueError(f"camera {name!r} moves with a body; only world-fixed cameras are supported")
    return cls(tuple(map(float, model.cam_pos0[cid])), tuple(map(float, model.cam_mat0[cid])),
               float(model.cam_fovy[cid]), int(width), int(height))

  @property
  def rotation(self) -> np.ndarray:
    """[3, 3] world-from-camera rotation (MuJoCo camera axes as columns)."""
    return np.asarray(self.xmat, np.float64).reshape(3, 3)

  @property
  def focal(self) -> float:
    """Focal length [pixels]."""
    return 0.5 * self.height / math.tan(math.radians(self.fovy) / 2)


def intrinsics(camera: Camera) -> np.ndarray:
  """[3, 3] float64 OpenCV intrinsic matrix K: (u, v, 1) ~ K (x, y, z) in the optical frame."""
  f = camera.focal
  return np.array([[f, 0.0, camera.width / 2], [0.0, f, camera.height / 2], [0.0, 0.0, 1.0]])


def ray_directions(camera: Camera) -> np.ndarray:
  """[H, W, 3] float64 world-frame ray direction of every pixel, scaled to unit z-depth (so the
  ray parameter of a hit is its depth along the optical axis)."""
  f = camera.focal
  u = (np.arange(camera.width) + 0.5 - camera.width / 2) / f
  v = (np.arange(camera.height) + 0.5 - camera.height / 2) / f
  x, y = np.meshgrid(u, -v)  # rows top to bottom: image v down is camera y up negated
  local = np.stack([x, y, -np.ones_like(x)], axis=-1)
  return local @ camera.rotation.T


def camera_points(camera: Camera, depth: jax.Array) -> jax.Array:
  """Depth [..., H, W] -> [..., H, W, 3] points in the OpenCV optical frame (x right, y down,
  z = depth forward). Pixels with infinite depth give infinite points (mask with
  `jnp.isfinite(depth)` or `segmentation >= 0`)."""
  f = camera.focal
  u = (jnp.arange(camera.width) + 0.5 - camera.width / 2) / f
  v = (jnp.arange(camera.height) + 0.5 - camera.height / 2) / f
  x, y = jnp.meshgrid(u, v)
  return jnp.stack([x * depth, y * depth, depth], axis=-1)


def unproject(camera: Camera, depth: jax.Array) -> jax.Array:
  """Depth [..., H, W] -> [..., H, W, 3] world-frame points of every pixel (see `camera_points`)."""
  directions = jnp.asarray(ray_directions(camera), jnp.float32)
  return jnp.asarray(camera.pos, jnp.float32) + depth[..., None] * directions


# ---- geom poses ----------------------------------------------------------------------------------
@struct.dataclass
class GeomPoses:
  """World poses of every geom: what `render` reads of a state (an `mjx.Data` or a host
  `mujoco.MjData` after `mj_kinematics` have the same two fields and serve as well).

  Attributes:
    geom_xpos: [ngeom, 3] positions.
    geom_xmat: [ngeom, 3, 3] (or [ngeom, 9], row-major) rotations.
  """

  geom_xpos: jax.Array
  geom_xmat: jax.Array


def geom_poses(model: mjx.Model, qpos: jax.Array) -> GeomPoses:
  """The geom poses of `qpos` by MJX forward kinematics, for states that carry none (the native
  backend's) or stale ones (after `mjx.step` they are those before the last integration)."""
  data = mjx.make_data(model).replace(qpos=jnp.asarray(qpos, jnp.float32))
  data = mjx.kinematics(model, data)
  return GeomPoses(data.geom_xpos, data.geom_xmat)


# ---- ray-geom intersections ------------------------------------------------------------------------
# Each takes the geom's size [G, 1, 3], the ray origin [G, 1, 3] and directions [G, P, 3] in the
# geom's local frame and returns the ray parameter t [G, P] of the nearest hit with t >= 0 (inf
# where none), following MuJoCo's engine_ray.c (a camera inside a solid sees its far side).
def _dot(a, b):
  return jnp.sum(a * b, axis=-1)


def _quadratic(a, b, c):
  """Smallest root >= 0 of a t^2 + 2 b t + c = 0 (inf if none)."""
  det = b * b - a * c
  sq = jnp.sqrt(jnp.maximum(det, 0.0))
  a = jnp.where(jnp.abs(a) < mujoco.mjMINVAL, mujoco.mjMINVAL, a)
  t0, t1 = (-b - sq) / a, (-b + sq) / a
  ok = det >= mujoco.mjMINVAL
  t = jnp.where(t0 >= 0, t0, jnp.where(t1 >= 0, t1, jnp.inf))
  return jnp.where(ok, t, jnp.inf)


def _safe_div(num, den):
  den = jnp.where(jnp.abs(den) < mujoco.mjMINVAL, jnp.where(den < 0, -mujoco.mjMINVAL, mujoco.mjMINVAL), den)
  return num / den


def _ray_plane(size, pnt, vec):
  t = -_safe_div(pnt[..., 2], vec[..., 2])
  hit = pnt[..., :2] + t[..., None] * vec[..., :2]
  inside = jnp.all((size[..., :2] <= 0) | (jnp.abs(hit) <= size[..., :2]), axis=-1)
  return jnp.where((vec[..., 2] <= -mujoco.mjMINVAL) & (t >= 0) & inside, t, jnp.inf)


def _ray_sphere(size, pnt, vec):
  r = size[..., 0]
  return _quadratic(_dot(vec, vec), _dot(vec, pnt), _dot(pnt, pnt) - r * r)


def _ray_ellipsoid(size, pnt, vec):
  s = 1.0 / jnp.square(size)
  return _quadratic(_dot(s * vec, vec), _dot(s * vec, pnt), _dot(s * pnt, pnt) - 1.0)


def _ray_side(size, pnt, vec):
  """The round side of a z-axis cylinder of radius size[0], |z| <= size[1]."""
  r, h = size[..., 0], size[..., 1]
  t = _quadratic(_dot(vec[..., :2], vec[..., :2]), _dot(vec[..., :2], pnt[..., :2]),
                 _dot(pnt[..., :2], pnt[..., :2]) - r * r)
  return jnp.where(jnp.abs(pnt[..., 2] + t * vec[..., 2]) <= h, t, jnp.inf)


def _ray_capsule(size, pnt, vec):
  r, h = size[..., 0], size[..., 1]
  t = _ray_side(size, pnt, vec)
  for sign in (1.0, -1.0):  # hemispherical caps centred at z = +-h
    centre = jnp.zeros_like(size).at[..., 2].set(sign * h)
    dif = pnt - centre
    a, b, c = _dot(vec, vec), _dot(vec, dif), _dot(dif, dif) - r * r
    det = b * b - a * c
    sq = jnp.sqrt(jnp.maximum(det, 0.0))
    for root in ((-b - sq) / a, (-b + sq) / a):
      on_cap = sign * (pnt[..., 2] + root * vec[..., 2]) >= h
      t = jnp.where((det >= mujoco.mjMINVAL) & (root >= 0) & on_cap & (root < t), root, t)
  return t


def _ray_cylinder(size, pnt, vec):
  r, h = size[..., 0], size[..., 1]
  t = _ray_side(size, pnt, vec)
  for sign in (1.0, -1.0):  # flat caps at z = +-h
    cap = _safe_div(sign * h - pnt[..., 2], vec[..., 2])
    hit = pnt[..., :2] + cap[..., None] * vec[..., :2]
    ok = (cap >= 0) & (_dot(hit, hit) <= r * r) & (cap < t)
    t = jnp.where(ok, cap, t)
  return t


def _ray_box(size, pnt, vec):
  t = jnp.inf
  for axis in range(3):
    others = [a for a in range(3) if a != axis]
    for sign in (1.0, -1.0):
      face = _safe_div(sign * size[..., axis] - pnt[..., axis], vec[..., axis])
      hit = pnt[..., others] + face[..., None] * vec[..., others]
      ok = (face >= 0) & jnp.all(jnp.abs(hit) <= size[..., others], axis=-1)
      t = jnp.minimum(t, jnp.where(ok, face, jnp.inf))
  return t


_INTERSECT = {
    int(_T.mjGEOM_PLANE): _ray_plane,
    int(_T.mjGEOM_SPHERE): _ray_sphere,
    int(_T.mjGEOM_CAPSULE): _ray_capsule,
    int(_T.mjGEOM_ELLIPSOID): _ray_ellipsoid,
    int(_T.mjGEOM_CYLINDER): _ray_cylinder,
    int(_T.mjGEOM_BOX): _ray_box,
}


def _local_normal(gtype, size, q):
  """Outward surface normal (geom frame, unnormalised) at the local hit point q; all [P, ...]."""
  z = jnp.zeros_like(q[..., 0])
  axis_pt = jnp.stack([z, z, jnp.clip(q[..., 2], -size[..., 1], size[..., 1])], -1)
  radial = jnp.stack([q[..., 0], q[..., 1], z], -1)
  on_cap = jnp.abs(q[..., 2]) - size[..., 1] > jnp.linalg.norm(q[..., :2], axis=-1) - size[..., 0]
  cap = jnp.stack([z, z, jnp.sign(q[..., 2])], -1)
  face = jnp.argmax(jnp.abs(q) - size, axis=-1)
  box = jax.nn.one_hot(face, 3) * jnp.sign(q)
  plane = jnp.stack([z, z, z + 1.0], -1)
  candidates = {
      int(_T.mjGEOM_PLANE): plane,
      int(_T.mjGEOM_SPHERE): q,
      int(_T.mjGEOM_CAPSULE): q - axis_pt,
      int(_T.mjGEOM_ELLIPSOID): q / jnp.square(size),
      int(_T.mjGEOM_CYLINDER): jnp.where(on_cap[..., None], cap, radial),
      int(_T.mjGEOM_BOX): box,
  }
  normal = plane
  for kind, n in candidates.items():
    normal = jnp.where((gtype == kind)[..., None], n, normal)
  return normal


def visible_geoms(model, geomgroup: Sequence[int] = VISIBLE_GROUPS,
                  bodyexclude: Sequence[int] = ()) -> np.ndarray:
  """Ids of the geoms a ray can hit (mj_ray's rule; see the module docstring)."""
  group = np.asarray(geomgroup, bool)
  if group.shape != (mujoco.mjNGROUP,):
    raise ValueError(f"geomgroup needs {mujoco.mjNGROUP} entries, got {len(group)}")
  matid = np.asarray(model.geom_matid)
  alpha = np.asarray(model.geom_rgba)[:, 3].copy()
  if model.nmat:  # a geom with a material takes the material's alpha (as mj_ray)
    has_mat = matid >= 0
    alpha[has_mat] = np.asarray(model.mat_rgba)[matid[has_mat], 3]
  keep = group[np.clip(np.asarray(model.geom_group), 0, mujoco.mjNGROUP - 1)] & (alpha != 0)
  keep &= ~np.isin(np.asarray(model.geom_bodyid), np.asarray(bodyexclude, int))
  return np.flatnonzero(keep)


def render(
    camera: Camera,
    model: mujoco.MjModel | mjx.Model,
    data,
    geomgroup: Sequence[int] = VISIBLE_GROUPS,
    bodyexclude: Sequence[int] = (),
) -> dict[str, jax.Array]:
  """Renders one image of the scene (vmap it over environments).

  Args:
    camera: the camera.
    model: the scene's `mujoco.MjModel` (or its `mjx.Model`, closed over, not traced): geom types,
      sizes, colours and groups are read as constants.
    data: any state with `geom_xpos` [ngeom, 3] and `geom_xmat` [ngeom, 3, 3]: `GeomPoses`
      (`geom_poses(mjx_model, qpos)` for any backend), an `mjx.Data` or a `mujoco.MjData`.
    geomgroup: which of MuJoCo's 6 geom groups are visible (default: 0, 1, 2, MuJoCo's default).
    bodyexclude: ids of bodies whose geoms are not seen.

  Returns:
    {'depth': [H, W] float32 z-depth [m] (inf: no hit), 'segmentation': [H, W] int32 geom id (-1:
    no hit), 'rgb': [H, W, 3] uint8}.
  """
  geoms = visible_geoms(model, geomgroup, bodyexclude)
  types = np.asarray(model.geom_type)[geoms]
  unsupported = sorted(set(types.tolist()) - _SUPPORTED)
  if unsupported:
    names = [mujoco.mjtGeom(t).name for t in unsupported]
    raise ValueError(f"camera.render supports primitive geoms only; the model has {names}")
  h, w = camera.height, camera.width
  if geoms.size == 0:  # nothing can be hit
    return {
        "depth": jnp.full((h, w), jnp.inf, jnp.float32),
        "segmentation": jnp.full((h, w), -1, jnp.int32),
        "rgb": jnp.zeros((h, w, 3), jnp.uint8),
    }
  sizes = jnp.asarray(np.asarray(model.geom_size)[geoms], jnp.float32)
  rgba = jnp.asarray(np.asarray(model.geom_rgba)[geoms], jnp.float32)
  dirs = jnp.asarray(ray_directions(camera).reshape(-1, 3), jnp.float32)  # [P, 3] world
  origin = jnp.asarray(camera.pos, jnp.float32)

  xpos = jnp.asarray(data.geom_xpos)[geoms]                    # [G, 3]
  xmat = jnp.asarray(data.geom_xmat)[geoms].reshape(-1, 3, 3)  # [G, 3, 3]
  local_origin = jnp.einsum("gji,gj->gi", xmat, origin - xpos)  # R^T (o - x), once per geom

  # Every ray against every geom, grouped by type (static): t [G, P], geoms in `order`.
  dists, order = [], []
  for kind, intersect in _INTERSECT.items():
    sel = np.flatnonzero(types == kind)
    if sel.size:
      local_dirs = jnp.einsum("gji,pj->gpi", xmat[sel], dirs)  # [g, P, 3]
      dists.append(intersect(sizes[sel][:, None, :], local_origin[sel][:, None, :], local_dirs))
      order.append(sel)
  order = np.concatenate(order)
  dist = jnp.concatenate(dists, axis=0)
  nearest = jnp.asarray(order)[jnp.argmin(dist, axis=0)]     # [P] index into `geoms`
  depth = jnp.min(dist, axis=0)
  hit = jnp.isfinite(depth)

  # Shading: the hit geom's normal at the hit point, against the ray (a headlight).
  point = origin + jnp.where(hit, depth, 0.0)[:, None] * dirs  # [P, 3] world
  rot = xmat[nearest]                                          # [P, 3, 3]
  q = jnp.einsum("pji,pj->pi", rot, point - xpos[nearest])
  normal = jnp.einsum("pij,pj->pi", rot, _local_normal(jnp.asarray(types)[nearest], sizes[nearest], q))
  cos = -_dot(normal, dirs) / (jnp.linalg.norm(normal, axis=-1) * jnp.linalg.norm(dirs, axis=-1)
                               + 1e-12)
  light = AMBIENT + (1.0 - AMBIENT) * jnp.clip(cos, 0.0, 1.0)
  colour = jnp.where(hit[:, None], rgba[nearest, :3] * light[:, None], 0.0)
  rgb = jnp.round(jnp.clip(colour, 0.0, 1.0) * 255.0).astype(jnp.uint8)
  segmentation = jnp.where(hit, jnp.asarray(geoms, jnp.int32)[nearest], -1)
  return {
      "depth": depth.reshape(h, w),
      "segmentation": segmentation.reshape(h, w),
      "rgb": rgb.reshape(h, w, 3),
  }
