"""Clutter scenes for the kernel learner (Boularias et al. 2015, §8): the paper's box-and-pipe
layout, its random family in the same corridor, random piles, and packed rows on the open table (a
pile that needs pushes), built on the Panda scene of `assets/panda.xml`.

Every movable object is a free body named `obj<i>` with one geom `obj<i>_geom`; fixed obstacles
are geoms `wall<i>` of the world body. `ClutterScene` keeps the ids a task needs.
"""

from __future__ import annotations

import dataclasses
import xml.etree.ElementTree as ET

import mujoco
import numpy as np

from mjx_envs import panda

# Where removed (successfully grasped) objects are parked: far off the table, out of view.
PARK = np.array([0.0, 3.0, 0.2])


@dataclasses.dataclass(frozen=True)
class Shape:
  """A rigid object: MuJoCo geom `kind` ('box', 'cylinder', 'ellipsoid') with MuJoCo `size`."""

  kind: str
  size: tuple[float, ...]
  pos: tuple[float, float, float]
  quat: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
  mass: float = 0.2
  rgba: tuple[float, float, float, float] = panda.YELLOW
  friction: tuple[float, float, float] = (1.0, 0.005, 0.0001)


@dataclasses.dataclass
class ClutterScene:
  """A compiled clutter scene and its ids.

  Attributes:
    model: the MjModel.
    objects: the movable Shapes (body `obj<i>`), in order.
    walls: the fixed Shapes (geom `wall<i>` of the world body).
    object_bodies, object_geoms, object_qpos: [n] body ids, geom ids, qpos address of each free
      joint.
    robot_bodies: ids of the Panda's bodies (excluded from the depth camera: between actions the
      arm stands out of the view, see `primitives`).
  """

  model: mujoco.MjModel
  objects: tuple[Shape, ...]
  walls: tuple[Shape, ...]
  object_bodies: np.ndarray
  object_geoms: np.ndarray
  object_qpos: np.ndarray
  robot_bodies: tuple[int, ...]

  def initial_qpos(self) -> np.ndarray:
    """qpos with the arm at home, fingers open, objects at their specified poses."""
    q = self.model.qpos0.copy()
    q[:7] = panda.HOME_QPOS
    q[7:9] = panda.FINGER_OPEN
    for adr, shape in zip(self.object_qpos, self.objects):
      q[adr:adr + 3] = shape.pos
      q[adr + 3:adr + 7] = shape.quat
    return q


def _attrs(shape: Shape) -> dict[str, str]:
  return dict(type=shape.kind, size=" ".join(map(repr, shape.size)),
              rgba=" ".join(map(str, shape.rgba)), friction=" ".join(map(str, shape.friction)),
              solref="0.01 1", solimp="0.95 0.99 0.001")


def build(objects: tuple[Shape, ...], walls: tuple[Shape, ...] = (),
          timestep: float | None = None) -> ClutterScene:
  """The Panda's table with free `objects` and fixed `walls`."""
  for s in objects + walls:
    if s.kind not in ("box", "cylinder", "ellipsoid"):
      raise ValueError(f"shape kind must be box, cylinder or ellipsoid, got {s.kind!r}")
  root = ET.fromstring(panda.robot_xml())
  if timestep is not None:
    root.find("option").set("timestep", repr(float(timestep)))
  world = root.find("worldbody")
  contact_all = str(panda.TABLE_BIT | panda.ROBOT_BIT | panda.OBJECT_BIT | panda.UPPER_ARM_BIT)
  for i, s in enumerate(walls):
    ET.SubElement(world, "geom", name=f"wall{i}", pos=" ".join(map(str, s.pos)),
                  quat=" ".join(map(str, s.quat)), contype=str(panda.OBJECT_BIT),
                  conaffinity=contact_all, condim="3", **_attrs(s))
  for i, s in enumerate(objects):
    body = ET.SubElement(world, "body", name=f"obj{i}", pos=" ".join(map(str, s.pos)),
                         quat=" ".join(map(str, s.quat)))
    ET.SubElement(body, "freejoint", name=f"obj{i}_joint")
    # condim 6: torsional and rolling friction, so that a pushed pipe rolls to a stop.
    ET.SubElement(body, "geom", name=f"obj{i}_geom", mass=str(s.mass), condim="6",
                  contype=str(panda.OBJECT_BIT), conaffinity=contact_all, **_attrs(s))
  model = mujoco.MjModel.from_xml_string(ET.tostring(root, encoding="unicode"))
  name = lambda t, n: mujoco.mj_name2id(model, t, n)
  bodies = np.array([name(mujoco.mjtObj.mjOBJ_BODY, f"obj{i}") for i in range(len(objects))], int)
  geoms = np.array([name(mujoco.mjtObj.mjOBJ_GEOM, f"obj{i}_geom") for i in range(len(objects))],
                   int)
  qadr = np.array([model.jnt_qposadr[name(mujoco.mjtObj.mjOBJ_JOINT, f"obj{i}_joint")]
                   for i in range(len(objects))], int)
  robot = tuple(b for b in range(1, model.nbody) if not model.body(b).name.startswith("obj"))
  return ClutterScene(model, tuple(objects), tuple(walls), bodies, geoms, qadr, robot)


# The paper's experiment (§8), rebuilt for a Panda: a box and a heavy pipe touching, between side
# walls and in front of a back wall. The box (12 cm wide) and the pipe (12 cm long) are wider than
# the hand opens (8 cm), so each can be grasped only with the fingers closing along x; each then
# blocks the other's fingers. The side walls leave 12 mm gaps, too narrow for the fingers, so no
# push along y is possible, and nothing fits between box and pipe (8 mm gaps were narrower than the
# camera's 5 mm pixels can reliably separate: the pipe merged with a side wall). The one useful push
# is the box forward (+x) from the 4 cm gap behind it, which rolls the pipe away: then both are
# free. The corridor is open at the front (+x), the one direction in which the paper's objects
# "can move only when pushed" (§8); an object that leaves it is put back by the experimenter (see
# `left_corridor`).
BOX_CENTER_X = 0.50
PIPE_RADIUS = 0.03
HALF_WIDTH = 0.06
SIDE_GAP = 0.012
BACK_GAP = 0.04
# Taller than the paper's obstacles (which its 3 cm height threshold ignored, §8): with 2.5 cm
# walls a sideways push slid the pipe over a side wall. So the height threshold of the candidate
# actions in this scene is MIN_OBJECT_HEIGHT, above the walls and below the box and the pipe (6 cm),
# which limits the actions to the box and the pipe as the paper's threshold did. (At 3 cm the back
# wall, 12 cm long, was a candidate object: a third of the candidates were grasps and pushes of a
# fixed wall, and runs of up to 15 pushes on it moved nothing.)
WALL_HEIGHT = 0.04
MIN_OBJECT_HEIGHT = WALL_HEIGHT + 0.01
# Where the side walls end, at the corridor's open front. The pipe rolled by the box push stops
# before it (near 0.69 m); pushed on, it rolls past it (to 0.78 m). Inside the corridor the pipe is
# whole in the camera's view (to x = 0.80 m) and has room in front for a grasp's finger. A front
# wall that closed the corridor trapped the pipe: resting against it, the pipe left no room for a
# grasp's front finger, and no push could get in front of it to roll it back.
CORRIDOR_END_X = 0.76


def paper_scene(timestep: float | None = None) -> ClutterScene:
  """The box and the heavy pipe of Boularias §8 among fixed walls (see the comment above)."""
  box = Shape("box", (0.025, HALF_WIDTH, 0.03), (0.0, 0.0, 0.0), mass=0.4, rgba=panda.RED)
  # A cylinder's axis is its local z; rotate it onto y.
  pipe = Shape("cylinder", (PIPE_RADIUS, HALF_WIDTH), (0.0, 0.0, 0.0), quat=_ALONG_Y, mass=1.5,
               rgba=(0.6, 0.6, 0.65, 1.0), friction=_PIPE_FRICTION)
  return corridor_scene((box, pipe), timestep)


_ALONG_Y = (0.7071068, 0.7071068, 0.0, 0.0)  # a cylinder's axis (local z) turned onto y
_PIPE_FRICTION = (1.0, 0.005, 0.002)  # rolling friction: a pushed pipe rolls to a stop


def corridor_scene(objects: tuple[Shape, ...], timestep: float | None = None) -> ClutterScene:
  """`objects` (boxes with their x half extent first, or cylinders along y; half widths along y
  at most HALF_WIDTH) in a row along +x, touching, the first one's back face where the paper
  scene's box has it (BACK_GAP in front of the back wall), each resting on the table, in the
  paper scene's corridor of fixed walls."""
  x = BOX_CENTER_X - 0.025
  placed = []
  for o in objects:
    depth, height = (o.size[0], o.size[2]) if o.kind == "box" else (o.size[0], o.size[0])
    if o.size[1] > HALF_WIDTH + 1e-9:
      raise ValueError(f"an object of the corridor is at most {HALF_WIDTH} m wide (half), got {o.size}")
    placed.append(dataclasses.replace(o, pos=(x + depth, 0.0, height)))
    x += 2 * depth
  h = WALL_HEIGHT / 2
  side_y = HALF_WIDTH + SIDE_GAP + 0.01
  back_x = BOX_CENTER_X - 0.025 - BACK_GAP - 0.01
  side_x, side_half = (back_x - 0.01 + CORRIDOR_END_X) / 2, (CORRIDOR_END_X - back_x + 0.01) / 2
  walls = (
      Shape("box", (0.01, HALF_WIDTH, h), (back_x, 0.0, h), rgba=panda.GREEN),
      Shape("box", (side_half, 0.01, h), (side_x, -side_y, h), rgba=panda.GREEN),
      Shape("box", (side_half, 0.01, h), (side_x, side_y, h), rgba=panda.GREEN),
  )
  return build(tuple(placed), walls, timestep)


# Ranges of `random_corridor`, around the paper scene's box (half extents 2.5 x 6 x 3 cm, 0.4 kg)
# and pipe (radius 3 cm, half length 6 cm, 1.5 kg): every object wider than the hand opens (8 cm)
# and taller than MIN_OBJECT_HEIGHT, so that, as in the paper's scene, each can be grasped only
# across its depth, which the other blocks until one is pushed.
CORRIDOR_RANGES = dict(box_depth=(0.02, 0.03), box_height=(0.028, 0.035), radius=(0.027, 0.033),
                       half_width=(0.052, HALF_WIDTH), box_mass=(0.3, 0.5), pipe_mass=(1.2, 1.8))
CORRIDOR_KINDS = (("box", "cylinder"), ("cylinder", "box"), ("cylinder", "cylinder"))  # back to front


def random_corridor(rng: np.random.Generator, timestep: float | None = None) -> ClutterScene:
  """The paper scene's family: two objects in its corridor, a box and a pipe (a lying cylinder) in
  either order or two pipes, of random size and mass (`CORRIDOR_RANGES`; `corridor_scene`). Two
  boxes are left out: they slide together under every push, and no grasp ever comes free."""
  r = lambda name: float(rng.uniform(*CORRIDOR_RANGES[name]))
  objects = []
  for kind in CORRIDOR_KINDS[rng.integers(len(CORRIDOR_KINDS))]:
    rgba = tuple(float(c) for c in rng.uniform(0.2, 1.0, 3)) + (1.0,)
    if kind == "box":
      objects.append(Shape("box", (r("box_depth"), r("half_width"), r("box_height")), (0.0, 0.0, 0.0),
                           mass=r("box_mass"), rgba=rgba))
    else:
      objects.append(Shape("cylinder", (r("radius"), r("half_width")), (0.0, 0.0, 0.0),
                           quat=_ALONG_Y, mass=r("pipe_mass"), rgba=rgba, friction=_PIPE_FRICTION))
  return corridor_scene(tuple(objects), timestep)


PACKED_OBJECTS = (2, 3)  # objects of a `random_packed` row, drawn per repetition


def random_packed(rng: np.random.Generator, center=(0.56, 0.0),
                  timestep: float | None = None) -> ClutterScene:
  """A pile that needs pushes, on the open table: 2 or 3 boxes and pipes (lying cylinders) of the
  corridor's ranges (`CORRIDOR_RANGES`: each wider than the hand opens, so graspable only across
  its depth), no two boxes side by side, in a touching row centred on `center` (under the camera by
  default, as `left_workspace`'s) and turned by a random yaw. Each object's neighbour blocks a finger of every grasp across its depth; nothing
  holds the row but friction, so pushes along it or across it can open it
  (`clutter.experiment.push_need` measures it)."""
  r = lambda name: float(rng.uniform(*CORRIDOR_RANGES[name]))
  yaw = float(rng.uniform(-np.pi, np.pi))
  turn = np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])
  along = np.array([np.cos(yaw), np.sin(yaw), 0.0])
  kinds = []
  for _ in range(int(rng.integers(PACKED_OBJECTS[0], PACKED_OBJECTS[1] + 1))):
    # No two boxes side by side: the depth image does not separate two touching boxes (ARI
    # 0.00-0.56 in the draws that had them: they segment as one object).
    kinds.append("cylinder" if kinds[-1:] == ["box"] else str(rng.choice(["box", "cylinder"])))
  # size[0] is each object's half extent along the row (a box's depth, a pipe's radius)
  sizes = [(r("box_depth"), r("half_width"), r("box_height")) if k == "box"
           else (r("radius"), r("half_width")) for k in kinds]
  x = -sum(size[0] for size in sizes)
  objects = []
  for kind, size in zip(kinds, sizes):
    x += size[0]
    rgba = tuple(float(c) for c in rng.uniform(0.2, 1.0, 3)) + (1.0,)
    if kind == "box":
      quat, height, mass, friction = turn, size[2], r("box_mass"), Shape.friction
    else:
      quat = np.zeros(4)
      mujoco.mju_mulQuat(quat, turn, np.array(_ALONG_Y))
      height, mass, friction = size[0], r("pipe_mass"), _PIPE_FRICTION
    pos = np.array([*center, height]) + x * along
    objects.append(Shape(kind, tuple(size), tuple(float(v) for v in pos),
                         tuple(float(v) for v in quat), mass=mass, rgba=rgba, friction=friction))
    x += size[0]
  return build(tuple(objects), (), timestep)


def wall_groups(scene: ClutterScene, tol: float = 1e-3) -> np.ndarray:
  """[len(walls)] int: the wall's group; walls whose boxes touch (within `tol` [m]) share one.

  Touching walls are one rigid obstacle in a depth image; a segmentation cannot (and need not)
  split them, so they are one object of the ground truth (`clutter.perception.object_ari`).
  """
  lo, hi = [], []
  for s in scene.walls:
    if s.kind != "box":
      raise ValueError(f"wall_groups handles box walls, got {s.kind!r}")
    rot = np.empty(9)
    mujoco.mju_quat2Mat(rot, np.asarray(s.quat, float))
    half = np.abs(rot.reshape(3, 3)) @ np.asarray(s.size)  # the rotated box's axis-aligned extent
    lo.append(np.asarray(s.pos) - half)
    hi.append(np.asarray(s.pos) + half)
  lo, hi = np.array(lo).reshape(-1, 3), np.array(hi).reshape(-1, 3)
  touch = np.all((lo[:, None] <= hi[None] + tol) & (lo[None] <= hi[:, None] + tol), axis=-1)
  group = np.arange(len(scene.walls))
  for _ in range(len(group)):  # connected components: each wall takes its neighbours' least label
    group = np.min(np.where(touch, group[None], len(group)), axis=1)
  return group


RESET_JITTER = (0.005, 5.0)  # [m], [deg]: the default of `jitter`, a hand's placement
# [m] `jitter` keeps an object this far from a wall: a gap narrower than two of the camera's 5 mm
# pixels merges the object with the wall in the segmentation (with the Kinect's noise, a corridor
# start jittered to 2-5 mm of a side wall had no eligible object), and the corridor's side gaps
# (SIDE_GAP, 12 mm) are the fingers' and the camera's margin, not the hand's.
WALL_CLEARANCE = 0.01


def jitter(scene: ClutterScene, qpos, rng: np.random.Generator, position: float = RESET_JITTER[0],
           yaw_deg: float = RESET_JITTER[1], iterations: int = 100) -> np.ndarray:
  """qpos with every object put down again as by an experimenter's hand: moved in x and y by
  uniform +-`position` [m] and turned about the vertical by uniform +-`yaw_deg` [deg] (about its
  centre), drawn from `rng`. Objects thereby pressed into one another are then moved apart in x-y
  along the contact's normal (each by half the penetration) until none penetrates by more than
  0.1 mm: touching objects stay touching or come a few mm apart; an object that came nearer than
  `WALL_CLEARANCE` to a wall (or no nearer than it was, if it started nearer) is moved away from it
  by the difference. Returns the new qpos (the objects' rest follows in `Executor.reset`)."""
  if position < 0 or yaw_deg < 0:
    raise ValueError(f"jitter's position and yaw_deg must be >= 0, got {position}, {yaw_deg}")
  q = np.array(qpos, float)
  model, data = scene.model, mujoco.MjData(scene.model)
  walls = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, f"wall{j}")
           for j in range(len(scene.walls))]
  fromto = np.zeros(6)

  def wall_gaps(qpos):
    data.qpos[:] = qpos
    mujoco.mj_forward(model, data)
    return np.array([[mujoco.mj_geomDistance(model, data, int(g), w, 0.05, fromto) for w in walls]
                     for g in scene.object_geoms]).reshape(len(scene.object_geoms), len(walls))

  clearance = np.minimum(wall_gaps(q), WALL_CLEARANCE)
  for adr in scene.object_qpos:
    q[adr:adr + 2] += rng.uniform(-position, position, 2)
    half = np.deg2rad(rng.uniform(-yaw_deg, yaw_deg)) / 2
    turned = np.zeros(4)
    mujoco.mju_mulQuat(turned, np.array([np.cos(half), 0.0, 0.0, np.sin(half)]), q[adr + 3:adr + 7])
    q[adr + 3:adr + 7] = turned
  index = {int(g): i for i, g in enumerate(scene.object_geoms)}
  for _ in range(iterations):
    moved = False
    gaps = wall_gaps(q)
    for i, w in zip(*np.nonzero(gaps < clearance - 1e-4)):
      mujoco.mj_geomDistance(model, data, int(scene.object_geoms[i]), walls[w], 0.05, fromto)
      away = fromto[:2] - fromto[3:5]  # from the wall's nearest point toward the object's
      if np.linalg.norm(away) > 1e-9:
        adr = scene.object_qpos[i]
        q[adr:adr + 2] += (clearance[i, w] - gaps[i, w] + 2e-5) * away / np.linalg.norm(away)
        moved = True
    data.qpos[:] = q
    mujoco.mj_forward(model, data)
    for c in data.contact[:data.ncon]:
      a, b = index.get(int(c.geom1)), index.get(int(c.geom2))
      if c.dist > -1e-4 or a is None or b is None:
        continue  # only two objects pressed together (walls are kept clear above)
      normal = np.array(c.frame[:2])  # from geom1 toward geom2
      if np.linalg.norm(normal) < 0.5:
        continue  # one on top of the other: not a placement's doing
      normal = normal / np.linalg.norm(normal)
      for i, sign in ((a, -1.0), (b, 1.0)):
        adr = scene.object_qpos[i]
        q[adr:adr + 2] += sign * 0.5 * (-c.dist + 2e-5) * normal
      moved = True
    if not moved:
      break
  return q


def left_corridor(positions: np.ndarray) -> np.ndarray:
  """[n] bool: which of the paper scene's objects, at `positions` [n, 3] (body centres), have left
  its corridor: past the open front, or out over a side or back wall.

  The paper is silent on what its experimenter did then; a real one would put the objects back, and
  `clutter.experiment` resets the scene.
  """
  back = BOX_CENTER_X - 0.025 - BACK_GAP
  inner = HALF_WIDTH + SIDE_GAP
  x, y = positions[:, 0], positions[:, 1]
  return (x > CORRIDOR_END_X) | (x < back) | (np.abs(y) > inner)


def _random_pose(rng, center, spread, layer):
  """Position above `center` (+- spread) at drop height `layer` and a uniformly tilted quat."""
  xy = np.asarray(center) + rng.uniform(-spread, spread, 2)
  axis = rng.normal(size=3)
  angle = rng.uniform(0, np.pi)
  quat = np.concatenate([[np.cos(angle / 2)], np.sin(angle / 2) * axis / np.linalg.norm(axis)])
  return (float(xy[0]), float(xy[1]), 0.05 + 0.07 * layer), tuple(quat)


def settle(scene: ClutterScene, qpos, settle_steps: int = 400) -> np.ndarray:
  """qpos after the objects at `qpos` fall and come to rest (arm at home, fingers open)."""
  data = mujoco.MjData(scene.model)
  data.qpos[:] = qpos
  data.ctrl[:7] = 0.0
  data.ctrl[7:9] = panda.FINGER_OPEN
  for _ in range(settle_steps):
    mujoco.mj_step(scene.model, data)
  return data.qpos.copy()


def random_pile(rng: np.random.Generator, num_objects: int = 6, center=(0.5, 0.0),
                spread: float = 0.1, settle_steps: int = 400,
                size_range: tuple[float, float] = (0.015, 0.035)) -> tuple[ClutterScene, np.ndarray]:
  """A pile of `num_objects` random boxes, lying cylinders and ellipsoids dropped around `center`
  and left to settle; half sizes (cylinder radii) in `size_range` [m], cylinder half lengths in
  [0.03, 0.05]. Returns the scene and the settled qpos."""
  lo, hi = size_range
  shapes = []
  for i in range(num_objects):
    kind = rng.choice(["box", "cylinder", "ellipsoid"])
    if kind == "box":
      size = tuple(rng.uniform(lo, hi, 3))
    elif kind == "cylinder":
      size = (rng.uniform(lo, min(hi, 0.03)), rng.uniform(0.03, 0.05))
    else:
      size = tuple(rng.uniform(lo, hi, 3))
    pos, quat = _random_pose(rng, center, spread, i)
    rgba = tuple(rng.uniform(0.2, 1.0, 3)) + (1.0,)
    shapes.append(Shape(str(kind), tuple(float(s) for s in size), pos, quat, rgba=rgba))
  scene = build(tuple(shapes))
  return scene, settle(scene, scene.initial_qpos(), settle_steps)


def redrop(scene: ClutterScene, rng: np.random.Generator, center=(0.5, 0.0), spread: float = 0.1,
           settle_steps: int = 400) -> np.ndarray:
  """The same objects piled up again: dropped at new random poses around `center` and settled
  (what the experimenter does when a pile is cleared). Returns the settled qpos."""
  q = scene.initial_qpos()
  for i, adr in enumerate(scene.object_qpos):
    pos, quat = _random_pose(rng, center, spread, i)
    q[adr:adr + 3], q[adr + 3:adr + 7] = pos, quat
  return settle(scene, q, settle_steps)


def rest_pose(shape: Shape, yaw: float) -> tuple[float, tuple[float, ...]]:
  """(centre height above the table [m], quat) of `shape` lying still on its flattest side: the
  shortest half extent vertical (a cylinder upright), turned by `yaw` about the vertical."""
  if shape.kind == "cylinder":
    height, tilt = shape.size[1], np.array([1.0, 0.0, 0.0, 0.0])
  else:
    k = int(np.argmin(shape.size))
    height = shape.size[k]
    s = np.sqrt(0.5)  # a quarter turn about y (body x up) or about x (body y up)
    tilt = np.array([[s, 0.0, -s, 0.0], [s, s, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]])[k]
  turn = np.zeros(4)
  mujoco.mju_mulQuat(turn, np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)]), tilt)
  return float(height), tuple(float(v) for v in turn)


def _radius(shape: Shape) -> float:
  """The radius of a sphere around `shape` in any orientation [m]."""
  if shape.kind == "box":
    return float(np.linalg.norm(shape.size))
  if shape.kind == "cylinder":
    return float(np.hypot(*shape.size))
  return float(max(shape.size))


def place_back(scene: ClutterScene, qpos, indices, rng: np.random.Generator, center=(0.5, 0.0),
               spread: float = 0.1, settle_steps: int = 400, tries: int = 200) -> np.ndarray:
  """What the experimenter does with objects that rolled away (`indices`): puts each down by hand
  at rest (`rest_pose`, random yaw) at a random spot within `center` +- `spread` clear of every
  other object, then lets the scene settle. A dropped near-spherical ellipsoid or lying cylinder can
  roll out of any number of drops; set down this way it stays. Returns the settled qpos; raises
  ValueError when no clear spot is found in `tries` draws."""
  q = np.array(qpos, float)
  xy = lambda j: q[scene.object_qpos[j]:scene.object_qpos[j] + 2]
  radius = [_radius(s) for s in scene.objects]
  placed = set(range(len(scene.objects))) - set(int(i) for i in indices)
  for i in indices:
    shape, adr = scene.objects[i], scene.object_qpos[i]
    for _ in range(tries):
      spot = np.asarray(center) + rng.uniform(-spread, spread, 2)
      if all(np.linalg.norm(spot - xy(j)) > radius[i] + radius[j] for j in placed):
        break
    else:
      raise ValueError(f"no spot within {spread} m of {center} clear of the other objects for "
                       f"object {i} ({shape.kind} {shape.size}) in {tries} draws")
    height, quat = rest_pose(shape, rng.uniform(0, 2 * np.pi))
    q[adr:adr + 3], q[adr + 3:adr + 7] = (*spot, height + 1e-3), quat
    placed.add(int(i))
  return settle(scene, q, settle_steps)


def left_workspace(positions: np.ndarray, center=(0.56, 0.0), half: float = 0.2) -> np.ndarray:
  """[n] bool: objects at `positions` [n, 3] whose centre is more than `half` [m] from `center`
  in x or y (out of the camera's view), or below the table top."""
  d = np.abs(positions[:, :2] - np.asarray(center))
  return np.any(d > half, axis=1) | (positions[:, 2] < 0.0)
