"""Helpers shared by every task: grasp detection, zone tests, placements and the common reward terms.

All are pure functions of arrays so that they jit, vmap, and read the same on every backend.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
import numpy as np


def in_zone(pos_xy: jax.Array, center_xy: jax.Array, radius: float) -> jax.Array:
  """[..., 2] positions inside the disc of `radius` around `center_xy` -> [...] bool.

  A zone is a disc on the table: a cube is "in the zone" when its centre's (x, y) is, whatever its
  height (a cube lifted straight up has not left the zone).
  """
  return jnp.linalg.norm(pos_xy - center_xy, axis=-1) <= radius


def in_box(pos_xy: jax.Array, low, high) -> jax.Array:
  """[..., 2] positions inside the axis-aligned box [low, high] (x, y) -> [...] bool."""
  low, high = jnp.asarray(low), jnp.asarray(high)
  return jnp.all((pos_xy >= low) & (pos_xy <= high), axis=-1)


def first_time(event: jax.Array, happened_before: jax.Array) -> tuple[jax.Array, jax.Array]:
  """Once-only events (thesis eq. 3.11's "exits zone for the first time").

  Args:
    event: [...] bool, the condition now (e.g. each cube outside the zone).
    happened_before: [...] bool, whether it already held at an earlier step of the episode.

  Returns:
    ([...] bool events that hold for the first time now, [...] bool updated record).
  """
  return event & ~happened_before, event | happened_before


def grasped(left_contact: jax.Array, right_contact: jax.Array, gripper_closed: jax.Array) -> jax.Array:
  """A cube is grasped when both fingertip pads touch it and the gripper is commanded closed."""
  return (left_contact > 0) & (right_contact > 0) & gripper_closed


def moving(velocity: jax.Array, threshold: float) -> jax.Array:
  """'v != 0' of thesis eqs 3.3, 3.7, 3.9, read as a speed above a small threshold [m/s]."""
  return jnp.linalg.norm(velocity, axis=-1) > threshold


def gripper_to_cube_reward(distance: jax.Array) -> jax.Array:
  """Thesis eq. 3.14 without its scale alpha: 1 / (100 d + 1), growing as the gripper nears."""
  return 1.0 / (100.0 * distance + 1.0)


def good_grasp(
    grasped_: jax.Array,
    left_pad: jax.Array,
    right_pad: jax.Array,
    area_points: jax.Array,
    tolerance: float,
) -> jax.Array:
  """A grasp "within the grasping zones" (thesis eq. 3.18): grasped, with the two fingertip pads on
  the two points of one pair of grasp areas (either pad on either point), each within `tolerance`.

  Args:
    grasped_: [] bool.
    left_pad, right_pad: [3] pad positions.
    area_points: [n_pairs, 2, 3] grasp-area points, the two of each pair on opposite faces.
    tolerance: [m] largest pad-to-point distance.

  Returns:
    [] bool.
  """
  d_left = jnp.linalg.norm(area_points - left_pad, axis=-1)    # [n_pairs, 2]
  d_right = jnp.linalg.norm(area_points - right_pad, axis=-1)  # [n_pairs, 2]
  straight = (d_left[:, 0] <= tolerance) & (d_right[:, 1] <= tolerance)
  swapped = (d_left[:, 1] <= tolerance) & (d_right[:, 0] <= tolerance)
  return grasped_ & jnp.any(straight | swapped)


def face_centers(pos: jax.Array, quat: jax.Array, half_size: float,
                 axes: tuple[int, ...]) -> jax.Array:
  """World positions of a cube's face centres, the two faces normal to each local axis in `axes`.

  Args:
    pos: [3] cube centre; quat: [4] its orientation (w, x, y, z).
    axes: local axes (0 = x, 1 = y, 2 = z), one pair of opposite faces each.

  Returns:
    [len(axes), 2, 3]: for each axis the (+, -) face centres.
  """
  rot = quat_to_mat(quat)
  normals = rot[:, jnp.asarray(axes)].T  # [n, 3]: world direction of each local axis
  return pos + half_size * jnp.stack([normals, -normals], axis=1)


def yaw_quat(yaw: jax.Array) -> jax.Array:
  """Quaternion (w, x, y, z) of a rotation by `yaw` about the vertical axis."""
  return jnp.stack([jnp.cos(yaw / 2), jnp.zeros_like(yaw), jnp.zeros_like(yaw), jnp.sin(yaw / 2)], -1)


def quat_to_mat(quat: jax.Array) -> jax.Array:
  """[..., 4] unit quaternions (w, x, y, z) -> [..., 3, 3] rotation matrices."""
  w, x, y, z = jnp.moveaxis(quat, -1, 0)
  return jnp.stack([
      jnp.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
      jnp.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
      jnp.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
  ], -2)


def quat_mul(a: jax.Array, b: jax.Array) -> jax.Array:
  """Hamilton product a * b of [..., 4] quaternions (w, x, y, z)."""
  aw, ax, ay, az = jnp.moveaxis(a, -1, 0)
  bw, bx, by, bz = jnp.moveaxis(b, -1, 0)
  return jnp.stack([
      aw * bw - ax * bx - ay * by - az * bz,
      aw * bx + ax * bw + ay * bz - az * by,
      aw * by - ax * bz + ay * bw + az * bx,
      aw * bz + ax * by - ay * bx + az * bw,
  ], -1)


def quat_conj(q: jax.Array) -> jax.Array:
  """Conjugate (the inverse of a unit quaternion) of [..., 4] quaternions (w, x, y, z)."""
  return q * jnp.array([1.0, -1.0, -1.0, -1.0])


def relative_pose(frame_pos, frame_quat, pos, quat) -> tuple[jax.Array, jax.Array]:
  """The pose (pos [3], quat [4]) expressed in the frame (frame_pos [3], frame_quat [4])."""
  rel_pos = quat_to_mat(frame_quat).T @ (pos - frame_pos)
  return rel_pos, quat_mul(quat_conj(frame_quat), quat)


def compose_pose(frame_pos, frame_quat, rel_pos, rel_quat) -> tuple[jax.Array, jax.Array]:
  """World pose of a pose (rel_pos, rel_quat) given in the frame (frame_pos, frame_quat)."""
  pos = frame_pos + quat_to_mat(frame_quat) @ rel_pos
  quat = quat_mul(frame_quat, rel_quat)
  return pos, quat / jnp.linalg.norm(quat)


def axis_angle_quat(axis: jax.Array, angle: jax.Array) -> jax.Array:
  """Quaternion (w, x, y, z) of a rotation by `angle` about the unit `axis` [3]."""
  return jnp.concatenate([jnp.cos(angle / 2)[None], jnp.sin(angle / 2) * axis])


def site_pose_fn(model: mujoco.MjModel, site: str):
  """Forward kinematics of one site from `qpos` alone, as MuJoCo's `mj_kinematics` computes it.

  Built once from the model's constants (body and site offsets, hinge and slide joints on the
  chain to the world), it needs no physics state beyond `qpos`, so it is exact on every backend
  (the `framepos` sensors are computed before the last substep's integration).

  Returns:
    `pose(qpos [nq]) -> (pos [3], quat [4])` of the site in the world frame.
  """
  sid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, site)
  if sid < 0:
    raise ValueError(f"no site {site!r} in the model")
  chain, body = [], int(model.site_bodyid[sid])
  while body != 0:
    chain.append(body)
    body = int(model.body_parentid[body])
  links = []
  for b in reversed(chain):
    joints = []
    for j in range(model.body_jntadr[b], model.body_jntadr[b] + model.body_jntnum[b]):
      kind = int(model.jnt_type[j])
      if kind not in (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE)):
        raise ValueError(f"site_pose_fn supports hinge and slide joints only (joint {j})")
      adr = int(model.jnt_qposadr[j])
      joints.append((kind == int(mujoco.mjtJoint.mjJNT_HINGE), adr, float(model.qpos0[adr]),
                     np.array(model.jnt_axis[j]), np.array(model.jnt_pos[j])))
    links.append((np.array(model.body_pos[b]), np.array(model.body_quat[b]), joints))
  site_pos, site_quat = np.array(model.site_pos[sid]), np.array(model.site_quat[sid])

  def pose(qpos: jax.Array) -> tuple[jax.Array, jax.Array]:
    pos, quat = jnp.zeros(3), jnp.array([1.0, 0.0, 0.0, 0.0])
    for body_pos, body_quat, joints in links:
      pos = pos + quat_to_mat(quat) @ body_pos
      quat = quat_mul(quat, body_quat)
      for hinge, adr, q0, axis, anchor in joints:
        if hinge:  # rotate about the anchor: keep the anchor's world position fixed
          world_anchor = pos + quat_to_mat(quat) @ anchor
          quat = quat_mul(quat, axis_angle_quat(jnp.asarray(axis), qpos[adr] - q0))
          quat = quat / jnp.linalg.norm(quat)
          pos = world_anchor - quat_to_mat(quat) @ anchor
        else:
          pos = pos + quat_to_mat(quat) @ axis * (qpos[adr] - q0)
    return pos + quat_to_mat(quat) @ site_pos, quat_mul(quat, site_quat)

  return pose


def frame_sensors_fn(model: mujoco.MjModel):
  """The model's frame sensors (world-frame `framepos` / `framequat` of a site or a free body)
  computed from `qpos` alone, as MuJoCo's sensor stage computes them at that qpos.

  MuJoCo evaluates sensors in mj_forward, before mj_step integrates, so after a control step
  `sensordata` holds the positions of the state one physics step before the final one (on every
  backend). This recomputes them at the final qpos: sites by `site_pose_fn` (hinge and slide
  chains), a free body from its free joint's qpos (its inertial frame for objtype "body", as
  MuJoCo's xipos / xiquat). No other sensor is touched: forces, touch and contacts stay those of the
  last physics step.

  Returns:
    `update(qpos [nq], sensordata [nsensordata]) -> sensordata` with the frame sensors replaced.

  Raises:
    ValueError: a frame sensor relative to another frame, or of an object kind not listed above.
  """
  kinds = (int(mujoco.mjtSensor.mjSENS_FRAMEPOS), int(mujoco.mjtSensor.mjSENS_FRAMEQUAT))
  free = int(mujoco.mjtJoint.mjJNT_FREE)
  site_poses, readers = {}, []
  for i in range(model.nsensor):
    kind, objtype, objid = int(model.sensor_type[i]), int(model.sensor_objtype[i]), int(model.sensor_objid[i])
    if kind not in kinds:
      continue
    name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_SENSOR, i) or f"#{i}"
    adr, is_pos = int(model.sensor_adr[i]), kind == kinds[0]
    if int(model.sensor_refid[i]) >= 0:
      raise ValueError(f"frame sensor {name!r}: only world-frame sensors are supported")
    if objtype == int(mujoco.mjtObj.mjOBJ_SITE):
      site = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_SITE, objid)
      pose = site_poses.setdefault(site, site_pose_fn(model, site))
      read = lambda qpos, pose=pose, k=int(not is_pos): pose(qpos)[k]
    elif objtype in (int(mujoco.mjtObj.mjOBJ_BODY), int(mujoco.mjtObj.mjOBJ_XBODY)):
      j = int(model.body_jntadr[objid])
      if (int(model.body_jntnum[objid]) != 1 or int(model.jnt_type[j]) != free
          or int(model.body_parentid[objid]) != 0):
        raise ValueError(f"frame sensor {name!r}: a body must hang from the world by a free joint")
      q = int(model.jnt_qposadr[j])
      inertial = objtype == int(mujoco.mjtObj.mjOBJ_BODY)
      ipos = np.array(model.body_ipos[objid]) if inertial else np.zeros(3)
      iquat = np.array(model.body_iquat[objid]) if inertial else np.array([1.0, 0.0, 0.0, 0.0])

      def read(qpos, q=q, ipos=ipos, iquat=iquat, is_pos=is_pos):
        quat = qpos[q + 3:q + 7] / jnp.linalg.norm(qpos[q + 3:q + 7])
        return qpos[q:q + 3] + quat_to_mat(quat) @ ipos if is_pos else quat_mul(quat, iquat)
    else:
      raise ValueError(f"frame sensor {name!r}: objtype {objtype} is not supported (site or body)")
    readers.append((adr, read))

  def update(qpos: jax.Array, sensordata: jax.Array) -> jax.Array:
    for adr, read in readers:
      value = read(qpos)
      sensordata = sensordata.at[adr:adr + value.shape[0]].set(value.astype(sensordata.dtype))
    return sensordata

  return update


# ---- random layouts ------------------------------------------------------------------------------
def uniform_in_box(low, high):
  """A draw function for `sample_separated`: points uniform in the box [low, high]."""
  low, high = jnp.asarray(low, jnp.float32), jnp.asarray(high, jnp.float32)
  return lambda key, n: jax.random.uniform(key, (n, 2), minval=low, maxval=high)


def uniform_in_annulus(center, r_min: float, r_max: float):
  """A draw function for `sample_separated`: points uniform (by area) in the annulus
  r_min <= |p - center| <= r_max (a disc when r_min = 0)."""
  center = jnp.asarray(center, jnp.float32)

  def draw(key, n):
    r_key, a_key = jax.random.split(key)
    r = jnp.sqrt(jax.random.uniform(r_key, (n,), minval=r_min**2, maxval=r_max**2))
    angle = jax.random.uniform(a_key, (n,), minval=-jnp.pi, maxval=jnp.pi)
    return center + r[:, None] * jnp.stack([jnp.cos(angle), jnp.sin(angle)], -1)

  return draw


def sample_separated(
    key: jax.Array,
    draws,
    min_distance: float,
    fixed: jax.Array | None = None,
    tries: int = 64,
    attempts: int = 8,
) -> jax.Array:
  """Points, one per draw function of `draws`, with pairwise distance >= `min_distance` and at least
  `min_distance` from every point of `fixed` [m, 2].

  Sequential rejection sampling with `tries` candidates per point, repeated for `attempts`
  independent layouts side by side; the first valid layout is kept (jit- and vmap-friendly: no
  data-dependent loop). Only if none is valid (a region too small for the points) the layout with
  the largest smallest distance is kept; the task configs leave room enough that tests never see it.

  Args:
    key: PRNG key.
    draws: sequence of `draw(key, tries) -> [tries, 2]` candidate generators (`uniform_in_box`,
      `uniform_in_annulus`), one per point, placed in this order.
    min_distance: [m] smallest distance between points (choose it above the objects' footprint
      diameter: 2 sqrt(2) h for cubes of half-size h at any yaw).
    fixed: optional [m, 2] points already placed.

  Returns:
    [len(draws), 2] positions.
  """
  n = len(draws)
  fixed = jnp.zeros((0, 2), jnp.float32) if fixed is None else jnp.asarray(fixed, jnp.float32)
  fixed = fixed.reshape(-1, 2)

  def layout(key):
    placed = jnp.concatenate([fixed, jnp.full((n, 2), 1e3, jnp.float32)])  # far: never constrains
    nearest = jnp.inf
    for i, (k, draw) in enumerate(zip(jax.random.split(key, n), draws)):
      cands = draw(k, tries)
      dist = jnp.linalg.norm(cands[:, None, :] - placed[None, :, :], axis=-1).min(axis=1)
      ok = dist >= min_distance
      best = jnp.where(jnp.any(ok), jnp.argmax(ok), jnp.argmax(dist))
      placed = placed.at[fixed.shape[0] + i].set(cands[best])
      nearest = jnp.minimum(nearest, dist[best])
    return placed[fixed.shape[0]:], nearest

  layouts, nearest = jax.vmap(layout)(jax.random.split(key, attempts))
  valid = nearest >= min_distance
  return layouts[jnp.where(jnp.any(valid), jnp.argmax(valid), jnp.argmax(nearest))]


def sample_separated_xy(
    key: jax.Array,
    n: int,
    low: jax.Array,
    high: jax.Array,
    min_distance: float,
    tries: int = 64,
) -> jax.Array:
  """`n` points uniform in the box [low, high] with pairwise distance >= `min_distance` -> [n, 2].

  (`sample_separated` with `n` box draws.)
  """
  return sample_separated(key, [uniform_in_box(low, high)] * n, min_distance, tries=tries)
