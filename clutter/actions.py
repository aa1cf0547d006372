"""Candidate actions of one state (Boularias §4, §8): grasps and pushes sampled on the detected
objects, with their elevation-grid features.

Only objects at least `min_height` tall (`MIN_HEIGHT`, §8's 3 cm, by default) and at most
`MAX_LENGTH` long are acted on: §8 ignores objects lower than its obstacles, and the length limit
leaves out long walls.
"""

from __future__ import annotations

import numpy as np

import kernel_rl as kr
from clutter import features as ft
from clutter.primitives import Grasp, Push

NUM_CANDIDATES = 16  # K: at most this many actions per state, drawn without replacement
MIN_HEIGHT, MAX_LENGTH = 0.03, 0.15  # [m]


def candidates(grid, seg, rng: np.random.Generator, num_candidates: int = NUM_CANDIDATES,
               min_height: float = MIN_HEIGHT):
  """Sampled grasps and pushes on the eligible detected objects, and their features.

  Per eligible object: 2 grasps (closing along its principal axis and across it) and 4 pushes (along
  +-axis and +-across), at the middle of its extent; at most `num_candidates` of them are kept, drawn
  with `rng`.

  Args:
    grid: [H, W, 3] world points; seg: the state's `segmentation.Segmentation` (numpy).

  Returns:
    actions: list of `Grasp` / `Push`; features: [len, FEATURE_DIM] float32; types: [len] int
    (kernel_rl.GRASP / kernel_rl.PUSH).
  """
  pts = grid.reshape(-1, 3)[:, :2]
  heights = seg.height
  centers = seg.object_center
  actions, feats, types = [], [], []
  for m in np.where(seg.object_valid)[0]:
    mine = pts[seg.labels == m]
    axis = np.arctan2(seg.object_axis[m, 1], seg.object_axis[m, 0])
    frame = np.array([seg.object_axis[m], [-seg.object_axis[m, 1], seg.object_axis[m, 0]]])
    lo, hi = (mine @ frame.T).min(0), (mine @ frame.T).max(0)
    if seg.object_height[m] < min_height or hi[0] - lo[0] > MAX_LENGTH:
      continue
    # The contact point (§4: the object's centre from segmentation) is the middle of the object's
    # extent in its principal frame, not the centroid of its visible points: the camera sees more
    # of a cylinder's near side, which pulls the centroid up to 5 mm toward it, more than a
    # centred grasp of the 6 cm pipe with the 8 cm opening tolerates (about 2 mm).
    top = float(seg.object_height[m])
    point = (*((lo + hi) / 2 @ frame).astype(float), top)
    for k in range(2):
      a = axis + k * np.pi / 2
      actions.append(Grasp(point, a))
      feats.append(ft.pad(ft.grasp_features(pts, heights, point, a, actions[-1].opening)))
      types.append(kr.GRASP)
    for k in range(4):
      a = axis + k * np.pi / 2
      u = np.array([np.cos(a), np.sin(a)])
      reach = float(np.max(-(mine - np.asarray(point[:2])) @ u))
      actions.append(Push(point, a, reach))
      feats.append(ft.pad(ft.push_features(pts, heights, centers[:, :2] * seg.object_valid[:, None]
                                           + 1e3 * ~seg.object_valid[:, None], m, a)))
      types.append(kr.PUSH)
  if len(actions) > num_candidates:
    keep = np.sort(rng.choice(len(actions), num_candidates, replace=False))
    actions, feats, types = [actions[i] for i in keep], [feats[i] for i in keep], [types[i] for i in keep]
  return actions, np.asarray(feats, np.float32).reshape(-1, ft.FEATURE_DIM), np.asarray(types)
