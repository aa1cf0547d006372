"""The clutter tables come out of the current code: the first steps of a shipped repetition, run
again, choose the same actions from the same candidates with the same rewards, ARI, predictions and
bandwidths (to float32 rounding: a run of 10 steps pads its programs to another capacity than the
shipped 100-step run). The paper's scene and pile logs of 2026-12-18 failed this (repetition 0
left them at steps 3-8) and were rerun (docs/results.md, "Clearing clutter")."""

import os

import numpy as np
import pytest

from clutter import experiment as ex
from clutter import report

RESULTS = os.path.join(os.path.dirname(__file__), "..", "..", "results", "clutter")
STEPS = 10


@pytest.mark.parametrize("scene, learner", [("paper", "model"), ("pile", "value_regression")])
def test_first_steps_of_a_shipped_repetition_come_out_again(scene, learner, tmp_path):
  shipped = report.load_logs(os.path.join(RESULTS, f"logs_{scene}.npz"))[learner][0]
  log = ex.run_repetition(learner, 0, ex.Config(scene=scene, steps=STEPS), str(tmp_path))
  for key in ("type", "reward", "num_candidates", "new_grasps", "new_pushes"):
    np.testing.assert_array_equal(log[key], shipped[key][:STEPS], err_msg=key)
  for key in ("ari", "predicted", "eps", "q_best_grasp", "q_best_push"):
    np.testing.assert_allclose(log[key], shipped[key][:STEPS], rtol=1e-5, atol=1e-6, err_msg=key)
