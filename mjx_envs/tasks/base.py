"""The Panda task base: the thesis's action mode and the observation of its Table 3.1.

A task subclass only says what its scene holds (`scene`), how an episode starts (`initial_objects`),
what it observes beyond the robot (`task_observation`), and how a transition is scored
(`evaluate`). Stepping reads as a list of stages:

    action -> controls -> physics (n_substeps) -> frame sensors at the final qpos -> grasp
           -> reward terms & flags -> observation -> done

Sensors. MuJoCo evaluates `sensordata` before a physics step integrates, so after the last substep
the position sensors would describe the state one substep earlier (the TCP up to ~9 mm, a pushed
cube ~8 mm behind at 5 ms; benchmarks/timestep_study.py). Every step therefore recomputes the frame
sensors (`framepos` / `framequat`: TCP, pads, cubes) from the final qpos (`common.frame_sensors_fn`,
forward kinematics, the same on every backend and without another mj_forward); forces, touch and
contact sensors stay those of the last substep. A control step ends with its final state's poses.

Actions are [8] vectors (another shape is a ValueError), clipped to [-1, 1]. A NaN entry (a diverged
policy) is simulated as 0, and the transition ends the episode (terminated, not truncated) with
reward 0 and the flag `invalid_action` = 1 in the metrics, on every backend alike; so a bad action
neither poisons the physics state nor passes unnoticed.

Observation modes (`obs_mode`): "state" is Table 3.1 (robot part, then the task's low-dimensional
state); "vision" is the robot part, then an image of a fixed camera (`mjx_envs.camera`) flattened in
[H, W, C] order, replacing the task's state (the thesis's vision-based state-space, §3.2/§3.3): the
channels named by `image_channels`, in that order, are 'rgb' (3, in [0, 1]), 'depth' (1, z-depth
in metres, clipped to `depth_far`, which also stands for "nothing hit") and 'segmentation' (one
0/1 mask per cube of the scene, in cube order). `image_shape` is (H, W, C) of that block, so
observation = [robot (32) | image (H * W * C)]; `observation_size` counts both.

The grasp stage writes `info['grasped']` ([n_cubes] bool), which every task reads:

* physical grasping (default, `attach=False`): a cube is grasped while both fingertip pads touch it
  and the gripper is commanded closed (`common.grasped`); it is held by friction alone.
* the thesis's simplified "fake grasp" (`attach=True`, §3.1): once a cube is grasped as above it is
  attached to the hand until the gripper is commanded open (RLBench's semantics: contact is needed
  to attach, not to stay attached). While attached, after every physics step the cube's free joint
  is set to the pose it had relative to the TCP when it was attached (`info['attach_offset']`, pos and
  quat in the TCP frame), its linear velocity to its displacement over the control period and its
  angular velocity to zero, and its `_pos`/`_quat` sensors to that pose. Only `qpos`, `qvel` and
  `sensordata` are read and written, so it works on every backend. The TCP pose comes from forward
  kinematics of `qpos` (`common.site_pose_fn`), as the frame sensors do.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import jax
import jax.numpy as jnp
import mujoco
from mujoco import mjx

from mjx_envs import camera, panda
from mjx_envs.core import Env, State, check_action
from mjx_envs.options import require
from mjx_envs.physics import BACKEND_NAMES, make_physics, resolve_backend
from mjx_envs.tasks.common import (compose_pose, frame_sensors_fn, grasped, relative_pose,
                                   site_pose_fn, yaw_quat)


@dataclasses.dataclass(frozen=True)
class PandaTaskConfig:
  """Options every Panda task has."""

  episode_length: int = 60
  """Control steps per episode before time-limit truncation."""
  timestep: float = 0.005
  """Physics time step [s]."""
  n_substeps: int = 10
  """Physics steps per control step (control period = timestep * n_substeps; 0.05 s as RLBench)."""
  solver_iterations: int = 6
  """Constraint solver iterations (MJX cost grows with these)."""
  ls_iterations: int = 8
  """Line-search iterations of the solver."""
  backend: str = "auto"
  """Physics backend: 'mjx' (MJX-JAX in the jitted program), 'warp' (MJX's MuJoCo Warp in the jitted
  program; the fast GPU path, needs warp-lang), 'native' (MuJoCo's C engine on all CPU cores via a
  batched host callback; the fast CPU path) or 'auto' ('warp' on a GPU with warp-lang, else 'mjx').
  See mjx_envs.physics; `env.config.backend` holds the resolved name."""
  contacts_per_world: int | None = None
  """warp backend: contacts budgeted per world (env) in MuJoCo Warp's shared contact buffer; None:
  the scene's budget (`contact_budget`, docs/tasks.md). An overflow ends the episode with
  metrics['physics_overflow'] = 1."""
  constraints_per_world: int | None = None
  """warp backend: constraint rows per world (njmax); None: the scene's budget (`contact_budget`)."""
  max_worlds: int = 1
  """warp backend: worlds (envs x runs) stepped in one program, which the shared contact buffer is sized
  for (`BatchedEnv` checks its own count; the PPO sweep sets it)."""
  velocity_threshold: float = 0.01
  """Speed [m/s] above which a body counts as moving ('v != 0' in thesis eqs 3.3, 3.7, 3.9)."""
  attach: bool = False
  """The thesis's simplified grasp: a grasped cube is locked to the hand until the gripper opens
  (see the module docstring). Off: grasping is physical (friction)."""
  reward_scales: dict[str, float] = dataclasses.field(default_factory=dict)
  """Scale of each named reward term; the reward is the scaled sum."""
  obs_mode: str = "state"
  """'state' (thesis Table 3.1) or 'vision' (robot part + camera image; see the module docstring)."""
  image_channels: tuple[str, ...] = ("rgb", "depth", "segmentation")
  """With obs_mode='vision': the image's channels, from 'rgb', 'depth', 'segmentation'."""
  image_size: tuple[int, int] = (64, 64)
  """With obs_mode='vision': (height, width) [pixels]."""
  camera_pos: tuple[float, float, float] = (1.1, -0.35, 0.6)
  """With obs_mode='vision': the fixed camera's position [m] (in front of the robot, to its right)."""
  camera_target: tuple[float, float, float] = (0.42, 0.0, 0.18)
  """With obs_mode='vision': the point the camera looks at [m] (above the work zone)."""
  camera_fovy: float = 50.0
  """With obs_mode='vision': vertical field of view [degrees]."""
  depth_far: float = 2.0
  """With obs_mode='vision': depths beyond this [m] (and rays that hit nothing) read as this."""

  def validate(self) -> None:
    """Raises ValueError naming the first option out of range (their types: `mjx_envs.options`)."""
    positive = lambda x: x > 0
    require(self, "episode_length", lambda x: x >= 1, ">= 1")
    require(self, "timestep", positive, "> 0")
    for name in ("n_substeps", "solver_iterations", "ls_iterations"):
      require(self, name, lambda x: x >= 1, ">= 1")
    require(self, "backend", lambda x: x in BACKEND_NAMES, f"one of {list(BACKEND_NAMES)}")
    for name in ("contacts_per_world", "constraints_per_world"):
      require(self, name, lambda x: x is None or x >= 1, "None (the scene's budget) or >= 1")
    require(self, "max_worlds", lambda x: x >= 1, ">= 1")
    require(self, "velocity_threshold", lambda x: x >= 0, ">= 0")
    require(self, "reward_scales", lambda x: all(math.isfinite(v) for v in x.values()), "finite scales")
    require(self, "obs_mode", lambda x: x in OBS_MODES, f"one of {OBS_MODES}")
    require(self, "image_channels", lambda x: x and set(x) <= set(IMAGE_CHANNELS) and len(set(x)) == len(x),
            f"distinct names from {IMAGE_CHANNELS}")
    require(self, "image_size", lambda x: len(x) == 2 and min(x) >= 1, "(height, width), each >= 1")
    require(self, "camera_fovy", lambda x: 0 < x < 180, "in (0, 180) degrees")
    require(self, "depth_far", positive, "> 0")


def contact_budget(n_cubes: int) -> tuple[int, int]:
  """(contacts, constraint rows) per world that the warp backend's buffers hold for a scene of
  `n_cubes` cubes.

  Measured (benchmarks/contact_budget.py, docs/tasks.md "Contact budget"): a cube resting on the table
  makes 4 contacts, a scripted grasp 12 in all for one cube, and a world never had more than 4 per
  cube + 8. The budget is 16 + 8 per cube (twice what a cube touching the table and a neighbour, or
  both pads, needs), and 4 rows per contact (the pyramidal cone of condim 3: 2 (condim - 1)) plus 32
  for joint limits.
  """
  contacts = 16 + 8 * n_cubes
  return contacts, 4 * contacts + 32


OBS_MODES = ("state", "vision")
IMAGE_CHANNELS = ("rgb", "depth", "segmentation")




class PandaTask(Env):
  """Franka Panda on a table; action in [-1, 1]^8 (7 joint velocities, 1 binary gripper)."""

  def __init__(self, config: PandaTaskConfig):
    config.validate()
    self.config = config
    cubes, markers = self.scene()
    self.cubes = cubes
    self.model = panda.build_scene(
        cubes, markers, timestep=config.timestep,
        solver_iterations=config.solver_iterations, ls_iterations=config.ls_iterations,
    )
    contacts, rows = contact_budget(len(cubes))
    config = dataclasses.replace(
        config, backend=resolve_backend(config.backend),
        contacts_per_world=contacts if config.contacts_per_world is None else config.contacts_per_world,
        constraints_per_world=rows if config.constraints_per_world is None else config.constraints_per_world,
    )
    self.config = config
    self.physics = make_physics(config.backend, self.model, config.n_substeps, config.contacts_per_world,
                                config.constraints_per_world, config.max_worlds)
    self._setup_camera(config)
    self.sensor = panda.SensorIndex(self.model)
    self.tcp_pose = site_pose_fn(self.model, "tcp")  # qpos -> TCP (pos, quat), exact
    self.frame_sensors = frame_sensors_fn(self.model)  # (qpos, sensordata) -> sensordata
    self._velocity_scale = jnp.asarray(panda.JOINT_VELOCITY_LIMIT, jnp.float32)
    self._reward_scales = dict(config.reward_scales)
    # Resolve the reward terms and the observation once (one trace), so that a scale naming no
    # term is caught at construction.
    terms, obs = jax.eval_shape(self._probe, jax.random.key(0))
    unknown = sorted(set(self._reward_scales) - set(terms))
    if unknown:
      raise ValueError(f"reward_scales name unknown term(s) {unknown}; terms: {sorted(terms)}")
    self._observation_size = int(obs.shape[-1])

  # ---- what a task defines ----------------------------------------------------------------------
  def scene(self) -> tuple[tuple[panda.Cube, ...], tuple[panda.Marker, ...]]:
    raise NotImplementedError

  def initial_objects(self, key: jax.Array) -> tuple[jax.Array, dict[str, Any]]:
    """[n_cubes, 7] cube poses (pos, quat) at the episode's start, and the task's initial info."""
    raise NotImplementedError

  def task_observation(self, data: Any, info: dict[str, Any]) -> jax.Array:
    raise NotImplementedError

  def evaluate(
      self, prev: Any, data: Any, info: dict[str, Any]
  ) -> tuple[dict[str, jax.Array], dict[str, jax.Array], dict[str, Any]]:
    """Scores the transition prev -> data.

    Returns:
      (reward terms, unscaled, by name; flags incl. `success` and optionally `failure`, [] bool;
       the updated info).
    """
    raise NotImplementedError

  # ---- the Env API --------------------------------------------------------------------------------
  @property
  def observation_size(self) -> int:
    return self._observation_size

  @property
  def image_shape(self) -> tuple[int, int, int] | None:
    return self._image_shape

  @property
  def action_size(self) -> int:
    return 8

  @property
  def episode_length(self) -> int:
    return self.config.episode_length

  def reset(self, key: jax.Array) -> State:
    data, info = self.reset_physics(key)
    terms, flags, info = self._evaluate_reset((data, info))
    metrics = {name: jnp.zeros(()) for name in terms}
    metrics.update({name: jnp.zeros(()) for name in flags})
    metrics["physics_unstable"] = jnp.zeros(())
    metrics["physics_overflow"] = jnp.zeros(())
    metrics["invalid_action"] = jnp.zeros(())
    zero = jnp.zeros(())
    return State(data, self.observation(data, info), zero, zero, zero, metrics, info)

  def step(self, state: State, action: jax.Array) -> State:
    check_action(action, self.action_size)
    # A NaN action (a diverged policy) is simulated as 0 and ends the episode, flagged
    # `invalid_action`, with reward 0: the same on every backend (MJX would carry NaN into the state,
    # MuJoCo's C engine would zero every control and go on).
    nan_action = jnp.any(jnp.isnan(action))
    ctrl = self.controls(jnp.clip(jnp.where(jnp.isnan(action), 0.0, action), -1.0, 1.0))
    data = self.physics.step(state.data, ctrl)
    data = data.replace(sensordata=self.frame_sensors(data.qpos, data.sensordata))  # module doc
    info = dict(state.info, step=state.info["step"] + 1)
    data, info = self.grasp_stage(state.data, data, info)
    terms, flags, info = self.evaluate(state.data, data, info)
    reward = sum(self._reward_scales.get(k, 1.0) * v for k, v in terms.items())
    unstable = ~(jnp.all(jnp.isfinite(data.qpos)) & jnp.all(jnp.isfinite(data.qvel)))
    overflow = self.physics.overflow(data)  # contacts were dropped: the transition is not the model's
    invalid = unstable | overflow | nan_action
    success = flags["success"]
    terminated = success | flags.get("failure", False) | invalid
    truncated = (info["step"] >= self.config.episode_length) & ~terminated
    metrics = {k: v.astype(jnp.float32) for k, v in {**terms, **flags}.items()}
    metrics["physics_unstable"] = unstable.astype(jnp.float32)
    metrics["physics_overflow"] = overflow.astype(jnp.float32)
    metrics["invalid_action"] = nan_action.astype(jnp.float32)
    obs = jnp.nan_to_num(self.observation(data, info), nan=0.0, posinf=0.0, neginf=0.0)
    return state.replace(
        data=data,
        obs=obs,
        reward=jnp.where(invalid, 0.0, reward).astype(jnp.float32),
        done=(terminated | truncated).astype(jnp.float32),
        truncated=truncated.astype(jnp.float32),
        metrics=metrics,
        info=info,
    )

  # ---- shared stages ----------------------------------------------------------------------------
  def reset_physics(self, key: jax.Array) -> tuple[Any, dict[str, Any]]:
    key, object_key = jax.random.split(key)
    cube_poses, info = self.initial_objects(object_key)
    home = jnp.asarray(panda.HOME_QPOS, jnp.float32)
    fingers = jnp.full((2,), panda.FINGER_OPEN, jnp.float32)
    qpos = jnp.concatenate([home, fingers, jnp.reshape(cube_poses, (-1,))])
    qvel = jnp.zeros(self.model.nv, jnp.float32)
    ctrl = jnp.concatenate([jnp.zeros(7, jnp.float32), fingers])
    data = self.physics.init(qpos, qvel, home, ctrl)
    n = len(self.cubes)
    info = dict(
        info, step=jnp.zeros((), jnp.int32), rng=key,
        grasped=jnp.zeros((n,), bool), attach_offset=jnp.zeros((n, 7), jnp.float32),
    )
    return data, info

  def _evaluate_reset(self, data_info):
    data, info = data_info
    return self.evaluate(data, data, dict(info))

  def _probe(self, key):
    data, info = self.reset_physics(key)
    terms, _, info = self.evaluate(data, data, info)
    return terms, self.observation(data, info)

  def grasp_stage(self, prev: Any, data: Any, info: dict[str, Any]) -> tuple[Any, dict[str, Any]]:
    """Grasp detection for every cube, and the `attach` option's fake grasp (module docstring).

    Returns:
      (data, with attached cubes moved to the hand when `attach`; info with `grasped` [n_cubes] bool
       and `attach_offset` [n_cubes, 7]).
    """
    n = len(self.cubes)
    if n == 0:
      return data, info
    contact = jnp.stack([self.cube_grasped(data, i) for i in range(n)])
    if not self.config.attach:
      return data, dict(info, grasped=contact)
    attached = contact | (info["grasped"] & self.gripper_closed(data))
    newly = attached & ~info["grasped"]
    tcp_pos, tcp_quat = self.tcp_pose(data.qpos)
    qpos, qvel, sensordata = data.qpos, data.qvel, data.sensordata
    offsets = []
    for i, cube in enumerate(self.cubes):
      p, v = 9 + 7 * i, 9 + 6 * i
      rel_pos, rel_quat = relative_pose(tcp_pos, tcp_quat, qpos[p:p + 3], qpos[p + 3:p + 7])
      offset = jnp.where(newly[i], jnp.concatenate([rel_pos, rel_quat]), info["attach_offset"][i])
      pos, quat = compose_pose(tcp_pos, tcp_quat, offset[:3], offset[3:])
      pos = jnp.where(attached[i], pos, qpos[p:p + 3])
      quat = jnp.where(attached[i], quat, qpos[p + 3:p + 7])
      velocity = jnp.concatenate([(pos - prev.qpos[p:p + 3]) / self.control_dt, jnp.zeros(3)])
      qpos = qpos.at[p:p + 7].set(jnp.concatenate([pos, quat]))
      qvel = qvel.at[v:v + 6].set(jnp.where(attached[i], velocity, qvel[v:v + 6]))
      for suffix, value in (("_pos", pos), ("_quat", quat)):
        name = cube.name + suffix
        value = jnp.where(attached[i], value, self.sensor(sensordata, name))
        sensordata = self.sensor.set(sensordata, name, value)
      offsets.append(offset)
    data = data.replace(qpos=qpos, qvel=qvel, sensordata=sensordata)
    return data, dict(info, grasped=attached, attach_offset=jnp.stack(offsets))

  def controls(self, action: jax.Array) -> jax.Array:
    """[8] action in [-1, 1] -> [9] controls: joint velocities scaled to each joint's limit, and
    both fingers open (action[7] < 0) or closed (action[7] > 0) (thesis §3.1, action mode)."""
    joint_velocity = action[:7] * self._velocity_scale
    finger = jnp.where(action[7] > 0, 0.0, panda.FINGER_OPEN)
    return jnp.concatenate([joint_velocity, jnp.stack([finger, finger])])

  def robot_observation(self, data: Any) -> jax.Array:
    """Thesis Table 3.1, general part: joint positions (7), velocities (7) and forces (7), gripper
    pose (position 3 + quaternion 4), gripper joint positions (2), fingertip forces (2) -> [32]."""
    s = data.sensordata
    forces = jnp.concatenate([self.sensor(s, f"joint{i}_frc") for i in range(1, 8)])
    return jnp.concatenate([
        data.qpos[:7], data.qvel[:7], forces,
        self.sensor(s, "tcp_pos"), self.sensor(s, "tcp_quat"),
        data.qpos[7:9],
        self.sensor(s, "left_pad_touch"), self.sensor(s, "right_pad_touch"),
    ])

  def observation(self, data: Any, info: dict[str, Any]) -> jax.Array:
    if self.config.obs_mode == "vision":
      return jnp.concatenate([self.robot_observation(data), self.image_observation(data).ravel()])
    return jnp.concatenate([self.robot_observation(data), self.task_observation(data, info)])

  # ---- the camera (obs_mode='vision') -----------------------------------------------------------
  def _setup_camera(self, config: PandaTaskConfig) -> None:
    self._image_shape = None
    if config.obs_mode != "vision":
      return
    height, width = (int(v) for v in config.image_size)
    self.camera = camera.Camera.look_at(config.camera_pos, config.camera_target,
                                        fovy=config.camera_fovy, width=width, height=height)
    self._camera_model = mjx.put_model(self.model)  # kinematics of the geoms, on every backend
    self._cube_geoms = [
        mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM, f"{c.name}_geom") for c in self.cubes
    ]
    sizes = {"rgb": 3, "depth": 1, "segmentation": len(self.cubes)}
    channels = sum(sizes[c] for c in config.image_channels)
    if channels == 0:
      raise ValueError("image_channels give no channel (segmentation of a scene without cubes)")
    self._image_shape = (height, width, channels)

  def image_observation(self, data: Any) -> jax.Array:
    """[H, W, C] float32 camera image of the state (channels: see the module docstring), rendered
    from the geom poses of `data.qpos` (so attached cubes are seen where the grasp stage put them)."""
    images = camera.render(self.camera, self.model, camera.geom_poses(self._camera_model, data.qpos))
    far = self.config.depth_far
    encode = {
        "rgb": lambda: images["rgb"].astype(jnp.float32) / 255.0,
        "depth": lambda: jnp.minimum(images["depth"], far)[..., None],
        "segmentation": lambda: jnp.stack(
            [images["segmentation"] == g for g in self._cube_geoms], -1).astype(jnp.float32),
    }
    return jnp.concatenate([encode[c]() for c in self.config.image_channels], axis=-1)

  # ---- readers shared by tasks ------------------------------------------------------------------
  @property
  def control_dt(self) -> float:
    """Seconds per control step."""
    return self.config.timestep * self.config.n_substeps

  def tcp_pos(self, data) -> jax.Array:
    return self.sensor(data.sensordata, "tcp_pos")

  def pad_pos(self, data, side: str) -> jax.Array:
    """[3] position of the 'left' or 'right' fingertip pad's centre."""
    return self.sensor(data.sensordata, f"{side}_pad_pos")

  def cube_pos(self, data, i: int) -> jax.Array:
    return self.sensor(data.sensordata, f"{self.cubes[i].name}_pos")

  def cube_quat(self, data, i: int) -> jax.Array:
    return self.sensor(data.sensordata, f"{self.cubes[i].name}_quat")

  def cube_velocity(self, data, i: int) -> jax.Array:
    start = 9 + 6 * i
    return data.qvel[start:start + 3]

  def gripper_closed(self, data) -> jax.Array:
    return data.ctrl[7] < 0.5 * panda.FINGER_OPEN

  def cube_grasped(self, data, i: int) -> jax.Array:
    """Physical grasp detection of cube i from the state alone (pad contacts, gripper closed).
    Tasks read `info['grasped']`, which the grasp stage fills (and latches with `attach`)."""
    s, name = data.sensordata, self.cubes[i].name
    return grasped(
        self.sensor(s, f"{name}_left_contact")[0], self.sensor(s, f"{name}_right_contact")[0],
        self.gripper_closed(data),
    )


def cube_pose(xy: jax.Array, yaw: jax.Array, half_size: float) -> jax.Array:
  """[7] pose of a cube resting on the table at `xy` rotated by `yaw`."""
  return jnp.concatenate([xy, jnp.array([half_size]), yaw_quat(yaw)])

