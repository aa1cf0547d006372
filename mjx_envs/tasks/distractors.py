"""Extraction with distractors (thesis §3.3, eqs 3.21-3.23): lead the green cube out of the white
zone while every yellow distractor stays inside it.

The thesis pictures its formations (Figs 3.7, 4.5, 4.6) without numbers; these are this project's.
The zone is a disc of radius 0.15 m at (0.5, 0); the green target starts at its centre (yaw 0) in
the fixed formations. Offsets of the distractors from the target (x, y) [m], from above (+x up, +y
left), and why:

  Formation A, the target surrounded, with gaps a cube fits through: four distractors at the corners
  (+-.08, +-.08) and a fifth on the far side (+.115, 0). The thesis's formation-A agents led the
  target "out between the distractors" (Fig. 4.5), so the gaps must let a cube pass: each side gap
  between two corners is 11 cm (a cube is 5 cm; the hand closed on it 7.4 cm across its fingers),
  except the far side, which the fifth distractor closes (3 cm gaps); the open fingers at either hand
  yaw keep >= 3.7 cm from every distractor. Three ways out: toward the robot (-x) and to either side
  (+-y), each between two distractors.

        . D .        far side: the fifth at +.115
        D . D        corners at +.08
          T
        D . D        corners at -.08

  Formation B, a wall on one side only (+y): (-.07, +.1) (0, +.1) (+.07, +.1), 2 cm apart; the target
  is pulled out the other way (-y) (Fig. 4.6: "pulling it out in the opposing direction of distractor
  cubes"). The wall is 5 cm from the target's face, so that the open hand at its home yaw (fingers
  across y) descends onto the target with 2.2 cm beside the wall-side finger.

        D . .
        D T .
        D . .

  The earlier layouts (kept as FORMATION_A_CLOSED and FORMATION_B_CLOSE, task option `formation`):
  A boxed in on three sides at 0.085 m, (0, +-.085) (+.085, 0) (+.085, +-.085), open toward the robot,
  and B's wall at 0.085 m. They left 3.5 cm between the target's and the distractors' faces, 8 mm
  beside an open finger, and (A) no gap a cube passes through; docs/tasks.md has what PPO learnt on
  them.

  Every distractor centre is inside the zone (A's corners 0.113 m from its centre, B's wall ends 0.122 m).

  Randomised ("scrambled every episode"): the target and 4 distractors uniform in the disc of
  radius 0.12 m around the zone centre (every centre >= 3 cm inside the zone's edge), pairwise
  >= 0.08 m apart (the cube's footprint diameter 0.071 m plus 9 mm), random yaws.

Success: the target's centre out of the zone, and no distractor has left the zone during the
episode (a distractor that left and was pushed back does not count as "remained within"). Pushing
counts as well as grasping (the thesis's policies did both, Fig. 4.5); eq. 3.15 still rewards
grasping. Eq. 3.21 fires once per distractor, at the step it first leaves the zone (the record is
`info['distractor_exited']`): a penalty every step outside would dwarf every other term.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from mjx_envs import panda
from mjx_envs.registry import register
from mjx_envs.tasks import common
from mjx_envs.tasks.base import PandaTask, PandaTaskConfig, cube_pose
from mjx_envs.tasks.extraction import extraction_terms

FORMATION_A = ((-0.08, -0.08), (-0.08, 0.08), (0.08, -0.08), (0.08, 0.08), (0.115, 0.0))
FORMATION_B = ((-0.07, 0.1), (0.0, 0.1), (0.07, 0.1))
FORMATION_A_CLOSED = ((0.085, -0.085), (0.085, 0.0), (0.085, 0.085), (0.0, 0.085), (0.0, -0.085))
FORMATION_B_CLOSE = ((-0.085, 0.085), (0.0, 0.085), (0.085, 0.085))


def distractor_terms(target: jax.Array, zone_center: jax.Array, radius: float,
                     exited_before: jax.Array, distractors: jax.Array):
  """Eqs 3.21-3.22 inputs: which distractors leave the zone for the first time, and success.

  Args:
    target: [3] target cube centre; zone_center: [3]; radius: zone radius [m].
    exited_before: [n] bool, distractors that already left the zone in this episode.
    distractors: [n, 3] distractor centres.

  Returns:
    (terms {"distractor_exit": number of first exits now (x -100, eq. 3.21)}, success [] bool,
     updated exited record [n] bool).
  """
  outside = ~common.in_zone(distractors[:, :2], zone_center[:2], radius)
  first_exit, exited = common.first_time(outside, exited_before)
  success = ~common.in_zone(target[:2], zone_center[:2], radius) & ~jnp.any(exited)
  return {"distractor_exit": jnp.sum(first_exit).astype(jnp.float32)}, success, exited


@dataclasses.dataclass(frozen=True)
class DistractorsConfig(PandaTaskConfig):
  episode_length: int = 80
  zone_center: tuple[float, float] = (0.5, 0.0)
  """(x, y) [m] of the white zone's centre."""
  zone_radius: float = 0.15
  """Radius [m] of the white zone."""
  formation: tuple[tuple[float, float], ...] = FORMATION_A
  """Distractor (x, y) offsets [m] from the target at the zone centre; ignored when `randomise`."""
  randomise: bool = False
  """Scramble the layout every episode instead of the fixed formation."""
  n_random_distractors: int = 4
  """Number of distractors when `randomise`."""
  random_radius: float = 0.12
  """Radius [m] around the zone centre of the disc the randomised cube centres are drawn in."""
  min_separation: float = 0.08
  """Smallest centre-to-centre distance [m] of randomised cubes."""
  reward_scales: dict[str, float] = dataclasses.field(
      default_factory=lambda: {
          "gripper_to_cube": 10.0,  # alpha of eq. 3.14 (thesis leaves it open): 10, see docs/tasks.md
          "cube_from_center": 10.0,   # beta of eq. 3.15
          "distractor_exit": -100.0,  # eq. 3.21, per distractor, once
          "task_complete": 1000.0,    # eq. 3.22
      }
  )


@dataclasses.dataclass(frozen=True)
class DistractorsAConfig(DistractorsConfig):
  formation: tuple[tuple[float, float], ...] = FORMATION_A


@dataclasses.dataclass(frozen=True)
class DistractorsBConfig(DistractorsConfig):
  formation: tuple[tuple[float, float], ...] = FORMATION_B


@dataclasses.dataclass(frozen=True)
class DistractorsRandomConfig(DistractorsConfig):
  randomise: bool = True


class ExtractionWithDistractors(PandaTask):
  """Thesis "Extraction with distractors" (eqs 3.21-3.23), 80 steps (module docstring for layouts).

  Cube 0 is the green target, cubes 1.. the yellow distractors.
  Observation: Table 3.1 robot part (32), target position (3), zone centre (3), every distractor's
  position (3 each) -> 53 (A, 5 distractors), 47 (B, 3), 50 (randomised, 4).
  Reward: alpha eq. 3.14 + beta eq. 3.15 (for the target) - 100 per first distractor exit (eq. 3.21)
  + 1000 on success (eq. 3.22).
  """

  config: DistractorsConfig

  @property
  def n_distractors(self) -> int:
    c = self.config
    return c.n_random_distractors if c.randomise else len(c.formation)

  def scene(self):
    c = self.config
    target = panda.Cube("target", rgba=panda.GREEN)
    distractors = tuple(panda.Cube(f"distractor{i}") for i in range(self.n_distractors))
    zone = panda.Marker("zone", c.zone_center, c.zone_radius, panda.ZONE_WHITE)
    return (target, *distractors), (zone,)

  def initial_objects(self, key):
    c, h = self.config, self.cubes[0].half_size
    center = jnp.asarray(c.zone_center, jnp.float32)
    n = len(self.cubes)
    if c.randomise:
      xy_key, yaw_key = jax.random.split(key)
      draw = common.uniform_in_annulus(center, 0.0, c.random_radius)
      xy = common.sample_separated(xy_key, [draw] * n, c.min_separation)
      yaw = jax.random.uniform(yaw_key, (n,), minval=-jnp.pi / 4, maxval=jnp.pi / 4)
    else:
      xy = center + jnp.concatenate([jnp.zeros((1, 2)), jnp.asarray(c.formation, jnp.float32)])
      yaw = jnp.zeros((n,))
    poses = jax.vmap(lambda p, a: cube_pose(p, a, h))(xy, yaw)
    info = {
        "zone_center": jnp.array([*c.zone_center, h], jnp.float32),
        "distractor_exited": jnp.zeros((self.n_distractors,), bool),
    }
    return poses, info

  def distractor_positions(self, data) -> jax.Array:
    return jnp.stack([self.cube_pos(data, i) for i in range(1, len(self.cubes))])

  def task_observation(self, data, info):
    return jnp.concatenate([self.cube_pos(data, 0), info["zone_center"],
                            self.distractor_positions(data).ravel()])

  def evaluate(self, prev, data, info):
    target, is_grasped = self.cube_pos(data, 0), info["grasped"][0]
    terms = extraction_terms(self.tcp_pos(data), target, info["zone_center"], is_grasped)
    exit_terms, success, exited = distractor_terms(
        target, info["zone_center"], self.config.zone_radius, info["distractor_exited"],
        self.distractor_positions(data))
    terms.update(exit_terms)
    terms["task_complete"] = success.astype(jnp.float32)  # eq. 3.22
    flags = {"success": success, "grasped": is_grasped, "distractor_left": jnp.any(exited)}
    return terms, flags, dict(info, distractor_exited=exited)


register("extraction_distractors_a", DistractorsAConfig)(ExtractionWithDistractors)
register("extraction_distractors_b", DistractorsBConfig)(ExtractionWithDistractors)
register("extraction_distractors_random", DistractorsRandomConfig)(ExtractionWithDistractors)
