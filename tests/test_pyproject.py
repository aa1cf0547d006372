"""pyproject.toml's [gpu] extra: JAX's CUDA build at the jax version the package needs, and MuJoCo Warp."""

import pathlib
import tomllib

from packaging.requirements import Requirement

ROOT = pathlib.Path(__file__).resolve().parents[1]


def _requirements(items):
  return {r.name: r for r in map(Requirement, items)}


def test_gpu_extra_brings_jax_cuda_at_the_base_jax_bound_and_warp():
  project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
  base = _requirements(project["dependencies"])
  gpu = _requirements(project["optional-dependencies"]["gpu"])
  assert gpu["jax"].extras & {"cuda12", "cuda13"}, gpu["jax"]
  assert gpu["jax"].specifier == base["jax"].specifier  # the CUDA build of the jax the package pins
  warp = _requirements(project["optional-dependencies"]["warp"])["warp-lang"]
  assert gpu["warp-lang"].specifier == warp.specifier
