"""Reach / reach-and-grasp a randomly positioned cube (thesis §3.3, "Reach and grasp a randomly
positioned cube"): the grasp-extraction task's design and rewards (eqs 3.14-3.17) with a cube placed
at random each episode, and success on proximity (reach) or on a grasp (grasp). Both use grasp
extraction's alpha = 10 of eq. 3.14 (with alpha = 1 one reach seed of three never succeeded in 1 M
steps; docs/tasks.md).

The thesis has no zone in these tasks; here the zone of eq. 3.15 is centred on the cube's initial
position, so the grasped-cube term rewards carrying it away exactly as in grasp extraction.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from mjx_envs import panda
from mjx_envs.registry import register
from mjx_envs.tasks.base import PandaTaskConfig, cube_pose
from mjx_envs.tasks.extraction import ExtractionTask, extraction_terms


@dataclasses.dataclass(frozen=True)
class RandomCubeConfig(PandaTaskConfig):
  episode_length: int = 60
  placement_low: tuple[float, float] = (0.35, -0.25)
  """Lower corner (x, y) [m] of the box the cube is placed in (robot base at the origin)."""
  placement_high: tuple[float, float] = (0.65, 0.25)
  """Upper corner (x, y) [m] of that box."""
  reach_threshold: float = 0.05
  """Gripper (TCP) to cube-centre distance [m] that counts as reached."""
  reward_scales: dict[str, float] = dataclasses.field(
      default_factory=lambda: {
          "gripper_to_cube": 10.0,    # alpha of eq. 3.14, as grasp extraction (docs/tasks.md)
          "cube_from_center": 10.0,   # beta of eq. 3.15, as grasp extraction
          "task_complete": 1000.0,    # eq. 3.16
      }
  )


class RandomCubeTask(ExtractionTask):
  """One yellow cube, uniformly placed with a random yaw; no zone marker (the zone moves with it).

  Observation: Table 3.1 robot part (32), cube position (3), zone centre (3) -> 38.
  """

  config: RandomCubeConfig

  def scene(self):
    return (panda.Cube("cube"),), ()

  def initial_objects(self, key):
    xy_key, yaw_key = jax.random.split(key)
    xy = jax.random.uniform(
        xy_key, (2,), minval=jnp.asarray(self.config.placement_low),
        maxval=jnp.asarray(self.config.placement_high),
    )
    yaw = jax.random.uniform(yaw_key, (), minval=-jnp.pi / 4, maxval=jnp.pi / 4)
    half = self.cubes[0].half_size
    zone_center = jnp.concatenate([xy, jnp.array([half])])
    return cube_pose(xy, yaw, half)[None], {"zone_center": zone_center}

  def terms(self, data, info):
    cube, is_grasped = self.cube_pos(data, 0), info["grasped"][0]
    distance = jnp.linalg.norm(self.tcp_pos(data) - cube)
    return extraction_terms(self.tcp_pos(data), cube, info["zone_center"], is_grasped), distance


@register("reach_random_cube", RandomCubeConfig)
class ReachRandomCube(RandomCubeTask):
  """Success when the gripper is within `reach_threshold` of the cube's centre."""

  def evaluate(self, prev, data, info):
    terms, distance = self.terms(data, info)
    success = distance < self.config.reach_threshold
    terms["task_complete"] = success.astype(jnp.float32)  # eq. 3.16
    return terms, {"success": success, "grasped": info["grasped"][0]}, info


@register("grasp_random_cube", RandomCubeConfig)
class GraspRandomCube(RandomCubeTask):
  """Success when the cube is grasped (both pads on it, gripper closed)."""

  def evaluate(self, prev, data, info):
    terms, _ = self.terms(data, info)
    is_grasped = info["grasped"][0]
    terms["task_complete"] = is_grasped.astype(jnp.float32)  # eq. 3.16
    return terms, {"success": is_grasped, "grasped": is_grasped}, info
