"""Scripted (non-learned) policies: a Cartesian controller and waypoint scripts on top of it.

They read only `qpos` (and the task's object positions) of a state, so they drive any backend, and
they compute Jacobians with native MuJoCo on the task's `MjModel`. Used by tests to show that a
task's success criterion can fire, and by the video script.
"""

from __future__ import annotations

from typing import Callable

import mujoco
import numpy as np

from mjx_envs import panda

# Gripper pointing straight down; the hand's fingers along the world y axis at yaw 0.
_DOWN = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])


def _yaw(angle: float) -> np.ndarray:
  c, s = np.cos(angle), np.sin(angle)
  return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


class CartesianController:
  """Damped-least-squares resolved-rate control of the TCP to a position, pointing down."""

  def __init__(self, model: mujoco.MjModel, gain: float = 8.0, damping: float = 1e-2,
               max_speed: float | None = None):
    """`max_speed` [m/s], if given, caps the commanded TCP speed (keeps the path straight where
    otherwise joint-velocity clipping would bend it)."""
    self.model = model
    self.data = mujoco.MjData(model)
    self.site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "tcp")
    self.gain = gain
    self.damping = damping
    self.max_speed = max_speed

  def tcp(self, qpos: np.ndarray) -> np.ndarray:
    self.data.qpos[:] = qpos
    mujoco.mj_kinematics(self.model, self.data)
    return self.data.site_xpos[self.site].copy()

  def action(self, qpos: np.ndarray, target: np.ndarray, yaw: float = 0.0) -> np.ndarray:
    """[7] joint-velocity action in [-1, 1] moving the TCP toward `target` [3]."""
    self.data.qpos[:] = qpos
    mujoco.mj_kinematics(self.model, self.data)
    mujoco.mj_comPos(self.model, self.data)
    jacp = np.zeros((3, self.model.nv))
    jacr = np.zeros((3, self.model.nv))
    mujoco.mj_jacSite(self.model, self.data, jacp, jacr, self.site)
    jac = np.vstack([jacp, jacr])[:, :7]
    pos_err = target - self.data.site_xpos[self.site]
    rot = self.data.site_xmat[self.site].reshape(3, 3)
    desired = _yaw(yaw) @ _DOWN
    rot_err_mat = desired @ rot.T
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, rot_err_mat.reshape(-1))
    rot_err = np.zeros(3)
    mujoco.mju_quat2Vel(rot_err, quat, 1.0)
    linear = self.gain * pos_err
    if self.max_speed is not None:
      linear *= min(1.0, self.max_speed / max(np.linalg.norm(linear), 1e-9))
    twist = np.concatenate([linear, 0.5 * self.gain * rot_err])
    qdot = jac.T @ np.linalg.solve(jac @ jac.T + self.damping * np.eye(6), twist)
    return np.clip(qdot / panda.JOINT_VELOCITY_LIMIT, -1.0, 1.0)


def waypoint_action(
    controller: CartesianController,
    qpos: np.ndarray,
    target: np.ndarray,
    close: bool,
    yaw: float = 0.0,
) -> np.ndarray:
  """[8] action: move toward `target`, gripper closed (`close`) or open."""
  return np.concatenate([controller.action(qpos, target, yaw), [1.0 if close else -1.0]])


class PickAndCarry:
  """Approach a cube from above, grasp it, lift it, and carry it to `carry_to` (a script).

  Phases by control step: above (hover 0.1 m over the cube), descend, close, (optionally) lift straight
  up for `lift_steps`, then lift and carry. The hand is turned by `yaw_offset` from the cube's yaw
  (pi/2: the pads close on the cube's local +-x faces instead of +-y).
  """

  def __init__(self, model: mujoco.MjModel, carry_to: np.ndarray, lift: float = 0.1,
               steps=(14, 12, 6), yaw_offset: float = 0.0, lift_steps: int = 0):
    self.controller = CartesianController(model)
    self.carry_to = np.asarray(carry_to, float)
    self.lift = lift
    self.steps = tuple(steps) + (lift_steps,)
    self.yaw_offset = yaw_offset
    self.t = 0
    self.cube = None

  def __call__(self, qpos: np.ndarray, cube_pos: np.ndarray, cube_yaw: float = 0.0) -> np.ndarray:
    above, descend, close, lift = np.cumsum(self.steps)
    if self.cube is None:
      self.cube = np.asarray(cube_pos, float).copy()
    t, self.t = self.t, self.t + 1
    yaw = cube_yaw + self.yaw_offset
    if t < above:
      return waypoint_action(self.controller, qpos, self.cube + [0, 0, self.lift], False, yaw)
    if t < descend:
      return waypoint_action(self.controller, qpos, self.cube + [0, 0, 0.005], False, yaw)
    if t < close:
      return waypoint_action(self.controller, qpos, self.cube + [0, 0, 0.005], True, yaw)
    if t < lift:  # straight up first: the held cube sweeps past nothing at table height
      return waypoint_action(self.controller, qpos, self.cube + [0, 0, self.lift], True, yaw)
    target = np.array([self.carry_to[0], self.carry_to[1], self.cube[2] + self.lift])
    return waypoint_action(self.controller, qpos, target, True, yaw)


# Half the depth of a closed fingertip pair along the pushing direction (pad box half-size in x).
_PAD_HALF_DEPTH = 0.0085


class SlideToTarget:
  """Push a cube along the table into a target (a script for `slide_cube_to_target`).

  Phases: approach, gripper closed, the point behind the cube on the line from the target through
  the cube's start, at `height` above the table (the TCP moves on a straight line, never over the
  cube); once within `tolerance` of it, push through to where the cube's centre reaches the
  target. The closed fingers face the pushing direction.
  """

  def __init__(self, model: mujoco.MjModel, target: np.ndarray, half_size: float = 0.025,
               height: float = 0.022, standoff: float = 0.02, tolerance: float = 0.015,
               approach_speed: float = 1.5, push_speed: float = 0.6):
    self.controller = CartesianController(model)
    self.target = np.asarray(target, float)[:2]
    self.reach = half_size + _PAD_HALF_DEPTH  # TCP to cube centre while pushing
    self.height, self.standoff, self.tolerance = height, standoff, tolerance
    self.approach_speed, self.push_speed = approach_speed, push_speed
    self.start = None
    self.pushing = False

  def __call__(self, qpos: np.ndarray, cube_pos: np.ndarray) -> np.ndarray:
    if self.start is None:
      self.start = np.asarray(cube_pos, float)[:2].copy()
    u = self.target - self.start
    u /= np.linalg.norm(u)
    yaw = float(np.arctan2(u[1], u[0]))
    behind = np.append(self.start - u * (self.reach + self.standoff), self.height)
    if not self.pushing and np.linalg.norm(self.controller.tcp(qpos) - behind) < self.tolerance:
      self.pushing = True
    if self.pushing:
      self.controller.max_speed = self.push_speed
      goal = np.append(self.target - u * self.reach, self.height)
    else:
      self.controller.max_speed = self.approach_speed
      goal = behind
    return waypoint_action(self.controller, qpos, goal, True, yaw)


class GraspAndExtract(PickAndCarry):
  """Grasp a cube and carry it out of a zone (a script for the extraction tasks).

  `PickAndCarry` to the point `margin` beyond the zone's edge in `direction` (x, y) from the zone
  centre, with the hand turned by `yaw_offset` from the cube's yaw.
  """

  def __init__(self, model: mujoco.MjModel, zone_center, zone_radius: float, direction=(0.0, 1.0),
               margin: float = 0.08, yaw_offset: float = 0.0, lift: float = 0.1, steps=(14, 12, 6)):
    u = np.asarray(direction, float) / np.linalg.norm(direction)
    carry_to = np.asarray(zone_center, float)[:2] + u * (zone_radius + margin)
    super().__init__(model, carry_to, lift=lift, steps=steps, yaw_offset=yaw_offset)


# Distance [m] from the TCP axis to the outer face of an open finger's pad (0.04 m opening + the pad).
_OPEN_FINGER_REACH = 0.053


def clear_direction(start: np.ndarray, obstacles: np.ndarray, length: float = 0.2,
                    n_directions: int = 32) -> np.ndarray:
  """The unit (x, y) direction from `start` [2] whose straight path of `length` [m] passes farthest
  from every obstacle centre in `obstacles` [n, 2] (the widest way out of a formation)."""
  angles = np.linspace(-np.pi, np.pi, n_directions, endpoint=False)
  directions = np.stack([np.cos(angles), np.sin(angles)], -1)  # [K, 2]
  rel = np.asarray(obstacles, float)[None] - np.asarray(start, float)[:2]  # [1, n, 2]
  along = np.clip((rel * directions[:, None]).sum(-1), 0.0, length)  # [K, n]
  gap = np.linalg.norm(rel - along[..., None] * directions[:, None], axis=-1).min(-1)
  return directions[int(np.argmax(gap))]


def finger_clear_yaw_offset(cube_xy: np.ndarray, cube_yaw_: float, obstacles: np.ndarray) -> float:
  """0 or pi/2: the hand yaw offset from the cube's yaw that leaves the open fingers (which close along
  the hand's y axis) farthest from the obstacle centres [n, 2]."""
  if len(obstacles) == 0:
    return 0.0

  def clearance(offset):
    yaw = cube_yaw_ + offset
    side = _OPEN_FINGER_REACH * np.array([-np.sin(yaw), np.cos(yaw)])
    fingers = np.stack([cube_xy + side, cube_xy - side])
    return np.linalg.norm(fingers[:, None] - np.asarray(obstacles)[None], axis=-1).min()

  return max((0.0, np.pi / 2), key=clearance)


def free_spot(obstacles: np.ndarray, low, high, margin: float = 0.05, resolution: float = 0.01) -> np.ndarray:
  """The (x, y) point of the box [low + margin, high - margin] farthest from every obstacle centre."""
  low, high = np.asarray(low, float) + margin, np.asarray(high, float) - margin
  xs, ys = np.arange(low[0], high[0] + 1e-9, resolution), np.arange(low[1], high[1] + 1e-9, resolution)
  grid = np.stack(np.meshgrid(xs, ys, indexing="ij"), -1).reshape(-1, 2)
  distance = np.linalg.norm(grid[:, None] - np.asarray(obstacles)[None], axis=-1).min(-1)
  return grid[int(np.argmax(distance))]


def cube_yaw(quat: np.ndarray) -> float:
  """Yaw [rad] of a cube's (w, x, y, z) orientation about the vertical (cube resting on a face)."""
  w, x, y, z = np.asarray(quat, float)
  return float(np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)))


def task_policy(env) -> Callable[..., np.ndarray]:
  """A scripted policy for one episode of `env` (make a new one per episode): state -> [8] action.

  Grasp extraction and extraction with improved grasping: `GraspAndExtract` out of the zone
  (the hand turned by 90 degrees where the one grasp-area pair is on the cube's +-x faces); slide
  cube to target: `SlideToTarget`; extraction with distractors: `GraspAndExtract` of the target along
  the straight way out that passes farthest from every distractor (`clear_direction`), the hand turned
  where that leaves the open fingers more room (`finger_clear_yaw_offset`); object isolation: the
  target grasped the same way and carried (lifted over the others) to the point of the work area
  farthest from every distractor (`free_spot`), which isolates it. Reads the unbatched `State`'s qpos,
  cube poses and info.

  Raises:
    ValueError: for a task with no script here.
  """
  from mjx_envs.tasks import distractors, extraction, isolation, slide  # pylint: disable=import-outside-toplevel

  script = None

  def cube(state):
    quat = np.asarray(env.cube_quat(state.data, 0))
    return np.asarray(state.data.qpos), np.asarray(env.cube_pos(state.data, 0)), cube_yaw(quat)

  if isinstance(env, extraction.ExtractionTask):
    axes = getattr(env.config, "grasp_area_axes", None)
    yaw_offset = np.pi / 2 if axes == (0,) else 0.0

    def act(state):
      nonlocal script
      if script is None:
        center = np.asarray(state.info["zone_center"])
        script = GraspAndExtract(env.model, center, env.config.zone_radius, yaw_offset=yaw_offset)
      return script(*cube(state))

    return act
  if isinstance(env, (distractors.ExtractionWithDistractors, isolation.ObjectIsolation)):

    def act(state):
      nonlocal script
      if script is None:
        _, target, yaw = cube(state)
        others = np.asarray(env.distractor_positions(state.data))[:, :2]
        offset = finger_clear_yaw_offset(target[:2], yaw, others)
        if isinstance(env, isolation.ObjectIsolation):
          c = env.config
          spot = free_spot(others, c.work_area_low, c.work_area_high)
          script = PickAndCarry(env.model, spot, yaw_offset=offset, lift_steps=8)
        else:
          center = np.asarray(state.info["zone_center"])
          script = GraspAndExtract(env.model, center, env.config.zone_radius,
                                   direction=clear_direction(target[:2], others), yaw_offset=offset)
      return script(*cube(state))

    return act
  if isinstance(env, slide.SlideCubeToTarget):
    pusher = SlideToTarget(env.model, target=np.asarray(env.config.target_center))
    return lambda state: pusher(*cube(state)[:2])
  raise ValueError(
      f"no scripted policy for {type(env).__name__}: scripts exist for grasp_extraction, "
      "extraction_grasp_areas_1pair/2pairs, the extraction_distractors tasks, object_isolation and "
      "slide_cube_to_target")
