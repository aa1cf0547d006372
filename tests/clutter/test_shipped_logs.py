"""The shipped clutter results hang together on any machine: results/clutter/summary.json is what the
report code makes of the shipped logs (results/clutter/logs_<scene>.npz). The logs themselves are not
rerun here: another CPU rounds the physics and the segmentation otherwise, and a few steps later takes
other actions; that a run reproduces is tested on the machine at hand (tests/scripts/test_clear_clutter.py,
an uninterrupted run against one killed and resumed again and again)."""

import json
import os

import numpy as np
import pytest

from clutter import report

RESULTS = os.path.join(os.path.dirname(__file__), "..", "..", "results", "clutter")
with open(os.path.join(RESULTS, "summary.json")) as _f:
  SHIPPED = json.load(_f)


def _assert_close(got, want, where=""):
  """Equal structure and integers; floats to a few ulps (numpy's sums may round otherwise on
  another CPU)."""
  if isinstance(want, dict):
    assert sorted(got) == sorted(want), where
    for k in want:
      _assert_close(got[k], want[k], f"{where}.{k}")
  elif isinstance(want, list):
    assert len(got) == len(want), where
    for i, (g, w) in enumerate(zip(got, want)):
      _assert_close(g, w, f"{where}[{i}]")
  elif isinstance(want, float) or isinstance(got, float):
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=0, err_msg=where)
  else:
    assert got == want, where


@pytest.mark.parametrize("scene", sorted(SHIPPED))
def test_shipped_summary_is_recomputed_from_the_shipped_logs(scene, tmp_path):
  logs = report.load_logs(os.path.join(RESULTS, f"logs_{scene}.npz"))
  steps = len(logs["model"][0]["reward"])
  summary = report.figures(logs, steps, str(tmp_path), 0.5, scene)
  _assert_close(json.loads(json.dumps(summary)), SHIPPED[scene], scene)
