"""TensorBoard event files of a sweep, beside its metrics.npz: one run directory per
configuration x seed, every metric under its namespaced key (`charts/success_rate`,
`losses/approx_kl`, ...) at the step `charts/env_steps`.

    tensorboard --logdir runs/x/tensorboard

Runs are `<out>/tensorboard/<configuration label>/seed_<seed>` (the label names the swept values,
as in curves.png). The event files are a copy of the checkpoint's metric history, kept equal to it:

* each chunk's events are written and flushed to the OS *before* the chunk's checkpoint (written
  synchronously: tensorboardX's `SummaryWriter` queues events in a thread and flushes them every
  `flush_secs`, so a killed process lost them), so a kill never leaves fewer points than the
  checkpoint holds;
* a session (a fresh start or a resume) deletes the run's event files and writes the whole history
  it starts from, so after a resume they hold exactly the points of an uninterrupted run (none lost,
  none from the chunk a kill cut short).

Non-finite values (an update in which no episode finished has NaN episode statistics) are skipped.
"""

from __future__ import annotations

import pathlib
import time

import numpy as np
from tensorboardX.event_file_writer import EventsWriter
from tensorboardX.proto import event_pb2
from tensorboardX.summary import scalar

STEP_KEY = "charts/env_steps"
EVENT_FILES = "events.out.tfevents.*"


def run_dir(out: pathlib.Path, label: str, seed: int) -> pathlib.Path:
  """The event directory of one run."""
  return pathlib.Path(out) / "tensorboard" / label.replace(", ", ",").replace("/", "_") / f"seed_{seed}"


class SweepEventLog:
  """Writes the [C, S, U] metrics of a sweep as scalars of C x S TensorBoard runs.

  Args:
    out: the sweep's output directory.
    labels: [C] configuration labels; seeds: [S] seeds.
    history: the [C, S, U] metrics the session starts from ({} on a fresh start): every run's old
      event files are replaced by one holding these.
  """

  def __init__(self, out: pathlib.Path, labels: list[str], seeds: list[int],
               history: dict[str, np.ndarray] | None = None):
    self.writers = []
    for label in labels:
      row = []
      for seed in seeds:
        directory = run_dir(out, label, seed)
        directory.mkdir(parents=True, exist_ok=True)
        for old in directory.glob(EVENT_FILES):
          old.unlink()
        row.append(EventsWriter(str(directory / "events")))
      self.writers.append(row)
    if history:
      self.write(history)

  def write(self, metrics: dict[str, np.ndarray]) -> None:
    """Logs every [C, S, U] array of `metrics` at the steps of `charts/env_steps`, and flushes."""
    steps = np.asarray(metrics[STEP_KEY])
    wall_time = time.time()
    for c, row in enumerate(self.writers):
      for s, writer in enumerate(row):
        for key, values in metrics.items():
          values = np.asarray(values)
          if values.shape != steps.shape or key == STEP_KEY:
            continue
          for step, value in zip(steps[c, s], values[c, s]):
            if np.isfinite(value):
              writer.write_event(event_pb2.Event(wall_time=wall_time, step=int(step),
                                                 summary=scalar(key, float(value))))
        writer.flush()

  def close(self) -> None:
    for row in self.writers:
      for writer in row:
        writer.close()
