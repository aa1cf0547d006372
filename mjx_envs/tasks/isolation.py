"""Object isolation (thesis §1.1, its goal task; never specified nor solved there): clear the
surroundings of a green target cube so that it becomes extractable.

This project's design, in the style of the thesis's shaping (§3.3):

Layout, random every episode: the target is placed uniformly in the box x in [0.45, 0.55],
y in [-0.1, 0.1] with a random yaw; 5 yellow distractors around it, the first 3 in the annulus
0.08-0.11 m from the target (inside the isolation radius, so no episode starts isolated), the others
in the annulus 0.08-0.15 m; every pair of cubes >= 0.08 m apart (the footprint diameter 0.071 m plus
9 mm). All centres stay within x in [0.3, 0.7], y in [-0.25, 0.25], the reachable table area.

Success: every distractor's centre farther than `isolation_radius` (0.12 m, in x-y) from the
target's centre, with the target still in the work area (x in [0.3, 0.7], y in [-0.3, 0.3]). The
target may be moved, and the task ends (`failure`) once it leaves the work area.

Reward, unscaled terms with their default scales:
  gripper_to_offender  1/(100 d + 1), d the TCP's distance to the nearest distractor still inside
                       the isolation radius (eq. 3.14's form; 0 when none is)            x 1
  distractor_cleared   number of distractors leaving the isolation radius for the first time
                       (eq. 3.11's once-only bonus; those starting outside never earn it;
                       the record is `info['cleared']`)                                  x 500
  target_left_area     1 when the target leaves the work area (ends the episode;
                       eq. 3.21's punishment)                                             x -100
  cleared_refund       on that failure, the number of clearing bonuses paid in the
                       episode (`info['bonus_count']`): they are taken back              x -500
  task_complete        1 on success (eq. 3.16)                                            x 1000

Why the refund: without it a policy that shoves the target clears several distractors at once and
keeps their 500 each even when the target flies out of the work area, which cost only 100. PPO found
that: at 190 k steps 30 % of its training episodes ended that way after three clearing bonuses
(docs/tasks.md, the diagnosis), and its deterministic policy, which shoves hardest, succeeded in 0.34
of its episodes against 0.64 in training. With the refund a failure nets -100, whatever it cleared.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from mjx_envs import panda
from mjx_envs.registry import register
from mjx_envs.tasks import common
from mjx_envs.tasks.base import PandaTask, PandaTaskConfig, cube_pose


def isolation_terms(
    tcp: jax.Array,
    target: jax.Array,
    distractors: jax.Array,
    cleared_before: jax.Array,
    bonus_before: jax.Array,
    radius: float,
    area_low,
    area_high,
):
  """The isolation reward terms (module docstring), success and failure.

  Args:
    tcp: [3]; target: [3]; distractors: [n, 3] centres; cleared_before: [n] bool, distractors that
    already left the isolation radius (or started outside it); bonus_before: [] clearing bonuses paid
    so far in the episode.

  Returns:
    (terms; flags: success, failure [] bool and `offending`, the number of distractors inside the
     isolation radius; updated cleared record [n] bool; updated bonus count []).
  """
  offending = jnp.linalg.norm(distractors[:, :2] - target[:2], axis=-1) <= radius
  # The nearest offending distractor; inf (a zero term) when none is left.
  nearest = jnp.min(jnp.where(offending, jnp.linalg.norm(distractors - tcp, axis=-1), jnp.inf))
  first_clear, cleared = common.first_time(~offending, cleared_before)
  in_area = common.in_box(target[:2], area_low, area_high)
  success = ~jnp.any(offending) & in_area
  bonus = bonus_before + jnp.sum(first_clear).astype(jnp.float32)
  terms = {
      "gripper_to_offender": common.gripper_to_cube_reward(nearest),   # eq. 3.14's form
      "distractor_cleared": jnp.sum(first_clear).astype(jnp.float32),  # eq. 3.11's form
      "target_left_area": (~in_area).astype(jnp.float32),              # eq. 3.21's form
      "cleared_refund": jnp.where(in_area, 0.0, bonus),                # the bonuses taken back
      "task_complete": success.astype(jnp.float32),                    # eq. 3.16's form
  }
  flags = {"success": success, "failure": ~in_area,
           "offending": jnp.sum(offending).astype(jnp.float32)}
  return terms, flags, cleared, bonus


@dataclasses.dataclass(frozen=True)
class IsolationConfig(PandaTaskConfig):
  episode_length: int = 150
  n_distractors: int = 5
  """Number of yellow distractors (>= 4)."""
  n_start_inside: int = 3
  """Distractors placed inside the isolation radius at the start (the first ones)."""
  target_low: tuple[float, float] = (0.45, -0.1)
  """Lower corner (x, y) [m] of the box the target is placed in."""
  target_high: tuple[float, float] = (0.55, 0.1)
  """Upper corner (x, y) [m] of that box."""
  inner_radius: float = 0.11
  """Largest target distance [m] of the distractors placed inside the isolation radius."""
  outer_radius: float = 0.15
  """Largest target distance [m] of the other distractors."""
  min_separation: float = 0.08
  """Smallest centre-to-centre distance [m] of any two cubes at the start."""
  isolation_radius: float = 0.12
  """Every distractor must end farther than this (x-y, centre to centre) from the target [m]."""
  work_area_low: tuple[float, float] = (0.3, -0.3)
  """Lower corner (x, y) [m] of the work area the target must stay in."""
  work_area_high: tuple[float, float] = (0.7, 0.3)
  """Upper corner (x, y) [m] of the work area."""
  reward_scales: dict[str, float] = dataclasses.field(
      default_factory=lambda: {
          "gripper_to_offender": 1.0,
          "distractor_cleared": 500.0,
          "target_left_area": -100.0,
          "cleared_refund": -500.0,
          "task_complete": 1000.0,
      }
  )


@register("object_isolation", IsolationConfig)
class ObjectIsolation(PandaTask):
  """Isolate the green target among 5 yellow distractors (module docstring), 150 steps.

  Observation: Table 3.1 robot part (32), target position (3), every distractor's position (15)
  -> 50.
  """

  config: IsolationConfig

  def __init__(self, config: IsolationConfig):
    if config.n_distractors < 4:
      raise ValueError(f"object_isolation needs n_distractors >= 4, got {config.n_distractors}")
    if not 0 < config.n_start_inside <= config.n_distractors:
      raise ValueError(f"n_start_inside must be in [1, n_distractors], got {config.n_start_inside}")
    if not config.min_separation < config.inner_radius < config.isolation_radius:
      raise ValueError("need min_separation < inner_radius < isolation_radius")
    super().__init__(config)

  def scene(self):
    target = panda.Cube("target", rgba=panda.GREEN)
    return (target, *(panda.Cube(f"distractor{i}") for i in range(self.config.n_distractors))), ()

  def initial_objects(self, key):
    c, h, n = self.config, self.cubes[0].half_size, len(self.cubes)
    target_key, xy_key, yaw_key = jax.random.split(key, 3)
    target = common.uniform_in_box(c.target_low, c.target_high)(target_key, 1)  # [1, 2]
    inner = common.uniform_in_annulus(target[0], c.min_separation, c.inner_radius)
    outer = common.uniform_in_annulus(target[0], c.min_separation, c.outer_radius)
    draws = [inner] * c.n_start_inside + [outer] * (c.n_distractors - c.n_start_inside)
    distractors = common.sample_separated(xy_key, draws, c.min_separation, fixed=target)
    xy = jnp.concatenate([target, distractors])
    yaw = jax.random.uniform(yaw_key, (n,), minval=-jnp.pi / 4, maxval=jnp.pi / 4)
    poses = jax.vmap(lambda p, a: cube_pose(p, a, h))(xy, yaw)
    started_outside = jnp.linalg.norm(distractors - target, axis=-1) > c.isolation_radius
    return poses, {"cleared": started_outside, "bonus_count": jnp.zeros(())}

  def distractor_positions(self, data) -> jax.Array:
    return jnp.stack([self.cube_pos(data, i) for i in range(1, len(self.cubes))])

  def task_observation(self, data, info):
    return jnp.concatenate([self.cube_pos(data, 0), self.distractor_positions(data).ravel()])

  def evaluate(self, prev, data, info):
    c = self.config
    terms, flags, cleared, bonus = isolation_terms(
        self.tcp_pos(data), self.cube_pos(data, 0), self.distractor_positions(data),
        info["cleared"], info["bonus_count"], c.isolation_radius, c.work_area_low, c.work_area_high)
    return terms, flags, dict(info, cleared=cleared, bonus_count=bonus)
