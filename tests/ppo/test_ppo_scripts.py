"""The entry points: typed CLIs with --help, and (slow) a real kill -9 of the sweep CLI, then --resume."""

import os
import pathlib
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
ENV = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")])))


def _cli(*args, **kwargs):
  return subprocess.run([sys.executable, *args], cwd=ROOT, env=ENV, capture_output=True, text=True, **kwargs)


@pytest.mark.parametrize(
    "script, flags",
    [("scripts/sweep.py", ["--ent-coefs", "--clip-ranges", "--seeds", "--total-steps", "--num-envs", "--resume"]),
     ("scripts/evaluate.py", ["--policy", "--episodes"]),
     ("benchmarks/ppo_throughput.py", ["--json", "--quick", "--task", "--network", "--task-options"]),
     ("benchmarks/render_throughput.py", ["--json", "--quick", "--batch", "--sizes", "--methods"]),
     # SB3's script and benchmark import SB3 only once they run: --help works without the extra.
     ("scripts/sb3_train.py", ["--total-steps", "--num-envs", "--ent-coef", "--eval-envs"]),
     ("benchmarks/sb3_comparison.py", ["--json", "--quick", "--chunks", "--reward-factor"])],
)
def test_help(script, flags):
  result = _cli(script, "--help", timeout=60)
  assert result.returncode == 0, result.stderr
  for flag in flags:
    assert flag in result.stdout, flag


@pytest.mark.slow
def test_sweep_cli_killed_with_sigkill_resumes(tmp_path):
  args = ["scripts/sweep.py", "--task", "point_reach", "--ent-coefs", "0", "0.01", "--seeds", "2",
          "--num-envs", "8", "--n-steps", "50", "--num-minibatches", "4", "--n-epochs", "2",
          "--total-steps", str(8 * 50 * 30), "--updates-per-chunk", "1"]
  subprocess.run([sys.executable, *args, "--out", str(tmp_path / "straight")], cwd=ROOT, env=ENV, check=True,
                 capture_output=True)

  out = tmp_path / "killed"
  proc = subprocess.Popen([sys.executable, *args, "--out", str(out)], cwd=ROOT, env=ENV,
                          stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
  while not (out / "metrics.npz").exists():
    time.sleep(0.01)
    assert proc.poll() is None, "finished before it could be killed"
  proc.send_signal(signal.SIGKILL)
  proc.wait()
  assert not (out / "summary.json").exists()

  subprocess.run([sys.executable, *args, "--out", str(out), "--resume"], cwd=ROOT, env=ENV, check=True,
                 capture_output=True)
  with np.load(out / "metrics.npz") as resumed, np.load(tmp_path / "straight" / "metrics.npz") as straight:
    for key in straight.files:
      if key not in ("charts/sps", "label"):
        np.testing.assert_allclose(resumed[key], straight[key], atol=1e-6, rtol=0, err_msg=key)
