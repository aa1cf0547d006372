"""The trainer's package boundary: no `ppo` module imports torch or Stable-Baselines3 (the SB3 bridge
lives in `mjx_envs.interop.sb3`), and importing `ppo` registers no task (the toy `point_reach` is
`mjx_envs`'s)."""

import ast
import pathlib
import subprocess
import sys

import ppo

TORCH_SIDE = {"torch", "stable_baselines3"}


def imported_packages(path: pathlib.Path) -> set[str]:
  """The top-level packages that the module at `path` imports, anywhere in it."""
  names = set()
  for node in ast.walk(ast.parse(path.read_text())):
    if isinstance(node, ast.Import):
      names.update(alias.name.split(".")[0] for alias in node.names)
    elif isinstance(node, ast.ImportFrom) and node.level == 0:
      names.add(node.module.split(".")[0])
  return names


def test_no_ppo_module_imports_torch_or_sb3():
  modules = sorted(pathlib.Path(ppo.__file__).parent.glob("*.py"))
  assert len(modules) > 10
  offenders = {m.name: sorted(imported_packages(m) & TORCH_SIDE) for m in modules}
  assert {k: v for k, v in offenders.items() if v} == {}


def test_importing_ppo_registers_no_task():
  code = "import mjx_envs; before = mjx_envs.registered(); import ppo; print(mjx_envs.registered() == before)"
  out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
  assert out.split() == ["True"]
