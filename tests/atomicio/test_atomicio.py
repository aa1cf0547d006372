"""The project's one atomic write: what it leaves on disk, and that every package writes through it."""

import json
import os
import zipfile

import numpy as np
import pytest

import atomicio
import kernel_rl as kr
from ppo import checkpoint


def test_write_replaces_the_file_and_leaves_no_temporary(tmp_path):
  path = tmp_path / "sub" / "out.json"
  atomicio.atomic_write(path, lambda f: f.write("old"), mode="w")
  atomicio.atomic_write(path, lambda f: f.write(b"new"))
  assert path.read_bytes() == b"new"
  assert os.listdir(path.parent) == ["out.json"]


def test_a_failing_write_keeps_the_previous_file(tmp_path):
  path = tmp_path / "out.bin"
  path.write_bytes(b"previous")

  def torn(f):
    f.write(b"half of it")
    raise RuntimeError("killed mid-write")

  with pytest.raises(RuntimeError, match="killed mid-write"):
    atomicio.atomic_write(path, torn)
  assert path.read_bytes() == b"previous"
  assert os.listdir(tmp_path) == ["out.bin"]
  with pytest.raises(ValueError, match="mode must be 'wb' or 'w'"):
    atomicio.atomic_write(path, lambda f: None, mode="a")


def test_ppo_and_kernel_rl_write_through_it(tmp_path, monkeypatch):
  """The atomic write existed twice (ppo/checkpoint.py, kernel_rl's agent): both now call atomicio's."""
  written = []
  real = atomicio.atomic_write
  monkeypatch.setattr(atomicio, "atomic_write", lambda path, write, mode="wb": (written.append(
      os.path.basename(path)), real(path, write, mode))[1])
  assert checkpoint.atomic_write is real
  agent = kr.KernelRLAgent(feature_dim=4, num_candidates=2, initial_capacity=4)
  agent.save(tmp_path / "agent.npz")
  assert written[0] == "agent.npz", written
  assert kr.KernelRLAgent.load(tmp_path / "agent.npz").t == 0
  assert json.loads(str(np.load(tmp_path / "agent.npz")["meta"]))["t"] == 0


def test_write_json_round_trips_and_refuses_nan_unless_allowed(tmp_path, rng):
  record = {"x": rng.normal(size=5).tolist(), "n": int(rng.integers(1 << 30)), "s": "α"}
  atomicio.write_json(tmp_path / "a.json", record)
  assert json.loads((tmp_path / "a.json").read_text()) == record
  atomicio.write_json(tmp_path / "a.json", {"bad": float("nan")}, allow_nan=True, indent=1)
  assert np.isnan(json.loads((tmp_path / "a.json").read_text())["bad"])
  with pytest.raises(ValueError):
    atomicio.write_json(tmp_path / "a.json", {"bad": float("nan")})
  assert np.isnan(json.loads((tmp_path / "a.json").read_text())["bad"])  # the last good file
  assert sorted(p.name for p in tmp_path.iterdir()) == ["a.json"]  # no temporary left


def test_write_npz_round_trips(tmp_path, rng):
  arrays = {"a": rng.normal(size=(3, 4)), "b": rng.integers(0, 9, 7)}
  atomicio.write_npz(tmp_path / "a.npz", arrays)
  with np.load(tmp_path / "a.npz") as f:
    for k, v in arrays.items():
      np.testing.assert_array_equal(f[k], v)


def test_write_npz_compress_deflates_and_round_trips(tmp_path, rng):
  """Metrics kept as results are written deflated (about half the bytes of a sweep's metrics.npz)."""
  steps = rng.integers(0, 4, size=(6, 3, 200)).astype(np.float32)  # a metric's few distinct values
  arrays = {"charts/success_rate": steps, "seed": rng.integers(0, 2**31, 3)}
  atomicio.write_npz(tmp_path / "stored.npz", arrays)
  atomicio.write_npz(tmp_path / "deflated.npz", arrays, compress=True)
  with zipfile.ZipFile(tmp_path / "deflated.npz") as z:
    assert {i.compress_type for i in z.infolist()} == {zipfile.ZIP_DEFLATED}
  with zipfile.ZipFile(tmp_path / "stored.npz") as z:
    assert {i.compress_type for i in z.infolist()} == {zipfile.ZIP_STORED}
  assert (tmp_path / "deflated.npz").stat().st_size < 0.5 * (tmp_path / "stored.npz").stat().st_size
  with np.load(tmp_path / "deflated.npz") as f:
    for k, v in arrays.items():
      np.testing.assert_array_equal(f[k], v)


def test_written_files_get_the_mode_open_gives(tmp_path, rng):
  """0666 less the umask, as `open(path, "w")` creates it (mkstemp alone gives 0600)."""
  mask = int(rng.choice([0o022, 0o002, 0o077]))
  old = os.umask(mask)
  try:
    atomicio.atomic_write(tmp_path / "a.bin", lambda f: f.write(b"x"))
    with open(tmp_path / "b.bin", "w") as f:
      f.write("x")
  finally:
    os.umask(old)
  assert (tmp_path / "a.bin").stat().st_mode & 0o777 == (tmp_path / "b.bin").stat().st_mode & 0o777
  assert (tmp_path / "a.bin").stat().st_mode & 0o777 == 0o666 & ~mask


def test_the_sweep_and_the_clutter_learner_raise_one_corrupt_file_error():
  """A damaged file of the sweep and one of the clutter learner are caught by one `except`: ppo's
  CorruptFileError is atomicio's (they were two classes, so `except ppo.checkpoint.CorruptFileError`
  missed a damaged agent file)."""
  assert checkpoint.CorruptFileError is atomicio.CorruptFileError
