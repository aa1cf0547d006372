"""Counts XLA backend compilations (a public jax.monitoring event) inside a `with` block."""

import jax


class CompileCounter:
  """`with CompileCounter() as c: ...` leaves in `c.count` the XLA compiles the block ran."""

  def __enter__(self):
    self.count = 0
    self._listener = lambda name, *_, **__: setattr(
        self, "count", self.count + (name == "/jax/core/compile/backend_compile_duration"))
    jax.monitoring.register_event_duration_secs_listener(self._listener)
    return self

  def __exit__(self, *exc):
    jax.monitoring.unregister_event_duration_listener(self._listener)
