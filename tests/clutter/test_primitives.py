"""Grasp and push primitives on the native MuJoCo Panda (clutter.primitives)."""

import dataclasses

import numpy as np
import pytest

import clutter
from clutter import primitives as pr
from mjx_envs import panda


@pytest.fixture(scope="module")
def free_box():
  half = 0.025
  box = clutter.Shape("box", (half, half, half), (0.5, 0.05, half), mass=0.2)
  return pr.Executor(clutter.build((box,)))


def test_scripted_grasp_of_a_free_box_earns_reward_1(free_box):
  rng = np.random.default_rng()
  ex = free_box
  ex.reset()
  q = ex.data.qpos.copy()
  xy = np.array([0.45, -0.1]) + rng.uniform(0, 0.1, 2)
  q[ex.scene.object_qpos[0]:ex.scene.object_qpos[0] + 2] = xy
  ex.reset(q)
  # closing within 15 deg of a face normal: near the diagonal the 5 cm cube (7 cm across) leaves
  # the open fingers no room, a finger lands on a corner and the grasp is abandoned
  angle = rng.uniform(-np.pi / 12, np.pi / 12) + rng.integers(2) * np.pi / 2
  assert ex.grasp(pr.Grasp((xy[0], xy[1], 0.05), angle)) == 1.0
  assert ex.removed[0]
  # a grasp of empty table beside where the box was earns 0
  ex.reset(q)
  assert ex.grasp(pr.Grasp((xy[0], xy[1] + 0.12, 0.0), 0.0)) == 0.0


def test_paper_scene_needs_the_push_of_the_box():
  ex = pr.Executor(clutter.paper_scene())
  ex.reset()
  box, pipe = ex.object_positions()[:, :2]
  assert ex.grasp(pr.Grasp((*box, 0.06), 0.0)) == 0.0   # blocked by the pipe
  ex.reset()
  assert ex.grasp(pr.Grasp((*pipe, 0.06), 0.0)) == 0.0  # blocked by the box
  ex.reset()
  ex.push(pr.Push((*box, 0.06), 0.0, 0.025))
  moved = ex.object_positions()
  assert moved[1, 0] - pipe[0] > 0.05                   # the pipe rolled forward
  assert ex.grasp(pr.Grasp((*moved[1, :2], 0.06), 0.0)) == 1.0
  assert ex.grasp(pr.Grasp((*moved[0, :2], 0.06), 0.0)) == 1.0
  assert ex.removed.all()


def test_state_round_trip(free_box):
  ex = free_box
  ex.reset()
  ex.push(pr.Push((0.5, 0.05, 0.05), 0.3, 0.025))
  state = ex.state()
  qpos = ex.data.qpos.copy()
  ex.reset()
  ex.set_state(state)
  np.testing.assert_array_equal(ex.data.qpos, qpos)
  np.testing.assert_array_equal(ex.state(), state)


def test_pipe_at_the_corridor_front_is_graspable_and_pushed_on_leaves_it():
  # the closed corridor's trap: a pipe resting against a front wall could not be grasped
  ex = pr.Executor(clutter.paper_scene())
  rng = np.random.default_rng()
  q = ex.scene.initial_qpos()
  box, pipe = ex.scene.object_qpos
  q[box] += 0.09  # where the box push leaves it
  q[pipe] = clutter.scene.CORRIDOR_END_X - clutter.scene.PIPE_RADIUS - rng.uniform(0.0, 0.01)
  ex.reset(q)
  at = ex.object_positions()
  assert not clutter.left_corridor(at).any()
  state = ex.state()
  assert ex.grasp(pr.Grasp((*at[1, :2], 0.06), 0.0)) == 1.0
  ex.set_state(state)
  ex.push(pr.Push((*at[1, :2], 0.06), 0.0, clutter.scene.PIPE_RADIUS))
  assert clutter.left_corridor(ex.object_positions()).tolist() == [False, True]


def test_wall_groups_join_touching_walls():
  rng = np.random.default_rng()
  x = rng.uniform(0.4, 0.6)
  wall = lambda pos, size: clutter.Shape("box", size, pos)
  walls = (wall((x, 0.0, 0.02), (0.01, 0.1, 0.02)),          # touches the next one's end
           wall((x + 0.11, 0.11, 0.02), (0.1, 0.01, 0.02)),
           wall((x + 0.11, -0.3, 0.02), (0.1, 0.01, 0.02)),   # apart
           # rotated 90 deg about z: its 0.1 m half length lies along y, touching the first wall
           wall((x - 0.02, -0.2, 0.02), (0.1, 0.01, 0.02)))
  walls = walls[:3] + (dataclasses.replace(walls[3], quat=(np.cos(np.pi / 4), 0, 0,
                                                            np.sin(np.pi / 4))),)
  scene = clutter.build((), walls)
  group = clutter.wall_groups(scene)
  assert group[0] == group[1] == group[3] != group[2]


def _top(shape):
  return 2 * (shape.size[2] if shape.kind == "box" else shape.size[0])


def test_a_blocked_grasp_leaves_the_objects_in_place():
  """A grasp across the depth of either object of a corridor scene (the paper's family) lands a
  finger on the other object: it is abandoned (`grasp_blocked`), earns 0, and moves no object by
  more than 5 mm. Before issue #36 the fast descent kicked the neighbour (27 of 40 such grasps
  moved one by more than 5 mm, a pipe by up to 6.7 cm)."""
  rng = np.random.default_rng()
  moved = []
  for _ in range(3):
    scene = clutter.random_corridor(np.random.default_rng(int(rng.integers(1 << 31))))
    ex = pr.Executor(scene)
    ex.reset()
    start, state = ex.object_positions(), ex.state()
    for i, shape in enumerate(scene.objects):
      ex.set_state(state)
      # centred to +-3 mm, closing along x (across the object's depth) to +-5 degrees
      point = (*(start[i, :2] + rng.uniform(-0.003, 0.003, 2)), _top(shape))
      assert ex.grasp(pr.Grasp(point, float(np.deg2rad(rng.uniform(-5, 5))))) == 0.0
      assert ex.grasp_blocked
      moved.append(np.max(np.linalg.norm(ex.object_positions() - start, axis=1)))
  assert max(moved) < 0.005, np.round(np.array(moved) * 1000, 1)


def test_the_blocked_grasp_of_before_issue_36_is_kept_as_an_option():
  """abandon_blocked=False keeps the old primitive (for the ablation of the world's premises): its
  fast descent onto the paper scene's box kicks the pipe away by more than 5 mm."""
  ex = pr.Executor(clutter.paper_scene(), abandon_blocked=False)
  ex.reset()
  start = ex.object_positions()
  assert ex.grasp(pr.Grasp((*start[0, :2], 0.06), np.pi)) == 0.0
  assert ex.grasp_blocked
  assert np.linalg.norm(ex.object_positions()[1] - start[1]) > 0.005
