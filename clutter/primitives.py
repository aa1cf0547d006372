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
    `abandon_blocked` (the default): the descent is slow (`GUARDED_SPEED`) and checked at every
    physics step, so it stops within half a millimetre of the first touch; there the arm holds
    still, the fingers keep the opening they were pressed to, and the hand lifts away straight up
    (`_lift_off`): a blocked grasp leaves the objects where they were, as a compliant hand that
    meets an obstacle does. Without it (the world before issue #36) the descent ran at full speed
    and was checked every control step (50 ms, up to 3 cm of travel): a finger landed with a
    kick of over 100 N, was pressed shut, and sprang back into the object on the way up, which
    sent a pipe rolling by 2-5 cm.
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
# [m/s] the hand's speed in a guarded grasp descent (`abandon_blocked`): 0.5 mm per 5 ms physics
# step, the distance it travels past the first touch before it stops.
GUARDED_SPEED = 0.1
TOUCH = 1.0  # [N] pad force that stops a guarded descent
PAD_HALF_DEPTH = 0.0085  # closed pads' half thickness along the pushing direction
# What mj_step reads (time, qpos, qvel, act, controls and applied forces, the solver's warm start).
_STATE_SPEC = mujoco.mjtState.mjSTATE_INTEGRATION.value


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

  def __init__(self, scene: ClutterScene, max_speed: float = 0.6, abandon_blocked: bool = True):
    """`abandon_blocked`: a grasp whose guarded descent meets an obstacle stops there and lifts
    away without moving it (the module docstring); False: the grasp before issue #36."""
    self.scene = scene
    self.abandon_blocked = bool(abandon_blocked)
    self.model = scene.model
    self.data = mujoco.MjData(self.model)
    self.controller = scripted.CartesianController(self.model, max_speed=max_speed)
    self.sensors = panda.SensorIndex(self.model)
    self.removed = np.zeros(len(scene.objects), bool)
    self.push_descended = False  # the last push's guarded descent reached its height
    self.grasp_blocked = False  # the last grasp's guarded descent was blocked: it was abandoned
    # The integration state before the last mj_step (None: the data were last brought up to date
    # by mj_forward). MuJoCo leaves an mj_step's derived quantities (body and geom poses, sensors)
    # at the step's start, one step behind qpos, and the camera and the object positions read them:
    # a restore must step from here again, not mj_forward the state after it.
    self._before_step: np.ndarray | None = None

  # -- state -----------------------------------------------------------------------------------

  def reset(self, qpos=None) -> None:
    qpos = self.scene.initial_qpos() if qpos is None else qpos
    mujoco.mj_resetData(self.model, self.data)
    self.data.qpos[:] = qpos
    self.removed[:] = False
    self.home_arm()

  def state(self) -> np.ndarray:
    """Everything needed to continue bit-identically, the derived quantities that the camera and
    `object_positions` read included: a flag (1: replay the last physics step, 0: mj_forward),
    MuJoCo's integration state (mj_getState, mjSTATE_INTEGRATION) before the last mj_step (flag 1)
    or now (flag 0), then the removed flags."""
    replay = self._before_step is not None
    if replay and self.data.time != self._before_step[0] + self.model.opt.timestep:
      raise RuntimeError("the data were stepped past `_physics_steps` (an mj_step of its own): the "
                         "state before the last step is unknown; step through _physics_steps")
    physics = self._before_step if replay else self._physics_state()
    return np.concatenate([[float(replay)], physics, self.removed.astype(float)])

  def set_state(self, state: np.ndarray) -> None:
    """Restores a `state()`, bit for bit (the data's derived quantities included)."""
    n = mujoco.mj_stateSize(self.model, _STATE_SPEC)
    state = np.asarray(state, float)
    if state.shape != (1 + n + len(self.removed),):
      raise ValueError(f"state must have shape [{1 + n + len(self.removed)}] (flag, mjSTATE_INTEGRATION "
                       f"of this scene, {len(self.removed)} removed flags), got {list(state.shape)}: "
                       "it is another scene's, or was saved by an older version")
    mujoco.mj_resetData(self.model, self.data)
    mujoco.mj_setState(self.model, self.data, state[1:1 + n], _STATE_SPEC)
    self.removed[:] = state[1 + n:] > 0.5
    if state[0] > 0.5:
      self._physics_steps(1)
    else:
      mujoco.mj_forward(self.model, self.data)
      self._before_step = None

  def _physics_state(self) -> np.ndarray:
    out = np.empty(mujoco.mj_stateSize(self.model, _STATE_SPEC))
    mujoco.mj_getState(self.model, self.data, out, _STATE_SPEC)
    return out

  def _physics_steps(self, steps: int) -> None:
    """`steps` mj_steps, the state before the last one kept for `state`."""
    for i in range(steps):
      if i == steps - 1:
        self._before_step = self._physics_state()
      mujoco.mj_step(self.model, self.data)

  def home_arm(self, settle_steps: int = 100) -> None:
    """Puts the arm at home (fingers open), then lets the objects settle."""
    d = self.data
    d.qpos[:7] = panda.HOME_QPOS
    d.qpos[7:9] = panda.FINGER_OPEN
    d.qvel[:9] = 0.0
    d.act[:7] = panda.HOME_QPOS
    d.ctrl[:7] = 0.0
    d.ctrl[7:9] = panda.FINGER_OPEN
    self._before_step = None  # qpos written: the derived quantities are stale until a step
    self._physics_steps(settle_steps)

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
    self._physics_steps(CONTROL_SUBSTEPS)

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

  def _touch(self) -> float:
    """[N] the fingertip pads' summed touch force."""
    return float(self.sensors(self.data.sensordata, "left_pad_touch")[0]
                 + self.sensors(self.data.sensordata, "right_pad_touch")[0])

  def _guarded_descent(self, target, yaw, finger, steps, tol) -> bool:
    """Moves the TCP toward `target` at `GUARDED_SPEED`, checking the pads at every physics step;
    at the first touch (> `TOUCH`) or when the TCP stops making progress, the arm stops where it
    is: its servos' targets are set to the joints' positions, so it no longer presses on what it
    met. Returns True if the target was reached."""
    speed, self.controller.max_speed = self.controller.max_speed, GUARDED_SPEED
    d, last, reached = self.data, np.inf, False
    for i in range(steps):
      err = np.linalg.norm(self._tcp() - target)
      if err < tol:
        reached = True
        break
      if i > 3 and last - err < 5e-4:
        break
      last = err
      d.ctrl[:7] = (self.controller.action(d.qpos.copy(), np.asarray(target, float), yaw)
                    * panda.JOINT_VELOCITY_LIMIT)
      d.ctrl[7:9] = finger
      touched = False
      for _ in range(CONTROL_SUBSTEPS):
        self._physics_steps(1)
        if self._touch() > TOUCH:
          touched = True
          break
      if touched:
        break
    self.controller.max_speed = speed
    d.act[:7] = d.qpos[:7]
    d.ctrl[:7] = 0.0
    return reached

  def _lift_off(self, yaw) -> None:
    """Straight up 10 cm at `GUARDED_SPEED` with the fingers held at the opening they have (a
    finger pressed shut by what it landed on does not spring back into it), then home."""
    finger = self.data.qpos[7:9].copy()
    target = self._tcp() + [0, 0, 0.1]
    speed, self.controller.max_speed = self.controller.max_speed, GUARDED_SPEED
    for _ in range(25):
      if np.linalg.norm(self._tcp() - target) < 0.01:
        break
      self._step(target, yaw, finger)
    self.controller.max_speed = speed
    self.home_arm()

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
    self.grasp_blocked = False
    if self.abandon_blocked:
      self._guarded_descent(goal, yaw, finger, 60, tol=0.002)
      if self._tcp()[2] > goal[2] + BLOCKED_ABOVE:  # a finger landed on something: abandon
        self.grasp_blocked = True
        self._lift_off(yaw)
        return 0.0
    else:
      self._move(goal, yaw, finger, 60, tol=0.002, guarded=True)
      if self._tcp()[2] > goal[2] + BLOCKED_ABOVE:
        self.grasp_blocked = True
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
    self._before_step = None
