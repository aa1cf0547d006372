"""configure_cpu: the flags it appends, the host device count, and jaxlib 0.10's thread-pool workaround."""

import os

import pytest

from mjx_envs import xla


@pytest.fixture
def fresh(monkeypatch):
  """A process whose backend has not started, with no XLA_FLAGS / PJRT_NPROC (restored afterwards)."""
  monkeypatch.setattr(xla, "_backends_initialised", lambda: False)
  monkeypatch.setenv("XLA_FLAGS", "")
  monkeypatch.delenv("PJRT_NPROC", raising=False)
  return monkeypatch


def _set_jaxlib(monkeypatch, version):
  monkeypatch.setattr(xla, "_jaxlib_version", lambda: version)


@pytest.mark.parametrize("version", [(0, 10, 2), (0, 12, 1)])
def test_device_count_replaces_the_one_in_xla_flags(fresh, version):
  _set_jaxlib(fresh, version)
  fresh.setenv("XLA_FLAGS", "--xla_force_host_platform_device_count=8 --xla_dump_to=/tmp/x")
  flags = xla.configure_cpu(4).split()
  assert [f for f in flags if f.startswith(xla.DEVICE_COUNT_FLAG)] == [f"{xla.DEVICE_COUNT_FLAG}=4"]
  assert "--xla_dump_to=/tmp/x" in flags and set(xla.CPU_XLA_FLAGS) <= set(flags)
  assert (xla.FUSION_EMITTERS_OFF in flags) == (version < (0, 11))


def test_old_jaxlib_with_several_host_devices_gets_a_larger_pool(fresh):
  _set_jaxlib(fresh, (0, 10, 2))
  xla.configure_cpu(4)
  assert int(os.environ["PJRT_NPROC"]) == max(os.cpu_count() or 1, 4 * xla.POOL_THREADS_PER_DEVICE)


@pytest.mark.parametrize("num_devices", [1, None])
def test_old_jaxlib_with_one_host_device_gets_a_larger_pool_too(fresh, num_devices):
  # one device on 2 cores deadlocked too: two of the initialisation's QRs blocked the 2 pool threads
  _set_jaxlib(fresh, (0, 10, 2))
  xla.configure_cpu(num_devices)
  assert int(os.environ["PJRT_NPROC"]) == max(os.cpu_count() or 1, xla.POOL_THREADS_PER_DEVICE)


def test_old_jaxlib_device_count_from_xla_flags(fresh):
  _set_jaxlib(fresh, (0, 10, 2))
  fresh.setenv("XLA_FLAGS", f"{xla.DEVICE_COUNT_FLAG}=3")
  xla.configure_cpu()
  assert int(os.environ["PJRT_NPROC"]) >= 3 * xla.POOL_THREADS_PER_DEVICE


@pytest.mark.parametrize("version, num_devices, preset", [
    ((0, 12, 1), 4, None),   # newer jaxlib: no LAPACK pool path, nothing to do
    ((0, 10, 2), 4, "5"),    # the user's own setting wins
])
def test_pool_left_alone(fresh, version, num_devices, preset):
  _set_jaxlib(fresh, version)
  if preset is not None:
    fresh.setenv("PJRT_NPROC", preset)
  xla.configure_cpu(num_devices)
  assert os.environ.get("PJRT_NPROC") == preset


def test_refuses_after_the_backend_started(monkeypatch):
  monkeypatch.setattr(xla, "_backends_initialised", lambda: True)
  monkeypatch.setenv("XLA_FLAGS", "")
  with pytest.raises(RuntimeError, match="before the first JAX computation"):
    xla.configure_cpu()


def test_repeat_call_after_the_backend_started_changes_nothing_and_passes(monkeypatch):
  monkeypatch.setattr(xla, "_backends_initialised", lambda: False)
  monkeypatch.setenv("XLA_FLAGS", "--xla_dump_to=/tmp/x")
  flags = xla.configure_cpu(2)
  monkeypatch.setattr(xla, "_backends_initialised", lambda: True)
  assert xla.configure_cpu(2) == flags == os.environ["XLA_FLAGS"]
  with pytest.raises(RuntimeError, match="before the first JAX computation"):
    xla.configure_cpu(3)
