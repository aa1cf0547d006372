"""Task registry: `make(name, **overrides)` builds a registered task from its config dataclass."""

from __future__ import annotations

import dataclasses
from typing import Callable

from mjx_envs import options
from mjx_envs.core import Env

# name -> (env class, config dataclass)
_REGISTRY: dict[str, tuple[Callable[..., Env], type]] = {}


def register(name: str, config_cls: type):
  """Class decorator registering `env_cls(config)` under `name` with its config dataclass."""

  def wrap(env_cls):
    if name in _REGISTRY:
      raise ValueError(f"task {name!r} is registered twice")
    _REGISTRY[name] = (env_cls, config_cls)
    return env_cls

  return wrap


def registered() -> list[str]:
  """Names of every registered task, sorted."""
  return sorted(_REGISTRY)


def default_config(name: str, **overrides):
  """The config dataclass instance of task `name`, its fields replaced by `overrides`; builds nothing, so it
  is cheap where only a setting is wanted (e.g. the episode length).

  Raises:
    ValueError: naming the option, for an unknown one, a value not of the field's type (`mjx_envs.options`:
      `{"attach": "false"}` is not a bool), or one out of the range the config's `validate()` allows.
  """
  config_cls = _lookup(name)[1]
  fields = {f.name for f in dataclasses.fields(config_cls)}
  unknown = sorted(set(overrides) - fields)
  if unknown:
    closest = {u: options.closest(u, sorted(fields)) for u in unknown}
    meant = [f"{m!r} for {u!r}" for u, m in closest.items() if m is not None]
    hint = f"; did you mean {', '.join(meant)}?" if meant else ";"
    raise ValueError(
        f"unknown option(s) {unknown} for task {name!r}{hint} valid options: {sorted(fields)}"
    )
  config = dataclasses.replace(config_cls(), **options.typed(config_cls, overrides))
  if hasattr(config, "validate"):
    config.validate()
  return config


def make(name: str, **overrides) -> Env:
  """Builds task `name`; `overrides` replace fields of its config (unknown fields are an error)."""
  return _lookup(name)[0](default_config(name, **overrides))


def make_for_worlds(name: str, worlds: int, **overrides) -> Env:
  """`make(name, **overrides)` for a program that steps `worlds` envs in one call (vmapped envs x runs):
  the warp backend's contact buffer, shared by all of them, is sized for `worlds` unless `overrides` sets
  `max_worlds`; other backends need no sizing."""
  env = make(name, **overrides)
  config = getattr(env, "config", None)
  if getattr(config, "backend", None) != "warp" or "max_worlds" in overrides or config.max_worlds >= worlds:
    return env
  return make(name, **overrides, max_worlds=int(worlds))


def _lookup(name: str):
  if name not in _REGISTRY:
    meant = options.closest(name, registered())
    hint = f"; did you mean {meant!r}?" if meant else ";"
    raise ValueError(f"unknown task {name!r}{hint} registered tasks: {registered()}")
  return _REGISTRY[name]
