"""Fault injection for tests/scripts/test_clear_clutter.py: scripts/clear_clutter.py killed with
SIGKILL again and again, each time resumed, then run to its end.

    python tests/scripts/kill_resume.py OUT SEED KILLS MAX_DELAY_S -- <clear_clutter.py arguments>

Imports once, then forks each run of `clear_clutter.main` (so a run starts without the imports, the
slow part of a launch on a loaded CPU; nothing has started JAX before a fork). A run is killed a
random delay (uniform in [0, MAX_DELAY_S)) after it saved its first step, wherever it then is
(perception, decision, physics, between the two files' writes); the next resumes with --resume.
After KILLS kills one more run goes to the end. Prints one JSON line: the delays and the exit status
of the last run.
"""

from __future__ import annotations

import json
import os
import signal
import sys
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.join(ROOT, "scripts"))
import clear_clutter  # noqa: E402  pylint: disable=wrong-import-position


def _saved(out: str) -> set:
  """What the agent files say of the progress: a new step saved changes it."""
  if not os.path.isdir(out):
    return set()
  return {(f, os.stat(os.path.join(out, f)).st_mtime_ns) for f in os.listdir(out)
          if f.endswith(".agent.npz")}


def _start(argv: list[str]) -> int:
  pid = os.fork()
  if pid == 0:  # the run; its output would only interleave with the parent's
    code = 1
    try:
      fd = os.open(os.devnull, os.O_WRONLY)
      os.dup2(fd, 1)
      clear_clutter.main(argv)
      code = 0
    except SystemExit as e:
      code = e.code if isinstance(e.code, int) else 1
    finally:
      os._exit(code)  # pylint: disable=protected-access
  return pid


def main() -> None:
  out, seed, kills, max_delay = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), float(sys.argv[4])
  argv = sys.argv[sys.argv.index("--") + 1:] + ["--out", out]
  rng = np.random.default_rng(seed)
  delays = []
  for i in range(kills):
    before = _saved(out)
    pid = _start(argv + (["--resume"] if i else []))
    while _saved(out) == before:
      if os.waitpid(pid, os.WNOHANG) != (0, 0):
        raise SystemExit(f"run {i} ended before it was killed: choose more steps")
      time.sleep(0.01)
    delays.append(float(rng.uniform(0.0, max_delay)))
    time.sleep(delays[-1])
    os.kill(pid, signal.SIGKILL)
    os.waitpid(pid, 0)
  _, status = os.waitpid(_start(argv + ["--resume"]), 0)
  print(json.dumps(dict(delays=delays, exit_status=os.waitstatus_to_exitcode(status))), flush=True)


if __name__ == "__main__":
  main()
