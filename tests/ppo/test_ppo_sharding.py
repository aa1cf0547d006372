"""The sweep over several devices: scripts/sweep.py on 4 CPU host devices (and, slow, 2 processes of 2
devices under jax.distributed) gives every run the result of the one-device sweep, pads a grid that the
devices do not divide, and resumes a one-device checkpoint on another device count.

XLA reads its device count once, when the backend starts, so every multi-device run is a subprocess;
this process has the one CPU device of tests/conftest.py and computes the references.

Runs are compared within float32 rounding, not bit for bit: each device vmaps its own block of runs,
and XLA may compile another batch size into other (equally valid) instruction sequences. Seen on
jax 0.12.1: blocks of 2 runs matched the one-device sweep bit for bit, blocks of 1 run differed by
<= 1.2e-6 after 4 updates. The runs here are short on purpose: training amplifies rounding, and over
tens of updates a run may drift well past any float tolerance (README, multi-device sweeps).
"""

import dataclasses
import json
import os
import pathlib
import socket
import subprocess
import sys

import numpy as np
import pytest
import tyro

import ppo
from mjx_envs import xla
from ppo import sharding

ROOT = pathlib.Path(__file__).resolve().parents[2]
# 3 configurations x 2 seeds = 6 runs: 4 devices get 2 each after padding to 8.
ARGS = ["--task", "point_reach", "--ent-coefs", "0", "0.01", "0.03", "--learning-rates", "1e-3", "--seeds", "2",
        "--num-envs", "8", "--n-steps", "40", "--n-epochs", "2", "--num-minibatches", "4",
        "--total-steps", str(4 * 8 * 40), "--updates-per-chunk", "2", "--task-options", '{"episode_length": 20}',
        "--eval-episodes", "32"]
RTOL, ATOL = 1e-5, 1e-5


class Killed(Exception):
  pass


def _env(num_devices: int | None) -> dict[str, str]:
  env = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")])))
  flags = [f for f in env.get("XLA_FLAGS", "").split() if not f.startswith(xla.DEVICE_COUNT_FLAG)]
  if num_devices is not None:
    flags.append(f"{xla.DEVICE_COUNT_FLAG}={num_devices}")
  env["XLA_FLAGS"] = " ".join(flags)
  return env


def _sweep_cli(*args: str, num_devices: int | None = None) -> subprocess.Popen:
  return subprocess.Popen([sys.executable, "scripts/sweep.py", *ARGS, *args], cwd=ROOT, env=_env(num_devices),
                          stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _finish(proc: subprocess.Popen, timeout: float = 300) -> str:
  try:
    stdout, stderr = proc.communicate(timeout=timeout)
  except subprocess.TimeoutExpired:
    proc.kill()
    stdout, stderr = proc.communicate()
    pytest.fail(f"scripts/sweep.py ran past {timeout} s (a deadlock?): {stderr[-4000:]}")
  assert proc.returncode == 0, stderr[-4000:]
  return stdout


def _assert_same_runs(out: pathlib.Path, reference: pathlib.Path) -> None:
  """Every metric, state array and summary entry of `out` equals the reference within float32 rounding."""
  for name, skip in (("metrics.npz", ("charts/sps", "label")), ("checkpoint.npz", ("metrics/charts/sps",))):
    with np.load(out / name) as got, np.load(reference / name) as want:
      assert sorted(got.files) == sorted(want.files), name
      for key in want.files:
        if key not in skip:
          assert got[key].shape == want[key].shape, (name, key)
          if want[key].dtype.kind in "US":  # the checkpoint's run record: the same run, whatever its devices
            np.testing.assert_array_equal(got[key], want[key], err_msg=f"{name} {key}")
          else:
            np.testing.assert_allclose(got[key], want[key], rtol=RTOL, atol=ATOL, err_msg=f"{name} {key}")
  got, want = (json.loads((d / "summary.json").read_text()) for d in (out, reference))
  assert len(got) == len(want) == 6
  for g, w in zip(got, want):
    assert g.keys() == w.keys()
    for k in w:
      assert g[k] == pytest.approx(w[k], rel=RTOL, abs=ATOL, nan_ok=True), (k, g, w)


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
  """The one-device sweep of ARGS, in this process."""
  out = tmp_path_factory.mktemp("one_device")
  cfg = tyro.cli(ppo.SweepConfig, args=ARGS + ["--out", str(out), "--devices", "1"])
  ppo.run_sweep(cfg, progress=False)
  record = json.loads((out / "config.json").read_text())["devices"]
  assert record["count"] == 1 and record["padded_runs"] == 6
  return cfg, out


def test_four_host_devices_equal_one_device(reference, tmp_path):
  """XLA_FLAGS=--xla_force_host_platform_device_count=4: scripts/sweep.py uses all 4, 6 runs padded to 8."""
  _, one_device = reference
  stdout = _finish(_sweep_cli("--out", str(tmp_path), num_devices=4))
  assert "on 4 device(s)" in stdout
  record = json.loads((tmp_path / "config.json").read_text())["devices"]
  assert record == {"platform": "cpu", "count": 4, "processes": 1, "padded_runs": 8}
  _assert_same_runs(tmp_path, one_device)
  # The runs really differ from one another (no run is a broadcast copy of a padded one).
  with np.load(tmp_path / "metrics.npz") as m:
    losses = m["losses/policy_loss"].reshape(6, -1)
    assert len({tuple(row) for row in losses.tolist()}) == 6


def test_one_device_checkpoint_resumes_on_three(reference, tmp_path):
  """Killed after its first chunk on one device, resumed by scripts/sweep.py --devices 3: the same result."""
  cfg, one_device = reference

  def kill_after_first_chunk(chunks_done):
    if chunks_done == 1:
      raise Killed

  with pytest.raises(Killed):
    ppo.run_sweep(dataclasses.replace(cfg, out=tmp_path), progress=False, on_chunk=kill_after_first_chunk)
  assert not (tmp_path / "summary.json").exists()
  stdout = _finish(_sweep_cli("--out", str(tmp_path), "--resume", "--devices", "3"))
  assert "on 3 device(s)" in stdout
  assert json.loads((tmp_path / "config.json").read_text())["devices"]["count"] == 3
  _assert_same_runs(tmp_path, one_device)


def test_layout_pads_and_shards_runs():
  """6 runs on 4 devices: padded with runs 0 and 1, 2 rows a device in run order, gathered back unpadded."""
  code = r"""
import numpy as np, jax, mjx_envs
mjx_envs.configure_cpu(4)
from ppo import sharding
x = np.random.default_rng().normal(size=(6, 3)).astype(np.float32)
layout = sharding.RunLayout(sharding.run_mesh(), 6)
assert (layout.num_devices, layout.padded_runs) == (4, 8)
g = layout.shard({"x": x})["x"]
assert g.shape == (8, 3)
padded = x[[0, 1, 2, 3, 4, 5, 0, 1]]
for shard in g.addressable_shards:
  i = jax.devices().index(shard.device)
  np.testing.assert_array_equal(np.asarray(shard.data), padded[2 * i : 2 * i + 2])
np.testing.assert_array_equal(layout.gather({"x": g})["x"], x)
doubled = sharding.parallel(lambda row: row * 2 + row.sum(), layout.mesh)(g)
np.testing.assert_allclose(layout.gather(doubled), x * 2 + x.sum(-1, keepdims=True), rtol=1e-6)
assert sharding.RunLayout(sharding.run_mesh(3), 6).padded_runs == 6
print("ok")
"""
  result = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=_env(None), capture_output=True, text=True,
                          timeout=120)
  assert result.returncode == 0 and "ok" in result.stdout, result.stderr[-4000:]


PANDA_STATE_CODE = r"""
import sys
import jax, jax.numpy as jnp, numpy as np, mjx_envs
mjx_envs.configure_cpu(4)
import ppo
from ppo import sharding, sweep
backend = sys.argv[1]
env = mjx_envs.make("reach_random_cube", backend=backend, episode_length=2)
trainer = ppo.make_train(env, ppo.PPOConfig(num_envs=2, n_steps=2, n_epochs=1, num_minibatches=1, hidden_sizes=(4,)),
                         total_steps=4, updates_per_chunk=1)
layout = sharding.RunLayout(sharding.run_mesh(), 3)  # 3 runs padded to 4, one a device
keys = np.asarray(jax.random.split(jax.random.PRNGKey(0), 3))
hparams = jax.tree.map(lambda x: np.full(3, x, np.float32), ppo.HParams())
# The real train state of this task, every leaf filled from the run's key: MJX's Data has zero-size
# leaves (history, plugin_state, mocap_pos, ...), the native backend's has none.
shapes = jax.eval_shape(trainer.init, keys[0], jax.tree.map(lambda x: x[0], hparams))
empty = [jax.tree_util.keystr(p) for p, x in jax.tree_util.tree_leaves_with_path(shapes) if x.size == 0]
print("zero-size leaves:", empty)
fill = lambda key, hp: jax.tree.map(lambda x: jnp.full(x.shape, key[0] % 7, x.dtype), shapes)
init = sharding.parallel(fill, layout.mesh)
state = init(layout.shard(keys), layout.shard(hparams))
# A chunk compiled ahead of its inputs, from their shapes, as prepare_sweep compiles run_chunk.
chunk = sharding.parallel(lambda s, hp: s, layout.mesh, donate_argnums=0)
compiled = chunk.lower(layout.abstract(state), layout.abstract(layout.shard(hparams))).compile()
state = compiled(state, layout.shard(hparams))
state = compiled(state, layout.shard(hparams))  # its own outputs are valid inputs too
for leaf in jax.tree.leaves(state):
  assert leaf.sharding == layout.sharding, leaf.sharding
for x, shape in zip(jax.tree.leaves(layout.gather(state)), jax.tree.leaves(shapes)):
  want = np.stack([np.full(shape.shape, k % 7).astype(shape.dtype) for k in keys[:, 0]])
  np.testing.assert_array_equal(x, want)
print("ok")
"""


@pytest.mark.parametrize("backend", ["mjx", "native"])
def test_panda_task_state_runs_on_four_host_devices(backend):
  """A Panda task's whole train state (MJX's Data has zero-size leaves) comes out of the sweep's init split
  over the runs, so the chunk compiled for that layout takes it (issue 17, item 0: every Panda task on
  `mjx` crashed a multi-device sweep). The full sweep on 4 devices: the slow test below."""
  result = subprocess.run([sys.executable, "-c", PANDA_STATE_CODE, backend], cwd=ROOT, env=_env(None),
                          capture_output=True, text=True, timeout=300)
  assert result.returncode == 0 and "ok" in result.stdout, result.stderr[-4000:]
  if backend == "mjx":
    assert "history" in result.stdout  # the case that failed: zero-size leaves in the state


@pytest.mark.slow
def test_panda_sweep_on_four_host_devices_equals_one_device(tmp_path):
  """scripts/sweep.py --devices 4 on reach_random_cube (mjx backend, tiny sizes) trains, and every run
  equals the one-device sweep within float rounding."""
  args = ["--task", "reach_random_cube", "--ent-coefs", "0", "0.01", "--clip-ranges", "0.1", "0.2", "--seeds", "1",
          "--num-envs", "2", "--n-steps", "4", "--n-epochs", "1", "--num-minibatches", "1", "--hidden-sizes", "8",
          "--total-steps", "16", "--updates-per-chunk", "1", "--task-options", '{"episode_length": 4}',
          "--no-tensorboard"]
  for devices in (4, 1):
    proc = subprocess.Popen([sys.executable, "scripts/sweep.py", *args, "--devices", str(devices),
                             "--out", str(tmp_path / str(devices))], cwd=ROOT, env=_env(None),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert f"on {devices} device(s)" in _finish(proc, timeout=1200)
  for name in ("metrics.npz", "checkpoint.npz"):
    with np.load(tmp_path / "4" / name) as got, np.load(tmp_path / "1" / name) as want:
      for key in want.files:
        if "sps" in key or want[key].dtype.kind in "US":  # throughput; labels and the run record
          continue
        np.testing.assert_allclose(got[key], want[key], rtol=1e-4, atol=1e-5, err_msg=f"{name} {key}")


def test_more_devices_than_visible_is_a_clear_error(tmp_path):
  with pytest.raises(ValueError, match="devices=2, but 1 cpu device"):
    sharding.run_mesh(2)
  with pytest.raises(ValueError, match="devices=-1"):
    sharding.run_mesh(-1)
  with pytest.raises(ValueError, match="devices=2"):
    ppo.run_sweep(ppo.SweepConfig(devices=2, out=tmp_path), progress=False)


@pytest.mark.slow
def test_two_processes_of_two_devices_equal_one_device(reference, tmp_path):
  """Two processes on this host joined by jax.distributed (gloo on CPU), 2 devices each: process 0 writes
  the result of the one-device sweep."""
  _, one_device = reference
  with socket.socket() as s:
    s.bind(("localhost", 0))
    port = s.getsockname()[1]
  launch = ["--out", str(tmp_path), "--distributed", "--coordinator-address", f"localhost:{port}",
            "--num-processes", "2"]
  procs = [_sweep_cli(*launch, "--process-id", str(i), num_devices=2) for i in range(2)]
  stdout = [_finish(p) for p in procs]
  assert "on 4 device(s)" in stdout[0] and "final_success_rate" not in stdout[1]  # process 0 reports
  record = json.loads((tmp_path / "config.json").read_text())["devices"]
  assert record == {"platform": "cpu", "count": 4, "processes": 2, "padded_runs": 8}
  _assert_same_runs(tmp_path, one_device)
