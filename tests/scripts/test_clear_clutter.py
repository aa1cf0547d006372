"""scripts/clear_clutter.py: a run killed mid-way resumes without losing or repeating a step."""

import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
SCRIPT = os.path.join(ROOT, "scripts", "clear_clutter.py")
ARGS = ["--steps", "6", "--repetitions", "1", "--learners", "model"]


def _run(out, *extra):
  env = dict(os.environ, PYTHONPATH=ROOT)
  return subprocess.Popen([sys.executable, SCRIPT, *ARGS, "--out", str(out), *extra], env=env,
                          stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)


@pytest.mark.slow
def test_killed_run_resumes_without_losing_a_step(tmp_path):
  reference = _run(tmp_path / "ref")
  assert reference.wait(timeout=600) == 0, reference.stderr.read()[-2000:]
  out = tmp_path / "killed"
  proc = _run(out)
  agent = out / "model_0.agent.npz"
  deadline = time.time() + 600
  while time.time() < deadline:  # kill once three steps are recorded
    if agent.exists():
      with np.load(agent) as f:
        if int(eval(str(f["meta"]).replace("true", "True").replace("false", "False"))["t"]) >= 3:
          break
    time.sleep(0.05)
  proc.send_signal(signal.SIGKILL)
  proc.wait()
  with np.load(out / "model_0.npz") as f:
    done = len(f["reward"])
  assert 3 <= done < 6
  resumed = _run(out, "--resume")
  assert resumed.wait(timeout=600) == 0, resumed.stderr.read()[-2000:]
  with np.load(tmp_path / "ref" / "model_0.npz") as a, np.load(out / "model_0.npz") as b:
    assert len(b["reward"]) == 6
    for key in ("reward", "type", "predicted", "num_candidates"):
      np.testing.assert_array_equal(a[key], b[key], err_msg=key)
    np.testing.assert_array_equal(a["states"], b["states"])
