"""scripts/clear_clutter.py: a run killed mid-way resumes without losing or repeating a step;
edge cases of its settings and of its summary."""

import json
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
        if json.loads(str(f["meta"]))["t"] >= 3:
          break
    time.sleep(0.05)
  proc.send_signal(signal.SIGKILL)
  proc.wait()
  with np.load(out / "model_0.npz") as f:
    done = len(f["reward"])
  assert 3 <= done < 6
  with np.load(agent) as f:
    resumed_at = json.loads(str(f["meta"]))["t"]  # the resumed process's first step
  resumed = _run(out, "--resume")
  assert resumed.wait(timeout=600) == 0, resumed.stderr.read()[-2000:]
  with np.load(tmp_path / "ref" / "model_0.npz") as a, np.load(out / "model_0.npz") as b:
    assert len(b["reward"]) == 6
    for key in ("reward", "type", "predicted", "num_candidates"):
      np.testing.assert_array_equal(a[key], b[key], err_msg=key)
    np.testing.assert_array_equal(a["states"], b["states"])
    # the first decision of each process compiled: the summary's decision time leaves both out
    assert np.flatnonzero(b["cold"]).tolist() == [0, resumed_at]
    warm = np.delete(b["decision_s"], [0, resumed_at])
  with open(out / "summary.json") as f:
    summary = json.load(f)
  np.testing.assert_allclose(summary["model"]["mean_decision_s"], warm.mean())


@pytest.mark.slow
def test_one_step_run_writes_its_summary(tmp_path):
  env = dict(os.environ, PYTHONPATH=ROOT)
  proc = subprocess.run([sys.executable, SCRIPT, "--steps", "1", "--repetitions", "1",
                         "--learners", "model", "--out", str(tmp_path)], env=env,
                        capture_output=True, text=True, timeout=600)
  assert proc.returncode == 0, proc.stderr[-2000:]
  with open(tmp_path / "summary.json") as f:
    summary = json.load(f)
  assert summary["model"]["mean_decision_s"] is None
  assert len(summary["model"]["total_reward"]) == 1


@pytest.mark.slow
def test_resume_with_another_bandwidth_rule_is_refused(tmp_path):
  env = dict(os.environ, PYTHONPATH=ROOT)
  args = [sys.executable, SCRIPT, "--steps", "1", "--repetitions", "1", "--learners", "model",
          "--out", str(tmp_path)]
  first = subprocess.run(args, env=env, capture_output=True, text=True, timeout=600)
  assert first.returncode == 0, first.stderr[-2000:]
  again = subprocess.run(args + ["--resume", "--cv-rule", "one_se"], env=env, capture_output=True,
                         text=True, timeout=600)
  assert again.returncode != 0
  assert "cv_rule = 'min', not 'one_se'" in again.stderr, again.stderr[-2000:]


@pytest.mark.parametrize("flags, field", [(["--steps", "0"], "steps"),
                                          (["--repetitions", "0"], "repetitions"),
                                          (["--learners", "cover_tree"], "learners"),
                                          (["--gamma", "1.0"], "gamma"),
                                          (["--cv-rule", "1se"], "cv_rule")])
def test_bad_settings_are_refused_naming_the_field(tmp_path, flags, field):
  proc = subprocess.run([sys.executable, SCRIPT, *flags, "--out", str(tmp_path / "out")],
                        env=dict(os.environ, PYTHONPATH=ROOT), capture_output=True, text=True,
                        timeout=300)
  assert proc.returncode != 0
  assert f"{field} must" in proc.stderr, proc.stderr[-2000:]
  assert not (tmp_path / "out").exists() or not os.listdir(tmp_path / "out")
