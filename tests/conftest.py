"""Test configuration: the CPU XLA flags must reach XLA before its backend initialises."""

import os

import numpy as np
import pytest

import mjx_envs
from mjx_envs import compile_cache

# Tests never read or fill the user's compile cache (the scripts they start inherit this); the cache's own
# tests point it at a tmp folder.
os.environ[compile_cache.ENV_VAR] = compile_cache.OFF
mjx_envs.configure_cpu()


@pytest.fixture
def rng(request):
  """A fresh numpy Generator per test; its seed is printed so a failure can be replayed
  (TEST_SEED=<seed>)."""
  seed = int(os.environ.get("TEST_SEED", np.random.SeedSequence().entropy % (2**32)))
  print(f"\n[{request.node.name}] TEST_SEED={seed}")
  return np.random.default_rng(seed)
