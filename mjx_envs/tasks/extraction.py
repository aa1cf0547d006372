"""Grasp extraction (thesis §3.3, eqs 3.14-3.17) and extraction with improved grasping (eqs
3.18-3.20): lead a yellow cube out of a white zone while it is grasped.

Layout (the thesis pictures it, Fig. 3.4, without numbers): the zone is a disc of radius 0.12 m
centred at (0.5, 0) (robot base at the origin), the cube rests at its centre with yaw 0, the same
every episode. "In the zone" is the cube centre's (x, y) inside the disc (`common.in_zone`). The
zone centre of eq. 3.15 is the point (0.5, 0, h) at the resting cube's centre height h, so that
d_CubeFromCenter starts at 0.

Constants the thesis leaves open, in the configs: alpha = 10 (eq. 3.14) and beta = 10 (eq. 3.15). With
alpha = 1 the approach term, 1/(100 d + 1) ~ 0.02 at the start's d ~ 0.5 m, was too weak for the TCP to
find the cube (docs/tasks.md has the measurement). Hovering on the cube pays at most alpha = 10 per step;
carrying it grasped keeps that term and adds beta d(cube, zone centre) (1.2 per step at the zone's edge).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from mjx_envs import panda
from mjx_envs.registry import register
from mjx_envs.tasks import common
from mjx_envs.tasks.base import PandaTask, PandaTaskConfig, cube_pose


def extraction_terms(
    tcp: jax.Array, cube: jax.Array, zone_center: jax.Array, is_grasped: jax.Array
) -> dict[str, jax.Array]:
  """The grasp-extraction shaping terms, unscaled (the scales are alpha and beta).

  Args:
    tcp: [3] gripper (TCP) position; cube: [3] cube centre; zone_center: [3]; is_grasped: [] bool.
  """
  d_gripper = jnp.linalg.norm(tcp - cube)
  d_center = jnp.linalg.norm(cube - zone_center)
  return {
      "gripper_to_cube": common.gripper_to_cube_reward(d_gripper),  # eq. 3.14 (x alpha)
      "cube_from_center": jnp.where(is_grasped, d_center, 0.0),     # eq. 3.15 (x beta)
  }


def extraction_success(cube: jax.Array, zone_center: jax.Array, radius: float,
                       is_grasped: jax.Array) -> jax.Array:
  """Grasp extraction's success criterion: the cube is out of the zone while grasped."""
  return ~common.in_zone(cube[:2], zone_center[:2], radius) & is_grasped


@dataclasses.dataclass(frozen=True)
class ExtractionConfig(PandaTaskConfig):
  episode_length: int = 50
  zone_center: tuple[float, float] = (0.5, 0.0)
  """(x, y) [m] of the white zone's centre."""
  zone_radius: float = 0.12
  """Radius [m] of the white zone."""
  cube_yaw: float = 0.0
  """Yaw [rad] of the cube at the start (the same every episode)."""
  reward_scales: dict[str, float] = dataclasses.field(
      default_factory=lambda: {
          "gripper_to_cube": 10.0,  # alpha of eq. 3.14 (thesis leaves it open): 10, see docs/tasks.md
          "cube_from_center": 10.0,   # beta of eq. 3.15 (thesis leaves it open)
          "task_complete": 1000.0,    # eq. 3.16
      }
  )


class ExtractionTask(PandaTask):
  """A yellow cube (index 0) in the white zone; `info['zone_center']` [3] is the zone centre."""

  config: ExtractionConfig

  def scene(self):
    zone = panda.Marker("zone", self.config.zone_center, self.config.zone_radius, panda.ZONE_WHITE)
    return (panda.Cube("cube"),), (zone,)

  def zone_center(self) -> jax.Array:
    """[3] the zone centre at the resting cube's centre height."""
    return jnp.array([*self.config.zone_center, self.cubes[0].half_size], jnp.float32)

  def initial_objects(self, key):
    center = self.zone_center()
    pose = cube_pose(center[:2], jnp.asarray(self.config.cube_yaw), self.cubes[0].half_size)
    return pose[None], {"zone_center": center}

  def task_observation(self, data, info):
    return jnp.concatenate([self.cube_pos(data, 0), info["zone_center"]])


@register("grasp_extraction", ExtractionConfig)
class GraspExtraction(ExtractionTask):
  """Thesis "Grasp extraction" (eqs 3.14-3.17), 50 steps.

  Observation: Table 3.1 robot part (32), cube position (3), zone centre (3) -> 38.
  Reward: alpha eq. 3.14 + beta eq. 3.15 + 1000 eq. 3.16.
  Success: the cube's centre out of the zone (radius 0.12 m) while it is grasped.
  """

  def evaluate(self, prev, data, info):
    cube, is_grasped = self.cube_pos(data, 0), info["grasped"][0]
    terms = extraction_terms(self.tcp_pos(data), cube, info["zone_center"], is_grasped)
    success = extraction_success(cube, info["zone_center"], self.config.zone_radius, is_grasped)
    terms["task_complete"] = success.astype(jnp.float32)  # eq. 3.16
    return terms, {"success": success, "grasped": is_grasped}, info


# ---- extraction with improved grasping ----------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class GraspAreasConfig(ExtractionConfig):
  episode_length: int = 60
  grasp_area_axes: tuple[int, ...] = (0,)
  """Cube-local axes whose two opposite side faces carry a pair of grasp areas (0 = x, 1 = y)."""
  grasp_area_tolerance: float = 0.02
  """Largest distance [m] from a fingertip pad's centre to its grasp-area point (a face centre)
  for a good grasp. The pad centre sits 6 mm behind the face it touches, so this allows ~1.9 cm
  off the face's centre on a 5 cm face; an edge grasp (thesis Fig. 3.1) is >= 2.5 cm off."""
  reward_scales: dict[str, float] = dataclasses.field(
      default_factory=lambda: {
          "gripper_to_cube": 10.0,  # alpha of eq. 3.14 (thesis leaves it open): 10, see docs/tasks.md
          "cube_from_center": 10.0,          # beta of eq. 3.15
          "grasping_pos": 10.0,              # eq. 3.18
          "task_complete": 1000.0,           # eq. 3.19, any grasp
          "task_complete_good_grasp": 1000.0,  # eq. 3.19, the extra 1000 (2000 in all)
      }
  )


@dataclasses.dataclass(frozen=True)
class GraspAreas1PairConfig(GraspAreasConfig):
  grasp_area_axes: tuple[int, ...] = (0,)


@dataclasses.dataclass(frozen=True)
class GraspAreas2PairsConfig(GraspAreasConfig):
  grasp_area_axes: tuple[int, ...] = (0, 1)


def grasp_areas_terms(success: jax.Array, good: jax.Array) -> dict[str, jax.Array]:
  """Eqs 3.18-3.19 as unit indicators (scales 10, 1000 and the extra 1000)."""
  return {
      "grasping_pos": good.astype(jnp.float32),                        # eq. 3.18
      "task_complete": success.astype(jnp.float32),                    # eq. 3.19 (1000)
      "task_complete_good_grasp": (success & good).astype(jnp.float32),  # eq. 3.19 (2000 in all)
  }


class GraspAreasTask(ExtractionTask):
  """Thesis "Extraction with improved grasping" (eqs 3.18-3.20), 60 steps, the layout of grasp
  extraction.

  Grasp areas (Fig. 3.5) are the centres of pairs of opposite side faces: one pair on the cube's
  local +-x faces, or two pairs on the +-x and +-y faces. With the cube at yaw 0 and the gripper's
  home yaw (fingers closing along world y), the one-pair cube must be grasped with the hand turned
  by 90 degrees. The observation gets the areas' world positions (Fig. 3.6) after the cube centre
  and zone centre: 32 + 6 + 6 (one pair) or + 12 (two pairs) -> 44 or 50.

  A good grasp: grasped, and each fingertip pad's centre (`left_pad_pos` / `right_pad_pos`
  sensors) within `grasp_area_tolerance` of one point of the same pair. Success is grasp
  extraction's; `success_good_grasp` also reports success with a good grasp.
  """

  config: GraspAreasConfig

  def area_points(self, data) -> jax.Array:
    """[n_pairs, 2, 3] world positions of the grasp areas."""
    return common.face_centers(self.cube_pos(data, 0), self.cube_quat(data, 0),
                               self.cubes[0].half_size, self.config.grasp_area_axes)

  def task_observation(self, data, info):
    return jnp.concatenate([super().task_observation(data, info), self.area_points(data).ravel()])

  def evaluate(self, prev, data, info):
    cube, is_grasped = self.cube_pos(data, 0), info["grasped"][0]
    terms = extraction_terms(self.tcp_pos(data), cube, info["zone_center"], is_grasped)
    success = extraction_success(cube, info["zone_center"], self.config.zone_radius, is_grasped)
    good = common.good_grasp(is_grasped, self.pad_pos(data, "left"), self.pad_pos(data, "right"),
                             self.area_points(data), self.config.grasp_area_tolerance)
    terms.update(grasp_areas_terms(success, good))
    flags = {"success": success, "success_good_grasp": success & good, "grasped": is_grasped,
             "good_grasp": good}
    return terms, flags, info


register("extraction_grasp_areas_1pair", GraspAreas1PairConfig)(GraspAreasTask)
register("extraction_grasp_areas_2pairs", GraspAreas2PairsConfig)(GraspAreasTask)
