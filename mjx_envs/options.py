"""Task options checked against their config dataclass: each value of the field's declared type, in range.

`mjx_envs.default_config(name, **overrides)` (and so `make`) passes every override through `typed`,
which reads the field's annotation and accepts only a value of that type (JSON spellings included: a
list for a tuple, an integer for a float), so that `{"attach": "false"}` or `episode_length: 2.5` is a
ValueError naming the field instead of a truthy string or a fractional step count. A config dataclass
may define `validate()` for its ranges (`episode_length >= 1`, ...), written with `require`; it runs
after the overrides are applied, and the task runs it again on construction.

Options are a mapping everywhere in the library; only a command line spells them as JSON (`from_json`).
"""

from __future__ import annotations

import dataclasses
import difflib
import functools
import json
import numbers
import types
import typing
from typing import Any, Callable, Sequence


def typed(config_cls: type, overrides: dict[str, Any]) -> dict[str, Any]:
  """`overrides` converted to the types of `config_cls`'s fields (tuples from lists, floats from ints).

  Raises:
    ValueError: naming the field (or entry) whose value is not of the field's type.
  """
  hints = _hints(config_cls)
  return {name: _typed(name, value, hints[name]) for name, value in overrides.items()}


def from_json(text: str, what: str = "task options") -> dict[str, Any]:
  """The mapping a command line gives as a JSON object, e.g. '{"episode_length": 30}'.

  Raises:
    ValueError: naming `what`, for text that is not valid JSON or not an object.
  """
  try:
    value = json.loads(text)
  except json.JSONDecodeError as e:
    raise ValueError(f"{what} is not valid JSON ({e}): {text!r}") from None
  if not isinstance(value, dict):
    raise ValueError(f"{what} must be a JSON object, got {text!r}")
  return value


def closest(name: str, choices: Sequence[str]) -> str | None:
  """The one of `choices` that a misspelt `name` most likely meant (difflib's closest match with a
  similarity ratio of at least 0.6), or None if none is that close."""
  matches = difflib.get_close_matches(name, choices, n=1)
  return matches[0] if matches else None


def require(config: Any, field: str, ok: Callable[[Any], bool], requirement: str) -> None:
  """Raises ValueError "`field` must be `requirement`, got ..." unless `ok(config.field)`."""
  value = getattr(config, field)
  if not ok(value):
    raise ValueError(f"{field} must be {requirement}, got {value!r}")


@functools.cache
def _hints(config_cls: type) -> dict[str, Any]:
  hints = typing.get_type_hints(config_cls)
  return {f.name: hints[f.name] for f in dataclasses.fields(config_cls)}


def _typed(name: str, value: Any, hint: Any) -> Any:
  origin, args = typing.get_origin(hint), typing.get_args(hint)
  fail = ValueError(f"{name} must be {_describe(hint)}, got {value!r}")
  if origin in (typing.Union, types.UnionType):
    if value is None and type(None) in args:
      return None
    for option in (a for a in args if a is not type(None)):
      try:
        return _typed(name, value, option)
      except ValueError:
        pass
    raise fail
  if origin is typing.Literal:
    if value in args and not isinstance(value, bool):
      return value
    raise fail
  if hint is bool:
    if isinstance(value, bool):
      return value
    raise fail
  if hint is int:
    if isinstance(value, numbers.Integral) and not isinstance(value, bool):
      return int(value)
    raise fail
  if hint is float:
    if isinstance(value, numbers.Real) and not isinstance(value, bool):
      return float(value)
    raise fail
  if hint is str:
    if isinstance(value, str):
      return value
    raise fail
  if origin is tuple:
    if not isinstance(value, (list, tuple)):
      raise fail
    if len(args) == 2 and args[1] is Ellipsis:
      return tuple(_typed(f"{name}[{i}]", v, args[0]) for i, v in enumerate(value))
    if len(value) != len(args):
      raise fail
    return tuple(_typed(f"{name}[{i}]", v, a) for i, (v, a) in enumerate(zip(value, args)))
  if origin is dict:
    if not isinstance(value, dict):
      raise fail
    return {_typed(f"{name} key", k, args[0]): _typed(f"{name}[{k!r}]", v, args[1]) for k, v in value.items()}
  return value  # an annotation not checked here: as given


_NAMES = {bool: ("true or false", "booleans"), int: ("an integer", "integers"), float: ("a number", "numbers"),
          str: ("a string", "strings")}


def _describe(hint: Any, plural: bool = False) -> str:
  if hint in _NAMES:
    return _NAMES[hint][plural]
  origin, args = typing.get_origin(hint), typing.get_args(hint)
  if origin is tuple and len(args) == 2 and args[1] is Ellipsis:
    return "lists" if plural else f"a list of {_describe(args[0], plural=True)}"
  if origin is tuple:
    if len(set(args)) == 1:
      return "lists" if plural else f"a list of {len(args)} {_describe(args[0], plural=True)}"
    return "lists" if plural else f"a list of {len(args)} entries ({', '.join(_describe(a) for a in args)})"
  if origin is dict:
    return "objects" if plural else f"an object of {_describe(args[1], plural=True)} by {_describe(args[0])} key"
  if origin is typing.Literal:
    return f"one of {list(args)}"
  if origin in (typing.Union, types.UnionType):
    return " or ".join("null" if a is type(None) else _describe(a, plural) for a in args)
  return getattr(hint, "__name__", str(hint))
