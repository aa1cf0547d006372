"""Ctrl-C for the command-line drivers: a clean exit that says how to continue, at once, even mid-compile.

Python delivers a SIGINT as KeyboardInterrupt in the main thread only between bytecodes, so a main thread
inside a long XLA compile (or any C call) hears it only when that call returns, and then prints a JAX
traceback. `run_interruptibly` runs the work in a daemon thread instead and waits for it in the main thread,
where the wait is interrupted at once: it prints the message (e.g. the exact `--resume` command) and ends
the process with exit status 130 (128 + SIGINT) by `os._exit`, which does not wait for the worker. That
is safe because every file of a run is written atomically (`ppo.checkpoint`) and its folder lock dies with
the process (`ppo.run_dir`): what the interrupted run leaves is its last complete chunk.
"""

from __future__ import annotations

import os
import shlex
import sys
import threading
from typing import Any, Callable, Sequence

EXIT_INTERRUPTED = 130


def resume_command(argv: Sequence[str], flag: str = "--resume") -> str:
  """The command line `argv` (sys.argv) as a shell command that resumes: `<this interpreter> <argv> --resume`.

  The interpreter is this process's own (`sys.executable`), so that the command works as printed
  whether or not the virtual environment that runs it is activated."""
  args = [a for a in argv[1:] if a not in (flag, "--no-" + flag[2:])]
  return shlex.join([sys.executable, argv[0], *args, flag])


def run_interruptibly(work: Callable[[], Any], on_interrupt: Callable[[], str]) -> Any:
  """`work()`, run in a daemon thread; its result is returned and its exception raised here. On Ctrl-C,
  prints `on_interrupt()` to stderr and exits the process (status 130) without waiting for `work`."""
  outcome: dict[str, Any] = {}

  def target():
    try:
      outcome["result"] = work()
    except BaseException as e:  # pylint: disable=broad-except  (re-raised in the main thread)
      outcome["error"] = e

  worker = threading.Thread(target=target, name="interruptible-work", daemon=True)
  try:
    worker.start()
    while worker.is_alive():
      worker.join(0.2)
  except KeyboardInterrupt:
    if sys.stdout.isatty():
      sys.stdout.write("\x1b[?25h")  # a progress bar may have hidden the cursor
    sys.stdout.flush()
    sys.stderr.write(f"\n{on_interrupt()}\n")
    sys.stderr.flush()
    os._exit(EXIT_INTERRUPTED)  # pylint: disable=protected-access
  if "error" in outcome:
    raise outcome["error"]
  return outcome["result"]
