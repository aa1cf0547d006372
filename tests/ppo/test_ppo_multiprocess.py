"""A warp sweep split over processes (ppo.multiprocess): 2 processes of scripts/sweep.py --distributed on
this host's CPU (warp runs its kernels on the CPU) write the one-process sweep's result, run for run, and
a process killed mid-run resumes with --resume to the same result.

Each process is a subprocess joined by jax.distributed through a local coordinator; this process computes
the one-process reference. 3 configurations x 2 seeds = 6 runs, so the shares [0, 1, 2] and [3, 4, 5]
cut a configuration's seeds apart (run r = c * S + s): each run's key must be its own, not its share's.

Runs are compared within float32 rounding, not bit for bit, for the reason ppo/sharding.py gives: a share
vmaps 3 runs where the one-process sweep vmaps 6, and XLA compiles another batch size into other (equally
valid) instruction sequences. Measured (jax 0.10.2, CPU): after 2 updates the losses differed by <= 2.4e-7
and summary.json was equal; the envs' physics
state after the contacts of 16 steps by up to 2.5e-4 (1 of 912 values of one leaf, hence STATE_TOL). Each test takes about 10 minutes on a loaded 2-core
host, nearly all of it compiling (warp kernels and the XLA programs; the warp kernel cache is reused).
"""

import dataclasses
import json
import os
import pathlib
import signal
import socket
import subprocess
import sys
import time

import jax
import numpy as np
import pytest
import tyro

import ppo
from ppo import multiprocess

pytest.importorskip("warp")

ROOT = pathlib.Path(__file__).resolve().parents[2]
ARGS = ["--task", "reach_random_cube", "--ent-coefs", "0", "0.01", "0.03", "--seeds", "2",
        "--num-envs", "4", "--n-steps", "8", "--n-epochs", "1", "--num-minibatches", "2",
        "--total-steps", str(2 * 4 * 8), "--updates-per-chunk", "1", "--eval-episodes", "3",
        "--task-options", '{"backend": "warp", "episode_length": 4}']
TIMEOUT = 900
RTOL, ATOL = 1e-5, 1e-5
STATE_TOL = 1e-3  # the envs' physics state amplifies the rounding: measured 2.5e-4 on 1 of 912 values


@pytest.fixture(scope="module")
def compile_cache(tmp_path_factory):
  """One persistent compilation cache for every subprocess: both shares (3 runs each) are one program."""
  return tmp_path_factory.mktemp("compile_cache")


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
  """The one-process sweep of ARGS, in this process (its one CPU device)."""
  out = tmp_path_factory.mktemp("one_process")
  cfg = tyro.cli(ppo.SweepConfig, args=ARGS + ["--out", str(out)])
  ppo.run_sweep(cfg, progress=False)
  return out


def test_shares_cover_every_run_once_in_contiguous_blocks(rng):
  for _ in range(20):
    processes = int(rng.integers(1, 9))
    runs = int(rng.integers(processes, 40))
    got = multiprocess.shares(runs, processes)
    assert len(got) == processes
    np.testing.assert_array_equal(np.concatenate(got), np.arange(runs))  # each run once, in order
    sizes = [len(share) for share in got]
    assert max(sizes) - min(sizes) <= 1 and min(sizes) >= 1, sizes


def test_bad_splits_are_clear_errors(tmp_path):
  with pytest.raises(ValueError, match="3 run.*4 processes"):
    multiprocess.shares(3, 4)
  cfg = tyro.cli(ppo.SweepConfig, args=ARGS + ["--out", str(tmp_path)])
  with pytest.raises(ValueError, match="train_seconds=5"):
    multiprocess.run_split_sweep(dataclasses.replace(cfg, train_seconds=5.0), progress=False)
  with pytest.raises(ValueError, match="devices=2"):
    multiprocess.run_split_sweep(dataclasses.replace(cfg, devices=2), progress=False)
  assert not any(tmp_path.iterdir())  # refused before anything is written


def _launch(out: pathlib.Path, cache: pathlib.Path, *extra: str) -> list[subprocess.Popen]:
  with socket.socket() as s:
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
  env = dict(os.environ, JAX_PLATFORMS="cpu", CLUTTER_RL_COMPILE_CACHE=str(cache),
             PYTHONPATH=os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")])))
  launch = ["--out", str(out), "--distributed", "--coordinator-address", f"127.0.0.1:{port}", "--num-processes", "2"]
  return [subprocess.Popen([sys.executable, "scripts/sweep.py", *ARGS, *launch, "--process-id", str(k), *extra],
                           cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
          for k in range(2)]


def _finish(procs: list[subprocess.Popen]) -> list[str]:
  outputs = []
  for proc in procs:
    try:
      stdout, stderr = proc.communicate(timeout=TIMEOUT)
    except subprocess.TimeoutExpired:
      for p in procs:
        p.kill()
      pytest.fail(f"scripts/sweep.py --distributed ran past {TIMEOUT} s (a deadlock?): {proc.communicate()[1][-4000:]}")
    assert proc.returncode == 0, stderr[-4000:]
    outputs.append(stdout)
  return outputs


def _assert_same_runs(out: pathlib.Path, reference: pathlib.Path) -> None:
  """Every metric, state array and summary entry of `out` equals the one-process sweep's within float32
  rounding (integers and records exactly)."""
  for name, skip in (("metrics.npz", ("charts/sps",)), ("checkpoint.npz", ("metrics/charts/sps",))):
    with np.load(out / name) as got, np.load(reference / name) as want:
      assert sorted(got.files) == sorted(want.files), name
      for key in want.files:
        if key not in skip:
          if want[key].dtype.kind in "USiub":  # run records, seeds, labels, step counts: exactly
            np.testing.assert_array_equal(got[key], want[key], err_msg=f"{name} {key}")
          else:
            tol = STATE_TOL if key.startswith("state/") else RTOL
            np.testing.assert_allclose(got[key], want[key], rtol=tol, atol=tol, err_msg=f"{name} {key}")
  got, want = (json.loads((d / "summary.json").read_text()) for d in (out, reference))
  assert len(got) == len(want) == 6
  for g, w in zip(got, want):
    assert g.keys() == w.keys()
    for k in w:
      assert g[k] == pytest.approx(w[k], rel=RTOL, abs=ATOL, nan_ok=True), (k, g, w)
  got, want = (json.loads((d / "config.json").read_text()) for d in (out, reference))
  for key in ("task_config", "run_hash", "schedule", "grid", "seeds"):
    assert got[key] == want[key], key
  # each process's contact buffer is sized for its own 3 runs x 4 envs (the one process's for 6 x 4)
  assert got["physics"] == {**want["physics"], "max_worlds": 3 * 4}
  assert got["devices"] == {"platform": "cpu", "count": 2, "processes": 2, "padded_runs": 6, "split": "processes"}
  got, want = (ppo.load_policy(d / "best_policy.msgpack") for d in (out, reference))
  assert got.meta.keys() == want.meta.keys() and got.meta["seed"] == want.meta["seed"]
  for a, b in zip(*(jax.tree.leaves(p.params) for p in (got, want))):
    np.testing.assert_allclose(a, b, rtol=RTOL, atol=ATOL)
  assert (out / "curves.png").stat().st_size > 0
  events = lambda d: sorted(p.parent.relative_to(d) for p in (d / "tensorboard").rglob("events*"))
  assert events(out) == events(reference) and len(events(out)) == 6


def test_two_processes_equal_one_process(reference, compile_cache, tmp_path):
  tic = time.perf_counter()
  stdout = _finish(_launch(tmp_path, compile_cache))
  print(f"2 processes: {time.perf_counter() - tic:.0f} s")
  assert "on 2 device(s)" in stdout[0] and "final_success_rate" not in stdout[1]  # process 0 reports
  for k in range(2):
    with np.load(multiprocess.share_folder(tmp_path, k) / "checkpoint.npz") as share:
      assert share["state/00000"].shape[0] == 3  # each process trained its 3 runs only
  _assert_same_runs(tmp_path, reference)


@pytest.mark.slow
def test_a_killed_process_resumes_to_the_same_result(reference, compile_cache, tmp_path):
  """Process 1 killed (SIGKILL) after its first chunk's checkpoint; the same command with --resume on both
  continues every share from its last chunk and merges the uninterrupted result."""
  procs = _launch(tmp_path, compile_cache)
  share = multiprocess.share_folder(tmp_path, 1) / "checkpoint.npz"
  deadline = time.monotonic() + TIMEOUT
  while not share.exists() and procs[1].poll() is None and time.monotonic() < deadline:
    time.sleep(0.05)
  procs[1].send_signal(signal.SIGKILL)
  procs[1].communicate()
  with np.load(share) as data:
    assert int(data["chunks_done"]) == 1
  tic = time.perf_counter()
  try:
    procs[0].communicate(timeout=TIMEOUT)  # jax.distributed ends the process whose peer is lost
  except subprocess.TimeoutExpired:
    procs[0].kill()
    pytest.fail("process 0 went on waiting for its killed peer")
  print(f"process 0 ended {time.perf_counter() - tic:.0f} s after its peer was killed")
  assert procs[0].returncode != 0 and not (tmp_path / "summary.json").exists()

  _finish(_launch(tmp_path, compile_cache, "--resume"))
  _assert_same_runs(tmp_path, reference)
