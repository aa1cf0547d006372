"""The entry points: typed CLIs with --help, Ctrl-C of the sweep CLI (while training, and mid-compile), and
(slow) a real kill -9 of the sweep CLI, then --resume."""

import os
import pathlib
import shlex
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


def _interrupt_message(stderr: str, out: pathlib.Path, args: list[str]) -> None:
  """Ctrl-C's exit: no traceback, and the exact command that resumes the run."""
  assert "Traceback" not in stderr and "KeyboardInterrupt" not in stderr, stderr[-3000:]
  assert f"Interrupted: {out} keeps every chunk finished so far. Resume it with:" in stderr, stderr[-3000:]
  command = stderr.strip().splitlines()[-1].strip()
  assert command == shlex.join([sys.executable, *args, "--resume"]), command


def _ctrl_c_heard() -> None:
  """In the child before exec: SIGINT at its default. A test run started in the background of a
  non-interactive shell (`cmd &`, as CI scripts do) ignores SIGINT, and Python keeps an ignored SIGINT
  ignored, so the Ctrl-C these tests send would go unheard (the run then finished with status 0)."""
  signal.signal(signal.SIGINT, signal.SIG_DFL)


POINT_REACH = ["--task", "point_reach", "--seeds", "1", "--num-envs", "4", "--n-steps", "20", "--num-minibatches",
               "2", "--n-epochs", "1", "--total-steps", str(4 * 20 * 12), "--updates-per-chunk", "1",
               "--task-options", '{"episode_length": 10}']
PANDA_MJX = ["--task", "reach_random_cube", "--seeds", "1", "--num-envs", "2", "--n-steps", "4", "--num-minibatches",
             "1", "--n-epochs", "1", "--total-steps", "8", "--task-options", '{"episode_length": 4, "backend": "mjx"}']


@pytest.mark.parametrize("task_args", [POINT_REACH, pytest.param(PANDA_MJX, marks=pytest.mark.slow)],
                         ids=["point_reach", "panda_mjx"])
def test_ctrl_c_during_the_compile_exits_at_once_with_the_resume_command(tmp_path, task_args):
  """Issue 17, item 9: Ctrl-C printed a JAX traceback and no --resume hint, and during a compile it waited
  for the compile. Sent while XLA compiles the training chunk (seconds for point_reach, minutes for a Panda
  task on mjx): exit status 130 within seconds, the compile not finished, no traceback, the exact resume
  command."""
  out = tmp_path / "run"
  args = ["scripts/sweep.py", *task_args, "--out", str(out)]
  proc = subprocess.Popen([sys.executable, *args], cwd=ROOT, env=dict(ENV, JAX_LOG_COMPILES="1"), preexec_fn=_ctrl_c_heard,
                          stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
  lines = []
  for line in proc.stderr:  # JAX logs each program's stages; XLA's compile of run_chunk follows this line
    lines.append(line)
    if "MLIR module conversion jit(run_chunk)" in line:
      break
  else:
    pytest.fail("no compile of run_chunk logged: " + "".join(lines[-20:]))
  tic = time.monotonic()
  proc.send_signal(signal.SIGINT)
  try:
    proc.wait(timeout=60)
  except subprocess.TimeoutExpired:
    proc.kill()
    pytest.fail("Ctrl-C waited for the compile")
  seconds = time.monotonic() - tic
  rest = proc.stderr.read()
  assert proc.returncode == 130, rest[-3000:]
  assert seconds < 15, seconds
  assert "Finished XLA compilation of jit(run_chunk)" not in rest  # it did not wait for the compile
  _interrupt_message(rest, out, args)
  assert not (out / "checkpoint.npz").exists()


@pytest.mark.slow
def test_ctrl_c_while_training_keeps_the_chunks_and_its_resume_command_completes(tmp_path):
  """Interrupted after a chunk: exit status 130, no traceback, the resume command, which completes the run."""
  out = tmp_path / "run"
  args = ["scripts/sweep.py", *POINT_REACH, "--no-tensorboard", "--out", str(out)]
  proc = subprocess.Popen([sys.executable, *args], cwd=ROOT, env=ENV, preexec_fn=_ctrl_c_heard, stdout=subprocess.PIPE,
                          stderr=subprocess.PIPE, text=True)
  deadline = time.monotonic() + 600
  while not (out / "metrics.npz").exists():
    assert proc.poll() is None and time.monotonic() < deadline, "ended or hung before its first chunk"
    time.sleep(0.01)
  proc.send_signal(signal.SIGINT)
  _, stderr = proc.communicate(timeout=60)
  assert proc.returncode == 130, stderr[-3000:]
  _interrupt_message(stderr, out, args)
  assert not (out / "summary.json").exists()
  command = shlex.split(stderr.strip().splitlines()[-1])
  resumed = _cli(*command[1:], timeout=600)
  assert resumed.returncode == 0, resumed.stderr[-3000:]
  with np.load(out / "metrics.npz") as m:
    np.testing.assert_array_equal(m["charts/env_steps"][0, 0], 80 * np.arange(1, 13))
  assert (out / "summary.json").exists()


def _script_module(script: str):
  import importlib.util  # pylint: disable=import-outside-toplevel
  spec = importlib.util.spec_from_file_location(pathlib.Path(script).stem + "_script", ROOT / script)
  module = importlib.util.module_from_spec(spec)
  sys.modules[spec.name] = module  # dataclasses look their module up
  spec.loader.exec_module(module)
  return module


@pytest.mark.parametrize("flag, field", [("--steps", "steps"), ("--num-envs", "num_envs")])
def test_rollout_refuses_a_count_below_one_naming_the_flag(flag, field, rng, monkeypatch):
  """--steps 0 printed nan and exited 0, --steps -3 failed in MLIR; both now name the flag, before JAX."""
  rollout = _script_module("scripts/rollout.py")
  monkeypatch.setattr(rollout.time, "perf_counter", lambda: pytest.fail("the rollout ran"))
  for value in (0, -int(rng.integers(1, 1000))):
    with pytest.raises(ValueError, match=f"{flag} must be >= 1, got {value}"):
      rollout.main(rollout.Args(task="point_reach", **{field: value}))


def test_sweep_cli_refuses_negative_devices_before_jax_starts(rng):
  """--devices -1 reached XLA as a host device count ('Unable to initialize backend cpu: vector::reserve')."""
  devices = -int(rng.integers(1, 100))
  result = _cli("scripts/sweep.py", "--devices", str(devices), "--out", os.devnull, timeout=120)
  assert result.returncode != 0
  assert f"devices={devices}: must be 0 (every visible device) or a device count >= 1" in result.stderr
  assert "Unable to initialize backend" not in result.stderr
