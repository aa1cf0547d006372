"""Cube extraction with vision-based observations (thesis §3.3, Figs 4.16-4.17): grasp extraction's
scene and rewards, observed through a fixed camera (RGB, depth and the cube's segmentation mask)
plus the robot part of Table 3.1, without the cube's or the zone's position.

The thesis trained two variants: one allowing only grasping strategies, one allowing the extraction
"by any means" (its agent learnt to push the cube out, ~30 %). The thesis gives no equations for
them; here:

* `vision_extraction_grasp`: grasp extraction exactly (eqs 3.14-3.16): success is the cube's centre
  out of the zone while it is grasped, and eq. 3.15 pays only while grasped.
* `vision_extraction_any`: success is the cube's centre out of the zone however it got there, and
  eq. 3.15's distance of the cube from the zone centre pays whether or not it is grasped (a pushed
  cube earns it too); eqs 3.14 and 3.16 as grasp extraction.

Both default to `obs_mode='vision'` (64 x 64 pixels, channels rgb, depth, segmentation: 5); any
option of `PandaTaskConfig` (image size, channels, camera pose) can be overridden, and
`obs_mode='state'` gives the low-dimensional observation of grasp extraction.

Beyond the thesis, `vision_object_isolation` is `object_isolation` (its scene, rewards, success and
failure exactly) observed through the same camera instead of the cubes' positions: the robot part and
a 64 x 64 rgb + depth image (4 channels). Depth alone would not tell the green target from the five
yellow distractors of the same size, and the per-cube segmentation masks would hand the policy the
cubes' identities as 6 more channels; colour is what the thesis's camera gives for that.
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp

from mjx_envs.registry import register
from mjx_envs.tasks import common
from mjx_envs.tasks.extraction import ExtractionConfig, ExtractionTask, GraspExtraction, extraction_terms
from mjx_envs.tasks.isolation import IsolationConfig, ObjectIsolation


@dataclasses.dataclass(frozen=True)
class VisionExtractionConfig(ExtractionConfig):
  obs_mode: str = "vision"
  reward_scales: dict[str, float] = dataclasses.field(
      default_factory=lambda: {
          "gripper_to_cube": 1.0,     # alpha: 1, with which the vision runs in the README were trained
          "cube_from_center": 10.0,   # beta of eq. 3.15
          "task_complete": 1000.0,    # eq. 3.16
      }
  )


register("vision_extraction_grasp", VisionExtractionConfig)(GraspExtraction)


@register("vision_extraction_any", VisionExtractionConfig)
class VisionExtractionAny(ExtractionTask):
  """Cube extraction by any means (grasping, pushing, ...), 50 steps.

  Reward: alpha eq. 3.14 + beta d(cube, zone centre) (eq. 3.15 without its grasp condition) +
  1000 on success. Success: the cube's centre out of the zone (radius 0.12 m).
  """

  def evaluate(self, prev, data, info):
    cube, is_grasped = self.cube_pos(data, 0), info["grasped"][0]
    terms = extraction_terms(self.tcp_pos(data), cube, info["zone_center"], jnp.array(True))
    success = ~common.in_zone(cube[:2], info["zone_center"][:2], self.config.zone_radius)
    terms["task_complete"] = success.astype(jnp.float32)
    return terms, {"success": success, "grasped": is_grasped}, info


@dataclasses.dataclass(frozen=True)
class VisionIsolationConfig(IsolationConfig):
  obs_mode: str = "vision"
  image_channels: tuple[str, ...] = ("rgb", "depth")
  """The target is told from the distractors by its colour (module docstring)."""


register("vision_object_isolation", VisionIsolationConfig)(ObjectIsolation)
