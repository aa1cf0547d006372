"""Grasp and push primitives of Boularias §4, executed by the Panda in native MuJoCo.

How the hand follows its path: the `scripted.CartesianController` (damped least squares on the
TCP's Jacobian, gripper pointing down, a wrist yaw) turns each waypoint into joint velocities for
the arm's `intvelocity` actuators, 10 physics steps of 5 ms per control step. The approach
direction is vertical (top-down) for every action; the wrist yaw sets the fingers' closing axis.
A descent is *guarded*, like the paper's compliant motions: it stops when a fingertip pad touches
something (touch sensor > 1 N) or the TCP stops making progress. Between actions the arm is put
back kinematically at its home pose, out of the camera's way (the paper's trajectory planning and
the time spent moving are outside the experiment).

  grasp: above the contact point with the fingers open to the opening (to 2 mm), guarded descent
    to 3 cm below the object's top (at least 1.2 cm above the table); if the descent is blocked
    more than 1 cm above that depth the grasp is abandoned, else close and lift 15 cm. Reward 1 iff an
    object rose by more than 8 cm; a lifted object is then removed (parked off the table).
  push: fingers closed, above the point behind the object (opposite the pushing direction),
    guarded descent to half the object's height; if blocked, the push is abandoned
    (`Executor.push_descended` is False; the fingers may have moved what they landed on).
    Otherwise the hand moves `PUSH_DISTANCE` along the support surface. Reward 0.
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np

from clutter.scene import PARK, ClutterScene
from mjx_envs import panda, scripted

CONTROL_SUBSTEPS = 10
PUSH_DISTANCE = 0.10  # [m]
LIFT = 0.15  # [m]
LIFTED = 0.08  # [m] rise of an object that counts as lifted
# [m] a grasp whose guarded descent stops this far above its goal depth is abandoned: a finger
# landed on the object or a neighbour, and closing there would pinch a few mm of an edge, which
# MuJoCo's soft contacts can lift but a real hand would not (Boularias §8: neither object can be
# grasped until one is pushed away).
BLOCKED_ABOVE = 0.01
PAD_HALF_DEPTH = 0.0085  # closed pads' half thickness along the pushing direction
_STATE_SPEC = (mujoco.mjtState.mjSTATE_FULLPHYSICS.value | mujoco.mjtState.mjSTATE_WARMSTART.value
               | mujoco.mjtState.mjSTATE_CTRL.value)


@dataclasses.dataclass(frozen=True)
class Grasp:
  """Top-down grasp: contact point (x, y, top z), closing-axis angle [rad] from world x,
  opening [m] between the fingertips."""

  point: tuple[float, float, float]
  closing_angle: float
  opening: float = 2 * panda.FINGER_OPEN


@dataclasses.dataclass(frozen=True)
class Push:
  """Push of the object at `point` (x, y, top z) along `angle` [rad] from world x, starting
  `reach` [m] behind the point (the object's extent opposite the push)."""

  point: tuple[float, float, float]
  angle: float
  reach: float


class Executor:
  """Runs primitives on a ClutterScene's native MjData."""

  def __init__(self, scene: ClutterScene, max_speed: float = 0.6):
    self.scene = scene
    self.model = scene.model
    self.data = mujoco.MjData(self.model)
    self.controller = scripted.CartesianController(self.model, max_speed=max_speed)
    self.sensors = panda.SensorIndex(self.model)
    self.removed = np.zeros(len(scene.objects), bool)
    self.push_descended = False  # the last push's guarded descent reached its height

  # -- state -----------------------------------------------------------------------------------

  def reset(self, qpos=None) -> None:
    qpos = self.scene.initial_qpos() if qpos is None else qpos
    mujoco.mj_resetData(self.model, self.data)
    self.data.qpos[:] = qpos
    self.removed[:] = False
    self.home_arm()

  def state(self) -> np.ndarray:
    """Everything needed to continue bit-identically: MuJoCo's full physics state with the
    solver's warm start and the controls (mj_getState), then the removed flags."""
    spec = _STATE_SPEC
    out = np.empty(mujoco.mj_stateSize(self.model, spec))
    mujoco.mj_getState(self.model, self.data, out, spec)
    return np.concatenate([out, self.removed.astype(float)])

  def set_state(self, state: np.ndarray) -> None:
    n = mujoco.mj_stateSize(self.model, _STATE_SPEC)
    mujoco.mj_resetData(self.model, self.data)
    mujoco.mj_setState(self.model, self.data, np.asarray(state[:n], float), _STATE_SPEC)
    self.removed[:] = state[n:] > 0.5
    mujoco.mj_forward(self.model, self.data)

  def home_arm(self, settle_steps: int = 100) -> None:
    """Puts the arm at home (fingers open), then lets the objects settle."""
    d = self.data
    d.qpos[:7] = panda.HOME_QPOS
    d.qpos[7:9] = panda.FINGER_OPEN
    d.qvel[:9] = 0.0
    d.act[:7] = panda.HOME_QPOS
    d.ctrl[:7] = 0.0
    d.ctrl[7:9] = panda.FINGER_OPEN
    for _ in range(settle_steps):
      mujoco.mj_step(self.model, d)

  def object_positions(self) -> np.ndarray:
    return self.data.xpos[self.scene.object_bodies].copy()

  def on_table(self) -> np.ndarray:
    """[n] bool: objects not removed."""
    return ~self.removed

  # -- motion ----------------------------------------------------------------------------------

  def _tcp(self) -> np.ndarray:
    return self.controller.tcp(self.data.qpos)

  def _step(self, target, yaw, finger) -> None:
    act = self.controller.action(self.data.qpos.copy(), np.asarray(target, float), yaw)
    self.data.ctrl[:7] = act * panda.JOINT_VELOCITY_LIMIT
    self.data.ctrl[7:9] = finger
    for _ in range(CONTROL_SUBSTEPS):
      mujoco.mj_step(self.model, self.data)

  def _move(self, target, yaw, finger, steps, tol=0.01, guarded=False) -> bool:
    """Moves the TCP toward target for at most `steps` control steps; returns True if reached.
    Guarded: stops early on pad contact or no progress."""
    last = np.inf
    for i in range(steps):
      err = np.linalg.norm(self._tcp() - target)
      if err < tol:
        return True
      if guarded:
        touch = (self.sensors(self.data.sensordata, "left_pad_touch")[0]
                 + self.sensors(self.data.sensordata, "right_pad_touch")[0])
        if touch > 1.0 or (i > 3 and last - err < 5e-4):
          return False
      last = err
      self._step(target, yaw, finger)
    return np.linalg.norm(self._tcp() - target) < tol

  def _hold(self, yaw, finger, steps) -> None:
    target = self._tcp()
    for _ in range(steps):
      self._step(target, yaw, finger)

  # -- primitives ------------------------------------------------------------------------------

  def grasp(self, g: Grasp) -> float:
    x, y, top = g.point
    yaw = g.closing_angle - np.pi / 2  # at yaw 0 the fingers close along world y
    finger = float(np.clip(g.opening / 2, 0.0, panda.FINGER_OPEN))
    start = self.object_positions()
    self._move(np.array([x, y, top + 0.10]), yaw, finger, 80, tol=0.002)
    goal = np.array([x, y, max(0.012, top - 0.03)])
    self._move(goal, yaw, finger, 60, tol=0.002, guarded=True)
    if self._tcp()[2] > goal[2] + BLOCKED_ABOVE:  # a finger landed on something: abandon
      self._move(self._tcp() + [0, 0, 0.1], yaw, finger, 20, tol=0.01)
      self.home_arm()
      return 0.0
    self._hold(yaw, 0.0, 15)
    tcp = self._tcp()
    self._move(tcp + [0, 0, LIFT], yaw, 0.0, 40, tol=0.01)
    rise = self.object_positions()[:, 2] - start[:, 2]
    lifted = (rise > LIFTED) & ~self.removed
    for i in np.where(lifted)[0]:
      self._park(i)
    self.home_arm()
    return float(lifted.any())

  def push(self, p: Push) -> float:
    x, y, top = p.point
    u = np.array([np.cos(p.angle), np.sin(p.angle), 0.0])
    height = float(np.clip(top / 2, 0.012, 0.03))
    start = np.array([x, y, 0.0]) - u * (p.reach + PAD_HALF_DEPTH + 0.006)
    self._move(start + [0, 0, top + 0.08], p.angle, 0.0, 60, tol=0.01)
    self.push_descended = self._move(start + [0, 0, height], p.angle, 0.0, 60, tol=0.006,
                                     guarded=True)
    if self.push_descended:
      self.controller.max_speed, speed = 0.2, self.controller.max_speed
      self._move(start + u * PUSH_DISTANCE + [0, 0, height], p.angle, 0.0, 40, tol=0.005)
      self.controller.max_speed = speed
    self._move(self._tcp() + [0, 0, 0.1], p.angle, 0.0, 20, tol=0.01)
    self.home_arm()
    return 0.0

  def _park(self, i: int) -> None:
    adr = self.scene.object_qpos[i]
    self.data.qpos[adr:adr + 3] = PARK + [0.3 * i, 0, 0]
    self.data.qpos[adr + 3:adr + 7] = (1, 0, 0, 0)
    dof = self.model.jnt_dofadr[self.model.body_jntadr[self.scene.object_bodies[i]]]
    self.data.qvel[dof:dof + 6] = 0.0
    self.removed[i] = True
    mujoco.mj_forward(self.model, self.data)
