"""The clutter-clearing system of Boularias, Bagnell & Stentz (AAAI 2015) on a simulated Panda:
scene, perception, actions and the experiment around the `kernel_rl` learner.

    world = clutter.World()                                  # the paper's scene (§8), camera, executor
    grid, valid, seg_ids, seg = world.observe(key)           # depth image -> segmentation (§3)
    actions, features, types = clutter.candidates(grid, seg, rng)   # grasps and pushes (§4)
    reward = world.exec.grasp(actions[k])                    # the primitive in native MuJoCo

    clutter.run_experiment(clutter.Config(steps=100), "runs/clutter")   # §8, both learners

Modules, one per stage: `scene` (MuJoCo scenes: the paper's, its random family, random piles,
packed rows that need pushes), `primitives` (guarded top-down grasp and push), `segmentation` (§3,
jitted array stages), `features` (§4 elevation grids), `perception` (camera -> point cloud ->
segmentation, ARI), `actions` (candidate sampling), `experiment` (the §8 loop, resumable), `report`
(Figs. 6-8 and the summary).
"""

from clutter import actions, features, perception, primitives, report, scene, segmentation
from clutter.actions import candidates
from clutter.experiment import Config, run as run_experiment, run_repetition
from clutter.perception import CAMERA, World, object_ari
from clutter.primitives import Executor, Grasp, Push
from clutter.scene import (ClutterScene, Shape, build, corridor_scene, left_corridor, paper_scene,
                           random_corridor, random_packed, random_pile, wall_groups)
from clutter.segmentation import Segmentation, adjusted_rand_index, segment

__all__ = [
    "CAMERA",
    "ClutterScene",
    "Config",
    "Executor",
    "Grasp",
    "Push",
    "Segmentation",
    "Shape",
    "World",
    "actions",
    "adjusted_rand_index",
    "build",
    "candidates",
    "corridor_scene",
    "features",
    "left_corridor",
    "object_ari",
    "paper_scene",
    "perception",
    "primitives",
    "random_corridor",
    "random_packed",
    "random_pile",
    "report",
    "run_experiment",
    "run_repetition",
    "scene",
    "segment",
    "segmentation",
    "wall_groups",
]
