"""A NumPy model of `mjx_envs.tasks.point_reach.PointReach`, the independent reference of the adapter tests."""

import numpy as np

from mjx_envs.tasks.point_reach import PointReachConfig

# Short episodes and a wide success radius: both episode ends happen often in a few steps.
OPTIONS = {"episode_length": 4, "success_radius": 0.3}
CONFIG = PointReachConfig(**OPTIONS)


def point_reach_step(obs, action, config=CONFIG):
  """obs [..., 4] = (pos, target - pos), action [..., 2] -> (next obs, reward, success)."""
  pos, target = obs[..., :2], obs[..., :2] + obs[..., 2:]
  new = np.clip(pos + config.max_speed * np.clip(action, -1, 1), -config.arena, config.arena)
  before, after = np.linalg.norm(target - pos, axis=-1), np.linalg.norm(target - new, axis=-1)
  success = after < config.success_radius
  reward = config.progress_scale * (before - after) + config.success_bonus * success
  return np.concatenate([new, target - new], -1), reward, success
