"""The printed resume command runs as printed, whether or not the virtual environment is activated."""

import os
import shlex
import sys

from ppo import interrupt


def test_the_resume_command_names_this_interpreter_and_resumes_once():
  """Issue 35: the printed command began with a bare `python`, which outside an activated venv is another
  interpreter (or none) than the one that ran the sweep."""
  argv = ["scripts/sweep.py", "--out", "runs/a b", "--resume", "--seeds", "2"]
  words = shlex.split(interrupt.resume_command(argv))
  assert words[0] == sys.executable and os.access(words[0], os.X_OK)
  assert words[1:] == ["scripts/sweep.py", "--out", "runs/a b", "--seeds", "2", "--resume"]
