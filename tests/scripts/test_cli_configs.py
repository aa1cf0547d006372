"""Each setting is declared once: the command lines nest the library's `PPOConfig` and `HParams` (tyro
gives their fields as flags) instead of declaring fields of the same names with defaults of their own."""

import dataclasses
import importlib.util
import pathlib
import sys

import pytest

import ppo

ROOT = pathlib.Path(__file__).resolve().parents[2]
LIBRARY_FIELDS = {f.name for cls in (ppo.PPOConfig, ppo.HParams) for f in dataclasses.fields(cls)}


def _config_class(script: str, name: str):
  spec = importlib.util.spec_from_file_location(pathlib.Path(script).stem + "_cli", ROOT / script)
  module = importlib.util.module_from_spec(spec)
  sys.modules[spec.name] = module  # dataclasses look their module up
  spec.loader.exec_module(module)
  return getattr(module, name)


@pytest.mark.parametrize("script, name", [
    ("scripts/curriculum.py", "CurriculumConfig"), ("scripts/sb3_train.py", "SB3Config"),
    ("scripts/diagnose.py", "DiagnoseConfig"), ("benchmarks/ppo_throughput.py", "BenchConfig"),
    ("benchmarks/sb3_comparison.py", "BenchConfig")])
def test_cli_configs_declare_no_ppo_setting_of_their_own(script, name):
  fields = {f.name for f in dataclasses.fields(_config_class(script, name))}
  assert fields & LIBRARY_FIELDS == set()


def test_sweep_config_declares_no_hparams_field():
  assert {f.name for f in dataclasses.fields(ppo.SweepConfig)} & LIBRARY_FIELDS == set()
