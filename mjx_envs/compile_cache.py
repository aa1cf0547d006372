"""JAX's persistent compilation cache, on for every script: a compile is paid once per machine.

A sweep's program takes 13 s to compile on a 2-core CPU and 20-70 s on a GPU, every launch, even when
only its swept (traced) values change. With the cache on, a relaunch, a resume or a new sweep over other
traced values loads the compiled executable from disk instead.

The folder is, in order: the ``CLUTTER_RL_COMPILE_CACHE`` environment variable (a folder, or ``off`` to
turn the cache off); JAX's own ``jax_compilation_cache_dir`` where the user already set it (e.g. through
``JAX_COMPILATION_CACHE_DIR``); else ``$XDG_CACHE_HOME/clutter-rl/jax`` (``~/.cache/clutter-rl/jax``).

Programs with host callbacks are compiled every launch: JAX does not write them to the cache ("uses host
callbacks"), and the ``native`` backend steps MuJoCo through a batched `jax.pure_callback`, so every
program that steps it (reset, step, a sweep's training chunk) compiles afresh; ``mjx`` programs are cached.

JAX sets its cache up at the first compile, so :func:`configure` must run before it; `mjx_envs.configure_cpu`
calls it, where every script already calls that. Nothing happens on import.
"""

from __future__ import annotations

import os
import pathlib

ENV_VAR = "CLUTTER_RL_COMPILE_CACHE"
OFF = "off"
MIN_COMPILE_SECONDS = 0.1  # JAX's default (1 s) would leave out the evaluation and reset programs


def default_dir() -> pathlib.Path:
  """``$XDG_CACHE_HOME/clutter-rl/jax``, ``~/.cache/clutter-rl/jax`` where XDG_CACHE_HOME is unset."""
  root = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
  return pathlib.Path(root) / "clutter-rl" / "jax"


def configure(cache_dir: str | os.PathLike | None = None) -> pathlib.Path | None:
  """Turns JAX's persistent compilation cache on in `cache_dir` (None: as the module docstring says).

  Returns:
    The cache folder, or None when ``CLUTTER_RL_COMPILE_CACHE=off`` turns it off.

  Raises:
    ValueError: if the folder exists as a file or cannot be created (naming it and the variable).
  """
  import jax  # pylint: disable=import-outside-toplevel

  chosen = cache_dir if cache_dir is not None else os.environ.get(ENV_VAR)
  if chosen is not None and str(chosen).strip().lower() == OFF:
    jax.config.update("jax_enable_compilation_cache", False)
    return None
  if chosen is None or str(chosen) == "":
    chosen = jax.config.jax_compilation_cache_dir or default_dir()
  path = pathlib.Path(chosen).expanduser()
  try:
    path.mkdir(parents=True, exist_ok=True)
  except OSError as e:
    raise ValueError(f"compile cache folder {path} cannot be created ({e}): set {ENV_VAR} to a writable "
                     f"folder, or {ENV_VAR}={OFF}") from e
  jax.config.update("jax_enable_compilation_cache", True)
  jax.config.update("jax_compilation_cache_dir", str(path))
  jax.config.update("jax_persistent_cache_min_compile_time_secs", MIN_COMPILE_SECONDS)
  jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
  return path


def current_dir() -> str | None:
  """The folder JAX caches compiled programs in now (None: the cache is off), as config.json records it."""
  import jax  # pylint: disable=import-outside-toplevel

  if not jax.config.jax_enable_compilation_cache or not jax.config.jax_compilation_cache_dir:
    return None
  return str(jax.config.jax_compilation_cache_dir)
